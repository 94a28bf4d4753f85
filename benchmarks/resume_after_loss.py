"""Resuming after a sensor loss: in place, or with a controller restart, as the node can.

While a sensor is lost the controller node commands 0 N and skips the law (the spring centres
the spool, the cylinder stops); when the sensor returns it either resumes in place (reference
clock running on, estimator continuing from its last update) or restarts the controller
(reference clock back to t = 0, estimator re-seeded from the measurement at rest).  This runs
both on the offline simulator (default scenario: true plant, realistic sensors, 0.05 m /
0.5 Hz sine about 0.15 m, 1 kHz) for losses of several lengths starting at three phases of
the sine, and prints the tracking error and the force over the second after the resume.

Run ``python -m benchmarks resume [--quick] [--output FILE]``.
"""

import argparse
import math
from pathlib import Path

from benchmarks.report import print_table, write_json
from hydro_backstepping.core.control_loop import (
    PISTON_POSITION,
    PISTON_PRESSURE,
    ROD_PRESSURE,
    SPOOL_POSITION,
    STATUS_FIELDS,
    ControlLoop,
)
from hydro_backstepping.sim.simulation import Scenario

DEFAULT_OUTPUT = Path(__file__).parent / 'results' / 'resume.json'

LOSS_STARTS = {2.0: 'peak velocity, x_d = offset', 2.25: 'mid', 2.5: 'reversal, x_d at its peak'}
LOSS_LENGTHS = (6, 10, 20, 50, 100, 200, 500)  # [ms]
AFTER = 1.0  # [s] window after the resume


def after_loss(loss_start, loss_length, restart):
    """Max and RMS tracking error [m], max |u| [N] and the saturated share over AFTER.

    The controller runs in the node's ControlLoop, on simulated time: the encoder's samples
    stop for ``loss_length``, the loop holds 0 N once they are stale, and on their return it
    resumes in place or (``restart``) restarts the controller.
    """
    scenario = Scenario()
    controller, plant, sensors = scenario.build()
    loop = ControlLoop.around(controller, restart_periods=0 if restart else 10 ** 9)
    period = controller.period
    first = round(loss_start / period)
    resume = first + round(loss_length / period)
    errors, forces = [], []
    for k in range(resume + round(AFTER / period)):
        now = k * period
        state = plant.state
        measurement = sensors.measure(state)
        for name, value in ((SPOOL_POSITION, measurement.spool_position),
                            (PISTON_PRESSURE, measurement.piston_pressure),
                            (ROD_PRESSURE, measurement.rod_pressure)):
            loop.sample(name, now, now, value)
        if not first <= k < resume:
            loop.sample(PISTON_POSITION, now, now, measurement.piston_position)
        output = loop.step(now)
        if k >= resume:
            errors.append(output.status[STATUS_FIELDS.index('reference_position')]
                          - state.piston_position)
            forces.append(abs(output.force))
        plant.advance(output.force, period)
    limit = scenario.model.solenoid_force_limit
    return (max(abs(error) for error in errors),
            math.sqrt(sum(error ** 2 for error in errors) / len(errors)),
            max(forces), sum(force >= 0.999 * limit for force in forces) / len(forces))


def main(argv=None):
    """Print one table per loss start and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true',
                        help='one loss start, losses of 6 and 200 ms, for the smoke test')
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT)
    options = parser.parse_args(argv)
    starts = dict(list(LOSS_STARTS.items())[:1]) if options.quick else LOSS_STARTS
    lengths = (LOSS_LENGTHS[0], 200) if options.quick else LOSS_LENGTHS
    results = []
    for loss_start, phase in starts.items():
        rows = []
        for loss_length in lengths:
            for restart in (False, True):
                peak, rms, force, saturated = after_loss(loss_start, loss_length * 1e-3,
                                                         restart)
                results.append({'loss_start_s': loss_start, 'loss_ms': loss_length,
                                'restart': restart, 'max_error_m': peak, 'rms_error_m': rms,
                                'max_force_n': force, 'saturated_fraction': saturated})
                rows.append([f'{loss_length}', 'restart' if restart else 'in place',
                             f'{1e3 * peak:.3f}', f'{1e3 * rms:.3f}', f'{force:.1f}',
                             f'{100 * saturated:.1f}'])
        print_table(f'loss from t = {loss_start} s ({phase}); the second after the resume',
                    ['loss [ms]', 'resume', 'max |e| [mm]', 'rms e [mm]', 'max |u| [N]',
                     'saturated [%]'], rows)
    write_json({'benchmark': 'resume', 'quick': options.quick, 'losses': results},
               options.output)


if __name__ == '__main__':
    main()
