"""The control laws, one record each, which the controller dispatches through.

:class:`~hydro_backstepping.core.tracking_controller.TrackingController` evaluates a law
through its record; the report, the trial and the tuner read what it needs from there too.

A record names the law, says how to evaluate it and what it needs: the paper's unit weights,
the memory and ``extension.*`` gains of the extended laws, the load force from the piston
observer, whether Theorem 1's rate and bound apply, whether the force comes from positions
alone (the PID; the backstepping errors are then evaluated for monitoring only), and the
estimator options it is meant to run with.  Adding a law is a record here and its evaluation
(docs/laws.md shows one); another package adds its own by declaring its records under the
entry-point group ``LAW_ENTRY_POINTS``, which the registry loads with the package's laws.

Every law but the PID inverts the hydraulic and the spool mode along the measured state.  A
sampled law follows a mode of natural frequency omega only while it turns through at most
``MODE_TURN_LIMIT`` radians in a control period, omega T <= 1: the control rates a law is
declared for (:meth:`Law.sampling_problems`; docs/envelope.md shows the loops lost beyond).
Unless the parameters name a law, a rig runs the one its model and control rate give
(:func:`default_law`): the paper's law within its rates, the PID beyond them.

An evaluation takes a :class:`LawInputs`, the estimates of the extended laws' memory and the
state, reference and reference time the law runs at, and returns (BacksteppingOutput,
Estimates of the rates of its memory, or None).
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
import math
from typing import NamedTuple

from hydro_backstepping.core.capability import (
    RigFrequencies,
    rig_problems,
    transducer_range_problem,
)
from hydro_backstepping.core.extended_laws import CompiledPredictiveLaw, extended_law
from hydro_backstepping.core.model import guarded_pressure_span

MODE_TURN_LIMIT = 1.0  # [rad] a mode the law inverts may turn through in one control period
DEFAULT_LAW = 'backstepping_predictive'  # where the control rate resolves the modes it inverts
UNRESOLVED_MODES_LAW = 'pid'  # beyond that: it inverts no mode
LAW_ENTRY_POINTS = 'hydro_backstepping.laws'  # entry-point group of other packages' Law records


class LawInputs(NamedTuple):
    """What a law's evaluation reads of the controller, as it stands between changes."""

    model: object  # ModelParameters
    gains: object  # BacksteppingGains the law evaluates with
    extension: object  # ExtensionGains
    compiled: object  # CompiledLaw of model and gains
    compiled_form: object  # what the law's Law.compiled_form built, or None
    estimator: object  # StateEstimator
    reference: object  # x_d(t)
    period: float  # [s]


@dataclass(frozen=True)
class Law:
    """One control law and what it needs."""

    name: str
    evaluate: Callable
    paper_form: bool = False  # evaluated with every weight one, as printed
    extended: bool = False  # memory (Estimates) and the extension.* gains
    observed: bool = False  # FL-hat = FL - mL d-hat from the piston observer
    theorem_1: bool = False  # Theorem 1's rate and bound apply
    positions_only: bool = False  # the force comes from positions; errors for monitoring
    estimator_options: dict = field(default_factory=dict)  # EstimatorOptions fields
    # (model, gains, extension) -> the law's own compiled evaluation, built once per setting
    # (LawInputs.compiled_form); None: the law evaluates through CompiledLaw alone.
    compiled_form: Callable | None = None

    def gains_of(self, gains):
        """Return the gains this law evaluates with: ``gains``, every weight one if paper form."""
        return gains.paper_form() if self.paper_form else gains

    def lowest_control_rate(self, model):
        """Return the lowest control rate [Hz] this law is declared for on ``model``.

        omega T <= ``MODE_TURN_LIMIT`` for each mode it inverts; 0 for the PID, which inverts
        none.
        """
        if self.positions_only:
            return 0
        frequencies = RigFrequencies.of(model, 1.0)
        return math.ceil(max(frequencies.hydraulic, frequencies.spool) / MODE_TURN_LIMIT)

    def sampling_problems(self, model, period):
        """Return [one line naming the modes this law inverts that ``period`` [s] misses].

        A mode resolves when omega T <= ``MODE_TURN_LIMIT``; [] where every mode does, and
        for the PID, which inverts none (its feedforward runs along the reference).
        """
        if self.positions_only:
            return []
        frequencies = RigFrequencies.of(model, period)
        beyond = [(mode, omega) for mode, omega in (('hydraulic', frequencies.hydraulic),
                                                    ('spool', frequencies.spool))
                  if omega * period > MODE_TURN_LIMIT]
        if not beyond:
            return []
        modes = ' and the '.join(f'{mode} mode ({omega:.0f} rad/s, {omega * period:.2g} rad '
                                 f'a period)' for mode, omega in beyond)
        return [f'law {self.name} at {1.0 / period:g} Hz inverts the {modes}, beyond the '
                f'{MODE_TURN_LIMIT:g} rad a period it is declared for, and can lose the loop: '
                f'raise control_rate to {self.lowest_control_rate(model):d} Hz or more, '
                f'or use law: {UNRESOLVED_MODES_LAW}, which inverts none']


