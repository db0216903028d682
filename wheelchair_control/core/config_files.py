"""
Where the shipped params files (``config/*.yaml``) are: a source tree or an installed package.

``setup.py`` installs ``config/`` as ``share/wheelchair_control/config`` (``data_files``): under
the install prefix for pip, under the colcon install space for ``colcon build``.  A source tree
(a clone, an editable install, ``PYTHONPATH`` on a worktree) uses its own ``config/``, so that
what a checkout runs is what it ships.  ROS-free: the ament index is asked only if it imports.
"""

from __future__ import annotations

from pathlib import Path
import sys

from wheelchair_control.core.errors import ConfigError

PACKAGE = 'wheelchair_control'
#: A directory holding these is taken for the package's config/.
_MARKERS = ('controller.yaml', 'controller_chair.yaml')


def _candidates() -> list[Path]:
    source_root = Path(__file__).resolve().parents[2]
    out: list[Path] = []
    if (source_root / 'package.xml').is_file():
        out.append(source_root / 'config')
    try:
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(PACKAGE)) / 'config')
    except (ImportError, LookupError, OSError, ValueError):
        pass
    out.append(Path(sys.prefix) / 'share' / PACKAGE / 'config')
    return out


def config_dir() -> Path:
    """
    Return the package's ``config/`` directory.

    The source tree's when this module runs from one, else the installed
    ``share/wheelchair_control/config`` (ament index, then ``sys.prefix``).

    Raises
    ------
    ConfigError
        If none of them holds the shipped params files.

    """
    candidates = _candidates()
    for path in candidates:
        if all((path / name).is_file() for name in _MARKERS):
            return path
    raise ConfigError("the package's config/ directory was not found (looked in "
                      + ', '.join(str(p) for p in candidates) + ')')


def config_path(name: str) -> Path:
    """Return the path of the shipped params file ``name`` (e.g. ``controller_chair.yaml``)."""
    path = config_dir() / name
    if not path.is_file():
        raise ConfigError(f'shipped params file {name!r} not found in {path.parent}')
    return path
