"""What the tests check in the bag of a lockstep trial."""

import numpy as np


def assert_complete(record, steps):
    """Exactly ``steps`` control steps in controller/status, and sensor ticks on each topic.

    ``record`` is ``hydro_backstepping.tools.report.read_bag`` of the trial's bag.  A tick the
    plant sent again (its answer was late) is in the bag twice, in order.
    """
    ticks = np.rint(record.status['time'] / 1e-3)
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert len(ticks) == steps
    for name, series in record.signals.items():
        if series.stamp is not None:
            assert np.all(np.diff(series.stamp) >= 0), name
            stamps = np.unique(series.stamp)
            assert np.array_equal(stamps, np.arange(len(stamps)) * 1_000_000), name
            assert len(stamps) == steps, name
