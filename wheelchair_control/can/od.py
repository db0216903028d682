"""Where the drive's EDS lives, and the object indices used by the CAN layer."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: File name of the drive EDS, in ``config/`` of the source tree and in the package data.
EDS_NAME = 'wheelchair_drive.eds'

# CiA 301 communication objects.
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017
IDENTITY = 0x1018
RPDO1_COMMUNICATION = 0x1400
#: Sub-index of the event timer in a PDO communication record (RPDO: deadline monitoring) [ms].
PDO_EVENT_TIMER = 5
# CiA 402 objects.
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
MOTOR_RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
PROFILE_ACCELERATION = 0x6083
PROFILE_DECELERATION = 0x6084
QUICK_STOP_DECELERATION = 0x6085
ENCODER_RESOLUTION = 0x608F
GEAR_RATIO = 0x6091
TARGET_VELOCITY = 0x60FF
SUPPORTED_MODES = 0x6502

#: CiA 402 profile number in the low word of 0x1000.
PROFILE_402 = 402


def eds_path() -> Path:
    """
    Return the path of the drive EDS shipped in the package data.

    ``config/wheelchair_drive.eds`` in the source tree is the same file (a test checks it); the
    package-data copy is found the same way from a source checkout, a wheel or a colcon install.
    """
    return Path(str(resources.files('wheelchair_control') / 'data' / EDS_NAME))
