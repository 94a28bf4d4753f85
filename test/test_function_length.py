"""No function in the package is longer than ``LONGEST`` lines, docstring included.

A function's length is ``end_lineno - lineno + 1`` of its ``def`` in the source (decorators
not counted); nested functions and methods count on their own.
"""

import ast
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / 'hydro_backstepping'
LONGEST = 60
# Functions still longer, by (path under the package, name): to be split, then removed here.
KNOWN_LONGER = {('sim/identification.py', 'identify')}


def long_functions(source, longest=LONGEST):
    """Return ``(name, lines)`` of each function in ``source`` longer than ``longest`` lines."""
    return [(node.name, node.end_lineno - node.lineno + 1)
            for node in ast.walk(ast.parse(source))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > longest]


def test_no_function_is_longer_than_the_limit():
    found = {}
    for path in sorted(PACKAGE_ROOT.rglob('*.py')):
        where = path.relative_to(PACKAGE_ROOT).as_posix()
        for name, lines in long_functions(path.read_text()):
            found[(where, name)] = lines
    too_long = {f'{where} {name}': lines for (where, name), lines in found.items()
                if (where, name) not in KNOWN_LONGER}
    assert too_long == {}, (
        f'functions over {LONGEST} lines (split each into named functions that say what '
        f'they do): {too_long}')
    assert KNOWN_LONGER <= found.keys(), (
        f'no longer over {LONGEST} lines: remove {KNOWN_LONGER - found.keys()} from '
        f'KNOWN_LONGER')


def test_a_long_function_is_found():
    body = ''.join(f'        x{index} = {index}\n' for index in range(LONGEST))
    source = f'def short():\n    pass\n\n\nclass A:\n    def long(self):\n{body}'
    assert long_functions(source) == [('long', LONGEST + 1)]
    assert long_functions(source, LONGEST + 1) == []
