"""config/can_bridge*.yaml against the can_bridge parameter spec."""

from __future__ import annotations

from pathlib import Path

import pytest

from wheelchair_control.can.bridge_params import bridge_config, CAN_BRIDGE
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.params import flatten, params_for_node
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FILES = ('can_bridge.yaml', 'can_bridge_sim.yaml')


@pytest.mark.parametrize('name', FILES)
def test_config_validates_strictly_and_builds(name):
    values = params_for_node([CONFIG / name], 'can_bridge')
    CAN_BRIDGE.resolve(values)  # no unknown names, every bound holds
    assert set(values) == set(CAN_BRIDGE.by_name())  # the file lists every parameter
    config = bridge_config(values)
    assert config.sync_period_s == pytest.approx(0.01)


@pytest.mark.parametrize('name', FILES)
def test_doubles_are_written_as_floats(name):
    raw = yaml.safe_load((CONFIG / name).read_text(encoding='utf-8'))
    flat = flatten(raw['can_bridge']['ros__parameters'])
    specs = CAN_BRIDGE.by_name()
    for key, value in flat.items():
        if specs[key].type == 'double':
            assert isinstance(value, float), f'{name}: {key} is written {value!r}, not a float'


def test_chair_and_sim_values():
    chair = CAN_BRIDGE.resolve(params_for_node([CONFIG / 'can_bridge.yaml'], 'can_bridge'))
    assert (chair['can.interface'], chair['can.channel'], chair['can.bitrate']) == (
        'socketcan', 'can0', 500000)
    assert chair['can.sync_rate_hz'] == 100.0
    sim = CAN_BRIDGE.resolve(params_for_node([CONFIG / 'can_bridge_sim.yaml'], 'can_bridge'))
    assert sim['can.interface'] == 'virtual'
    differ = {k for k in chair if chair[k] != sim[k]}
    # the bus, the simulated right drive's mounting, heartbeat and RPDO timeouts for drives
    # that share the bridge's process, and the chair's real-time bridge (a simulated chain runs
    # the bridge in the process of everything else: a test, the bring-up)
    assert differ == {'can.interface', 'can.channel', 'drives.right.inverted',
                      'drives.heartbeat_timeout_s', 'drives.master_heartbeat_timeout_ms',
                      'drives.rpdo_timeout_ms', 'realtime.priority'}
    assert chair['realtime.priority'] > 0 and sim['realtime.priority'] == 0
    assert sim['drives.heartbeat_timeout_s'] > chair['drives.heartbeat_timeout_s']
    assert sim['drives.rpdo_timeout_ms'] > chair['drives.rpdo_timeout_ms']


def test_chair_rpdo_deadline():
    chair = bridge_config(params_for_node([CONFIG / 'can_bridge.yaml'], 'can_bridge'))
    # ten SYNC periods: late or lost setpoints are ridden through, a stopped loop is not
    assert chair.left.rpdo_timeout_ms == chair.right.rpdo_timeout_ms == 100
    assert chair.left.rpdo_timeout_ms >= 3000 * chair.sync_period_s


@pytest.mark.parametrize('values, words', [
    ({'frames.base': ''}, 'frames.base must not be empty'),
    ({'frames.odom': ' '}, 'frames.odom must not be empty'),
    ({'frames.odom': 'base_link'}, 'frames.odom and frames.base must differ'),
    ({'joints.right': 'left_wheel_joint'}, 'joints.left and joints.right must differ'),
])
def test_frames_and_joints_that_cannot_work_are_refused(values, words):
    """Issue 17 item 5: an empty base frame, odom = base, one joint name for both wheels."""
    with pytest.raises(ConfigError, match=words):
        CAN_BRIDGE.resolve({'can.interface': 'virtual', **values})


def test_the_chair_controller_never_commands_more_braking_than_the_bridge_executes():
    """
    The controller brakes on a velocity predicted from its own commands when odometry is lost.

    A deceleration the bridge clips makes that prediction reach zero while the chair still
    rolls: the controller goes idle, the bridge holds the rest until its watchdog (seen in the
    deployment campaign: 0.31 m/s held, stops 0.04 m past d_max with 2.0 against 1.5 m/s^2).
    """
    from wheelchair_control.core.param_specs import CONTROLLER
    chair = CAN_BRIDGE.resolve(params_for_node([CONFIG / 'can_bridge.yaml'], 'can_bridge'))
    controller = CONTROLLER.resolve(params_for_node([CONFIG / 'controller_chair.yaml'],
                                                    'controller'))
    assert (controller['limits.linear.max_deceleration']
            <= chair['limits.linear.x.max_deceleration'])
    assert (controller['limits.angular.max_acceleration']
            <= chair['limits.angular.z.max_deceleration'])
