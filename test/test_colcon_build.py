"""``colcon build`` of the package in a fresh workspace, and its installed executables."""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest
from test_node_support import fresh_domain, REPO, ros_env

pytestmark = pytest.mark.slow

PACKAGE = 'wheelchair_control'
#: What of the repository makes the package (the rest, .venv, .git, outputs, stays out).
PACKAGE_FILES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', PACKAGE, 'launch', 'config')
EXECUTABLES = ('trajectory_publisher', 'controller', 'sim_platform', 'wheelchair-bringup')
BUILD_TIMEOUT_S = 600


@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> Path:
    """Copy the package into ``ws/src`` and ``colcon build`` it; return the workspace."""
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / PACKAGE
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        source = REPO / name
        if source.is_dir():
            shutil.copytree(source, src / name, ignore=shutil.ignore_patterns('__pycache__'))
        else:
            shutil.copy2(source, src / name)
    env = dict(os.environ)
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    proc = subprocess.run([str(Path(sys.executable).parent / 'colcon'), 'build',
                           '--base-paths', 'src', '--event-handlers', 'console_direct-'],
                          cwd=ws, env=env, capture_output=True, text=True,
                          timeout=BUILD_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws


def test_colcon_installs_executables_launch_files_and_config(workspace):
    prefix = workspace / 'install' / PACKAGE
    lib = prefix / 'lib' / PACKAGE
    for name in EXECUTABLES:
        assert (lib / name).is_file(), name
    share = prefix / 'share' / PACKAGE
    assert (share / 'launch' / 'sim.launch.py').is_file()
    assert (share / 'launch' / 'chair.launch.py').is_file()
    for node in ('controller', 'trajectory_publisher', 'sim_platform'):
        assert (share / 'config' / f'{node}.yaml').is_file()
        assert (share / 'config' / f'{node}_chair.yaml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).exists()


def _installed_env(workspace: Path) -> dict[str, str]:
    """Return the environment of the installed package: its site-packages first."""
    prefix = workspace / 'install' / PACKAGE
    (site,) = prefix.glob('lib/python3*/site-packages')
    env = ros_env(fresh_domain())
    env['PYTHONPATH'] = os.pathsep.join([str(site), env.get('PYTHONPATH', '')])
    env['AMENT_PREFIX_PATH'] = str(prefix)
    return env


def test_installed_executable_runs_from_the_install_tree(workspace, tmp_path):
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    env = _installed_env(workspace)
    proc = subprocess.run([sys.executable, str(lib / 'controller'), '--help'], env=env,
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert 'itc.k_x' in proc.stdout


@pytest.mark.realtime
def test_installed_bringup_runs_the_scenario_from_the_install_tree(workspace, tmp_path):
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    env = _installed_env(workspace)
    probe = subprocess.run([sys.executable, '-c', 'import wheelchair_control, sys; '
                            'print(wheelchair_control.__file__)'], env=env, cwd=tmp_path,
                           capture_output=True, text=True, timeout=60)
    assert str(workspace / 'install') in probe.stdout
    out = tmp_path / 'metrics.json'
    proc = subprocess.run([sys.executable, str(lib / 'wheelchair-bringup'), 'sim', '--json',
                           str(out)], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert out.exists() and 'MSE x' in proc.stdout
