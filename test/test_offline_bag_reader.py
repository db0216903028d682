"""Bag reading: fast and reference decoders agree; every damaged or wrong bag is refused."""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
import shutil

import numpy as np
import pytest

from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import bag_reader, bag_writer
from wheelchair_control.offline.errors import BagError

BAGS = Path(__file__).resolve().parent.parent / 'bags'
ALL_ROLES = ('accel_cmd', 'velocity_target', 'tracking_error', 'adaptation')


def sim_messages(seed: int = 0, controller_type: str = 'itc'):
    params = resolve_scenario(get_scenario('paper-table1'))
    result = run_once(params, controller_type, seed)
    return result, bag_writer.sim_run_messages(result, 0.1)


def write_sim_bag(path: Path, storage: str = 'mcap', seed: int = 0) -> Path:
    _, messages = sim_messages(seed)
    return bag_writer.write_messages(path, messages, storage=storage)


def tree_digest(path: Path) -> str:
    digest = hashlib.sha256()
    for item in sorted(path.rglob('*')):
        digest.update(item.name.encode())
        if item.is_file():
            digest.update(item.read_bytes())
            digest.update(str(item.stat().st_mtime_ns).encode())
    return digest.hexdigest()


@pytest.mark.parametrize('storage,humble', [('mcap', False), ('sqlite3', False),
                                            ('sqlite3', True)])
def test_fast_and_reference_decoders_agree_and_match_the_simulation(tmp_path, storage,
                                                                    humble):
    result, messages = sim_messages(seed=4)
    path = bag_writer.write_messages(tmp_path / 'bag', messages, storage=storage)
    if humble:
        bag_writer.make_humble_format(path)
    fast = bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, ALL_ROLES)
    slow = bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, ALL_ROLES, fast=False)
    assert fast.info.storage == storage
    assert set(fast.series) == set(bag_reader.CONTROLLER_INPUTS + ALL_ROLES)
    for role, series in fast.series.items():
        np.testing.assert_array_equal(series.stamp_ns, slow[role].stamp_ns)
        np.testing.assert_array_equal(series.order, slow[role].order)
        for name, values in series.fields.items():
            np.testing.assert_array_equal(values, slow[role][name])
    steps = len(result.series)
    assert len(fast['pose']) == steps
    np.testing.assert_allclose(fast['pose']['x'], result.column('x_c'), rtol=0, atol=0)
    heading = np.angle(np.exp(1j * result.column('theta')))
    np.testing.assert_allclose(fast['pose']['theta'], heading, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fast['accel_cmd']['v_dot'], result.column('v_dot'))
    np.testing.assert_array_equal(fast['odom']['omega'], result.column('omega_enc'))
    np.testing.assert_array_equal(fast['adaptation']['data'][:, 0], result.column('theta_v1'))


def test_fast_decoder_handles_frame_ids_of_different_lengths(tmp_path):
    f = bag_writer.MessageFactory()
    frames = ['odom', 'map', 'a_much_longer_frame_name', 'odom']
    messages = [('/odom', bag_reader.ODOMETRY, 10 + i,
                 f.odometry(i * 1000, float(i), -float(i), 0.1 * i, 0.5 * i, -0.2 * i,
                            frame_id=frame, child='c' * (i + 1)))
                for i, frame in enumerate(frames)]
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    fast = bag_reader.read_bag(path, ('odom',))
    slow = bag_reader.read_bag(path, ('odom',), fast=False)
    for name in ('x', 'y', 'theta', 'v', 'omega'):
        np.testing.assert_array_equal(fast['odom'][name], slow['odom'][name])
    np.testing.assert_allclose(fast['odom']['theta'], 0.1 * np.arange(4), atol=1e-15)


