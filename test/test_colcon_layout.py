"""Build the package with colcon as a ROS 2 workspace does and check the installed layout.

``ros2 run`` finds executables in ``<prefix>/lib/<package>/`` and ``ros2 launch`` and the
nodes find launch and config files through the ament index (``<prefix>/share/<package>/``).
The ros2 CLI is not available here, so these tests build with colcon, source the generated
``install/setup.bash`` and look where those tools would.
"""

import importlib.metadata
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import catkin_pkg.package
import pytest

PACKAGE = 'hydro_backstepping'
REPO = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).with_name('colcon')
NOT_SOURCES = shutil.ignore_patterns(
    '.git', '.venv', '.venv-*', 'build', 'install', 'log', 'trials', '__pycache__', '*.egg-info',
    '.pytest_cache', '.ruff_cache', '.hypothesis')


def run(command, timeout, **kwargs):
    """Run ``command``; fail the test with its output unless it exits 0."""
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout, **kwargs)
    assert result.returncode == 0, (
        f'{" ".join(map(str, command))} exited {result.returncode}\n'
        f'--- stdout ---\n{result.stdout}--- stderr ---\n{result.stderr}')
    return result.stdout


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Make a colcon workspace holding a copy of this repository as src/hydro_backstepping."""
    assert COLCON.exists(), f'{COLCON} is missing: run scripts/setup'
    root = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(REPO, root / 'src' / PACKAGE, ignore=NOT_SOURCES)
    env = {name: value for name, value in os.environ.items()
           if name not in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH',
                           'PYTHONPATH')}
    env['COLCON_HOME'] = str(root / 'colcon_home')
    return root, env


@pytest.fixture(scope='module')
def install(workspace):
    """Run ``colcon build`` in the workspace; return the install base."""
    root, env = workspace
    run([COLCON, '--log-base', 'log', 'build', '--base-paths', 'src', '--build-base', 'build',
         '--install-base', 'install'], timeout=120, cwd=root, env=env)
    return root / 'install'


def in_sourced_workspace(install, code, timeout=30):
    """Run Python ``code`` after ``source install/setup.bash``; return its stdout.

    The working directory is the workspace, so the repository's sources are not importable.
    """
    script = f'source {install / "setup.bash"} && exec {sys.executable} -c "$0"'
    return run(['bash', '-c', script, code], timeout=timeout, cwd=install.parent)


def test_package_xml_is_format_3_and_valid():
    root = ElementTree.parse(REPO / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('export/build_type') == 'ament_python'
    # What colcon-ros parses: an invalid package.xml (a malformed maintainer e-mail, say)
    # makes colcon quietly build the package as plain Python instead.
    catkin_pkg.package.parse_package(REPO / 'package.xml')


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_colcon_detects_an_ament_python_package(workspace):
    root, env = workspace
    listed = run([COLCON, '--log-base', 'log', 'list', '--base-paths', 'src'], timeout=60,
                 cwd=root, env=env)
    assert listed.split() == [PACKAGE, f'src/{PACKAGE}', '(ros.ament_python)']


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ament_index_finds_the_installed_package(install):
    found = json.loads(in_sourced_workspace(install, (
        'import json, ament_index_python as index, hydro_backstepping\n'
        f'print(json.dumps([index.get_package_prefix("{PACKAGE}"),\n'
        f'                  index.get_package_share_directory("{PACKAGE}"),\n'
        '                  hydro_backstepping.__file__]))')))
    prefix, share, module = map(Path, found)
    assert prefix == install / PACKAGE
    assert share == prefix / 'share' / PACKAGE
    assert prefix in module.parents, 'the installed package must be imported, not the source'


@pytest.mark.slow
def test_share_holds_package_xml_config_and_launch_files(install):
    share = install / PACKAGE / 'share' / PACKAGE
    assert (share / 'package.xml').read_bytes() == (REPO / 'package.xml').read_bytes()
    for folder in ('config', 'launch'):
        source_files = sorted(path.relative_to(REPO) for path in (REPO / folder).glob('*')
                              if path.is_file())
        for relative in source_files:
            installed = share / relative
            assert installed.is_file(), (
                f'{relative} is not installed to share/{PACKAGE}/{relative}: '
                f'add it to data_files in setup.py (or give it the name pattern used there)')
            assert installed.read_bytes() == (REPO / relative).read_bytes()


@pytest.mark.slow
@pytest.mark.dds
def test_every_declared_executable_is_installed_and_answers_help(install):
    prefix = install / PACKAGE
    site_packages = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}'
    distribution, = importlib.metadata.distributions(path=[str(site_packages / 'site-packages')])
    declared = {entry.name for entry in distribution.entry_points
                if entry.group == 'console_scripts'}
    executables_dir = prefix / 'lib' / PACKAGE
    installed = ({path.name for path in executables_dir.iterdir()}
                 if executables_dir.is_dir() else set())
    assert installed == declared, f'{executables_dir} must hold exactly the console scripts'

    for name in sorted(declared):
        executable = executables_dir / name
        assert os.access(executable, os.X_OK), f'{executable} is not executable'
        script = f'source {install / "setup.bash"} && exec "$0" --help'
        usage = run(['bash', '-c', script, executable], timeout=60, cwd=install.parent)
        assert usage.strip(), f'{name} --help printed nothing'
