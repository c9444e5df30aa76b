"""The python-can edge: opening a bus and converting frames to and from the codec's `Frame`.
Nothing else in the package imports python-can."""

from __future__ import annotations

from typing import Any

from cdam_driver.c610 import Frame


def open_bus(interface: str, channel: str) -> Any:
    """A python-can bus; the only place that knows python-can's names."""
    import can

    if interface not in ("socketcan", "virtual"):
        raise ValueError(f"interface: '{interface}' is not one of socketcan, virtual")
    try:
        if interface == "socketcan":
            return can.Bus(interface="socketcan", channel=channel, bitrate=1_000_000)
        return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    except (OSError, can.CanError) as exc:
        raise ValueError(f"cannot open {interface} bus '{channel}': {exc}") from None


def to_frame(msg: Any) -> Frame:
    return Frame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame)


def to_message(frame: Frame) -> Any:
    import can

    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
