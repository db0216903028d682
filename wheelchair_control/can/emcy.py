"""
EMCY decoding: CiA 301 / CiA 402 emergency error codes into words.

An EMCY frame carries a 16-bit error code, the error register (0x1001) and five bytes of
manufacturer data.  :func:`describe_error_code` names the code from the most specific table entry
(CiA 402-2 annex, then CiA 301 classes); :func:`decode_emcy` turns a raw frame payload into an
:class:`EmcyEvent`.
"""

from __future__ import annotations

from dataclasses import dataclass
import struct

#: Error codes with exact meanings (CiA 402-2 annex A and CiA 301 table 21).
EXACT_CODES: dict[int, str] = {
    0x0000: 'error reset or no error',
    0x1000: 'generic error',
    0x2310: 'continuous over-current',
    0x2311: 'over-current, device internal',
    0x2320: 'short circuit at the outputs',
    0x3110: 'mains over-voltage',
    0x3120: 'mains under-voltage',
    0x3210: 'DC link over-voltage',
    0x3220: 'DC link under-voltage',
    0x4210: 'excess temperature, device',
    0x4310: 'excess temperature, drive',
    0x5530: 'data storage error (non-volatile memory)',
    0x6010: 'software reset (watchdog)',
    0x7121: 'motor blocked',
    0x7305: 'incremental sensor 1 fault (encoder)',
    0x7306: 'incremental sensor 2 fault (encoder)',
    0x8110: 'CAN overrun (objects lost)',
    0x8120: 'CAN in error passive mode',
    0x8130: 'life guard or heartbeat error',
    0x8140: 'recovered from bus off',
    0x8141: 'bus off occurred',
    0x8210: 'PDO not processed due to length error',
    0x8220: 'PDO length exceeded',
    0x8250: 'RPDO timeout',
    0x8311: 'excess torque',
    0x8400: 'velocity speed controller (velocity error)',
    0x8611: 'following error',
    0xFF00: 'device specific',
}

#: (mask, code, words) classes, most specific first (CiA 301 table 21, CiA 402 annex).
CLASSES: tuple[tuple[int, int, str], ...] = (
    (0xFF00, 0x2300, 'current, device output side'),
    (0xFF00, 0x2200, 'current inside the device'),
    (0xFF00, 0x2100, 'current, device input side'),
    (0xF000, 0x2000, 'current'),
    (0xFF00, 0x3100, 'mains voltage'),
    (0xFF00, 0x3200, 'voltage inside the device'),
    (0xF000, 0x3000, 'voltage'),
    (0xFF00, 0x4200, 'device temperature'),
    (0xF000, 0x4000, 'temperature'),
    (0xFF00, 0x5000, 'device hardware'),
    (0xF000, 0x6000, 'device software'),
    (0xFF00, 0x7100, 'motor'),
    (0xFF00, 0x7300, 'sensor'),
    (0xF000, 0x7000, 'additional modules'),
    (0xFF00, 0x8100, 'communication'),
    (0xFF00, 0x8200, 'protocol error'),
    (0xFF00, 0x8300, 'torque control'),
    (0xFF00, 0x8400, 'velocity speed controller'),
    (0xFF00, 0x8500, 'position controller'),
    (0xFF00, 0x8600, 'positioning controller'),
    (0xF000, 0x8000, 'monitoring'),
    (0xFF00, 0x9000, 'external error'),
    (0xFF00, 0xF000, 'additional functions'),
    (0xFF00, 0xFF00, 'device specific'),
)

#: Bits of the error register (0x1001, CiA 301 table 48).
ERROR_REGISTER_BITS: tuple[str, ...] = (
    'generic', 'current', 'voltage', 'temperature', 'communication', 'device profile',
    'reserved', 'manufacturer')

_EMCY = struct.Struct('<HB5s')


def describe_error_code(code: int) -> str:
    """
    Return the words for an EMCY / 0x603F error code.

    Parameters
    ----------
    code:
        16-bit error code.

    Returns
    -------
    str
        Exact meaning when the code is in :data:`EXACT_CODES`, else its class followed by the code
        in hexadecimal, e.g. ``'current (0x2399)'``.

    """
    if code in EXACT_CODES:
        return EXACT_CODES[code]
    for mask, value, words in CLASSES:
        if code & mask == value:
            return f'{words} (0x{code:04X})'
    return f'unknown error (0x{code:04X})'


def describe_error_register(register: int) -> list[str]:
    """Return the names of the bits set in an error register (0x1001)."""
    return [name for bit, name in enumerate(ERROR_REGISTER_BITS) if register & (1 << bit)]


@dataclass(frozen=True)
class EmcyEvent:
    """
    One decoded EMCY frame.

    Attributes
    ----------
    node_id:
        CANopen node id of the sender.
    code:
        16-bit error code (0 is an error reset).
    register:
        Error register (0x1001).
    vendor_data:
        The five manufacturer-specific bytes.
    timestamp_s:
        Reception time [s] on the bus clock.

    """

    node_id: int
    code: int
    register: int
    vendor_data: bytes
    timestamp_s: float

    @property
    def is_reset(self) -> bool:
        """Return True for an 'error reset / no error' frame."""
        return self.code & 0xFF00 == 0

    @property
    def words(self) -> str:
        """Return the meaning of the error code in words."""
        return describe_error_code(self.code)

    def __str__(self) -> str:
        register = ', '.join(describe_error_register(self.register)) or 'none'
        return (f'EMCY node {self.node_id}: 0x{self.code:04X} {self.words} '
                f'(error register: {register})')


def decode_emcy(node_id: int, payload: bytes, timestamp_s: float = 0.0) -> EmcyEvent:
    """
    Decode an EMCY payload.

    Parameters
    ----------
    node_id:
        Sender node id (the COB-ID minus 0x80).
    payload:
        The eight data bytes of the frame; shorter frames are zero-padded.
    timestamp_s:
        Reception time [s].

    """
    data = bytes(payload[:8]).ljust(8, b'\x00')
    code, register, vendor = _EMCY.unpack(data)
    return EmcyEvent(node_id=node_id, code=code, register=register, vendor_data=vendor,
                     timestamp_s=timestamp_s)