def inside_condition_27(model, state):
    """Return ``state``, or a copy with its pressures moved PRESSURE_GUARD inside (27)."""
    low, high = guarded_pressure_span(model)
    piston_pressure, rod_pressure = state.piston_pressure, state.rod_pressure
    if low <= piston_pressure <= high and low <= rod_pressure <= high:
        return state
    return state._replace(piston_pressure=min(max(piston_pressure, low), high),
                          rod_pressure=min(max(rod_pressure, low), high))


def predicted_within(compiled, predict, state):
    """``predict(state)``, or None where that leaves the model's guarded domain (16), (27).

    ``compiled`` (the CompiledLaw) tests the domain (``within_guarded_domain``).
    """
    try:
        ahead = predict(state)
    except (ValueError, ZeroDivisionError, OverflowError):  # ModelDomainError is a ValueError
        return None
    return ahead if compiled.within_guarded_domain(ahead) else None


def _backstepping(inputs, estimates, state, reference, time):
    return inputs.compiled(state, reference), None


def _extended(name):
    def evaluate(inputs, estimates, state, reference, time):
        return extended_law(inputs.model, inputs.gains, inputs.extension, state, reference,
                            estimates, name, inputs.compiled)
    return evaluate


def _predictive(inputs, estimates, state, reference, time):
    """Evaluate the predictive law, compiled (``predictive_step`` of extended_laws).

    Delta = T/2 + prediction_lead; the reference at t_k + Delta; the spool observer's applied
    force and current lag for the prediction passes.
    """
    horizon = 0.5 * inputs.period + inputs.extension.prediction_lead
    estimator = inputs.estimator
    return inputs.compiled_form(state, reference, inputs.reference.sample(time + horizon),
                                horizon, estimates, estimator.spool.applied_force,
                                estimator.options.current_time_constant)


def plugged_in_laws(known):
    """Return the Law records other packages declare under ``LAW_ENTRY_POINTS``.

    A ValueError names an entry point that is not a Law or whose name is taken (``known``).
    """
    laws = []
    for entry in entry_points(group=LAW_ENTRY_POINTS):
        law = entry.load()
        where = f'entry point {entry.name!r} = {entry.value!r} of group {LAW_ENTRY_POINTS!r}'
        if not isinstance(law, Law):
            raise ValueError(f'{where} is a {type(law).__name__}, not a '
                             f'hydro_backstepping.core.laws.Law record')
        if law.name in known or law.name in (other.name for other in laws):
            raise ValueError(f'{where} registers the law {law.name!r}, whose name is taken: '
                             f'give the record another name')
        laws.append(law)
    return laws


_PACKAGE_LAWS = (
    Law('backstepping', _backstepping, theorem_1=True),
    Law('backstepping_paper', _backstepping, paper_form=True, theorem_1=True),
    Law('pid', _backstepping, positions_only=True),
    Law('backstepping_integral', _extended('backstepping_integral'), extended=True),
    Law('backstepping_adaptive', _extended('backstepping_adaptive'), extended=True),
    Law('backstepping_observer', _extended('backstepping_observer'), extended=True,
        observed=True),
    # It trusts the model: a Kalman spool observer and the pressures filtered through the
    # model (its figures in docs/paper.md and the robustness benchmark are with these).
    Law('backstepping_predictive', _predictive, extended=True, observed=True,
        estimator_options={'spool_drift_density': 0.03, 'pressure_correction': 0.15},
        compiled_form=CompiledPredictiveLaw),
)
REGISTRY = {law.name: law for law in _PACKAGE_LAWS}
REGISTRY.update((law.name, law) for law in plugged_in_laws(REGISTRY))
LAWS = tuple(REGISTRY)
EXTENDED_LAWS = tuple(name for name, law in REGISTRY.items() if law.extended)


def configuration_problems(model, reference, law, period, pressure_range=(-math.inf, math.inf)):
    """Return a line for each thing the rig cannot do as configured, none if it can.

    What the rig cannot be asked (:func:`~hydro_backstepping.core.capability.rig_problems`),
    the modes ``law`` runs too slowly for at ``period`` [s] (:meth:`Law.sampling_problems`),
    and a ``pressure_range`` (low, high) [Pa] of the transducers that misses part of PT..PS.
    """
    transducers = transducer_range_problem(model, *pressure_range)
    return (rig_problems(model, reference) + law_named(law).sampling_problems(model, period)
            + ([transducers] if transducers else []))


def default_law(model, period):
    """Return the name of the law a rig of ``model`` runs every ``period`` [s] by default.

    ``DEFAULT_LAW`` where ``period`` resolves the modes it inverts
    (:meth:`Law.sampling_problems`), else ``UNRESOLVED_MODES_LAW``, whose default
    feedforward comes from the model (docs/laws.md says why these two).
    """
    if REGISTRY[DEFAULT_LAW].sampling_problems(model, period):
        return UNRESOLVED_MODES_LAW
    return DEFAULT_LAW


def law_named(name):
    """Return the Law called ``name``; a ValueError names the valid ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f'unknown law {name!r}; valid laws are: {", ".join(LAWS)}') from None
