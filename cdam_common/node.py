"""What the package's ROS 2 nodes share: QoS, stamps, parameters from frozen dataclasses,
diagnostics, and a `main` that ends cleanly on SIGINT/SIGTERM.

The only rclpy code outside the nodes themselves; the math modules never import it.
"""

from __future__ import annotations

import array
import ctypes
import functools
import gc
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions

from cdam_common import schema
from cdam_common.errors import ConfigError, enable_faulthandler
from cdam_common.shared_parameters import REALTIME, ManagedParameters, StatsParameters
from cdam_common.timing import LoopStats, PeriodicLoop, Realtime

# 1 kHz topics: best effort, depth 10 (depth 1 silently drops samples when the executor is
# late, which breaks the uniform sampling the LESO and fractional operators assume).
SENSOR_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=10)
# Trajectories: reliable; a best-effort subscriber would also accept a best-effort publisher,
# but a trajectory must not be lost.
TRAJECTORY_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.VOLATILE,
)
TRAJECTORY_PUB_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
T = TypeVar("T")


def stamp_ns(stamp: Any) -> int:
    """A message stamp (builtin_interfaces/Time) in integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp(stamp: Any, ns: int) -> None:
    """Write integer nanoseconds `ns` into a message stamp, in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


class NodeClock:
    """`node`'s clock as nanoseconds, cheaply: the system clock read directly (what rcl's ROS
    time is while no simulated time overrides it) instead of an rclpy `Time` object a call, and
    the node's clock whenever simulated time is active (kept current by a jump callback)."""

    def __init__(self, node: Node) -> None:
        from rclpy.clock import ClockType, JumpThreshold

        self._clock = node.get_clock()
        self._ros = self._clock.clock_type == ClockType.ROS_TIME
        self._direct = self._clock.clock_type != ClockType.STEADY_TIME and not (
            self._ros and self._clock.ros_time_is_active
        )
        if self._ros:
            self._handle = self._clock.create_jump_callback(
                JumpThreshold(min_forward=None, min_backward=None, on_clock_change=True),
                post_callback=self._changed,
            )

    def _changed(self, jump: Any) -> None:
        self._direct = not self._clock.ros_time_is_active

    def __call__(self) -> int:
        return time.time_ns() if self._direct else self._clock.now().nanoseconds


def describe(
    text: str, read_only: bool = False, lo: float | None = None, hi: float | None = None
) -> ParameterDescriptor:
    """A parameter descriptor: `text`, read-only or not, and a float range [lo, hi] when both are
    given."""
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def message_class(topic: str, msgtype: str) -> type:
    """The Python class of a topic's 'package/msg/Type', or a ValueError naming the topic."""
    import importlib

    try:
        pkg, kind, name = msgtype.split("/")
        if kind != "msg":
            raise ValueError(msgtype)
        cls: type = getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (AttributeError, ModuleNotFoundError, ValueError):
        raise ValueError(f"topics: message type '{msgtype}' of '{topic}' is not available") from None
    return cls


def ros_value(v: Any) -> Any:
    """A dataclass field value as a ROS parameter value (tuples become lists)."""
    return list(v) if isinstance(v, tuple) else v


