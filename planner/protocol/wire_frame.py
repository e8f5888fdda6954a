"""The frame every message of the zenoh wire format shares: its header (magic, version, kind,
fleet id), the format's version history, and the little-endian writer and checked reader of the
bodies (the agents' messages: planner/protocol/wire_messages.py; the station's request and the
agents' plans: planner/protocol/wire.py).

Every message is a 22-byte header and float64 arrays of shapes the header fixes (little endian):

    magic b"SG" | version u8 | kind u8 | fleet id u32 (CRC-32 of the fleet name) | round u32 |
    step u32 (the iteration; the plan's ADMM iterations) | sender u16 | receiver u16 |
    horizon N u16

`receiver` is NOBODY (0xFFFF) for broadcasts and copies, `sender` is STATION for the station's
request. Version 2 carries a sender's copies of an exchange as one COPIES message, each
receiver taking its own row (version 1's COPY, one copy to one receiver, kind 3, is gone).
Version 3's TRAJECTORY carries who converged (planner/admm/stopping.py) as bit masks, where version
2 carried a table of residuals. Version 4's REQUEST settings carry the flight area, `world`
(planner/world.py, `World.to_dict`: floor, ceiling, fence, speed limits, obstacles) and the
corridor; a version 3 agent would plan without them, so it is refused by the version check.
Version 5's REQUEST carries each vehicle's failsafe braking (`ReplanRequest.braking`); a
version 4 agent would certify plans without it. Version 6's REQUEST settings carry the
settling weights (`settle_radius`, `settle_stiffness`); a version 5 agent would plan its
arrivals with the seed's weights.

Decoding raises `planner.exceptions.WireError` (with a one-word reason for the drop counters)
for anything else: another magic or version, an unknown kind, another fleet, a length or
horizon that does not fit, a NaN or infinity, values out of range.
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.exceptions import WireError

VERSION = 6
MAGIC = b"SG"
HEADER = struct.Struct("<2sBBIIIHHH")
NOBODY = 0xFFFF
STATION = 0xFFFE

HELLO, TRAJECTORY, FINAL, PLAN, REQUEST, COPIES = 1, 2, 4, 5, 6, 7  # 3 was version 1's COPY
KIND_NAMES = {HELLO: "hello", TRAJECTORY: "trajectory", FINAL: "final", PLAN: "plan",
              REQUEST: "request", COPIES: "copies"}


@functools.lru_cache(maxsize=64)
def fleet_id(fleet: str) -> int:
    """The header's fleet field: CRC-32 of the fleet name (UTF-8)."""
    return zlib.crc32(fleet.encode("utf-8"))


@dataclass(frozen=True)
class Header:
    kind: int
    fleet: int
    round_id: int
    step: int
    sender: int
    receiver: int
    horizon: int


@functools.lru_cache(maxsize=256)
def _struct(fmt: str) -> struct.Struct:
    return struct.Struct(fmt)


class Writer:
    """A message body, little endian, each array checked against the shape it must have."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def pack(self, fmt: str, *values: object) -> None:
        self.parts.append(_struct("<" + fmt).pack(*values))

    def array(self, a: npt.ArrayLike, shape: tuple[int, ...], dtype: str = "<f8") -> None:
        arr = np.asarray(a)
        if arr.shape != shape:
            raise WireError("shape", f"array of shape {arr.shape}, expected {shape}")
        self.parts.append(np.ascontiguousarray(arr, dtype=dtype).tobytes())

    def bytes(self) -> bytes:
        return b"".join(self.parts)


class Reader:
    """A message body read from byte `offset` on: every read checked against the length, every
    float against NaN and infinity."""

    def __init__(self, data: bytes, offset: int) -> None:
        self.data = data
        self.offset = offset

    def unpack(self, fmt: str) -> tuple:
        s = _struct("<" + fmt)
        if self.offset + s.size > len(self.data):
            raise WireError("shape", f"message ends at byte {len(self.data)}, expected more")
        out = s.unpack_from(self.data, self.offset)
        self.offset += s.size
        return out

    def raw(self, size: int) -> bytes:
        """The next `size` bytes."""
        end = self.offset + size
        if end > len(self.data):
            raise WireError("shape", f"message ends at byte {len(self.data)}, expected {end}")
        out = bytes(self.data[self.offset:end])
        self.offset = end
        return out

    def array(self, shape: tuple[int, ...], dtype: str | np.dtype = "<f8") -> npt.NDArray:
        dt = np.dtype(dtype)
        count = math.prod(shape)  # (numpy's prod costs more than the read here)
        end = self.offset + count * dt.itemsize
        if end > len(self.data):
            raise WireError("shape", f"message ends at byte {len(self.data)}, expected {end}")
        arr = np.frombuffer(self.data, dtype=dt, count=count, offset=self.offset).reshape(shape)
        self.offset = end
        if dt.kind == "f" and not np.isfinite(arr).all():
            raise WireError("nan", "an array holds NaN or infinity")
        return arr.copy()  # owns its memory (the buffer is zenoh's)

    def arrays(self, *shapes: tuple[int, ...]) -> list[npt.NDArray[np.float64]]:
        """Float64 arrays of `shapes` stored one after the other: `array` for each, but read,
        checked and copied as one block (a message's arrays cost one numpy call each, not
        four: ~20 us a message to decode became ~7)."""
        sizes = [math.prod(shape) for shape in shapes]
        count = sum(sizes)
        end = self.offset + 8 * count
        if end > len(self.data):
            raise WireError("shape", f"message ends at byte {len(self.data)}, expected {end}")
        block = np.frombuffer(self.data, dtype="<f8", count=count, offset=self.offset)
        self.offset = end
        if not np.isfinite(block).all():
            raise WireError("nan", "an array holds NaN or infinity")
        block = block.astype(np.float64)  # owns its memory (the buffer is zenoh's)
        out = []
        start = 0
        for shape, size in zip(shapes, sizes):
            out.append(block[start:start + size].reshape(shape))
            start += size
        return out

    def finite(self, fmt: str) -> tuple:
        values = self.unpack(fmt)
        if not all(np.isfinite(v) for v in values):
            raise WireError("nan", "a value is NaN or infinity")
        return values

    def done(self) -> None:
        if self.offset != len(self.data):
            raise WireError("shape", f"{len(self.data) - self.offset} bytes past the message end")


def header(kind: int, fleet: str, round_id: int, step: int, sender: int, receiver: int,
           horizon: int) -> bytes:
    """The header's bytes, of this version."""
    return HEADER.pack(MAGIC, VERSION, kind, fleet_id(fleet), round_id, step, sender, receiver,
                       horizon)


def decode_header(data: bytes, fleet: str) -> Header:
    """The header of `data`, checked (magic, version, kind, fleet)."""
    if len(data) < HEADER.size:
        raise WireError("shape", f"{len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, fid, round_id, step, sender, receiver, n = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("magic", f"magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise WireError("version", f"wire version {version}, this build speaks {VERSION}")
    if kind not in KIND_NAMES:
        raise WireError("kind", f"unknown kind {kind}")
    if fid != fleet_id(fleet):
        raise WireError("fleet", f"fleet id {fid:#x} is not fleet {fleet!r}")
    return Header(kind, fid, round_id, step, sender, receiver, n)
