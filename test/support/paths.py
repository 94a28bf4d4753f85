"""The repository's folders, and the PYTHONPATH a child process of the tests gets."""

import os
from pathlib import Path

TEST_DIR = Path(__file__).resolve().parents[1]
REPO = TEST_DIR.parent


def python_path(*folders, environ=os.environ):
    """Return a PYTHONPATH with ``folders`` first, then ``environ``'s own, if any."""
    return os.pathsep.join([*map(str, folders), *filter(None, [environ.get('PYTHONPATH')])])