def _field_name(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


INT32 = 2**31 - 1


def declare_dataclass(node: Node, prefix: str, obj: Any) -> None:
    """Declare `prefix.field` (`field` for an empty prefix) for every field of a parameter
    dataclass (a controller's gains, the rig effects, a node's own schema: cdam_common.schema),
    with its value, the description, the range or choices and whether it may change at run time
    written once, in the field's metadata ("doc", "range", "choices", "live": default true); the
    dataclass's own check enforces the same rules."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = _field_name(prefix, f.name)
        desc = ParameterDescriptor(description=schema.description(f), read_only=not f.metadata.get("live", True))
        lo, hi = f.metadata.get("range", (-math.inf, math.inf))
        if isinstance(v, int) and not isinstance(v, bool) and "range" in f.metadata:
            desc.integer_range = [
                IntegerRange(from_value=int(max(lo, -INT32 - 1)), to_value=int(min(hi, INT32)), step=1)
            ]
        elif isinstance(v, float) and math.isfinite(lo) and math.isfinite(hi):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        if v == () and f.metadata.get("element") is not None:  # an empty list has no type of its own
            node.declare_parameter(name, _ARRAY_TYPES[f.metadata["element"]], desc)
        else:
            node.declare_parameter(name, ros_value(v), desc)


_ARRAY_TYPES = {
    int: Parameter.Type.INTEGER_ARRAY,
    float: Parameter.Type.DOUBLE_ARRAY,
    str: Parameter.Type.STRING_ARRAY,
}


def is_sequence(v: Any) -> bool:
    """A ROS array parameter value: list, tuple, numpy or array.array (from the service)."""
    return isinstance(v, (list, tuple, np.ndarray, array.array))


def _as_field(default: Any, v: Any, element: type | None = None) -> Any:
    """A parameter value as its field holds it: an array as a tuple of the default's element type
    (`element`, else floats, where the default gives none), a number as the default's type."""
    if is_sequence(v):
        kind = type(default[0]) if isinstance(default, tuple) and default else (element or float)
        return tuple(kind(x) for x in v)
    if isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    return v


def dataclass_values(node: Node, prefix: str, cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """Current values of `prefix.*`, with pending `overrides` (name → value) on top."""
    out: dict[str, Any] = {}
    for f in fields(cls):
        name = _field_name(prefix, f.name)
        try:
            v = overrides[name] if name in overrides else node.get_parameter(name).value
        except ParameterUninitializedException:  # declared by type (an empty list), not given
            v = f.default
        out[f.name] = _as_field(f.default, v, f.metadata.get("element"))
    return out


def read_dataclass(node: Node, prefix: str, cls: type[T]) -> T:
    """The declared `prefix.*` parameters as an instance of `cls`, checked by its `__post_init__`
    (a ValueError naming the parameter ends the node's start with that one line)."""
    return cls(**dataclass_values(node, prefix, cls, {}))


def live_parameters(node: Node, names: Sequence[str]) -> dict[str, Any]:
    """The values of `names`, kept current after every accepted change: the hot paths read a
    dict instead of calling get_parameter (µs each) several times per period."""
    values = {n: node.get_parameter(n).value for n in names}

    def update(params: list[Any]) -> None:
        for p in params:
            if p.name in values:
                values[p.name] = p.value

    node.add_post_set_parameters_callback(update)
    return values


LOOP_KINDS = ("thread", "timer", "none")


def check_loop_kind(kind: str) -> None:
    """Refuse (ValueError) a `loop` parameter that is not one of LOOP_KINDS."""
    if kind not in LOOP_KINDS:
        raise ValueError(f"loop: '{kind}' is not one of {', '.join(LOOP_KINDS)}")


def declare_autostart(node: Node) -> bool:
    """A managed node's `autostart` (`ManagedParameters`): configure and activate at start."""
    declare_dataclass(node, "", ManagedParameters())
    return read_dataclass(node, "", ManagedParameters).autostart


def answer_every_transition(node: Any) -> None:
    """Make a managed node's `change_state` service answer any request. rclpy's handler runs a
    transition given by id without asking whether the current state has it, and an id it lacks
    raises RCLError out of the executor (the node dies); a label it lacks is refused. Here an id
    is held to the same rule: one the current state has not is answered `success=false`, and so
    is anything else the state machine refuses."""
    from rclpy._rclpy_pybind11 import RCLError

    # rclpy keeps both as private attributes and offers no public handle on either.
    service = node._service_change_state
    machine = node._state_machine
    handler = service.callback

    def on_change_state(request: Any, response: Any) -> Any:
        t = request.transition
        state = machine.current_state[1]
        if not t.label and t.id not in {d[0] for d in machine.available_transitions}:
            node.get_logger().warning(f"change_state refused: transition id {t.id} does not leave state '{state}'")
            response.success = False
            return response
        try:
            return handler(request, response)
        except (RCLError, RuntimeError) as exc:
            node.get_logger().error(f"change_state refused: transition {t.id or t.label!r} in state '{state}': {exc}")
            response.success = False
            return response

    service.callback = on_change_state


class SinglePublisher:
    """A raw subscription to a topic that must have one publisher (one commander, one encoder),
    which counts the publishers matched to it from its `matched` events. `problem` says why not,
    naming them from the graph. A message carries no publisher id in rclpy, so with two
    publishers neither can be told apart: the owner treats every message as refused until one
    remains (docs/safety.md)."""

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[bytes], None], qos: Any) -> None:
        from rclpy.event_handler import SubscriptionEventCallbacks

        self.node = node
        self.topic = topic
        self.count = 0
        self.problem = ""
        events = SubscriptionEventCallbacks(matched=self._on_matched)
        self.subscription = node.create_subscription(msg_type, topic, callback, qos, raw=True, event_callbacks=events)

    def _on_matched(self, info: Any) -> None:
        self.count = int(info.current_count)
        if self.count <= 1:
            if self.problem:
                self.node.get_logger().info(f"{self.topic}: one publisher again")
            self.problem = ""
            return
        try:
            infos = self.node.get_publishers_info_by_topic(self.node.resolve_topic_name(self.topic))
            who = ", ".join(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))
        except Exception:  # the graph is for the message only
            who = "?"
        self.problem = f"{self.count} publishers on {self.topic} ({who}): every message refused until one remains"
        self.node.get_logger().error(self.problem)


