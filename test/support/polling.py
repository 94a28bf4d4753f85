"""The one poll-until loop of the tests: every wait on something another process does."""

import time

POLL_PERIOD = 0.005  # [s]


def wait_for(what, condition, timeout, period=POLL_PERIOD, seen=None):
    """Poll ``condition()`` every ``period`` s until it is true; return its value.

    Raises TimeoutError naming ``what`` after ``timeout`` s; ``seen()``, when given, adds what
    was seen instead (the last diagnostics, the topics on the domain, a process's output).
    """
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        if time.monotonic() > deadline:
            detail = f'; {seen()}' if seen is not None else ''
            raise TimeoutError(f'waited {timeout} s for {what}{detail}')
        time.sleep(period)
    return value
