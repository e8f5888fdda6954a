"""The agents' ADMM messages (planner/protocol/messages.py) as bytes: a frame
(planner/protocol/wire_frame.py: header, version) and a body of arrays, with N the horizon:

    HELLO       position (3) velocity (3) p_bar (N+1, 3) intent (N+1, 3)
    TRAJECTORY  positions (N, 3), then count u16, mask length B u16 (bytes), the count
                iterations u32, then count masks of B bytes each (little endian; bit j set
                when drone j's residual at that iteration was below the tolerance)
    COPIES      one sender's copies of one exchange, to several receivers: count u16, the
                receivers (count) u16 (ascending, unique), then per receiver w (N, 3) lam (N, 3)
    FINAL       positions (N+1, 3) velocities (N+1, 3) accelerations (N, 3)

Positions in [m], velocities [m/s], accelerations [m/s^2], in the fleet frame. `decode` raises
`planner.exceptions.WireError` for anything else (planner/protocol/wire_frame.py says what).
"""

from __future__ import annotations

import numpy as np

from planner.exceptions import WireError
from planner.protocol.messages import Copies, Final, Hello, Message, Trajectory
from planner.protocol.wire_frame import (
    COPIES,
    FINAL,
    HEADER,
    HELLO,
    KIND_NAMES,
    NOBODY,
    TRAJECTORY,
    Reader,
    Writer,
    decode_header,
    header,
)

MAX_MASK_BYTES = 8192
"""A convergence mask's length bound: one bit per drone id (u16)."""


def encode(msg: Message, fleet: str) -> bytes:
    """The bytes of an ADMM message of fleet `fleet`."""
    if isinstance(msg, Hello):
        n = msg.p_bar.shape[0] - 1
        w = Writer()
        w.array(msg.position, (3,))
        w.array(msg.velocity, (3,))
        w.array(msg.p_bar, (n + 1, 3))
        w.array(msg.intent, (n + 1, 3))
        head = header(HELLO, fleet, msg.round_id, 0, msg.sender, NOBODY, n)
    elif isinstance(msg, Trajectory):
        n = msg.positions.shape[0]
        w = Writer()
        w.array(msg.positions, (n, 3))
        masks = [mask for _, mask in msg.converged]
        if any(mask < 0 for mask in masks):
            raise WireError("malformed", "a convergence mask is negative")
        size = (max(masks, default=0).bit_length() + 7) // 8
        if size > MAX_MASK_BYTES:
            raise WireError("malformed", f"a convergence mask of {size} bytes, at most "
                                         f"{MAX_MASK_BYTES} (one bit per drone id)")
        w.pack("HH", len(masks), size)
        w.array([s for s, _ in msg.converged], (len(masks),), "<u4")
        w.parts.extend(mask.to_bytes(size, "little") for mask in masks)
        head = header(TRAJECTORY, fleet, msg.round_id, msg.iteration, msg.sender, NOBODY, n)
    elif isinstance(msg, Copies):
        count, n = len(msg.receivers), msg.w.shape[1]
        if count == 0 or any(a >= b for a, b in zip(msg.receivers, msg.receivers[1:])):
            raise WireError("malformed", f"copies to {msg.receivers}: not ascending and unique")
        w = Writer()
        w.pack("H", count)
        w.array(msg.receivers, (count,), "<u2")
        w.array(np.stack([msg.w, msg.lam], axis=1), (count, 2, n, 3))
        head = header(COPIES, fleet, msg.round_id, msg.iteration, msg.sender, NOBODY, n)
    else:
        n = msg.accelerations.shape[0]
        w = Writer()
        w.array(msg.positions, (n + 1, 3))
        w.array(msg.velocities, (n + 1, 3))
        w.array(msg.accelerations, (n, 3))
        head = header(FINAL, fleet, msg.round_id, 0, msg.sender, NOBODY, n)
    return head + w.bytes()


def decode(data: bytes, fleet: str, horizon: int | None = None) -> Message:
    """The ADMM message in `data`; its horizon must be `horizon` when given."""
    h = decode_header(data, fleet)
    n = h.horizon
    if horizon is not None and n != horizon:
        raise WireError("shape", f"horizon {n}, this fleet plans over {horizon}")
    if n < 1:
        raise WireError("shape", f"horizon {n}")
    r = Reader(data, HEADER.size)
    msg: Message
    if h.kind == HELLO:
        msg = Hello(h.sender, h.round_id, *r.arrays((3,), (3,), (n + 1, 3), (n + 1, 3)))
    elif h.kind == TRAJECTORY:
        (positions,) = r.arrays((n, 3))
        count, size = r.unpack("HH")
        if size > MAX_MASK_BYTES:
            raise WireError("shape", f"convergence masks of {size} bytes, at most "
                                     f"{MAX_MASK_BYTES}")
        iterations = r.unpack(f"{count}I")
        masks = r.raw(count * size)
        converged = tuple(
            (s, int.from_bytes(masks[k * size:(k + 1) * size], "little"))
            for k, s in enumerate(iterations)
        )
        msg = Trajectory(h.sender, h.round_id, h.step, positions, converged)
    elif h.kind == COPIES:
        (count,) = r.unpack("H")
        receivers = r.unpack(f"{count}H")
        if count == 0 or any(a >= b for a, b in zip(receivers, receivers[1:])):
            raise WireError("malformed", f"copies to {receivers}: not ascending and unique")
        (table,) = r.arrays((count, 2, n, 3))
        msg = Copies(h.sender, h.round_id, h.step, receivers, table[:, 0], table[:, 1])
    elif h.kind == FINAL:
        msg = Final(h.sender, h.round_id, *r.arrays((n + 1, 3), (n + 1, 3), (n, 3)))
    else:
        raise WireError("kind", f"a {KIND_NAMES[h.kind]} where an ADMM message was expected")
    r.done()
    if h.receiver != NOBODY:
        raise WireError("malformed", f"a broadcast addressed to {h.receiver}")
    return msg
