"""ament_pep257, as ``colcon test`` runs it: pydocstyle with ament's convention."""

from __future__ import annotations

from ament_pep257.main import _ament_ignore, main
from lint_support import codes, ini_section, lint_paths, REPO
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=lint_paths())
    assert rc == 0, 'ament_pep257 found docstring errors (printed above)'


def test_setup_cfg_repeats_ament_pep257_ignore_list():
    project = ini_section(REPO / 'setup.cfg', 'pydocstyle')
    assert codes(project['ignore']) == set(_ament_ignore)
