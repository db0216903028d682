"""
The fault campaign on the deployment that ships (``wheelchair-faults --deployment processes``).

The command lines and parameters are those of ``chair.launch.py`` with the chair's files (only
the CAN interface and the pose topic changed); the tracking error of a ride-through is measured
from the reference carried forward; and a seeded quick subset runs both ways on real processes,
a localhost bus server and the simulated drives, each stop within the chair's d_max.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
import subprocess
import sys

import pytest

from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.geometry import g_from_c
from wheelchair_control.core.params import params_for_node, read_params_file


def test_the_processes_get_the_chair_files_and_only_the_can_bus_and_pose_changed(tmp_path):
    from wheelchair_control.faults.deployment import (CHAIR_FILES, chair_params,
                                                      launch_commands, POSE_TOPIC)

    params = chair_params('remote', 'ws://127.0.0.1:1/')
    for node, name in CHAIR_FILES.items():
        expected = params_for_node([config_dir() / name], node)
        changed = {k: v for k, v in params[node].items() if expected.get(k, object()) != v}
        assert changed == ({'can.interface': 'remote', 'can.channel': 'ws://127.0.0.1:1/',
                            'use_sim_time': False} if node == 'can_bridge'
                           else {'use_sim_time': False}), node
    three = launch_commands(False, params, tmp_path,
                            {'controller': [('accel_cmd', 'faults/accel_cmd')]})
    assert set(three) == set(CHAIR_FILES)
    for node, cmd in three.items():
        file = Path(cmd[cmd.index('--params-file') + 1])
        assert read_params_file(file)[node] == params[node], node
        remaps = [cmd[i + 1] for i, arg in enumerate(cmd) if arg == '-r']
        assert remaps == (([f'pose:={POSE_TOPIC}'] if node != 'can_bridge' else [])
                          + ['controller:accel_cmd:=faults/accel_cmd']), node
    one = launch_commands(True, params, tmp_path)
    (cmd,) = one.values()
    assert 'wheelchair_control.nodes.chair_stack' in cmd
    file = Path(cmd[cmd.index('--params-file') + 1])
    assert read_params_file(file) == {n: params[n] for n in CHAIR_FILES}
    assert all(f'/{n}:' in file.read_text(encoding='utf-8') for n in CHAIR_FILES)
    assert cmd[cmd.index('-r') + 1] == f'pose:={POSE_TOPIC}'


def test_reference_error_carries_the_reference_of_c_forward():
    from wheelchair_control.faults.deployment import (reference_error_m,
                                                      REFERENCE_MAX_AGE_S)

    a = 0.25
    # a reference of G at (1 + a, 0) heading +x at 0.5 m/s, 0.2 s old: C is at 1.1 now
    ref = (10.0, 1.0 + a, 0.0, 0.0, 0.5, 0.0)
    assert reference_error_m(ref, 10.2, 1.1, 0.0, a) == pytest.approx(0.0, abs=1e-12)
    assert reference_error_m(ref, 10.2, 1.1, 0.03, a) == pytest.approx(0.03)
    # on an arc of radius 1 about the origin, a quarter turn later
    x_g, y_g = g_from_c(1.0, 0.0, math.pi / 2, a)
    arc = (0.0, x_g, y_g, math.pi / 2, 5.0, 5.0)
    assert reference_error_m(arc, math.pi / 10, 0.0, 1.0, a) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(reference_error_m(ref, 10.0 + REFERENCE_MAX_AGE_S + 0.01, 1.1, 0.0, a))
    assert math.isnan(reference_error_m(None, 0.0, 0.0, 0.0, a))


#: One class of each kind per way: a hang with every lock held, a kill, an output lost on the
#: bus, a drive's fault.
QUICK = {'three_processes': ('can_bridge_sigstop', 'controller_sigkill',
                             'can_bridge_can_output_lost'),
         'one_process': ('chair_stack_sigkill', 'emcy')}


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(900)
@pytest.mark.parametrize('way', sorted(QUICK))
def test_quick_deployment_subset_stops_within_the_chairs_d_max(tmp_path, way):
    # in a process of its own: the campaign puts itself at SCHED_FIFO (the world)
    out = tmp_path / 'faults.json'
    cmd = [sys.executable, '-m', 'wheelchair_control.cli.faults', '--deployment', 'processes',
           '--ways', way, '--classes', ','.join(QUICK[way]), '--injections', '2',
           '--seed', '3', '--json', str(out), '--out', str(tmp_path / 'logs')]
    run = subprocess.run(cmd, env=dict(os.environ), capture_output=True, text=True,
                         timeout=840)
    assert out.exists(), run.stdout[-3000:] + run.stderr[-3000:]
    classes = json.loads(out.read_text(encoding='utf-8'))['classes']
    assert set(classes) == {f'{way}/{name}' for name in QUICK[way]}
    for name, c in classes.items():
        assert 'error' not in c, (name, c['error'])
        why = [r['notes'] for r in c['per_injection']]
        assert c['injections'] == 2, name
        assert c['runaways'] == 0, (name, why)
        assert c['unrequested_resumes'] == 0, (name, why)
        for r in c['per_injection']:
            assert r['distance_m'] <= r['d_max_m'], (name, r)
        assert c['passed'], (name, why)
    assert run.returncode == 0, run.stdout[-3000:]


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(180)
def test_a_sigterm_ends_the_campaign_with_the_processes_it_started(tmp_path):
    """A default SIGTERM left the stack, the bus server and a bridge at SCHED_FIFO orphaned."""
    import time

    from wheelchair_control.faults.children import descendants

    cmd = [sys.executable, '-m', 'wheelchair_control.cli.faults', '--deployment', 'processes',
           '--ways', 'three_processes', '--classes', 'controller_sigkill', '--injections', '5',
           '--seed', '3', '--no-bags', '--json', str(tmp_path / 'faults.json')]
    campaign = subprocess.Popen(cmd, env=dict(os.environ), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    started: set[int] = set()
    try:
        deadline = time.monotonic() + 90.0
        while len(started) < 4 and time.monotonic() < deadline:  # bus server and three nodes
            time.sleep(0.5)
            started |= descendants(campaign.pid)
        assert len(started) >= 4, started
        campaign.terminate()
        campaign.wait(timeout=60)
        deadline = time.monotonic() + 30.0
        while any(_alive(p) for p in started) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in started if _alive(p)]
    finally:
        if campaign.poll() is None:
            campaign.kill()
        for pid in started | descendants(campaign.pid):
            if _alive(pid):
                os.kill(pid, 9)
