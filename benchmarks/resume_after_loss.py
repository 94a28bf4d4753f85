"""Riding through a sensor loss: keep the last command or command 0 N, then resume.

When the encoder's samples stop, the controller's loop first bridges the gap with the last
command (``coast_limit``), then commands 0 N (the spring centres the spool, the cylinder
stops); when they return it resumes in place (estimator continuing from its last update) or
restarts from the measured state (estimator re-seeded, ``restart_periods``).  The reference's
time base runs on in both.  This runs each policy on the offline simulator (default scenario:
true plant, realistic sensors, 0.05 m / 0.5 Hz sine about 0.15 m, 1 kHz) for losses of
several lengths starting at three phases of the sine.  It reports the largest distance from
the running reference x_d(t) from the start of the loss to one second after the resume, the
RMS error over that second and the share of it at the force limit.  The defaults of the loop
(``COAST_LIMIT``, ``RESTART_PERIODS``) are the policy with the smallest mean of that largest
distance over every start and loss.

Run ``python -m benchmarks resume [--quick] [--output FILE] [--markdown [FILE]]``.
"""

import math

from benchmarks.report import command_line, print_table
from hydro_backstepping.core.control_loop import COAST_LIMIT, RESTART_PERIODS, ControlLoop
from hydro_backstepping.core.sensor_table import CYLINDER_POSITION, STAMPED_SENSORS
from hydro_backstepping.sim.simulation import Scenario

LOSS_STARTS = {2.0: 'peak velocity, x_d = offset', 2.25: 'mid', 2.5: 'reversal, x_d at its peak'}
LOSS_LENGTHS = (6, 20, 50, 100, 200, 500, 1000)  # [ms]
NEVER = 10 ** 9  # restart_periods that never restarts
# name: (coast_limit [s], restart_periods)
POLICIES = {
    '0 N, in place': (0.0, NEVER),
    '0 N, restart': (0.0, 0),
    'coast 50 ms, restart': (0.05, 0),
    'coast 100 ms, restart (default)': (COAST_LIMIT, RESTART_PERIODS),
    'coast 200 ms, restart': (0.2, 0),
    'coast 200 ms, in place': (0.2, NEVER),
    'coast 500 ms, restart': (0.5, 0),
}
AFTER = 1.0  # [s] window after the resume


def after_loss(loss_start, loss_length, coast_limit, restart_periods):
    """Max |x_d - x| [m] from the loss on, RMS error [m] and saturated share after the resume.

    The controller runs in the node's ControlLoop, on simulated time: the encoder's samples
    stop for ``loss_length``, and the loop coasts, holds and resumes as its limits say.
    """
    scenario = Scenario()
    controller, plant, sensors = scenario.build()
    reference = scenario.reference
    loop = ControlLoop.around(controller, restart_periods=restart_periods,
                              coast_limit=coast_limit)
    period = controller.period
    first = round(loss_start / period)
    resume = first + round(loss_length / period)
    peak, after, saturated = 0.0, [], 0
    limit = scenario.model.solenoid_force_limit
    for k in range(resume + round(AFTER / period)):
        now = k * period
        state = plant.state
        measurement = sensors.measure(state)
        lost = first <= k < resume
        for sensor in STAMPED_SENSORS:
            if not (lost and sensor == CYLINDER_POSITION):
                loop.sample(sensor.topic, now, now, getattr(measurement, sensor.measurement))
        output = loop.step(now)
        if k >= first:
            error = reference.sample(now)[0] - state.piston_position
            peak = max(peak, abs(error))
            if k >= resume:
                after.append(error)
                saturated += abs(output.force) >= 0.999 * limit
        plant.advance(output.force, period)
    return peak, math.sqrt(sum(error ** 2 for error in after) / len(after)), saturated / len(after)


def measure(options):
    """Print one table per loss start and the means; return the report."""
    starts = dict(list(LOSS_STARTS.items())[:1]) if options.quick else LOSS_STARTS
    lengths = (LOSS_LENGTHS[0], 200) if options.quick else LOSS_LENGTHS
    results = []
    peaks = {policy: [] for policy in POLICIES}
    for loss_start, phase in starts.items():
        rows = []
        for loss_length in lengths:
            row = [f'{loss_length}']
            for policy, (coast_limit, restart_periods) in POLICIES.items():
                peak, rms, saturated = after_loss(loss_start, loss_length * 1e-3, coast_limit,
                                                  restart_periods)
                peaks[policy].append(peak)
                results.append({'loss_start_s': loss_start, 'loss_ms': loss_length,
                                'policy': policy, 'coast_limit_s': coast_limit,
                                'restart_periods': restart_periods, 'max_error_m': peak,
                                'rms_error_m': rms, 'saturated_fraction': saturated})
                row.append(f'{1e3 * peak:.2f} / {1e3 * rms:.2f} / {100 * saturated:.0f}')
            rows.append(row)
        print_table(f'loss from t = {loss_start} s ({phase}): max |x_d - x| from the loss on / '
                    f'RMS e over the second after the resume [mm] / saturated [%]',
                    ['loss [ms]', *POLICIES], rows)
    print_table('mean over every start and loss of max |x_d - x| [mm]', list(POLICIES),
                [[f'{1e3 * sum(values) / len(values):.2f}' for values in peaks.values()]])
    return {'benchmark': 'resume', 'quick': options.quick, 'losses': results}


def main(argv=None):
    """Command line: ``python -m benchmarks resume [--quick] ...``."""
    return command_line('resume', __doc__, measure, argv,
                        quick='one loss start, losses of 6 and 200 ms, for the smoke test')


if __name__ == '__main__':
    main()
