"""Lint the package with ruff and the repository's ruff.toml (the ament_flake8/pep257 rules)."""

from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parents[1]
# Folders that hold no file yet are absent from a fresh clone.
CHECKED = [name for name in ('hydro_backstepping', 'launch', 'test', 'benchmarks', 'scripts',
                             'setup.py') if (REPO / name).exists()]


def test_ruff_reports_nothing():
    result = subprocess.run(
        [sys.executable, '-m', 'ruff', 'check', '--config', str(REPO / 'ruff.toml'),
         '--no-cache', '--output-format', 'full', *CHECKED],
        cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, (
        f'ruff found style problems (fix them, or run `{sys.executable} -m ruff check --fix`):\n'
        f'{result.stdout}{result.stderr}')
