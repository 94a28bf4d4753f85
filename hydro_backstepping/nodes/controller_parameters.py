"""The controller node's parameter surface: its parameter groups, and what they build.

One :class:`~hydro_backstepping.nodes.ros_parameters.ParameterGroup` per concern
(:func:`controller_groups`): ``loop`` (``law`` and the loop's read-only settings),
``backstepping`` (``backstepping.*``, :class:`~hydro_backstepping.core.backstepping
.BacksteppingTuning`), ``pid`` (``pid.*``), ``reference`` (``reference.kind`` and the fields of
every reference class), ``extension`` (``extension.*``) and ``estimator`` (``estimator.*``,
read-only).  The defaults follow from the rig: the law's from the model and the control rate
(:func:`~hydro_backstepping.core.laws.default_law`), every gain's from the model, and the
estimator's from the law configured.  :func:`runtime_config` builds the law, gains and
reference from the groups (the node validates a change with it and keeps what it built) and
:func:`control_loop` the whole loop: the node and the offline twin of a trial build theirs
with it.
"""

from typing import NamedTuple

from hydro_backstepping.core.backstepping import BacksteppingGains, BacksteppingTuning
from hydro_backstepping.core.control_loop import (
    COAST_LIMIT,
    PREDICT_DELAY,
    RESTART_PERIODS,
    STALE_PERIODS,
    ControlLoop,
)
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.extended_laws import ExtensionGains
from hydro_backstepping.core.laws import LAWS, default_law, law_named
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import (
    REFERENCE_KINDS,
    fit_to_rig,
    make_reference,
    within_stroke,
)
from hydro_backstepping.core.tracking_controller import TrackingController
from hydro_backstepping.nodes.ros_parameters import (
    InvalidParameterError,
    ParameterGroup,
    ParameterSpec,
    specs_from,
)

LOOP_SETTING_SPECS = (
    ParameterSpec('stale_periods', STALE_PERIODS, '', (1, 1000),
                  'A sensor sample older than this many control periods is late: the law '
                  'pauses (see coast_limit).', read_only=True),
    ParameterSpec('coast_limit', COAST_LIMIT, 's', (0.0, 10.0),
                  'Late (stale) sensor samples keep the last command for up to this long; '
                  'then, and at once for a missing or invalid sample, the loop holds 0 N.',
                  read_only=True),
    ParameterSpec('restart_periods', RESTART_PERIODS, '', (0, 1000000),
                  'A hold longer than this many control periods ends in a restart from the '
                  'measured state (estimator re-seeded, the reference time runs on); a '
                  'shorter one resumes in place.', read_only=True),
    ParameterSpec('predict_delay', PREDICT_DELAY, '', None,
                  'Wall mode: run the law on the state the model predicts over the age of the '
                  "encoder sample, under the commands sent meanwhile (the hosts' clocks must "
                  'agree).', read_only=True),
)
LOOP_SETTINGS = tuple(spec.name for spec in LOOP_SETTING_SPECS)


def law_spec(model, period):
    """Return the ``law`` parameter of a rig of ``model`` controlled every ``period`` [s].

    Its default is the law the model and the control rate give (``default_law``).
    """
    return ParameterSpec('law', default_law(model, period), '', None,
                         'Control law; by default backstepping_predictive where control_rate '
                         'resolves the hydraulic and spool modes it inverts (docs/laws.md), '
                         'else pid.',
                         choices=LAWS)


def _reference_fields(kind):
    """Names of the parameters of one reference kind (the dataclass fields)."""
    return [name for name, f in REFERENCE_KINDS[kind].__dataclass_fields__.items() if f.init]


def reference_specs():
    """``reference.kind`` and every field of every kind, from the reference classes.

    A field that two kinds share (``offset``, ``ramp_time``) is declared once; its spec is the
    same in both, as a test checks.  The defaults are those of the default objects: ROS types
    a parameter by its default, so the multisine's phases are declared as its zeros, not as
    the empty list that stands for them.
    """
    specs = {'reference.kind': ParameterSpec('reference.kind', 'sine', '', None,
                                             'Reference x_d(t).',
                                             choices=tuple(REFERENCE_KINDS))}
    for cls in REFERENCE_KINDS.values():
        default = cls()
        for spec in specs_from(cls, prefix='reference'):
            value = getattr(default, spec.name.removeprefix('reference.'))
            specs.setdefault(spec.name, spec._replace(
                default=[float(v) for v in value] if isinstance(value, tuple) else value))
    return tuple(specs.values())