def test_topic_overrides_and_namespaced_topics(tmp_path):
    _, messages = sim_messages()
    renamed = ((('/chair' + t) if t != '/ground_truth' else '/localisation', k, s, m)
               for t, k, s, m in messages)
    path = bag_writer.write_messages(tmp_path / 'bag', renamed)
    with pytest.raises(BagError, match='pose'):
        bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS)
    bag = bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, (),
                              bag_reader.parse_topic_overrides('pose=localisation'))
    assert bag['pose'].topic == '/localisation'
    assert bag['odom'].topic == '/chair/odom'


@pytest.mark.parametrize('text,match', [('pose', 'ROLE=TOPIC'), ('speed=/x', 'unknown role'),
                                        ('pose=', 'ROLE=TOPIC')])
def test_bad_topic_overrides(text, match):
    with pytest.raises(BagError, match=match):
        bag_reader.parse_topic_overrides(text)


def test_missing_path_and_not_a_bag(tmp_path):
    with pytest.raises(BagError, match='no bag at'):
        bag_reader.read_bag(tmp_path / 'nothing', ('odom',))
    (tmp_path / 'plain').mkdir()
    with pytest.raises(BagError, match='no metadata.yaml'):
        bag_reader.read_bag(tmp_path / 'plain', ('odom',))


def test_a_file_inside_the_bag_directory_reads_the_bag():
    bag = bag_reader.read_bag(BAGS / 'paper_itc_line_circle' / 'paper_itc_line_circle.mcap',
                              ('odom',))
    assert bag.info.path == BAGS / 'paper_itc_line_circle'
    assert len(bag['odom']) == bag.info.topics['/odom'][1] > 200


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('damage', ['truncate', 'corrupt'])
def test_truncated_or_corrupted_bag_is_refused_in_one_line(tmp_path, storage, damage):
    path = write_sim_bag(tmp_path / 'bag', storage)
    data_file = next(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
    size = data_file.stat().st_size
    with open(data_file, 'r+b') as handle:
        if damage == 'truncate':
            handle.truncate(size // 2)
        else:
            handle.seek(size // 3)
            handle.write(np.random.default_rng(0).bytes(4096))
    with pytest.raises(BagError) as info:
        bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS)
    assert '\n' not in str(info.value)
    assert str(path) in str(info.value)


def test_empty_bag(tmp_path):
    path = bag_writer.write_messages(tmp_path / 'empty', [])
    with pytest.raises(BagError, match='holds no messages'):
        bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS)


def test_missing_topics_are_named_with_what_the_bag_has(tmp_path):
    result, messages = sim_messages()
    path = bag_writer.write_messages(tmp_path / 'bag', (m for m in messages
                                                        if m[0] in ('/odom', '/accel_cmd')))
    with pytest.raises(BagError) as info:
        bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS)
    text = str(info.value)
    steps = len(result.series)
    assert 'pose (pose or ground_truth)' in text and 'reference (reference)' in text
    assert f'/odom (nav_msgs/msg/Odometry, {steps})' in text
    assert f'/accel_cmd (geometry_msgs/msg/AccelStamped, {steps})' in text


def test_wrong_message_type(tmp_path):
    f = bag_writer.MessageFactory()
    messages = [('/odom', bag_reader.TWIST_STAMPED, i, f.twist(i, 0.1, 0.0))
                for i in range(5)]
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    with pytest.raises(BagError, match="'/odom' is geometry_msgs/msg/TwistStamped, but odom "
                                       'needs nav_msgs/msg/Odometry'):
        bag_reader.read_bag(path, ('odom',))


def _odom_bag(tmp_path: Path, stamps_ns, x=None) -> Path:
    f = bag_writer.MessageFactory()
    x = x if x is not None else [0.0] * len(stamps_ns)
    messages = [('/odom', bag_reader.ODOMETRY, 1000 + i, f.odometry(s, x[i], 0.0, 0.0, 0.1, 0.0))
                for i, s in enumerate(stamps_ns)]
    return bag_writer.write_messages(tmp_path / 'bag', messages)


