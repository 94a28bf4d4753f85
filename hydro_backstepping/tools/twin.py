"""The offline twin of a trial: the same configuration run by the offline simulation, compared.

A trial in ``lockstep`` is the sampled closed loop itself, so the offline simulation of the
same parameter file (same model, plant, sensors and seed, same law, gains and reference, same
control and sensor periods) must give the same command and the same tracking error at every
control step.  :func:`offline_twin` builds that simulation from the parameter file the trial
ran with, the way the two nodes build theirs (their parameter declarations give every
default), runs it and compares it with the bag's ``controller/status``.  Every runtime change
the controller accepted (``controller/settings``) is applied to the twin after the control step
the controller applied it after, so the twin stays exact across retunes; how far each change
moved the reference x_d at the next step is reported.
"""

import numpy as np
import yaml

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.tracking_controller import ControllerStatus
from hydro_backstepping.nodes.controller_parameters import (
    control_loop,
    controller_groups,
    runtime_config,
)
from hydro_backstepping.nodes.plant_node import plant_groups
from hydro_backstepping.nodes.ros_parameters import CLOCK_SPECS, MODEL_SPECS, build, rig_clock
from hydro_backstepping.nodes.sensor_messages import (
    AMBIENT_PRESSURE,
    PressureReference,
    WireSensors,
)
from hydro_backstepping.nodes.topics import CONTROLLER_NODE, PLANT_NODE
from hydro_backstepping.sim.simulation import simulate, simulated_rig

COMPARED = ('force', 'tracking_error')  # status fields compared step by step


def node_parameters(document, node_name):
    """Parameters a ROS 2 parameter file gives ``node_name``: the ``/**`` section, then its own.

    Parameters
    ----------
    document : dict
        The parsed YAML of a ``--params-file``.
    node_name : str
        Node name without namespace, e.g. 'backstepping_controller'.
    """
    values = {}
    for key in ('/**', f'/**/{node_name}', node_name, f'/{node_name}'):
        values.update(flat_parameters((document.get(key) or {}).get('ros__parameters') or {}))
    return values


def flat_parameters(section, prefix=''):
    """Return nested ros__parameters dicts as ``{dotted.name: value}``, as ROS declares them."""
    flat = {}
    for key, value in section.items():
        if isinstance(value, dict):
            flat.update(flat_parameters(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def _declared(specs, given):
    """Values of ``specs`` as a node declares them: the file's value, else the default."""
    return {spec.name: given.get(spec.name, spec.default) for spec in specs}


def build_twin(parameters_text):
    """Return (loop, plant, sensors, sensor_period) of the trial this parameter file runs."""
    document = yaml.safe_load(parameters_text) or {}
    plant_values = node_parameters(document, PLANT_NODE)
    controller_values = node_parameters(document, CONTROLLER_NODE)
    model = build(ModelParameters, _declared(MODEL_SPECS, controller_values))
    clock = rig_clock(_declared(CLOCK_SPECS, controller_values))
    groups = plant_groups()
    options, truth, friction, sensor_options, settings = (
        group.checked(group.values(plant_values)) for group in groups)
    pressures = {name: plant_values[f'initial_{name}']
                 for name in ('piston_pressure', 'rod_pressure')
                 if f'initial_{name}' in plant_values}  # else: holding the true load
    plant, sensors = simulated_rig(model, options, sensor_options,
                                   settings['initial_piston_position'], pressures, truth,
                                   friction)
    loop = control_loop(model, clock.control_period, controller_values)
    ambient = _declared((AMBIENT_PRESSURE,), controller_values)[AMBIENT_PRESSURE.name]
    return loop, plant, WireSensors(sensors, PressureReference(ambient)), clock.sensor_period


class RetunedLoop:
    """A ControlLoop that takes runtime changes after the steps the controller took them after.

    ``changes``: (reference time [s], {name: value} of every parameter after the change), in
    order.  ``reference_jumps`` lists (time [s], x_d jump [m]) of each change applied: the new
    reference at the next step less the old one there.
    """

    def __init__(self, loop, model, changes):
        self._loop, self._model = loop, model
        self._changes = list(changes)
        self.sample = loop.sample
        self.reference_jumps = []

    def step(self, now):
        """Step the loop at ``now`` [s]; then apply the changes due after this step."""
        output = self._loop.step(now)
        controller = self._loop.controller
        while self._changes and self._changes[0][0] <= controller.reference_time:
            time, values = self._changes.pop(0)
            groups = controller_groups(self._model, controller.period)
            config = runtime_config(self._model, *(group.checked(group.values(values))
                                                   for group in groups.runtime))
            following = controller.reference_time + controller.period
            before = controller.reference.sample(following)[0]
            controller.configure(*config)
            self.reference_jumps.append((time, controller.reference.sample(following)[0]
                                         - before))
        return output


def offline_twin(parameters_text, status, changes=()):
    """Run the offline twin for as many control steps as ``status`` has; compare.

    Parameters
    ----------
    parameters_text : str
        The parameter file the trial ran with.
    status : dict of str to ndarray
        The trial's controller/status columns; each row is matched to the twin's step by its
        ``time`` (a step missing from the bag is not compared).
    changes : sequence
        The runtime changes the controller published on ``controller/settings`` after its
        start-up settings: (reference time [s], changed names, {name: value}) each.

    Returns
    -------
    dict
        ``steps`` compared, ``max_force_difference`` [N], ``max_error_difference`` [m],
        ``reference_jumps`` (time [s], x_d jump [m]) of each change; the twin under
        ``trajectory``.
    """
    loop, plant, sensors, sensor_period = build_twin(parameters_text)
    retuned = RetunedLoop(loop, loop.controller.model,
                          [(time, values) for time, _, values in changes])
    rows = np.rint(np.asarray(status['time']) / loop.period).astype(int)
    trajectory = simulate(loop.controller, plant, sensors, (rows.max() + 1) * loop.period,
                          sensor_period=sensor_period, loop=retuned)
    differences = {}
    for name in COMPARED:
        twin = trajectory.status[rows, ControllerStatus._fields.index(name)]
        differences[name] = float(np.max(np.abs(twin - status[name])))
    return {'steps': len(rows),
            'max_force_difference': differences['force'],
            'max_error_difference': differences['tracking_error'],
            'reference_jumps': retuned.reference_jumps,
            'trajectory': trajectory}