# --- DDS writes that do not hold the GIL -----------------------------------------------------
# rclpy's `publish` holds the GIL for the whole DDS write, and FastDDS can block a write for
# ~335 ms while it sets up the transport to a reader that has just joined (the writer waits on the
# participant's send-resource mutex): every Python thread of the process then waits with it, a
# CAN loop's included (docs/realtime.md). rcl's serialized publish, called through ctypes, drops
# the GIL for the write; a queued `Writer` also takes the write off the loop's thread.


class _SerializedMessage(ctypes.Structure):
    """rcutils_uint8_array_t (rcl_serialized_message_t); rcl's publish reads only the buffer and
    its length."""

    _fields_ = [
        ("buffer", ctypes.c_char_p),
        ("buffer_length", ctypes.c_size_t),
        ("buffer_capacity", ctypes.c_size_t),
        ("allocator", ctypes.c_void_p * 5),  # rcutils_allocator_t: four functions and a state
    ]


class _ErrorString(ctypes.Structure):
    _fields_ = [("str", ctypes.c_char * 1024)]  # rcutils_error_string_t


def _loaded_library(name: str) -> str:
    """The path of shared library `name` as this process loaded it (rclpy's, so the same rcl)."""
    with open("/proc/self/maps") as maps:
        for line in maps:
            path = line.rsplit(None, 1)[-1]
            if path.endswith("/" + name):
                return path
    raise OSError(f"{name} is not loaded (is rclpy imported?)")


@functools.cache
def _rcl() -> tuple[Any, Any, Any]:
    """rcl's serialized publish, rcutils' error string and its reset, as ctypes functions (which
    release the GIL while they run), loaded once."""
    rcl = ctypes.CDLL(_loaded_library("librcl.so"))
    rcutils = ctypes.CDLL(_loaded_library("librcutils.so"))
    publish = rcl.rcl_publish_serialized_message
    publish.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage), ctypes.c_void_p]
    publish.restype = ctypes.c_int
    error, reset = rcutils.rcutils_get_error_string, rcutils.rcutils_reset_error
    error.argtypes, error.restype = [], _ErrorString
    reset.argtypes, reset.restype = [], None
    return publish, error, reset


def rcl_write(publisher: Any, raw: bytes, message: _SerializedMessage | None = None) -> str:
    """Publish serialized message `raw` on rclpy `publisher` with the GIL released during the DDS
    write; '' or rcl's error. `message` is a struct to reuse (one per calling thread)."""
    publish, error, reset = _rcl()
    m = message if message is not None else _SerializedMessage()
    m.buffer = raw
    m.buffer_length = m.buffer_capacity = len(raw)
    try:
        with publisher.handle:  # the publisher is not destroyed while rcl writes
            ret = publish(publisher.handle.pointer, ctypes.byref(m), None)
    except rclpy_implementation.InvalidHandle:
        return "the publisher is destroyed"
    if ret == 0:
        return ""
    text = error().str.decode(errors="replace")
    reset()
    return f"rcl_publish_serialized_message returned {ret}: {text}"


# A backlog's pace: at most one write per 0.1 ms (10 kHz) while more than WRITER_BURST are queued
# (a 1 kHz loop puts 2-3 a period: joint and motor states, now and then diagnostics).
WRITER_PACE = 1e-4  # s
WRITER_BURST = 16


