"""CiA 402 encoding, EMCY words, unit conversions and the EDS, without a bus."""

from __future__ import annotations

import filecmp
import math
from pathlib import Path
import subprocess
import sys

import canopen
import pytest

from wheelchair_control.can import od
from wheelchair_control.can.cia402 import (Command, Controlword, decode_controlword,
                                           decode_statusword, encode_statusword,
                                           next_controlword, State)
from wheelchair_control.can.emcy import decode_emcy, describe_error_code
from wheelchair_control.can.units import DriveGeometry, position_delta_inc
from wheelchair_control.core.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
KNOWN_STATES = [s for s in State if s is not State.UNKNOWN]


@pytest.mark.parametrize('state', KNOWN_STATES)
def test_statusword_round_trip(state):
    for extra in (0, 1 << 7, 1 << 10, 1 << 15):
        assert decode_statusword(encode_statusword(state) | extra) is state


@pytest.mark.parametrize('word, state', [
    (0x0250, State.SWITCH_ON_DISABLED), (0x0231, State.READY_TO_SWITCH_ON),
    (0x0233, State.SWITCHED_ON), (0x0237, State.OPERATION_ENABLED),
    (0x0217, State.QUICK_STOP_ACTIVE), (0x0218, State.FAULT),
    (0x021F, State.FAULT_REACTION_ACTIVE)])
def test_statusword_examples_from_drive_manuals(word, state):
    assert decode_statusword(word) is state


@pytest.mark.parametrize('word, command', [
    (0x06, Command.SHUTDOWN), (0x07, Command.SWITCH_ON), (0x0F, Command.ENABLE_OPERATION),
    (0x00, Command.DISABLE_VOLTAGE), (0x02, Command.QUICK_STOP), (0x0B, Command.QUICK_STOP),
    (0x80, Command.FAULT_RESET), (0x10F, Command.ENABLE_OPERATION)])
def test_controlword_commands(word, command):
    assert decode_controlword(word) is command


