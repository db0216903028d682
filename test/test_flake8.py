"""
ament_flake8, as ``colcon test`` runs it: flake8, ament's plugins, ament's configuration.

In a process of its own: flake8 forks its workers, and a fork of this pytest process, which
holds rclpy contexts and DDS threads of the tests before, crashes in the child (seen under
``colcon test``: every worker died with a segmentation fault and the pool made new ones).
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from lint_support import codes, ini_section, lint_paths, REPO
import pytest

#: Longest run of ament_flake8 over the package [s].
FLAKE8_TIMEOUT_S = 300


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    proc = subprocess.run([sys.executable, '-m', 'ament_flake8.main', *lint_paths()],
                          cwd=REPO, capture_output=True, text=True, timeout=FLAKE8_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout[-8000:] + proc.stderr[-2000:]


def test_setup_cfg_repeats_ament_flake8_configuration():
    import ament_flake8
    ament = ini_section(Path(ament_flake8.__file__).parent / 'configuration' /
                        'ament_flake8.ini', 'flake8')
    project = ini_section(REPO / 'setup.cfg', 'flake8')
    assert codes(project.pop('extend-ignore')) == codes(ament.pop('extend-ignore'))
    project.pop('exclude')  # where a plain flake8 run in the repository should not look
    assert project == ament


def test_the_ros_development_setups_flake8_plugins_are_installed():
    """Issue 17, 8: ROS 2's development setup adds these; test_flake8 runs with them."""
    proc = subprocess.run([sys.executable, '-m', 'flake8', '--version'], capture_output=True,
                          text=True, timeout=60)
    listed = ''.join(proc.stdout.split()).replace('-', '_')  # flake8 wraps its lines
    for plugin in ('flake8_class_newline', 'flake8_blind_except', 'flake8_deprecated'):
        assert plugin in listed, proc.stdout