def test_stamps_that_go_back_are_refused_unless_allowed(tmp_path):
    path = _odom_bag(tmp_path, [0, 100, 200, 150, 300])
    with pytest.raises(BagError, match="stamps on '/odom' go back in time at message 3"):
        bag_reader.read_bag(path, ('odom',))
    bag = bag_reader.read_bag(path, ('odom',), check_order=False)
    assert bag['odom'].stamp_ns.tolist() == [0, 100, 200, 150, 300]


def test_non_finite_values_are_refused_unless_allowed(tmp_path):
    path = _odom_bag(tmp_path, [0, 100, 200], x=[0.0, math.nan, 1.0])
    with pytest.raises(BagError, match="field 'x' of message 1 on '/odom' is nan"):
        bag_reader.read_bag(path, ('odom',))
    bag = bag_reader.read_bag(path, ('odom',), allow_nonfinite=True)
    assert math.isnan(bag['odom']['x'][1])


def test_reading_never_modifies_the_bag(tmp_path):
    for name in ('paper_itc_line_circle', 'chair_itc_line_humble'):
        copy = shutil.copytree(BAGS / name, tmp_path / name)
        os.chmod(copy, 0o555)
        for item in copy.iterdir():
            os.chmod(item, 0o444)
        before = tree_digest(copy)
        bag = bag_reader.read_bag(copy, bag_reader.CONTROLLER_INPUTS, ALL_ROLES)
        assert len(bag['pose']) > 100
        assert tree_digest(copy) == before
        os.chmod(copy, 0o755)


def test_progress_reaches_the_total():
    seen = []
    bag = bag_reader.read_bag(BAGS / 'paper_itc_line_circle', bag_reader.CONTROLLER_INPUTS,
                              progress=lambda done, total: seen.append((done, total)))
    total = sum(len(s) for s in bag.series.values())
    assert seen[-1] == (total, total)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_an_orientation_that_is_no_rotation_is_refused_unless_allowed(tmp_path):
    f = bag_writer.MessageFactory()
    messages = []
    for i, stamp in enumerate([0, 100, 200]):
        msg = f.odometry(stamp, 0.1 * i, 0.0, 0.0, 0.1, 0.0)
        if i == 1:  # an orientation never set: all zero, not heading 0
            q = msg.pose.pose.orientation
            q.x = q.y = q.z = q.w = 0.0
        messages.append(('/odom', bag_reader.ODOMETRY, 1000 + i, msg))
    path = bag_writer.write_messages(tmp_path / 'bag', messages)
    with pytest.raises(BagError, match="orientation of message 1 on '/odom' is no rotation "
                                       r'\(quaternion norm 0\)'):
        bag_reader.read_bag(path, ('odom',))
    bag = bag_reader.read_bag(path, ('odom',), allow_nonfinite=True)
    theta = bag['odom']['theta']
    assert math.isnan(theta[1]) and theta[0] == 0.0 and theta[2] == 0.0


def test_big_endian_cdr_falls_back_to_the_full_deserialiser(tmp_path):
    """Issue 17 item 7: big-endian CDR, which rosbags reads, was refused by the fast path."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    result, messages = sim_messages(seed=4)
    messages = list(messages)
    little = bag_writer.write_messages(tmp_path / 'little', messages)
    store = bag_writer.typestore()
    path = tmp_path / 'big'
    connections = {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, msgtype, log_ns, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            raw = bytes(store.serialize_cdr(msg, msgtype, little_endian=False))
            assert raw[:2] == b'\x00\x00'  # encapsulation: big-endian plain CDR
            writer.write(connections[topic], int(log_ns), raw)
    big = bag_reader.read_bag(path, bag_reader.CONTROLLER_INPUTS, ALL_ROLES)
    ref = bag_reader.read_bag(little, bag_reader.CONTROLLER_INPUTS, ALL_ROLES)
    for role, series in ref.series.items():
        for name, values in series.fields.items():
            np.testing.assert_array_equal(big[role][name], values)
