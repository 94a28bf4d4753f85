"""Docstrings and comments say what the code does: no date and no commit hash in them.

What was measured once, and when, and what was tried before, belongs in a page of ``docs/``
(docs/development.md); a docstring links the page where the reason matters.
"""

import ast
import io
import re
import tokenize

import pytest

from support.paths import REPO

CHECKED = ('hydro_backstepping', 'benchmarks', 'launch', 'scripts')
MONTHS = ('January|February|March|April|May|June|July|August|September|October|November|'
          'December')
DATE = re.compile(rf'\b20\d\d-[01]\d-[0-3]\d\b|\b[0-3]?\d(?:-[0-3]?\d)? (?:{MONTHS})\b'
                  rf'|\b(?:{MONTHS}) 20\d\d\b')
# A commit hash: 7 to 40 hex digits with at least one digit and one letter (not a word, not a
# number).
COMMIT = re.compile(r'\b(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b')


def python_text(source):
    """Yield ``(line, text)`` of every comment and docstring of a Python source."""
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            yield token.start[0], token.string
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                yield body[0].lineno, body[0].value.value


def shell_text(source):
    """Yield ``(line, text)`` of every comment line of a shell script."""
    for number, line in enumerate(source.splitlines(), 1):
        if line.lstrip().startswith('#'):
            yield number, line


def files():
    for folder in CHECKED:
        for path in sorted((REPO / folder).rglob('*')):
            if path.is_file() and (path.suffix == '.py' or folder == 'scripts') \
                    and '__pycache__' not in path.parts:
                yield path


def findings(path):
    source = path.read_text()
    texts = python_text(source) if path.suffix == '.py' else shell_text(source)
    return [f'{path.relative_to(REPO)}:{line}: {match.group(0)!r}'
            for line, text in texts for pattern in (DATE, COMMIT)
            for match in pattern.finditer(text)]


@pytest.mark.parametrize('path', list(files()), ids=lambda path: str(path.relative_to(REPO)))
def test_no_docstring_or_comment_holds_a_date_or_a_commit(path):
    found = findings(path)
    assert not found, ('dates and commits belong in docs/ (a dated page with the command), '
                       'not in the code:\n' + '\n'.join(found))


def test_the_patterns_find_dates_and_commits_and_nothing_else():
    text = ('measured 2026-12-23 on 1e2dded, on 12-13 December and in December 2026; '
            'not 1.0e-13, 2e10, 0x7fffffff, decade, 5000 samples or 10 000 ticks')
    assert [match.group(0) for match in DATE.finditer(text)] == [
        '2026-12-23', '12-13 December', 'December 2026']
    assert [match.group(0) for match in COMMIT.finditer(text)] == ['1e2dded']

