"""Output of the benchmarks: plain-text tables and JSON files."""

import json
import math
from pathlib import Path


def print_table(title, header, rows):
    """Print ``rows`` (lists of strings) under ``header`` in left-aligned columns."""
    widths = [max(len(str(row[column])) for row in [header, *rows])
              for column in range(len(header))]
    line = '  '.join('-' * width for width in widths)
    print(f'\n{title}')
    for row in [header, None, *rows]:
        print(line if row is None else '  '.join(
            str(cell).ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip())


def _finite_or_none(value):
    """Replace nan and infinities (not valid JSON) by None, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(item) for item in value]
    return value


def write_json(report, output):
    """Write ``report`` to the file ``output`` (folders created), nan as null."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(_finite_or_none(report), indent=2) + '\n')
    print(f'wrote {output}')
