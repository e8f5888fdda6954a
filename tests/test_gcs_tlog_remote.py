"""The .tlog writer (read back by pymavlink) and the zenoh goal messages."""

from __future__ import annotations

import asyncio
import json
import os
import socket
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from gcs.results.tlog import PacketParser, TlogRecorder, TlogWriter, timestamp_us  # noqa: E402
from gcs.station.operator.goals import GoalListener, goal_key, parse_goal  # noqa: E402


def packet(sysid: int, t_ms: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msg = mavlink2.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
    return bytes(msg.pack(mav))


def corrupt_crc(data: bytes) -> bytes:
    """The same packet with its CRC's last byte flipped."""
    return data[:-1] + bytes([data[-1] ^ 0xFF])


def test_parser_keeps_valid_packets_and_rejects_garbage_bad_crc_and_tails() -> None:
    a, b = packet(1, 10), packet(2, 20)
    parser = PacketParser()
    messages = parser.parse(b"\x00\x01" + a + corrupt_crc(b) + b + a[:7])
    assert [(m.get_srcSystem(), m.time_boot_ms) for m in messages] == [(1, 10), (2, 20)]
    assert [bytes(m.get_msgbuf()) for m in messages] == [a, b]
    assert parser.rejected >= 3  # the garbage, the bad CRC and the truncated tail
    # a truncated tail never swallows the next datagram's first packet
    assert [m.time_boot_ms for m in parser.parse(b)] == [20]


def test_tlog_is_read_back_by_pymavlink(tmp_path: Path) -> None:
    path = tmp_path / "vehicle0.tlog"
    writer = TlogWriter(path)
    parser = PacketParser()
    for k in range(5):
        (message,) = parser.parse(packet(1, 100 * k))
        writer.write(message, t_us=1_700_000_000_000_000 + k * 20_000)
    writer.close()
    assert writer.packets == 5
    log = mavutil.mavlink_connection(str(path))
    messages = []
    while (msg := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        messages.append(msg)
    assert [m.time_boot_ms for m in messages] == [0, 100, 200, 300, 400]
    assert messages[0].z == pytest.approx(-3.0)
    assert messages[1]._timestamp == pytest.approx(1_700_000_000.02)


def test_tlog_timestamps_leave_pymavlinks_link_bits_clear() -> None:
    assert timestamp_us(1_700_000_000.000003) % 4 == 0
    assert timestamp_us(1_700_000_000.5) == 1_700_000_000_500_000


async def test_recorder_splits_by_system_id_and_drops_bad_packets(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    recorder = TlogRecorder({1: tmp_path / "v0.tlog", 2: tmp_path / "v1.tlog"}, port)
    await recorder.start()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for k in range(3):
            tx.sendto(packet(1, k), ("127.0.0.1", port))
            tx.sendto(packet(2, k) + packet(9, k), ("127.0.0.1", port))
            tx.sendto(b"garbage", ("127.0.0.1", port))
            tx.sendto(corrupt_crc(packet(1, 100 + k)), ("127.0.0.1", port))
        for _ in range(100):  # bounded wait for the datagrams
            if recorder.packets() == 6 and recorder.rejected >= 6:
                break
            await asyncio.sleep(0.01)
    await recorder.stop()
    assert recorder.packets(1) == 3 and recorder.packets(2) == 3
    assert recorder.foreign == 3
    assert recorder.rejected >= 6  # three garbage datagrams, three bad CRCs
    assert (tmp_path / "v1.tlog").stat().st_size == 3 * (8 + len(packet(2, 0)))
    log = mavutil.mavlink_connection(str(tmp_path / "v0.tlog"))
    times = []
    while (msg := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        times.append(msg.time_boot_ms)
    assert times == [0, 1, 2]  # none of the corrupted packets reached the file


def test_parse_goal() -> None:
    assert parse_goal("swarm-gcs/lab/goal/2", b"[1, 2.5, 3]", 3) == (2, (1.0, 2.5, 3.0))
    with pytest.raises(ValueError, match="drone 3 is not in this fleet of 3"):
        parse_goal("swarm-gcs/lab/goal/3", b"[1, 2, 3]", 3)
    with pytest.raises(ValueError, match="expected .../goal/<drone index>"):
        parse_goal("swarm-gcs/lab/goal/x", b"[1, 2, 3]", 3)
    with pytest.raises(ValueError, match="payload is not JSON"):
        parse_goal("swarm-gcs/lab/goal/0", b"[1, 2", 3)
    with pytest.raises(ValueError, match=r"expected a JSON list \[x, y, z\]"):
        parse_goal("swarm-gcs/lab/goal/0", b'[1, 2, "z"]', 3)
    assert goal_key("lab") == "swarm-gcs/lab/goal/*"


async def test_goal_listener_over_zenoh_loopback() -> None:
    import zenoh

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    got: list[tuple[int, tuple[float, float, float]]] = []
    listener = GoalListener(
        "lab",
        4,
        lambda i, g: got.append((i, g)),
        {"listen/endpoints": json.dumps([f"tcp/127.0.0.1:{port}"])},
    )
    listener.start()
    cfg = zenoh.Config()
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    session = zenoh.open(cfg)
    try:
        for _ in range(50):  # bounded: until the subscription is matched
            session.put("swarm-gcs/lab/goal/1", json.dumps([0.5, 1.0, 2.0]))
            session.put("swarm-gcs/lab/goal/7", json.dumps([0.5, 1.0, 2.0]))
            await asyncio.sleep(0.1)
            if got:
                break
    finally:
        session.close()
        listener.stop()
    assert got[0] == (1, (0.5, 1.0, 2.0))
    assert listener.rejected >= 1
