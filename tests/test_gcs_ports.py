"""Loopback ports for `swarm-gcs sim`: free, and never where the kernel picks its own."""

from __future__ import annotations

import socket
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.ports import HOST, ephemeral_range, free_udp_ports


@settings(max_examples=40, deadline=None)
@given(count=st.integers(1, 300), lo=st.integers(21000, 50000), width=st.integers(100, 14000))
def test_ranges_stay_outside_the_kernel_s_ephemeral_ports(count: int, lo: int,
                                                          width: int) -> None:
    hi = min(lo + width, 65000)
    base = free_udp_ports(count, ephemeral=(lo, hi))
    assert base >= 20000 and base + count - 1 <= 65535
    assert base + count - 1 < lo or base > hi


def test_the_range_is_free_and_clear_of_this_machine_s_ephemeral_ports() -> None:
    lo, hi = ephemeral_range()
    base = free_udp_ports(51)
    assert base + 50 < lo or base > hi
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(51)]
    try:
        for k, s in enumerate(sockets):
            s.bind((HOST, base + k))  # still free
    finally:
        for s in sockets:
            s.close()


def test_a_host_whose_ephemeral_range_is_everything_still_gets_ports() -> None:
    base = free_udp_ports(10, ephemeral=(1024, 65535))
    assert 1024 <= base and base + 9 <= 65535


def test_the_edges_of_the_spans_are_usable() -> None:
    # exactly `count` ports below the range, and none above: the only base is 20000
    assert free_udp_ports(5, ephemeral=(20005, 65535)) == 20000


def test_an_unreadable_range_falls_back_to_linux_s_default(tmp_path: Path) -> None:
    assert ephemeral_range(tmp_path / "missing") == (32768, 60999)
    bad = tmp_path / "range"
    bad.write_text("garbage\n")
    assert ephemeral_range(bad) == (32768, 60999)
