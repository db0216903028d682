"""
Helpers of the lint tests (no tests here): what the project lints, and ament's own settings.

``make lint`` and ``colcon test`` run the same linters with the same settings: ament_flake8
(flake8 with ament's plugins and ``ament_flake8.ini``) and ament_pep257 (pydocstyle with
ament's ignore list), over the paths below.  ``setup.cfg`` repeats ament's settings for a plain
``flake8`` or ``pydocstyle`` run (an editor's); a test keeps the two equal.
"""

from __future__ import annotations

import configparser
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: What the project lints, relative to the package root (those that exist: a colcon workspace
#: copy may hold only the installable part).
LINT_PATHS = ('wheelchair_control', 'test', 'bench', 'launch', 'setup.py', '.ci')


def lint_paths() -> list[str]:
    """Return the absolute paths of :data:`LINT_PATHS` that exist in this checkout."""
    return [str(REPO / name) for name in LINT_PATHS if (REPO / name).exists()]


def ini_section(path: Path, section: str) -> dict[str, str]:
    """Return the options of ``section`` of the ini file ``path``, values whitespace-normalised."""
    parser = configparser.ConfigParser()
    parser.read(path, encoding='utf-8')
    return {key: ' '.join(value.split()) for key, value in parser[section].items()}


def codes(value: str) -> set[str]:
    """Return the comma-separated error codes of an option value."""
    return {code.strip() for code in value.split(',') if code.strip()}
