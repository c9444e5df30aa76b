"""`bag_recorder_node`: records topics to a rosbag2 (MCAP, or sqlite3) with the rosbags library.

Subscriptions take the serialized bytes (no deserialisation) and only put them on a bounded
queue; a writer thread does all file work, so recording never delays the control loop. A full
queue drops the message and counts it (`/diagnostics`). Each run gets a new directory
`<output_dir>/<prefix>_<date>_<time>[_n]`; nothing is overwritten. SIGINT/SIGTERM drain the
queue and close the bag (metadata.yaml written): every message received before the signal is in
it. Topics are the package's, or `name:package/msg/Type` for any other.
"""

from __future__ import annotations

import queue
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from cdam_common.node import (
    ERROR,
    OK,
    WARN,
    check_overrides,
    declare_dataclass,
    diagnostic,
    message_class,
    read_dataclass,
    run,
)
from cdam_common.schema import check, param
from cdam_control.bag import open_run, parse_topic

DEFAULT_TOPICS = (
    "joint_states",
    "reference_sample",
    "torque_command",
    "motor_states",
    "controller_state",
    "reference_trajectory",
)
# Best effort accepts every publisher (reliable or not); deep, so that a burst is not lost
# before the callback runs.
RECORD_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1000)
_STOP = object()


@dataclass(frozen=True)
class RecorderParameters:
    """bag_recorder_node's parameters (cdam_common.schema), all read at start."""

    topics: tuple[str, ...] = param(
        DEFAULT_TOPICS, "topics to record: a package topic, or name:package/msg/Type", any_length=True
    )
    storage: str = param("mcap", "the bag's storage format", choices=("mcap", "sqlite3"))
    output_dir: str = param("bags", "directory for the run directories")
    prefix: str = param("run", "run directory name prefix")
    # at least 1: 0 would make queue.Queue unbounded
    queue_size: int = param(200_000, "messages buffered for the writer thread", lo=1, hi=2**31 - 1)

    def __post_init__(self) -> None:
        check(self)


class BagRecorderNode(Node):
    """Records the listed topics, serialised as received, into a rosbag2 directory (`storage`: mcap
    or sqlite3); the bag is closed, and readable, on shutdown."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bag_recorder", **kwargs)
        declare_dataclass(self, "", RecorderParameters())
        check_overrides(self)
        cfg = read_dataclass(self, "", RecorderParameters)
        topics = [parse_topic(t) for t in cfg.topics]
        types = {name: message_class(name, msgtype) for name, msgtype in topics}
        size = cfg.queue_size
        self.path, self.writer = open_run(
            Path(cfg.output_dir), cfg.prefix, {"/" + n: t for n, t in topics}, cfg.storage
        )
        self.queue: queue.Queue[Any] = queue.Queue(maxsize=size)
        self.received = 0
        self.per_topic: dict[str, int] = {"/" + n: 0 for n, _ in topics}
        self.dropped = 0
        self.write_errors = 0
        self.failure = ""  # the first write error: recording stopped there
        self.exit_code: int | None = None  # set when the node must stop (cdam_common.node.run polls it)
        self._closed = False
        for name, _ in topics:
            self.create_subscription(types[name], name, self._enqueue("/" + name), RECORD_QOS, raw=True)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._on_diagnostics)
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._thread.start()
        self.get_logger().info(f"recording {[n for n, _ in topics]} to {self.path} ({cfg.storage})")

    def _enqueue(self, topic: str) -> Any:
        def callback(raw: bytes) -> None:
            if self.failure:
                return
            self.received += 1
            self.per_topic[topic] += 1
            try:
                self.queue.put_nowait((topic, self.get_clock().now().nanoseconds, raw))
            except queue.Full:
                self.dropped += 1

        return callback

    def _write_loop(self) -> None:
        while True:
            item = self.queue.get()
            if item is _STOP:
                return
            if self.failure:
                continue  # recording has stopped: only drain the queue
            topic, t, raw = item
            try:
                self.writer.write_raw(topic, t, raw)
            except Exception as exc:  # a full disk, a removed directory: stop, close what we have
                self.write_errors += 1
                self.failure = f"{type(exc).__name__}: {exc}"
                self.get_logger().error(
                    f"bag write failed, recording stopped: {self.failure}; closing {self.path} with "
                    f"{self.writer.count} messages"
                )
                self.exit_code = 1

    def close(self) -> None:
        """Write everything received so far and close the bag (metadata.yaml)."""
        if self._closed:
            return
        self._closed = True
        self.queue.put(_STOP)
        self._thread.join()
        try:
            self.writer.close()
        except Exception as exc:  # the disk may be full for the summary too
            self.exit_code = 1
            self.get_logger().error(
                f"closing {self.path} failed: {exc}; no metadata.yaml was written, but every complete "
                "chunk is kept: cdam-analyze and cdam-identify read the bag by scanning its MCAP"
            )
            raise
        self.get_logger().info(f"closed {self.path}: {self.writer.count} messages, {self.dropped} dropped")

    def on_shutdown(self) -> None:
        """Close the bag."""
        self.close()

    def _on_diagnostics(self) -> None:
        level = ERROR if self.write_errors else (WARN if self.dropped else OK)
        values = [
            ("path", str(self.path)),
            ("received", str(self.received)),
            ("written", str(self.writer.count)),
            ("dropped", str(self.dropped)),
            ("queued", str(self.queue.qsize())),
            ("write_errors", str(self.write_errors)),
        ]
        self.pub_diag.publish(diagnostic(self, "bag_recorder", level, "recording", values))


def main(args: list[str] | None = None) -> int:
    """The `bag_recorder_node` entry point."""
    return run(lambda: BagRecorderNode(), args)


if __name__ == "__main__":
    sys.exit(main())
