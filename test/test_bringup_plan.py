"""
``wheelchair-bringup sim --plan``: a planned path over real DDS, lockstep, to the end.

The sample path (config/paths/waypoints_sample.yaml, 0.5 m/s limit) is tracked within 5 cm
of the path's polyline; a replan mid-run joins without a velocity step larger than one
control period's acceleration limit; on the chair files, base_link stays within the path's
tolerance of sharp-cornered paths (issue 18).
"""

from __future__ import annotations

import json
import math
import os
import subprocess

import numpy as np
import pytest
from test_node_support import CONFIG, find_executable, fresh_domain, ros_context, ros_env

from wheelchair_control.core.path_reference import PathPose
from wheelchair_control.nodes import bringup

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SAMPLE = CONFIG / 'paths' / 'waypoints_sample.yaml'
#: Wall-time limit of one run [s].
RUN_TIMEOUT_S = 300
#: The target of issue 11: max lateral error of C from the path [m].
MAX_PATH_ERROR_M = 0.05
#: Simulated time the chair has after the reference ended, to come to rest [s].
SETTLE_S = 3.0
#: Slack of the velocity-step check (float rounding of the stamps' arcs).
SLACK = 1.001
#: The chair's files: the physical chair model under the shipped controller and publisher.
CHAIR_FILES = [CONFIG / 'controller_chair.yaml', CONFIG / 'trajectory_publisher_chair.yaml',
               CONFIG / 'sim_platform_chair.yaml']


def test_cli_plan_tracks_the_sample_path_within_5_cm_at_half_a_metre_per_second(tmp_path):
    report = tmp_path / 'plan.json'
    cmd = [str(find_executable('wheelchair-bringup')), 'sim', '--plan', str(SAMPLE), '--json',
           str(report)]
    proc = subprocess.run(cmd, env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads(report.read_text())
    assert data['scenario'] == 'plan'
    itc = data['results']['itc']
    assert itc['max_lateral_error'] < MAX_PATH_ERROR_M, proc.stdout
    assert 'max lateral error of C from the path' in proc.stdout
    assert 'tracking_max_lateral_error' in itc
    # existing outputs are not overwritten
    again = subprocess.run(cmd, env=ros_env(fresh_domain()), capture_output=True, text=True,
                           timeout=RUN_TIMEOUT_S)
    assert again.returncode != 0 and '--force' in again.stderr


def test_a_bad_plan_file_is_one_line_and_non_zero(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('[[0, 0], [1]]\n')
    proc = subprocess.run([str(find_executable('wheelchair-bringup')), 'sim', '--plan', str(bad)],
                          env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == bringup.EXIT_ERROR
    assert proc.stderr.strip().count('\n') == 0 and 'point 1' in proc.stderr


def test_a_replan_mid_run_has_no_velocity_step_and_reaches_the_new_end():
    setup = bringup.resolve('sim', plan=SAMPLE)
    limits = setup.params['trajectory_publisher']
    accel = max(limits['path.max_acceleration'], limits['path.max_deceleration'])
    period = setup.params['controller']['control_period_s']
    # the new plan: the same start, then 0.3 m further left after the turn
    new = [PathPose(p.x - 0.3 * min(max(p.y - 0.5, 0.0), 1.0), p.y) for p in setup.plan]
    sent: list[float] = []

    def replan(trajectory, planner):
        if sent or trajectory.plans < 1 or not trajectory.running:
            return
        t = trajectory._elapsed_s(trajectory._trajectory_ns())
        if t >= 6.0:
            sent.append(t)
            planner.publish(new)

    domain = fresh_domain()
    with ros_context(domain) as context:
        result = bringup.run(setup, timeout_s=RUN_TIMEOUT_S, context=context, during=replan)
    assert sent, 'the replan was not sent'
    refs = result.samples.reference
    stamps = sorted(refs)
    v = np.array([refs[s][3] for s in stamps])
    dt = np.diff(stamps) / 1e9
    assert np.allclose(dt, period)
    # moving at the switch, and no velocity step above one period's acceleration limit
    assert np.max(v) > 0.4
    assert np.max(np.abs(np.diff(v))) <= accel * period * SLACK
    # the position is continuous too: no step longer than a period at the speed limits
    xy = np.array([refs[s][:2] for s in stamps])
    reach = (limits['path.speed_mps'] + setup.params['controller']['geometry.a_m']
             * limits['path.max_angular_velocity']) * period
    assert np.max(np.hypot(*np.diff(xy, axis=0).T)) <= reach * SLACK
    # the chair ends at the new path's end
    last = max(result.samples.truth)
    x, y, _ = result.samples.truth[last]
    assert math.hypot(x - new[-1].x, y - new[-1].y) < MAX_PATH_ERROR_M


@pytest.mark.parametrize('name', ['right_angle', 'hairpin', 'zigzag_sharp'])
def test_base_link_stays_in_the_corridor_of_a_sharp_cornered_path_on_the_chair(name):
    # closed loop: the true base_link (C) of the physical chair model, not the reference
    setup = bringup.resolve('sim', params_files=CHAIR_FILES,
                            plan=CONFIG / 'paths' / f'{name}.yaml')
    tolerance = setup.params['trajectory_publisher']['path.tolerance_m']
    with ros_context(int(os.environ['ROS_DOMAIN_ID'])) as context:
        result = bringup.run(setup, timeout_s=RUN_TIMEOUT_S, context=context,
                             settle_s=SETTLE_S)
    assert result.path_lateral_error_m is not None
    assert result.path_lateral_error_m < tolerance
    last = max(result.samples.truth)
    x, y, _ = result.samples.truth[last]
    assert math.hypot(x - setup.plan[-1].x, y - setup.plan[-1].y) < tolerance
