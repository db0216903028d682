"""``colcon build`` and ``colcon test`` of the package in a fresh workspace, from its install."""

from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest
from test_node_support import fresh_domain, REPO, ros_env

pytestmark = pytest.mark.slow

PACKAGE = 'wheelchair_control'
#: What of the repository makes the package (the rest, .venv, .git, outputs, stays out).
PACKAGE_FILES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', PACKAGE, 'launch', 'config',
                 'test')
EXECUTABLES = ('trajectory_publisher', 'controller', 'sim_platform', 'can_bridge',
               'chair_stack', 'wheelchair-bringup')
BUILD_TIMEOUT_S = 600
#: What ``colcon test`` runs in the workspace: the executable lookup and the tests that run the
#: installed executables, the lint as ament runs it, the package's own configuration checks.
#: (The whole suite is ``make test``; here it would take as long again.)
COLCON_TEST_SELECTION = ('test_executable_lookup or test_help_lists_the_parameters or '
                         'test_bad_configuration_stops_the_executable or test_flake8 or '
                         'test_pep257 or setup_cfg_repeats')
COLCON_TEST_TIMEOUT_S = 600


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
    proc = subprocess.run([str(Path(sys.executable).parent / 'colcon'), 'build',
                           '--base-paths', 'src', '--event-handlers', 'console_direct-'],
                          cwd=ws, env=_colcon_env(), capture_output=True, text=True,
                          timeout=BUILD_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws


def _colcon_env() -> dict[str, str]:
    """Return the environment of a colcon run: this interpreter's scripts first on PATH."""
    env = ros_env(fresh_domain())
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    # the workspace's own install must be what its tests find, not this checkout's
    env.pop('PYTHONPATH', None)
    env.pop('AMENT_PREFIX_PATH', None)
    return env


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


@pytest.fixture(scope='module')
def colcon_tested(workspace) -> tuple[subprocess.CompletedProcess, Path]:
    """Run ``colcon test`` on the workspace (a selection); return the run and its junit XML."""
    proc = subprocess.run([str(Path(sys.executable).parent / 'colcon'), 'test',
                           '--base-paths', 'src', '--packages-select', PACKAGE,
                           '--event-handlers', 'console_direct+',
                           '--pytest-args', '-k', COLCON_TEST_SELECTION,
                           '-o', 'junit_logging=system-out'],
                          cwd=workspace, env=_colcon_env(), capture_output=True, text=True,
                          timeout=COLCON_TEST_TIMEOUT_S)
    return proc, workspace / 'build' / PACKAGE / 'pytest.xml'


def test_colcon_test_passes_in_the_workspace(colcon_tested):
    proc, junit = colcon_tested
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, output[-8000:]
    suite = ElementTree.parse(junit).getroot()
    if suite.tag == 'testsuites':
        (suite,) = suite
    cases = suite.findall('testcase')
    assert len(cases) >= 10, output[-4000:]
    assert suite.get('failures') == '0' and suite.get('errors') == '0', output[-8000:]
    assert not suite.findall('testcase/skipped'), 'a selected test was skipped under colcon'


def test_colcon_test_reads_setup_cfg_and_applies_the_timeout(colcon_tested):
    proc, _ = colcon_tested
    # pytest's header: the [tool:pytest] section of setup.cfg, and pytest-timeout reading it
    assert 'configfile: setup.cfg' in proc.stdout, proc.stdout[-4000:]
    assert 'timeout: 600.0s' in proc.stdout, proc.stdout[-4000:]


def test_colcon_test_collects_every_test_module(colcon_tested):
    proc, _ = colcon_tested
    # a test module that fails to import from the installed layout is a collection error
    assert 'errors during collection' not in proc.stdout, proc.stdout[-8000:]
    here = subprocess.run([sys.executable, '-m', 'pytest', '--collect-only', '-q',
                           '-p', 'no:cacheprovider', 'test'], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    in_checkout = re.search(r'^(\d+) tests? collected', here.stdout, re.MULTILINE)
    in_workspace = re.search(r'collected (\d+) items', proc.stdout)
    assert in_checkout and in_workspace, here.stdout[-2000:] + proc.stdout[-2000:]
    assert in_workspace.group(1) == in_checkout.group(1)


def test_colcon_test_runs_the_installed_executables(colcon_tested, workspace):
    _, junit = colcon_tested
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    found = [case.findtext('system-out') or '' for case in ElementTree.parse(junit).iter(
        'testcase') if case.get('name') == 'test_the_installed_controller_is_found_and_runs']
    assert found and f'controller executable: {lib / "controller"}' in found[0], found
