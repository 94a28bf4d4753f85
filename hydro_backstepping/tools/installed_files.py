"""Files the package installs into its share directory: configurations, the Fast DDS profile."""

from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PACKAGE = 'hydro_backstepping'
SOURCE_ROOT = Path(__file__).resolve().parents[2]


def config_file(name='default.yaml'):
    """Return the path of ``config/<name>``: installed share directory, else the source tree.

    Raises
    ------
    FileNotFoundError
        When neither ``<share>/config/<name>`` nor ``<source>/config/<name>`` exists.
    """
    candidates = []
    try:
        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config' / name)
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set
        pass
    candidates.append(SOURCE_ROOT / 'config' / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'no configuration {name!r}: looked for '
                            f'{", ".join(str(path) for path in candidates)}; pass the path of '
                            f'a parameter file instead')