def _drive_transition(state: State, controlword: int) -> State:
    """Figure 14 of CiA 402-2, for the transitions that next_controlword can ask for."""
    command = decode_controlword(controlword)
    table = {
        (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,
        (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): State.SWITCHED_ON,
        (State.SWITCHED_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,
        (State.OPERATION_ENABLED, Command.QUICK_STOP): State.QUICK_STOP_ACTIVE,
        (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,
        (State.SWITCHED_ON, Command.SWITCH_ON): State.SWITCHED_ON,
        (State.OPERATION_ENABLED, Command.SWITCH_ON): State.SWITCHED_ON,
        (State.READY_TO_SWITCH_ON, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,
    }
    if command is Command.DISABLE_VOLTAGE:
        return State.SWITCH_ON_DISABLED if state is not State.FAULT else State.FAULT
    if command is Command.SHUTDOWN and state in (State.SWITCHED_ON, State.OPERATION_ENABLED):
        return State.READY_TO_SWITCH_ON
    return table.get((state, command), state)


@pytest.mark.parametrize('start', [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON,
                                   State.SWITCHED_ON, State.OPERATION_ENABLED,
                                   State.QUICK_STOP_ACTIVE])
@pytest.mark.parametrize('target', [State.SWITCH_ON_DISABLED, State.SWITCHED_ON,
                                    State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE])
def test_next_controlword_reaches_target_in_at_most_four_steps(start, target):
    state = start
    for _ in range(4):
        if state is target:
            break
        state = _drive_transition(state, next_controlword(state, target))
    if target is State.QUICK_STOP_ACTIVE and start is not State.OPERATION_ENABLED \
            and start is not State.QUICK_STOP_ACTIVE:
        assert state is State.SWITCH_ON_DISABLED  # quick stop of a disabled drive
    else:
        assert state is target


def test_next_controlword_never_resets_a_fault():
    for target in (State.OPERATION_ENABLED, State.SWITCHED_ON, State.QUICK_STOP_ACTIVE):
        word = next_controlword(State.FAULT, target)
        assert word == Controlword.DISABLE_VOLTAGE
        assert not word & Controlword.FAULT_RESET


@pytest.mark.parametrize('code, words', [
    (0x2310, 'continuous over-current'), (0x7305, 'incremental sensor 1 fault (encoder)'),
    (0x8611, 'following error'), (0x8130, 'life guard or heartbeat error'),
    (0x2399, 'current, device output side (0x2399)'), (0x4321, 'temperature (0x4321)'),
    (0xFF42, 'device specific (0xFF42)'), (0x0000, 'error reset or no error')])
def test_error_code_words(code, words):
    assert describe_error_code(code) == words


def test_decode_emcy_frame():
    event = decode_emcy(3, bytes([0x10, 0x23, 0x03, 1, 2, 3, 4, 5]), 12.5)
    assert (event.node_id, event.code, event.register) == (3, 0x2310, 0x03)
    assert event.vendor_data == bytes([1, 2, 3, 4, 5])
    assert not event.is_reset
    assert 'over-current' in str(event) and 'current' in str(event)
    assert decode_emcy(3, b'\x00\x00\x00').is_reset


GEOMETRY = DriveGeometry(left_wheel_radius_m=0.17, right_wheel_radius_m=0.171,
                         wheel_separation_m=0.55, gear_ratio=20.0,
                         encoder_counts_per_rev=4096, right_inverted=True)


def test_body_wheel_round_trip():
    left, right = GEOMETRY.body_to_wheels(0.8, -0.4)
    v, omega = GEOMETRY.wheels_to_body(left, right)
    assert v == pytest.approx(0.8) and omega == pytest.approx(-0.4)
    assert left * 0.17 == pytest.approx(0.8 + 0.4 * 0.275)


def test_drive_units_and_inversion():
    # 1 wheel rev/s = 20 motor rev/s = 81920 inc/s
    assert GEOMETRY.wheel_to_drive_velocity('left', 2 * math.pi) == 81920
    assert GEOMETRY.wheel_to_drive_velocity('right', 2 * math.pi) == -81920
    assert GEOMETRY.drive_to_wheel_velocity('right', -81920) == pytest.approx(2 * math.pi)
    assert GEOMETRY.drive_to_wheel_angle('left', 40960) == pytest.approx(math.pi)


def test_position_delta_wraps():
    assert position_delta_inc(-(1 << 31) + 4, (1 << 31) - 6) == 10
    assert position_delta_inc((1 << 31) - 6, -(1 << 31) + 4) == -10
    assert position_delta_inc(100, 40) == 60


def test_bad_geometry_names_the_field():
    with pytest.raises(ConfigError, match='wheel_separation_m'):
        DriveGeometry(0.17, 0.17, 0.0, 20.0, 4096)


def test_eds_shipped_copy_is_config_copy_and_loads():
    assert filecmp.cmp(REPO / 'config' / od.EDS_NAME, od.eds_path(), shallow=False)
    obj = canopen.import_od(str(od.eds_path()), 5)
    for index in (0x1000, 0x1001, 0x1016, 0x1017, 0x1400, 0x1600, 0x1800, 0x1A00, 0x6040,
                  0x6041, 0x6060, 0x6061, 0x606C, 0x6064, 0x60FF, 0x6071, 0x6083, 0x6084,
                  0x605A, 0x6007):
        assert index in obj, hex(index)
    assert obj[0x1000].default & 0xFFFF == 402
    assert obj[0x1400][1].default == 0x205  # $NODEID+0x200
    for index in (0x6040, 0x6041, 0x6064, 0x606C, 0x60FF, 0x6071):
        assert obj[index].pdo_mappable


@pytest.mark.parametrize('index', [0x1400, 0x1401])
def test_eds_rpdo_communication_has_the_event_timer(index):
    # CiA 301 RPDO communication parameter: sub 5 is the event timer (deadline monitoring)
    obj = canopen.import_od(str(od.eds_path()), 5)[index]
    assert obj[0].default == 5
    assert obj[3].name == 'Inhibit time'
    assert obj[3].data_type == canopen.objectdictionary.UNSIGNED16
    assert obj[5].data_type == canopen.objectdictionary.UNSIGNED16 and obj[5].writable
    assert obj[5].default == 0  # off until the master writes it


def test_can_layer_imports_without_rclpy():
    code = ('import sys\n'
            'class Block:\n'
            '    def find_spec(self, name, path=None, target=None):\n'
            '        if name.split(".")[0] == "rclpy" or name.split(".")[0].endswith("_msgs"):\n'
            '            raise ImportError("blocked: " + name)\n'
            'sys.meta_path.insert(0, Block())\n'
            'import wheelchair_control.can.drive, wheelchair_control.can.sim_drives\n'
            'import wheelchair_control.can.bridge_params, wheelchair_control.can.limiter\n'
            'import wheelchair_control.can.odometry\n'
            'print("ok")\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         cwd=REPO, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'ok'


def test_bridge_defaults_build_a_config():
    from wheelchair_control.can.bridge_params import bridge_config, CAN_BRIDGE
    config = bridge_config({})
    assert config.left.node_id == 1 and config.right.node_id == 2
    assert config.sync_period_s == pytest.approx(0.01)
    assert config.left.rpdo_timeout_ms == config.right.rpdo_timeout_ms == 100
    for spec in CAN_BRIDGE.params:
        assert spec.description and (spec.type != 'double' or isinstance(spec.default, float))


@pytest.mark.parametrize('name, value', [
    ('drives.right.node_id', 1), ('cmd_timeout_s', 0.015), ('geometry.wheel_separation', -1.0),
    ('can.interface', 'carrier-pigeon'), ('limits.linear.x.min_velocity', 0.5),
    ('drives.heartbeat_timeout_s', 0.05), ('drives.rpdo_timeout_ms', 0),
    ('drives.rpdo_timeout_ms', 29)])
def test_bad_bridge_config_names_the_parameter(name, value):
    from wheelchair_control.can.bridge_params import bridge_config
    with pytest.raises(ConfigError, match=name.replace('.', r'\.')):
        bridge_config({name: value})


def test_rpdo_timeout_is_at_least_three_sync_periods():
    from wheelchair_control.can.bridge_params import bridge_config
    assert bridge_config({'drives.rpdo_timeout_ms': 30}).left.rpdo_timeout_ms == 30
    with pytest.raises(ConfigError, match=r'drives\.rpdo_timeout_ms .*3 SYNC periods'):
        bridge_config({'drives.rpdo_timeout_ms': 59, 'can.sync_rate_hz': 50.0})
