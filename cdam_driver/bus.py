"""The python-can edge: opening a bus and converting frames to and from the codec's `Frame`.
Nothing else in the package imports python-can."""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, ClassVar

import can

from cdam_driver.c610 import Frame

INTERFACES = ("socketcan", "virtual", "inprocess")


class InProcessBus(can.BusABC):
    """python-can's virtual bus without its cost: every bus on the same channel in this process
    receives what the others send (not its own frames), in order, and nothing crosses processes.
    The virtual bus deep-copies each frame for each receiver and passes it through a
    `queue.Queue` (~25 µs a frame here); this one builds one `can.Message` per receiver and
    appends it to a deque. Each receive queue keeps the newest `RX_QUEUE` frames, as a CAN
    controller's FIFO would: a reader that stops reading loses the oldest, memory stays bounded."""

    RX_QUEUE = 4096
    _channels: ClassVar[dict[str, list[InProcessBus]]] = {}
    _channels_lock = threading.Lock()

    def __init__(self, channel: str, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"in-process channel '{channel}'"
        self._channel = str(channel)
        self._rx: deque[can.Message] = deque(maxlen=self.RX_QUEUE)
        self._ready = threading.Condition()
        self._open = True
        with self._channels_lock:
            self._channels.setdefault(self._channel, []).append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver `msg` to every other bus open on this channel."""
        if not self._open:
            raise can.CanOperationError("send on a bus that was shut down")
        now = time.time()
        for peer in tuple(self._channels.get(self._channel, ())):  # a peer may shut down meanwhile
            if peer is not self:
                peer._put(
                    can.Message(
                        timestamp=now,
                        arbitration_id=msg.arbitration_id,
                        is_extended_id=msg.is_extended_id,
                        is_remote_frame=msg.is_remote_frame,
                        is_error_frame=msg.is_error_frame,
                        dlc=msg.dlc,
                        data=msg.data,
                        channel=self._channel,
                        is_rx=True,
                        check=False,
                    )
                )

    def _put(self, msg: can.Message) -> None:
        with self._ready:
            self._rx.append(msg)
            self._ready.notify()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("receive on a bus that was shut down")
        try:
            return self._rx.popleft(), False
        except IndexError:
            if timeout == 0.0:
                return None, False
        with self._ready:
            if not self._rx:
                self._ready.wait(timeout)
            return (self._rx.popleft() if self._rx else None), False

    def shutdown(self) -> None:
        """Close this end: it leaves the channel and its readers are woken."""
        if self._open:
            self._open = False
            with self._channels_lock:
                peers = self._channels.get(self._channel, [])
                if self in peers:
                    peers.remove(self)
        super().shutdown()


def open_bus(interface: str, channel: str) -> Any:
    """A python-can bus; the only place that knows python-can's names. `inprocess`: the
    `InProcessBus` above (one process, e.g. `sim_rig`); `virtual`: python-can's own."""
    if interface not in INTERFACES:
        raise ValueError(f"interface: '{interface}' is not one of {', '.join(INTERFACES)}")
    try:
        if interface == "socketcan":
            return can.Bus(interface="socketcan", channel=channel, bitrate=1_000_000)
        if interface == "inprocess":
            return InProcessBus(channel)
        return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    except (OSError, can.CanError) as exc:
        raise ValueError(f"cannot open {interface} bus '{channel}': {exc}") from None


def to_frame(msg: Any) -> Frame:
    """A python-can Message as the codec's Frame."""
    return Frame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame)


def to_message(frame: Frame) -> Any:
    """A codec Frame as a python-can Message (standard id)."""
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
