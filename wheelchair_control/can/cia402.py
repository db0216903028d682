"""
CiA 402 drive profile: the power state machine, controlword commands and operation modes.

Pure functions over integers (no bus access), after CiA 402-2 section 6.  The statusword bits
that identify a state are masked as the standard's table 30 gives them; the controlword
commands are table 29's.  :func:`next_controlword` walks the state machine one transition at a
time towards a wanted state, so that a driver can send one controlword per SYNC period instead of
blocking on SDO.
"""

from __future__ import annotations

import enum


class State(enum.Enum):
    """The states of the CiA 402 power state machine."""

    NOT_READY_TO_SWITCH_ON = 'not ready to switch on'
    SWITCH_ON_DISABLED = 'switch on disabled'
    READY_TO_SWITCH_ON = 'ready to switch on'
    SWITCHED_ON = 'switched on'
    OPERATION_ENABLED = 'operation enabled'
    QUICK_STOP_ACTIVE = 'quick stop active'
    FAULT_REACTION_ACTIVE = 'fault reaction active'
    FAULT = 'fault'
    UNKNOWN = 'unknown'


class Mode(enum.IntEnum):
    """Modes of operation (0x6060) that this package drives."""

    PROFILE_VELOCITY = 3
    PROFILE_TORQUE = 4
    CYCLIC_SYNC_VELOCITY = 9


class Controlword(enum.IntEnum):
    """Controlword (0x6040) values of the device-control commands, halt bit clear."""

    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    DISABLE_OPERATION = 0x0007
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080


#: Statusword bits.
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11

#: Controlword bit 8: halt (stop at the profile deceleration, stay enabled).
CW_HALT = 1 << 8

# (mask, value) -> state, CiA 402-2 table 30.
_STATE_PATTERNS: tuple[tuple[int, int, State], ...] = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)

# state -> statusword low bits that the drive reports in it (voltage-enabled bit set).
_STATE_BITS: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x00,
    State.SWITCH_ON_DISABLED: 0x40,
    State.READY_TO_SWITCH_ON: 0x21,
    State.SWITCHED_ON: 0x23,
    State.OPERATION_ENABLED: 0x27,
    State.QUICK_STOP_ACTIVE: 0x07,
    State.FAULT_REACTION_ACTIVE: 0x0F,
    State.FAULT: 0x08,
}


def decode_statusword(statusword: int) -> State:
    """
    Return the state machine state that a statusword (0x6041) reports.

    Parameters
    ----------
    statusword:
        Raw 16-bit statusword.

    Returns
    -------
    State
        :attr:`State.UNKNOWN` for bit patterns that the standard does not define.

    """
    for mask, value, state in _STATE_PATTERNS:
        if statusword & mask == value:
            return state
    return State.UNKNOWN


def encode_statusword(state: State, *, target_reached: bool = False,
                      voltage_enabled: bool = True, warning: bool = False) -> int:
    """
    Return a statusword that reports ``state`` (the inverse of :func:`decode_statusword`).

    Used by the simulated drive.  Bit 9 (remote) is always set.
    """
    if state is State.UNKNOWN:
        raise ValueError('cannot encode the UNKNOWN state')
    word = _STATE_BITS[state] | SW_REMOTE
    if voltage_enabled and state not in (State.NOT_READY_TO_SWITCH_ON,
                                         State.SWITCH_ON_DISABLED):
        word |= SW_VOLTAGE_ENABLED
    if target_reached:
        word |= SW_TARGET_REACHED
    if warning:
        word |= SW_WARNING
    return word


class Command(enum.Enum):
    """A device-control command decoded from a controlword (CiA 402-2 table 29)."""

    SHUTDOWN = 'shutdown'
    SWITCH_ON = 'switch on'
    ENABLE_OPERATION = 'enable operation'
    DISABLE_VOLTAGE = 'disable voltage'
    QUICK_STOP = 'quick stop'
    DISABLE_OPERATION = 'disable operation'
    FAULT_RESET = 'fault reset'


def decode_controlword(controlword: int) -> Command:
    """
    Return the device-control command of a controlword (bits 0-3 and 7).

    Bit 7 (fault reset) is acted upon on its rising edge; the caller tracks the edge.
    """
    if controlword & Controlword.FAULT_RESET:
        return Command.FAULT_RESET
    bits = controlword & 0x0F
    if bits & 0x02 == 0:
        return Command.DISABLE_VOLTAGE
    if bits & 0x06 == 0x02:
        return Command.QUICK_STOP
    if bits & 0x07 == 0x06:
        return Command.SHUTDOWN
    if bits == 0x07:
        return Command.SWITCH_ON  # also 'disable operation' from Operation Enabled
    return Command.ENABLE_OPERATION


def next_controlword(state: State, target: State) -> int:
    """
    Return the controlword that moves a drive one transition from ``state`` towards ``target``.

    Parameters
    ----------
    state:
        The state the drive reports now.
    target:
        One of SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED or
        QUICK_STOP_ACTIVE.

    Returns
    -------
    int
        The controlword.  A drive in Fault gets DISABLE_VOLTAGE: leaving Fault needs an explicit
        fault reset (:attr:`Controlword.FAULT_RESET`), which this function never sends.

    """
    if target is State.QUICK_STOP_ACTIVE:
        if state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            return Controlword.QUICK_STOP
        return Controlword.DISABLE_VOLTAGE
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON,
                 State.UNKNOWN):
        return Controlword.DISABLE_VOLTAGE
    if target is State.SWITCH_ON_DISABLED:
        return Controlword.DISABLE_VOLTAGE
    if target is State.READY_TO_SWITCH_ON:
        return Controlword.SHUTDOWN
    if target is State.SWITCHED_ON:
        if state is State.SWITCH_ON_DISABLED:
            return Controlword.SHUTDOWN
        if state is State.QUICK_STOP_ACTIVE:
            return Controlword.DISABLE_VOLTAGE
        return Controlword.SWITCH_ON
    if target is State.OPERATION_ENABLED:
        if state is State.SWITCH_ON_DISABLED:
            return Controlword.SHUTDOWN
        if state is State.READY_TO_SWITCH_ON:
            return Controlword.SWITCH_ON
        return Controlword.ENABLE_OPERATION  # from Switched On, and 16 from Quick Stop Active
    raise ValueError(f'unsupported target state {target}')