def _reference(model, kind, **values):
    """Return the reference of ``kind`` from its fields in ``values``; it must fit the stroke."""
    fields = {name: tuple(values[name]) if isinstance(values[name], (list, tuple))
              else values[name] for name in _reference_fields(kind)}
    try:
        reference = fit_to_rig(make_reference(kind, **fields), model)
    except ValueError as error:
        raise InvalidParameterError(f'reference: {error}') from None
    check = within_stroke(reference, model)
    if not check:
        raise InvalidParameterError(f'reference: {check.reason}')
    return reference


class ControllerGroups(NamedTuple):
    """The controller's parameter groups, in declaration order."""

    loop: ParameterGroup
    backstepping: ParameterGroup
    pid: ParameterGroup
    reference: ParameterGroup
    extension: ParameterGroup
    estimator: ParameterGroup

    @property
    def runtime(self):
        """The groups with parameters that change while running."""
        return self.loop, self.backstepping, self.pid, self.reference, self.extension

    @property
    def specs(self):
        """Every spec of every group."""
        return tuple(spec for group in self for spec in group.specs)


def controller_groups(model, period, law=None):
    """Return the controller's ControllerGroups on ``model`` controlled every ``period`` [s].

    The gains' defaults are the model's (``for_model`` of each gains class), so a parameter
    left out of the YAML takes the value derived from the configured rig; the estimator's are
    the options of ``law``, the law configured (None: the rig's default law); the reference
    must fit the stroke.
    """
    estimator = EstimatorOptions(**law_named(law or default_law(model, period)).estimator_options)
    return ControllerGroups(
        ParameterGroup((law_spec(model, period), *LOOP_SETTING_SPECS)),
        ParameterGroup.of(BacksteppingTuning, 'backstepping',
                          defaults=BacksteppingTuning.for_model(model, period)),
        ParameterGroup.of(PidGains, 'pid', defaults=PidGains.for_model(model, period)),
        ParameterGroup(reference_specs(), lambda **values: _reference(model, **values),
                       'reference'),
        ParameterGroup.of(ExtensionGains, 'extension',
                          defaults=ExtensionGains.for_model(model, period)),
        ParameterGroup.of(EstimatorOptions, 'estimator', read_only=True, defaults=estimator))


class RuntimeConfig(NamedTuple):
    """What a runtime change swaps in whole: law, gains, reference (``configure``'s order)."""

    law: str
    backstepping_gains: BacksteppingGains
    pid_gains: PidGains
    reference: object
    extension_gains: ExtensionGains


def runtime_config(model, loop, tuning, pid_gains, reference, extension_gains):
    """Return the RuntimeConfig of what the runtime groups built (``loop``: its values).

    The backstepping tuning becomes gains here, once (:meth:`BacksteppingTuning.gains`).
    """
    return RuntimeConfig(loop['law'], tuning.gains(model), pid_gains, reference,
                         extension_gains)


def control_loop(model, period, values, statistics_window=1000):
    """Return the ControlLoop that the controller's parameter values describe.

    Parameters
    ----------
    model : ModelParameters
        The shared model.
    period : float
        Control period [s].
    values : dict
        ``{name: value}`` of the parameters of :func:`controller_groups` (a missing one takes
        its declared default).
    statistics_window : int
        Periods over which the loop keeps its compute times.

    Raises
    ------
    InvalidParameterError
        When the values do not make a law, gains, reference or estimator.
    """
    built = [group.checked(group.values(values))
             for group in controller_groups(model, period, values.get('law'))]
    return loop_from(model, period, *built, statistics_window=statistics_window)


def loop_from(model, period, loop, tuning, pid_gains, reference, extension_gains, estimator,
              statistics_window=1000):
    """Return the ControlLoop of what the controller's groups built (see control_loop)."""
    config = runtime_config(model, loop, tuning, pid_gains, reference, extension_gains)
    controller = TrackingController(model, config.law, config.backstepping_gains,
                                    config.pid_gains, config.reference, estimator, period,
                                    config.extension_gains)
    return ControlLoop.around(controller, **{name: loop[name] for name in LOOP_SETTINGS},
                              statistics_window=statistics_window)
