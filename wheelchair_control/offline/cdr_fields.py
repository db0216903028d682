"""
Vectorised decoding of a few fields of little-endian CDR messages, without deserialising them.

The fast path of :mod:`wheelchair_control.offline.bag_reader`.  The messages the replay needs
(``nav_msgs/Odometry``, ``geometry_msgs/AccelStamped`` ...) all start with a
``std_msgs/Header`` (``int32 sec``, ``uint32 nanosec``, ``string frame_id``), maybe more
strings, then a block of float64 values aligned to 8 bytes.  Within one topic the frame ids
rarely change, so the offset of that block is the same for every message: the raw messages of
a topic are stacked into one ``uint8`` array and the needed doubles read as a strided view.
Messages whose lengths or offsets differ are handled group by group.

CDR alignment is relative to the end of the 4-byte encapsulation header.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

#: Byte offset of the payload after the encapsulation header.
_PAYLOAD = 4
#: Encapsulation kind of little-endian plain CDR, what ROS 2 writes (0x0000 is big-endian
#: CDR, 0x0002 / 0x0003 parameter-list CDR: not this fast path's layout).
_CDR_LE = (0x0001,)


class CdrLayoutError(ValueError):
    """A raw message is shorter than its layout or not little-endian CDR."""


class CdrEncodingError(CdrLayoutError):
    """A raw message is in another CDR encapsulation (a full deserialiser may read it)."""


@dataclass(frozen=True)
class HeaderDoublesLayout:
    """
    Layout of a message: a header, ``strings_after_header`` strings, then float64 values.

    ``doubles`` maps field names to the index of the float64 in the block.
    """

    msgtype: str
    strings_after_header: int
    doubles: dict[str, int]

    @property
    def block_len(self) -> int:
        """Return the number of float64 values read (up to the highest index)."""
        return max(self.doubles.values()) + 1


_POSE = {'x': 0, 'y': 1, 'qx': 3, 'qy': 4, 'qz': 5, 'qw': 6}

LAYOUTS: dict[str, HeaderDoublesLayout] = {
    'nav_msgs/msg/Odometry': HeaderDoublesLayout(
        'nav_msgs/msg/Odometry', 1, dict(_POSE, v=43, omega=48)),
    'geometry_msgs/msg/PoseStamped': HeaderDoublesLayout(
        'geometry_msgs/msg/PoseStamped', 0, dict(_POSE)),
    'geometry_msgs/msg/PoseWithCovarianceStamped': HeaderDoublesLayout(
        'geometry_msgs/msg/PoseWithCovarianceStamped', 0, dict(_POSE)),
    'geometry_msgs/msg/AccelStamped': HeaderDoublesLayout(
        'geometry_msgs/msg/AccelStamped', 0, {'v_dot': 0, 'omega_dot': 5}),
    'geometry_msgs/msg/TwistStamped': HeaderDoublesLayout(
        'geometry_msgs/msg/TwistStamped', 0, {'v': 0, 'omega': 5}),
    'geometry_msgs/msg/Vector3Stamped': HeaderDoublesLayout(
        'geometry_msgs/msg/Vector3Stamped', 0, {'x': 0, 'y': 1, 'z': 2}),
}


def _align(offset: np.ndarray, size: int) -> np.ndarray:
    rel = offset - _PAYLOAD
    return _PAYLOAD + (rel + size - 1) // size * size


def _u32(rows: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Read one little-endian uint32 per row at the per-row byte ``offset``."""
    idx = offset[:, None] + np.arange(4)[None, :]
    b = np.take_along_axis(rows, idx, axis=1).astype(np.uint32)
    return b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16) | (b[:, 3] << 24)


def _decode_group(rows: np.ndarray, layout: HeaderDoublesLayout
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode equal-length rows: return (sec, nanosec, doubles of shape (n, block_len))."""
    n, width = rows.shape
    need_header = _PAYLOAD + 12
    if width < need_header:
        raise CdrLayoutError(f'{width}-byte message is too short for a header')
    kind = rows[:, 0].astype(np.uint16) << 8 | rows[:, 1]
    if not np.isin(kind, _CDR_LE).all():
        raise CdrEncodingError('message is not little-endian plain CDR (encapsulation '
                               f'0x{int(kind[~np.isin(kind, _CDR_LE)][0]):04x})')
    head = np.ascontiguousarray(rows[:, _PAYLOAD:_PAYLOAD + 8]).view('<i4')
    sec = head[:, 0].astype(np.int64)
    nanosec = head[:, 1].astype(np.int64) & 0xFFFFFFFF
    offset = np.full(n, _PAYLOAD + 8, dtype=np.int64)
    for _ in range(1 + layout.strings_after_header):
        offset = _align(offset, 4)
        if (offset + 4 > width).any():
            raise CdrLayoutError('message ends inside a string length')
        offset = offset + 4 + _u32(rows, offset).astype(np.int64)
    offset = _align(offset, 8)
    count = layout.block_len
    if (offset + 8 * count > width).any():
        raise CdrLayoutError(f'{width}-byte message is too short for {layout.msgtype}')
    doubles = np.empty((n, count))
    for start in np.unique(offset):
        sel = offset == start
        block = np.ascontiguousarray(rows[sel, start:start + 8 * count])
        doubles[sel] = block.view('<f8')
    return sec, nanosec, doubles


def decode(raws: Sequence[bytes], layout: HeaderDoublesLayout
           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """
    Decode the header stamp and the layout's float64 fields of ``raws``.

    Returns
    -------
    stamp_ns:
        Header stamps [ns], int64, shape (n,).
    fields:
        Field name -> float64 array of shape (n,).

    Raises :class:`CdrLayoutError` if a message does not fit the layout.

    """
    n = len(raws)
    stamp_ns = np.empty(n, dtype=np.int64)
    block = np.empty((n, layout.block_len))
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    for width in np.unique(lengths):
        index = np.nonzero(lengths == width)[0]
        if len(index) == n:
            joined = b''.join(raws)
        else:
            joined = b''.join(raws[int(i)] for i in index)
        rows = np.frombuffer(joined, dtype=np.uint8).reshape(len(index), int(width))
        sec, nanosec, doubles = _decode_group(rows, layout)
        stamp_ns[index] = sec * 1_000_000_000 + nanosec
        block[index] = doubles
    fields = {name: block[:, i] for name, i in layout.doubles.items()}
    return stamp_ns, fields
