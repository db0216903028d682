"""ament_flake8, as ``colcon test`` runs it: flake8, ament's plugins, ament's configuration."""

from __future__ import annotations

from pathlib import Path

from ament_flake8.main import main_with_errors
from lint_support import codes, ini_section, lint_paths, REPO
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=lint_paths())
    assert rc == 0, f'{len(errors)} flake8 findings:\n' + '\n'.join(errors)


def test_setup_cfg_repeats_ament_flake8_configuration():
    import ament_flake8
    ament = ini_section(Path(ament_flake8.__file__).parent / 'configuration' /
                        'ament_flake8.ini', 'flake8')
    project = ini_section(REPO / 'setup.cfg', 'flake8')
    assert codes(project.pop('extend-ignore')) == codes(ament.pop('extend-ignore'))
    project.pop('exclude')  # where a plain flake8 run in the repository should not look
    assert project == ament
