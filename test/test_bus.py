"""The in-process CAN bus (cdam_driver.bus.InProcessBus): what python-can's virtual bus does for
the frames this package sends, without its per-frame copies."""

from __future__ import annotations

import threading
import time

import can
import pytest

from cdam_driver.bus import InProcessBus, open_bus, to_frame, to_message
from cdam_driver.c610 import Frame


def frame(i: int) -> can.Message:
    return to_message(Frame(0x200, bytes([i % 256] * 8)))


@pytest.fixture
def pair():
    a, b = InProcessBus("test_bus_pair"), InProcessBus("test_bus_pair")
    yield a, b
    a.shutdown()
    b.shutdown()


def test_peers_receive_in_order_and_the_sender_does_not(pair) -> None:
    a, b = pair
    for i in range(5):
        a.send(frame(i))
    got = [b.recv(0.0) for _ in range(6)]
    assert [bytes(m.data)[0] for m in got[:5]] == [0, 1, 2, 3, 4] and got[5] is None
    assert all(m.is_rx and m.channel == "test_bus_pair" and m.dlc == 8 for m in got[:5])
    assert a.recv(0.0) is None  # no echo of its own frames
    assert to_frame(got[0]) == Frame(0x200, bytes(8))


def test_channels_are_apart_and_a_closed_bus_leaves_its_channel(pair) -> None:
    a, b = pair
    other = InProcessBus("test_bus_other")
    a.send(frame(1))
    assert other.recv(0.0) is None
    b.shutdown()
    a.send(frame(2))  # no peer left: goes nowhere, raises nothing
    with pytest.raises(can.CanOperationError):
        b.recv(0.0)
    other.shutdown()


def test_a_receiver_that_stops_reading_keeps_the_newest_frames(pair) -> None:
    a, b = pair
    for i in range(InProcessBus.RX_QUEUE + 10):
        a.send(frame(i))
    first = b.recv(0.0)
    assert first is not None and bytes(first.data)[0] == 10 % 256  # the 10 oldest were dropped


def test_recv_with_a_timeout_waits_for_a_frame(pair) -> None:
    a, b = pair
    threading.Timer(0.05, lambda: a.send(frame(7))).start()
    m = b.recv(2.0)
    assert m is not None and bytes(m.data)[0] == 7
    t0 = time.monotonic()
    assert b.recv(0.05) is None and time.monotonic() - t0 >= 0.04


def test_open_bus_names_the_interfaces() -> None:
    bus = open_bus("inprocess", "test_bus_open")
    assert isinstance(bus, InProcessBus)
    bus.shutdown()
    with pytest.raises(ValueError, match="is not one of socketcan, virtual, inprocess"):
        open_bus("vcan", "x")
