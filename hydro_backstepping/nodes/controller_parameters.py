"""The controller node's parameter surface: every parameter it declares, and what it builds.

``law`` and the loop's read-only settings (``LOOP_SPECS``), the weighted law's gains
(``backstepping.*``), the PID's (``pid.*``), the reference (``reference.*``), the extensions'
(``extension.*``) and the estimator's (``estimator.*``).  :func:`runtime_config` builds the
law, gains and reference from their values (the node validates a change with it) and
:func:`control_loop` the whole loop: the node and the offline twin of a trial build theirs
with it.
"""

from hydro_backstepping.core.backstepping import (
    DEFAULT_ALPHA,
    DEFAULT_COUPLING,
    DEFAULT_RATES,
    BacksteppingGains,
)
from hydro_backstepping.core.control_loop import (
    COAST_LIMIT,
    RESTART_PERIODS,
    STALE_PERIODS,
    ControlLoop,
)
from hydro_backstepping.core.controller import LAWS, TrackingController
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.extensions import ExtensionGains
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import REFERENCE_KINDS, make_reference, within_stroke
from hydro_backstepping.nodes.ros_parameters import (
    InvalidParameterError,
    ParameterSpec,
    build,
    specs_from,
)

LOOP_SPECS = (
    ParameterSpec('law', LAWS[0], '', None, f'Control law: one of {", ".join(LAWS)}.'),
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
)
LOOP_SETTINGS = ('stale_periods', 'restart_periods', 'coast_limit')


def _loop_settings(values):
    """Return the loop parameters among ``values``, as ControlLoop.around takes them."""
    return {name: values[name] for name in LOOP_SETTINGS}


def backstepping_specs(load_mass):
    """Parameters of the weighted law: rates, k1 as a damping and the coupling rates."""
    rate = (1e-3, 1e5)
    coupling = (1.0, 1e5)
    return (
        ParameterSpec('backstepping.alpha', DEFAULT_ALPHA, '1/s', rate,
                      'alpha of (29): r = e-dot + alpha e.'),
        ParameterSpec('backstepping.k1', DEFAULT_RATES[0] * load_mass, 'N*s/m', (1e-3, 1e9),
                      'k1 of (35): the filtered error r decays at k1 / mL.'),
        ParameterSpec('backstepping.k2', DEFAULT_RATES[1], '1/s', rate,
                      'k2 of (39): rate of the force error eta_f.'),
        ParameterSpec('backstepping.k3', DEFAULT_RATES[2], '1/s', rate,
                      'k3 of (51): rate of the spool-function error eta_z.'),
        ParameterSpec('backstepping.k4', DEFAULT_RATES[3], '1/s', rate,
                      'k4 of (56): rate of the spool-velocity error eta_1.'),
        ParameterSpec('backstepping.coupling_force', DEFAULT_COUPLING[0], 'rad/s', coupling,
                      'w1: weight c_f = 1 / (mL w1^2) of eta_f in V (weighted law only).'),
        ParameterSpec('backstepping.coupling_spool', DEFAULT_COUPLING[1], 'rad/s', coupling,
                      'w2: weight c_z = c_f / w2^2 of eta_z in V (weighted law only).'),
        ParameterSpec('backstepping.coupling_velocity', DEFAULT_COUPLING[2], 'rad/s', coupling,
                      'w3: weight c_1 = c_z (beta_e zeta0)^2 / w3^2 of eta_1 in V '
                      '(weighted law only).'),
    )


# Unit and meaning of every reference field, by the kinds that use it.
REFERENCE_FIELDS = {
    'amplitude': ('m', 'sine: half the peak-to-peak motion, >= 0.'),
    'frequency': ('Hz', 'sine: frequency, > 0.'),
    'offset': ('m', 'sine, multisine: centre of the motion.'),
    'phase': ('rad', 'sine: phase at t = 0.'),
    'ramp_time': ('s', 'sine, multisine: duration of the amplitude ramp-in, >= 0.'),
    'amplitudes': ('m', 'multisine: amplitude of each component, each >= 0.'),
    'frequencies': ('Hz', 'multisine: frequency of each component, each > 0.'),
    'phases': ('rad', 'multisine: phase of each component, as many as amplitudes.'),
    'waypoints': ('m', 'point_to_point: positions passed through, at least two.'),
    'move_time': ('s', 'point_to_point: duration of each move, > 0.'),
    'dwell_time': ('s', 'point_to_point: hold at each waypoint before the next move, >= 0.'),
    'position': ('m', 'hold: the constant position.'),
}