class WriterPublisher:
    """A publisher whose messages go out through its node's `Writer`, with rclpy's
    `get_subscription_count`. `publish` takes the serialized message (a `wire.Template`'s, on the
    1 kHz path) or a message, which rclpy serializes: exactly for messages without arrays of
    doubles (diagnostics, the clock), not always for others (`wire.joint_state_template`)."""

    def __init__(self, writer: Writer, publisher: Any) -> None:
        self.writer = writer
        self.publisher = publisher

    def publish(self, msg: Any) -> None:
        """Queue (or, unqueued, write) `msg`; never waits on DDS with the GIL held."""
        self.writer.put(self.publisher, msg if isinstance(msg, bytes) else serialize_message(msg))

    def get_subscription_count(self) -> int:
        """How many subscriptions are matched (rclpy's count)."""
        return int(self.publisher.get_subscription_count())


class Writer:
    """A node's DDS writes, none with the GIL held. Queued (for a node whose loop must keep its
    period: the driver, and whatever shares its process), `publish` puts the serialized message on
    a bounded queue and returns, and the writer's thread hands each to rcl in order: a write that
    blocks holds up that thread alone, and what it held up goes out after it (the oldest dropped,
    and counted, past `depth`). Unqueued, the caller writes, with the GIL released.

    A backlog (what a blocked write held up) goes out paced, `pace` s after each write while more
    than `burst` are queued: sent at once, the third of a second a FastDDS stall holds overflowed a
    reader's transport queue, and a recorder lost 56-246 ms of `motor_states` (2-109 ms paced;
    docs/realtime.md). Paced so, a backlog still drains faster than a 1 kHz loop fills it.

    `write` is the write itself (`rcl_write`; a test gives one that blocks), `sleep` the pause."""

    def __init__(
        self,
        node: Node,
        queued: bool,
        depth: int = 1000,
        write: Callable[[Any, bytes, _SerializedMessage | None], str] = rcl_write,
        pace: float = WRITER_PACE,
        burst: int = WRITER_BURST,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.node = node
        self.queued = queued
        self.write = write
        self.pace = pace
        self.burst = burst
        self.sleep = sleep
        self.dropped = 0  # queued messages dropped, the queue full
        self.errors = 0  # writes rcl refused
        self.longest = 0.0  # s, the longest single write
        self._queue: deque[tuple[Any, bytes]] = deque(maxlen=depth)
        self._message = _SerializedMessage()  # the thread's, reused
        self._wake = threading.Event()
        self._stopping = False
        # started by the first message: a node that fails to start, or never publishes, has none
        self._thread: threading.Thread | None = None
        self._start = threading.Lock()

    def publisher(self, msg_type: type, topic: str, qos: Any) -> WriterPublisher:
        """A publisher of `node` on `topic` whose messages go through this writer."""
        return WriterPublisher(self, self.node.create_publisher(msg_type, topic, qos))

    def put(self, publisher: Any, raw: bytes) -> None:
        """Write `raw` on `publisher`: queued, or here."""
        if not self.queued:
            self._write(publisher, raw, None)  # callers on several threads: a struct each
            return
        if self._thread is None:
            self._start_thread()
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append((publisher, raw))
        self._wake.set()

    def _start_thread(self) -> None:
        with self._start:
            if self._thread is None and not self._stopping:
                self._thread = threading.Thread(target=self._run, name=f"{self.node.get_name()}-writer", daemon=True)
                self._thread.start()

    def values(self) -> list[tuple[str, str]]:
        """The writer's figures, for diagnostics."""
        return [
            ("writes_longest_ms", f"{1e3 * self.longest:.1f}"),
            ("writes_dropped", str(self.dropped)),
            ("writes_refused", str(self.errors)),
        ]

    @property
    def pending(self) -> int:
        """Messages queued and not yet written."""
        return len(self._queue)

    def _write(self, publisher: Any, raw: bytes, message: _SerializedMessage | None) -> None:
        t0 = time.monotonic()
        try:
            problem = self.write(publisher, raw, message)
        except Exception as exc:  # the writer's thread must outlive a write that fails
            problem = f"write failed: {exc!r}"
        self.longest = max(self.longest, time.monotonic() - t0)
        if problem:
            self.errors += 1
            self.node.get_logger().error(f"{publisher.topic}: {problem}", throttle_duration_sec=1.0)

    def _run(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()  # before the drain: a message put during it wakes the next round
            while self._queue:
                publisher, raw = self._queue.popleft()
                self._write(publisher, raw, self._message)
                if len(self._queue) > self.burst and not self._stopping:
                    self.sleep(self.pace)
            if self._stopping:
                return

    def close(self, timeout: float = 1.0) -> None:
        """Write what is queued (for up to `timeout` s), then stop the thread. Before the node's
        publishers are destroyed."""
        with self._start:
            self._stopping = True
            thread, self._thread = self._thread, None
        if thread is not None:
            self._wake.set()
            thread.join(timeout)


def start_managed(node: Any) -> None:
    """Configure and activate a managed node from its constructor. A transition that fails raises
    ConfigError with the reason the node left in `transition_error` (its callback logged it), so
    the executable ends with that one line and exit 2 rather than idling unconfigured."""
    for name in ("configure", "activate"):
        node.transition_error = ""
        if getattr(node, f"trigger_{name}")() != TransitionCallbackReturn.SUCCESS:
            raise ConfigError(node.transition_error or f"{node.get_name()}: {name} failed")


def start_loop(
    node: Node, kind: str, period: float, fn: Callable[[], None], name: str, realtime: Realtime | None = None
) -> PeriodicLoop | None:
    """Run `fn` every `period`: on a thread with absolute deadlines, on an executor timer, or not
    at all (the caller drives it, as the tests do). `realtime` applies to the loop thread; for a
    timer, to the executor's thread, which `run` sets up (a node's `ticks_on_executor`)."""
    check_loop_kind(kind)
    if kind == "thread":
        setup = None if realtime is None else lambda: log_refusals(node, realtime.apply_thread())
        loop = PeriodicLoop(period, fn, name, setup)
        loop.start()
        return loop
    if kind == "timer":
        node.create_timer(period, fn)
    return None


def declare_realtime(node: Node) -> Realtime:
    """ros2_control's real-time parameters (docs/realtime.md) with the nodes' profile as defaults
    (`shared_parameters.REALTIME`), validated once."""
    declare_dataclass(node, "", REALTIME)
    return read_dataclass(node, "", Realtime)


def log_refusals(node: Node, warnings: list[str]) -> None:
    """Log each of `warnings` (what a real-time setting could not apply, and why) at WARN on `node`."""
    for w in warnings:
        node.get_logger().warning(w)


def declare_stats(node: Node) -> None:
    """Declare the loop-statistics parameters every real-time node has (`StatsParameters`)."""
    declare_dataclass(node, "", StatsParameters())


def write_stats(node: Node, stats: LoopStats, extra: dict[str, float]) -> None:
    """Write `stats` (and `extra`) as JSON to the node's `stats_file`, if it names one."""
    cfg = read_dataclass(node, "", StatsParameters)
    if cfg.stats_file:
        seconds = cfg.stats_seconds
        stats.write(cfg.stats_file, extra, last=round(seconds / stats.nominal) if seconds > 0 else None)


def diagnostic(node: Node, name: str, level: int, message: str, values: Sequence[tuple[str, str]]) -> DiagnosticArray:
    """A DiagnosticArray of one status: `name`, `level`, `message` and key-value pairs, stamped
    now."""
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus(level=level, name=name, message=message, hardware_id=node.get_name())
    st.values = [KeyValue(key=k, value=v) for k, v in values]
    arr.status = [st]
    return arr


def finite(values: Sequence[float]) -> bool:
    """Every one of `values` is finite (no NaN, no ±inf)."""
    return all(math.isfinite(v) for v in values)


def make_executor() -> Any:
    """rclpy's EventsExecutor (far less overhead per callback than the default executor, which
    rebuilds its wait set on every spin); `CDAM_EXECUTOR=single` selects the default one."""
    if os.environ.get("CDAM_EXECUTOR", "events") == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def given_parameters(node: Node) -> set[str]:
    """The names given to `node` from outside (params files, `-p`, `parameter_overrides`).
    rclpy (Jazzy) keeps them only in `Node._parameter_overrides` and has no public accessor;
    this is the one place that reads it."""
    return set(node._parameter_overrides)


def check_overrides(node: Node, sections: Sequence[str] = ()) -> None:
    """Refuse parameters given to `node` (params file or `-p`) that it does not have — a misspelt
    key, a nested one it never declared — and, for each prefix in `sections`, a section given in
    part: a half-written set of gains never runs with the other half silently defaulted."""
    given = given_parameters(node)
    declared = set(node.list_parameters([], 0).names)
    unknown = sorted(given - declared)
    if unknown:
        raise ConfigError(
            f"unknown parameter(s) for node '{node.get_name()}': {', '.join(unknown)} "
            f"(see `ros2 param list` or docs/parameters.md for the accepted names)"
        )
    for sec in sections:
        names = {n for n in declared if n.startswith(sec + ".")}
        got = names & given
        if got and got != names:
            missing = ", ".join(sorted(n.split(".", 1)[1] for n in names - got))
            raise ConfigError(f"{sec}: a section given must be complete; missing {missing}")


def _params_files(args: Sequence[str]) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--params-file"]


def run(factory: Callable[[], Node | list[Node]], args: list[str] | None = None) -> int:
    """Spin the nodes until SIGINT/SIGTERM, or until a node sets `exit_code`; then call each node's
    `on_shutdown()` if it has one (zero the motors, close the bus or the bag) before destroying it.
    Construction errors (a bad params file or parameter, an argument rcl cannot parse, a params
    file that configures nothing of the node) end with one line and exit code 2."""
    from rclpy._rclpy_pybind11 import RCLError

    enable_faulthandler()
    argv = sys.argv if args is None else args
    # The nodes take no arguments of their own: everything before --ros-args is a mistake (rcl
    # would read `name:=value` there as a deprecated remap, or ignore it).
    stray = list(argv[1 : argv.index("--ros-args") if "--ros-args" in argv else len(argv)])
    if stray:
        # `node name:=value` without --ros-args is no parameter: it would run on the defaults.
        name = Path(argv[0]).name if argv else "node"
        given = " ".join(f"-p {a}" if ":=" in a else a for a in stray)
        print(
            f"error: unknown argument(s) {' '.join(stray)}: parameters go after --ros-args, as in "
            f"`{name} --ros-args {given}`",
            file=sys.stderr,
        )
        return 2
    stop = threading.Event()

    def _term(signum: int, frame: Any) -> None:
        stop.set()

    # Handlers first: a signal during start-up ends the node cleanly once it exists (a recorder
    # closes its bag) instead of killing it with files half made.
    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)
    try:
        # Our own handlers, so that the context is still valid for the last (zeroing) messages.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        first = str(exc).split(", at /")[0]
        print(f"error: {first}", file=sys.stderr)
        return 2
    try:
        made = factory()
        nodes = made if isinstance(made, list) else [made]
        files = _params_files(argv)
        for node in nodes:
            if files and not given_parameters(node):
                raise ConfigError(
                    f"{', '.join(files)}: no parameters for node '{node.get_name()}' (expected "
                    f"'{node.get_name()}: ros__parameters: ...'); refusing to run on defaults unasked"
                )
    except (ValueError, KeyError, ParameterException, OSError) as exc:  # bad params file or parameter
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # The real-time profile of what this process runs: the memory lock and the PM QoS request
    # once for the process, priority and affinity for this thread where a node ticks on it.
    for node in nodes:
        rt = getattr(node, "realtime", None)
        if rt is not None:
            log_refusals(node, rt.apply_process())
            if getattr(node, "ticks_on_executor", False):
                log_refusals(node, rt.apply_thread())
    executor = make_executor()
    for node in nodes:
        executor.add_node(node)
    # What start-up built (messages, trajectories, numba's dispatchers) stays: out of the
    # collector's sight, so that a full collection in a period walks only what the loop made.
    gc.collect()
    gc.freeze()
    for node in nodes:
        node.get_logger().info("running")  # from here on SIGINT/SIGTERM end it cleanly
    code = 0
    watched = [n for n in nodes if hasattr(n, "exit_code")]  # the recorder: not the 1 kHz nodes
    try:
        while not stop.is_set() and rclpy.ok():
            # With a timeout: the EventsExecutor's spin() and untimed spin_once() poll (a core).
            executor.spin_once(timeout_sec=0.05)
            asked = [n.exit_code for n in watched if n.exit_code is not None]
            if asked:
                code = asked[0]
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            hook = getattr(node, "on_shutdown", None)
            if hook is not None:
                try:
                    hook()
                except Exception as exc:  # the node must still be destroyed
                    print(f"shutdown: {exc}", file=sys.stderr)
                    code = code or 1
            node.get_logger().info("shut down")
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
