"""``wheelchair-bringup sim``: the three nodes on one executor, the bag, the metrics."""

from __future__ import annotations

import json
import subprocess

from mcap.reader import make_reader
from numpy.testing import assert_allclose
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
from test_node_support import find_executable, fresh_domain, ros_context, ros_env

from wheelchair_control.core.control_loop import ControlLoop
from wheelchair_control.core.param_specs import CONTROLLER
from wheelchair_control.core.params import read_params_file
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.nodes import bringup
from wheelchair_control.nodes import conversions as conv

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Wall-time limit of one bring-up run (25.7 s simulated, lockstep) [s].
RUN_TIMEOUT_S = 300
#: Topics every simulation bag must hold.
EXPECTED_TOPICS = {'/reference', '/reference_path', '/accel_cmd', '/odom', '/ground_truth',
                   '/joint_states', '/clock', '/diagnostics', '/controller/velocity_target',
                   '/controller/tracking_error', '/controller/adaptation',
                   '/trajectory_publisher/finished'}


def _core(controller_type: str, seed: int):
    params = resolve_scenario(get_scenario('paper-table1'), bringup.default_params_files())
    return run_once(params, controller_type, seed).metrics


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Run the installed ``wheelchair-bringup sim --record --json`` once for the module."""
    out = tmp_path_factory.mktemp('bringup')
    bag, report = out / 'bag', out / 'metrics.json'
    cmd = [str(find_executable('wheelchair-bringup')), 'sim', '--record', str(bag), '--json',
           str(report), '--seed', '2']
    proc = subprocess.run(cmd, env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return cmd, bag, report, proc


@pytest.mark.realtime
def test_metrics_json_has_the_wheelchair_sim_schema_and_the_core_values(recorded):
    _, _, report, proc = recorded
    data = json.loads(report.read_text())
    assert set(data) >= {'scenario', 'dt', 'seeds', 'results', 'paper'}
    assert data['scenario'] == 'paper-table1' and data['dt'] == 0.1 and data['seeds'] == [2]
    itc = data['results']['itc']
    assert set(itc) >= {'mse_x', 'mse_y', 'mse_theta', 'max_lateral_error', 'rms_accel',
                        'final_pose_error', 'per_seed'}
    assert len(itc['rms_accel']) == 2 and len(itc['final_pose_error']) == 3
    assert itc['per_seed'][0]['seed'] == 2
    assert data['paper']['itc']['mse_x'] == 5.53e-4
    core = _core('itc', 2)
    assert_allclose([itc['mse_x'], itc['mse_y'], itc['mse_theta']],
                    [core.mse_x, core.mse_y, core.mse_theta], rtol=1e-6)
    assert 'MSE x' in proc.stdout


def _rosbags_counts(bag):
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        accel = [c for c in reader.connections if c.topic == '/accel_cmd']
        first = next(reader.messages(connections=accel))
        msg = reader.deserialize(first[2], first[0].msgtype)
        return counts, msg


@pytest.mark.realtime
def test_bag_reads_back_with_rosbags(recorded):
    _, bag, _, _ = recorded
    counts, msg = _rosbags_counts(bag)
    assert EXPECTED_TOPICS <= set(counts)
    assert counts['/accel_cmd'] >= 257
    assert counts['/reference_path'] == 1
    assert msg.accel.linear.x == pytest.approx(4.0)  # the paper's start step: 0.4 m/s in 0.1 s
    assert (bag / 'metadata.yaml').exists()


@pytest.mark.realtime
def test_bag_reads_back_with_the_mcap_package(recorded):
    _, bag, _, _ = recorded
    (path,) = bag.glob('*.mcap')
    counts: dict[str, int] = {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        for _, channel, message in reader.iter_messages():
            assert channel.message_encoding == 'cdr'
            assert message.data[:4] in (b'\x00\x01\x00\x00', b'\x00\x00\x00\x00')
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == _rosbags_counts(bag)[0]


@pytest.mark.realtime
def test_existing_outputs_are_not_overwritten(recorded):
    cmd, bag, report, _ = recorded
    before = report.read_bytes(), sorted(p.name for p in bag.iterdir())
    proc = subprocess.run(cmd, env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 2
    assert 'exists' in proc.stderr and '--force' in proc.stderr
    assert (report.read_bytes(), sorted(p.name for p in bag.iterdir())) == before


@pytest.mark.realtime
def test_clock_driven_lockstep_runs_faster_than_real_time_and_matches_the_core():
    with ros_context(fresh_domain()) as context:
        from rclpy.executors import SingleThreadedExecutor
        setup = bringup.resolve('sim', controller_type='ktc', seed=5)
        result = bringup.run(setup, executor=SingleThreadedExecutor(context=context),
                             context=context)
    assert result.sim_s > 2.0 * result.wall_s
    core = _core('ktc', 5)
    assert result.metrics.samples == core.samples
    assert_allclose([result.metrics.mse_x, result.metrics.mse_y, result.metrics.mse_theta],
                    [core.mse_x, core.mse_y, core.mse_theta], rtol=1e-6)


def test_bad_params_file_is_refused_naming_the_parameter(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller:\n  ros__parameters:\n    itc:\n      k_x: 900.0\n')
    proc = subprocess.run([str(find_executable('wheelchair-bringup')), 'sim', '--params',
                           str(bad)],
                          env=ros_env(fresh_domain()), capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 2
    assert 'itc.k_x' in proc.stderr


@pytest.mark.realtime
def test_recorded_accel_cmd_is_reproduced_by_control_loop_offline(recorded):
    """The replay contract: the bag's inputs through ControlLoop give its accel_cmd to 1e-9."""
    _, bag, _, _ = recorded
    values = read_params_file(bag / bringup.PARAMS_FILE_NAME)['controller']
    loop = ControlLoop(CONTROLLER.resolve(values), bridge_state_input=False)
    replayed: dict[int, tuple[float, float]] = {}
    recorded_cmds: dict[int, tuple[float, float]] = {}
    topics = ['/reference', '/odom', '/ground_truth', '/accel_cmd']
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for connection, log_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            arrival = {'now_s': log_ns * 1e-9, 'now_mono_s': log_ns * 1e-9}
            if connection.topic == '/accel_cmd':
                stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
                recorded_cmds[stamp] = (msg.accel.linear.x, msg.accel.angular.z)
                continue
            if connection.topic == '/reference':
                out = loop.on_reference(*conv.odometry_to_reference_args(msg), **arrival)
            elif connection.topic == '/odom':
                out = loop.on_odom(*conv.odometry_to_twist_args(msg), **arrival)
            else:
                out = loop.on_pose(*conv.odometry_to_pose_args(msg), **arrival)
            if out is not None:
                replayed[round(out.stamp_s * 1e9)] = (out.command.v_dot, out.command.omega_dot)
    assert len(replayed) >= 257
    common = sorted(set(replayed) & set(recorded_cmds))
    assert len(common) == len(replayed)
    assert_allclose([replayed[s] for s in common], [recorded_cmds[s] for s in common],
                    rtol=1e-9, atol=1e-9)