def _reference_fields(kind):
    """Names of the parameters of one reference kind (the dataclass fields)."""
    return [name for name in REFERENCE_KINDS[kind].__dataclass_fields__
            if not name.startswith('_')]


def reference_specs():
    """``reference.kind`` and every field of every kind, defaults from the default objects."""
    specs = [ParameterSpec('reference.kind', 'sine', '', None,
                           f'Reference x_d(t): one of {", ".join(REFERENCE_KINDS)}.')]
    declared = set()
    for kind, cls in REFERENCE_KINDS.items():
        default = cls()
        for name in _reference_fields(kind):
            if name not in declared:
                declared.add(name)
                value = getattr(default, name)
                unit, doc = REFERENCE_FIELDS[name]
                value = [float(v) for v in value] if isinstance(value, tuple) else float(value)
                specs.append(ParameterSpec(f'reference.{name}', value, unit, None, doc))
    return tuple(specs)


def _prefixed(prefix, specs):
    """Return ``specs`` renamed ``<prefix>.<name>`` (a YAML subsection)."""
    return tuple(spec._replace(name=f'{prefix}.{spec.name}') for spec in specs)


def _section(values, prefix):
    """Return ``{field: value}`` of the parameters named ``<prefix>.<field>``."""
    start = len(prefix) + 1
    return {name[start:]: value for name, value in values.items() if name.startswith(prefix + '.')}


def runtime_config(model, values):
    """Build law, gains, reference and extension gains; InvalidParameterError if bad.

    ``values`` holds ``law``, ``backstepping.*``, ``pid.*``, ``reference.*`` and
    ``extension.*`` (all of them: the declared defaults where a file gives none).  The offline
    twin of a trial builds its controller with this too.
    """
    law = values['law']
    if law not in LAWS:
        raise InvalidParameterError(f'law {law!r} is unknown; valid laws are: '
                                    f'{", ".join(LAWS)}')
    try:
        backstepping_gains = BacksteppingGains.from_parameters(
            model, **_section(values, 'backstepping'))
    except ValueError as error:
        raise InvalidParameterError(f'backstepping: {error}') from None
    pid_gains = build(PidGains, _section(values, 'pid'))
    extension = build(ExtensionGains, _section(values, 'extension'))
    return law, backstepping_gains, pid_gains, _reference(model, values), extension


def _reference(model, values):
    kind = values['reference.kind']
    if kind not in REFERENCE_KINDS:
        raise InvalidParameterError(f'reference.kind {kind!r} is unknown; valid kinds are: '
                                    f'{", ".join(REFERENCE_KINDS)}')
    fields = {name: values[f'reference.{name}'] for name in _reference_fields(kind)}
    fields = {name: tuple(value) if not isinstance(value, float) else value
              for name, value in fields.items()}
    try:
        reference = make_reference(kind, **fields)
    except ValueError as error:
        raise InvalidParameterError(f'reference: {error}') from None
    check = within_stroke(reference, model)
    if not check:
        raise InvalidParameterError(f'reference: {check.reason}')
    return reference


def runtime_specs(model):
    """Parameters that change while running: backstepping, PID, reference and extensions."""
    return (backstepping_specs(model.load_mass) + _prefixed('pid', specs_from(PidGains))
            + reference_specs() + _prefixed('extension', specs_from(ExtensionGains)))


def estimator_specs():
    """Parameters of the state estimator (read-only)."""
    return _prefixed('estimator', specs_from(EstimatorOptions, read_only=True))


def control_loop(model, period, values, statistics_window=1000):
    """Return the ControlLoop that the controller's parameter values describe.

    Parameters
    ----------
    model : ModelParameters
        The shared model.
    period : float
        Control period [s].
    values : dict
        ``{name: value}`` of every parameter of ``LOOP_SPECS``, :func:`runtime_specs` and
        :func:`estimator_specs` (the declared defaults where a file gives none).
    statistics_window : int
        Periods over which the loop keeps its compute times.

    Raises
    ------
    InvalidParameterError
        When the values do not make a law, gains, reference or estimator.
    """
    law, backstepping_gains, pid_gains, reference, extension = runtime_config(model, values)
    estimator = build(EstimatorOptions, _section(values, 'estimator'))
    controller = TrackingController(model, law, backstepping_gains, pid_gains, reference,
                                    estimator, period, extension)
    return ControlLoop.around(controller, **_loop_settings(values),
                              statistics_window=statistics_window)
