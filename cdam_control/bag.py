"""rosbag2 files through the `rosbags` library (no ROS needed): the package's topics, their
message types, and builders for the messages as docs/design.md §2 defines them.

Topic names in bags carry the leading slash, as `ros2 bag record` writes them.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from cdam_common.wire import Cdr, Template

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FloatArray = NDArray[np.float64]

JOINT_STATE = "sensor_msgs/msg/JointState"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"

TOPICS: dict[str, str] = {
    "/joint_states": JOINT_STATE,
    "/torque_command": JOINT_STATE,
    "/motor_states": JOINT_STATE,
    "/reference_sample": JOINT_TRAJECTORY,
    "/controller_state": FLOAT64_MULTI_ARRAY,
}
# Every topic of the package, by name, with its type: what bag_recorder_node records by name.
KNOWN_TOPICS: dict[str, str] = {
    **{k.lstrip("/"): v for k, v in TOPICS.items()},
    "reference_trajectory": JOINT_TRAJECTORY,
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def parse_topic(spec: str) -> tuple[str, str]:
    """'name' (a package topic) or 'name:pkg/msg/Type' → (name without slash, type)."""
    name, _, msgtype = spec.partition(":")
    name = name.strip().lstrip("/")
    if not name:
        raise ValueError(f"topics: empty topic name in '{spec}'")
    if msgtype:
        return name, msgtype.strip()
    if name not in KNOWN_TOPICS:
        known = ", ".join(sorted(KNOWN_TOPICS))
        raise ValueError(f"topics: unknown topic '{name}': give it as '{name}:package/msg/Type' (known: {known})")
    return name, KNOWN_TOPICS[name]


def new_run_dir(base: Path, prefix: str) -> Path:
    """A new directory name under `base` for one run: prefix_date_time (_n if taken). Refuses a
    prefix that is not a plain name, and a `base` that exists but is no directory."""
    if not prefix or prefix in (".", "..") or "/" in prefix or "\\" in prefix or "\0" in prefix:
        raise ValueError(f"prefix: '{prefix}' must be a plain name (no path separators, not '.' or '..')")
    if base.exists() and not base.is_dir():
        raise ValueError(f"output_dir: {base} is not a directory")
    stem = f"{prefix}_{time.strftime('%Y%m%d_%H%M%S')}"
    path = base / stem
    n = 1
    while path.exists():
        path = base / f"{stem}_{n}"
        n += 1
    return path


def open_run(base: Path, prefix: str, topics: dict[str, Any], storage: str = "mcap") -> tuple[Path, Any]:
    """A new run directory under `base` and its BagWriter; a directory that cannot be written is
    refused with a ValueError naming `output_dir`."""
    path = new_run_dir(base, prefix)
    try:
        return path, BagWriter(path, topics, storage=storage)
    except OSError as exc:
        raise ValueError(f"output_dir: cannot write a bag under {base} ({exc.strerror or exc})") from None


_T = TYPESTORE.types
_Time = _T["builtin_interfaces/msg/Time"]
_Duration = _T["builtin_interfaces/msg/Duration"]
_Header = _T["std_msgs/msg/Header"]
_JointState = _T[JOINT_STATE]
_JointTrajectory = _T[JOINT_TRAJECTORY]
_JointTrajectoryPoint = _T["trajectory_msgs/msg/JointTrajectoryPoint"]
_Float64MultiArray = _T[FLOAT64_MULTI_ARRAY]
_MultiArrayLayout = _T["std_msgs/msg/MultiArrayLayout"]
_MultiArrayDimension = _T["std_msgs/msg/MultiArrayDimension"]

_EMPTY = np.zeros(0, dtype=np.float64)


def header(stamp_ns: int, frame_id: str = "") -> Any:
    """A std_msgs/Header stamped `stamp_ns` [ns]."""
    return _Header(
        stamp=_Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)), frame_id=frame_id
    )


def joint_state(
    stamp_ns: int, names: Sequence[str], position: Any = None, velocity: Any = None, effort: Any = None
) -> Any:
    """A sensor_msgs/JointState (the rosbags type) stamped `stamp_ns`; an array not given is empty."""

    def arr(v: Any) -> np.ndarray:
        return _EMPTY if v is None else np.asarray(v, dtype=np.float64)

    return _JointState(
        header=header(stamp_ns), name=list(names), position=arr(position), velocity=arr(velocity), effort=arr(effort)
    )


def reference_sample(stamp_ns: int, names: Sequence[str], q: Any, dq: Any, ddq: Any) -> Any:
    """A trajectory_msgs/JointTrajectory of one point (q, q̇, q̈): what `reference_sample` carries."""
    point = _JointTrajectoryPoint(
        positions=np.asarray(q, dtype=np.float64),
        velocities=np.asarray(dq, dtype=np.float64),
        accelerations=np.asarray(ddq, dtype=np.float64),
        effort=_EMPTY,
        time_from_start=_Duration(sec=0, nanosec=0),
    )
    return _JointTrajectory(header=header(stamp_ns), joint_names=list(names), points=[point])


def state_layout(fields: Sequence[str], joints: Sequence[str]) -> Any:
    """Row-major (field, joint) layout; each dimension's label lists its entries, comma-separated."""
    n, m = len(fields), len(joints)
    return _MultiArrayLayout(
        dim=[
            _MultiArrayDimension(label=",".join(fields), size=n, stride=n * m),
            _MultiArrayDimension(label=",".join(joints), size=m, stride=m),
        ],
        data_offset=0,
    )


def controller_state(layout: Any, values: Any) -> Any:
    """A std_msgs/Float64MultiArray of `values` laid out by `layout`: what `controller_state`
    carries."""
    return _Float64MultiArray(layout=layout, data=np.ascontiguousarray(values, dtype=np.float64).ravel())


def parse_layout(layout: Any) -> tuple[list[str], list[str]]:
    """(fields, joints) from a controller_state layout written by `state_layout`."""
    if len(layout.dim) != 2:
        raise ValueError(f"controller_state layout: expected 2 dimensions, got {len(layout.dim)}")
    return layout.dim[0].label.split(","), layout.dim[1].label.split(",")


class BagWriter:
    """A new rosbag2 directory (MCAP by default); refuses to overwrite an existing path."""

    def __init__(self, path: str | Path, topics: dict[str, str], storage: str = "mcap") -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path}: already exists; a bag is never overwritten")
        plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            raise ValueError(f"unknown bag storage '{storage}'; accepted: mcap, sqlite3")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._writer.open()
        self._conn = {t: self._writer.add_connection(t, ty, typestore=TYPESTORE) for t, ty in topics.items()}
        self._types = dict(topics)
        self.count = 0

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialise `msg` and write it on `topic` at `stamp_ns`."""
        self.write_raw(topic, stamp_ns, TYPESTORE.serialize_cdr(msg, self._types[topic]))

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """An already serialized (CDR) message."""
        self._writer.write(self._conn[topic], int(stamp_ns), data)
        self.count += 1

    def close(self) -> None:
        """Finish the bag: the metadata is written and the file closed."""
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- fast readers for the two hot message types ----------------------------------------------
# Deserialising 300k messages through the generic typestore takes ~15 µs each. The messages of
# one topic in our bags share a layout (same names, same array lengths), so the arrays sit at the
# same offsets in every message: one message is parsed, the rest are read as columns of a byte
# matrix. Anything else returns None and the caller takes the typestore.


@dataclass(frozen=True)
class TrajectoryColumns:
    """A trajectory_msgs/JointTrajectory as columns: one row per point."""

    stamp: int
    joint_names: list[str]
    times: FloatArray  # (N,) time_from_start [s]
    positions: list[list[float]] | FloatArray  # (N, n) rows; rows may differ in length (then refused)
    velocities: list[list[float]] | FloatArray
    accelerations: list[list[float]] | FloatArray


def _point(c: Cdr) -> tuple[list[tuple[int, int, int]], int]:
    """Walk one JointTrajectoryPoint: (count offset, data offset, count) of positions, velocities,
    accelerations and effort, and the offset of time_from_start; leaves `c` after the point."""
    arrays = []
    for _ in range(4):
        n = c.u32()
        count_at = c.pos - 4
        if n:
            c.align(8)
        arrays.append((count_at, c.pos, n))
        c.pos += 8 * n
    c.align(4)
    t_at = c.pos
    c.pos += 8
    return arrays, t_at


def _time(buf: bytes, end: str, at: int) -> float:
    (sec,) = struct.unpack_from(end + "i", buf, at)
    (nsec,) = struct.unpack_from(end + "I", buf, at + 4)
    return sec + 1e-9 * nsec


def trajectory_size(raw: bytes) -> int:
    """Where the CDR of serialized JointTrajectory `raw` ends (rclpy's `serialize_message` can
    give more: `wire.joint_state_template` says why)."""
    c = Cdr(raw)
    c.stamp()
    c.strings()
    for _ in range(c.u32()):
        _point(c)
    if c.pos > len(raw):
        raise ValueError(f"not a serialized trajectory_msgs/JointTrajectory (it ends at {c.pos} of {len(raw)} bytes)")
    return c.pos


def parse_trajectory(raw: bytes | memoryview, max_points: int | None = None) -> TrajectoryColumns:
    """A serialized JointTrajectory, read without building a Python object per point.

    When the points repeat with one layout (the same array lengths; CDR's padding makes the first
    point, or every other point, differ) — the usual case — they are read as rows of a byte
    matrix; otherwise point by point. Raises ValueError for bytes that are not such a message."""
    try:
        c = Cdr(raw)
        stamp = c.stamp()
        names = c.strings()
        n = c.u32()
        if max_points is not None and n > max_points:
            raise ValueError(f"{n:,} points; at most {max_points:,} in one trajectory")
        p0 = c.pos
        starts, layouts = [], []
        for _ in range(min(n, 7)):
            start = c.pos
            arrays, t_at = _point(c)
            starts.append(start)
            layouts.append((tuple((ca - start, da - start, m) for ca, da, m in arrays), t_at - start))
        starts.append(c.pos)
        if c.end == "<" and n >= 7:
            for first in (0, 1):
                for m in (1, 2):
                    k_max = len(layouts) - m
                    same = all(layouts[k] == layouts[k + m] for k in range(first, k_max))
                    even = all(
                        starts[k + m] - starts[k] == starts[first + m] - starts[first] for k in range(first, k_max)
                    )
                    if same and even:
                        cols = _periodic(c, layouts, starts, n, first, m)
                        if cols is not None:
                            return TrajectoryColumns(stamp, names, *cols)
        return _point_by_point(c, stamp, names, n, p0)
    except (struct.error, IndexError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"not a serialized trajectory_msgs/JointTrajectory ({exc})") from None


def _periodic(
    c: Cdr, layouts: list[Any], starts: list[int], n: int, first: int, period: int
) -> tuple[FloatArray, ...] | None:
    """Points first … first + groups·period − 1 as a byte matrix of `groups` rows, one row per
    `period` points; the points before and after, one by one. None if a count does not match."""
    buf = c.buf
    base = starts[first]
    stride = starts[first + period] - base
    groups = (n - first) // period
    if base + groups * stride > len(buf):
        return None
    block = np.frombuffer(buf, dtype=np.uint8, count=groups * stride, offset=base).reshape(groups, stride)
    widths = [m for _, _, m in layouts[first][0][:3]]
    cols = [np.empty((groups * period, m)) for m in widths]
    times = np.empty(groups * period)
    for j in range(period):  # the j-th point of every group
        shift = starts[first + j] - base
        arrays, t_rel = layouts[first + j]
        for i, (ca, da, m) in enumerate(arrays):
            counts = block[:, shift + ca : shift + ca + 4].copy().view("<u4")[:, 0]
            if not np.all(counts == m):
                return None
            if i < 3 and m:
                cols[i][j::period] = block[:, shift + da : shift + da + 8 * m].copy().view("<f8").reshape(groups, m)
        t = block[:, shift + t_rel : shift + t_rel + 8].copy()
        times[j::period] = t[:, :4].view("<i4")[:, 0] + 1e-9 * t[:, 4:].view("<u4")[:, 0].astype(float)

    def single(at: int) -> tuple[list[FloatArray], float] | None:
        c.pos = at
        arrays, t_at = _point(c)
        if [m for _, _, m in arrays[:3]] != widths:
            return None
        return [np.array(struct.unpack_from(f"<{m}d", buf, da)) for _, da, m in arrays[:3]], _time(buf, "<", t_at)

    head = [single(starts[k]) for k in range(first)]
    tail_at = base + groups * stride
    tail = []
    for _ in range(n - first - groups * period):
        tail.append(single(tail_at))
        tail_at = c.pos
    if any(x is None for x in (*head, *tail)):
        return None
    extra_head = [x for x in head if x is not None]
    extra_tail = [x for x in tail if x is not None]
    if extra_head or extra_tail:
        times = np.concatenate([[t for _, t in extra_head], times, [t for _, t in extra_tail]])
        cols = [
            np.vstack(
                [
                    np.array([r[i] for r, _ in extra_head]).reshape(len(extra_head), w),
                    cols[i],
                    np.array([r[i] for r, _ in extra_tail]).reshape(len(extra_tail), w),
                ]
            )
            for i, w in enumerate(widths)
        ]
    return times, cols[0], cols[1], cols[2]


def _point_by_point(c: Cdr, stamp: int, names: list[str], n: int, p0: int) -> TrajectoryColumns:
    try:
        c.pos = p0
        times: list[float] = []
        rows: tuple[list[Any], list[Any], list[Any]] = ([], [], [])
        for _ in range(n):
            arrays, t_at = _point(c)
            for (_, da, m), dest in zip(arrays[:3], rows, strict=True):
                dest.append(list(struct.unpack_from(f"{c.end}{m}d", c.buf, da)))
            times.append(_time(c.buf, c.end, t_at))
        return TrajectoryColumns(stamp, names, np.array(times), *rows)
    except (struct.error, IndexError) as exc:
        raise ValueError(f"not a serialized trajectory_msgs/JointTrajectory ({exc})") from None


def _layout(raw: bytes, first_point: bool) -> tuple[list[str], list[tuple[int, int]]] | None:
    """Names and (offset, count) of the double arrays of one little-endian message (JointState:
    position, velocity, effort; JointTrajectory: the first point's four arrays), or None."""
    c = Cdr(raw)
    if c.end != "<":
        return None
    c.stamp()
    names = c.strings()
    if first_point and c.u32() == 0:
        return None
    arrays = []
    for _ in range(4 if first_point else 3):
        n = c.u32()
        if n:
            c.align(8)
        arrays.append((c.pos, n))
        c.pos += 8 * n
    return names, arrays


def decode(reader: Any, msgtype: str, raws: list[bytes], reference: bool) -> list[tuple[int, list[str], list[Any]]]:
    """Every message of one topic as (stamp [ns], names, arrays): a JointState's [position,
    velocity, effort], a reference_sample's (`reference`) [positions] of its one point (a
    sample without a point is left out). At numpy speed where the messages share one layout
    (`read_batch`), else by `reader`'s (a rosbags AnyReader's) typestore."""
    batch: list[tuple[int, list[str], list[Any]]] | None = read_batch(raws, first_point=reference)
    if batch is None:
        batch = []
        for raw in raws:
            m = reader.deserialize(raw, msgtype)
            st = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            if not reference:
                batch.append((st, list(m.name), [m.position, m.velocity, m.effort]))
            elif m.points:
                batch.append((st, list(m.joint_names), [m.points[0].positions]))
    return [(st, names, arrays[:1] if reference else arrays) for st, names, arrays in batch]


def read_batch(raws: list[bytes], first_point: bool) -> list[tuple[int, list[str], list[np.ndarray]]] | None:
    """Decode many messages of one topic that share one layout (same length; same bytes outside
    the stamp and the double arrays: frame_id, names, counts) at numpy speed. Returns
    (stamp, names, arrays) per message, or None when they do not share a layout."""
    if not raws:
        return []
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    lay = _layout(raws[0], first_point)
    if lay is None:
        return None
    names, arrays = lay
    block = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    fixed = np.ones(size, dtype=bool)
    fixed[4:12] = False
    for off, n in arrays:
        fixed[off : off + 8 * n] = False
    if not np.array_equal(block[:, fixed], np.broadcast_to(block[0, fixed], (len(raws), int(fixed.sum())))):
        return None
    sec = block[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
    nsec = block[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
    stamps = (sec * 1_000_000_000 + nsec).tolist()
    cols = [block[:, off : off + 8 * n].copy().view("<f8") for off, n in arrays]
    return [(stamps[i], names, [c[i] for c in cols]) for i in range(len(raws))]


# --- templates of the loop's messages (cdam_common.wire.Template) ------------------------------


def reference_template(names: Sequence[str]) -> Template:
    """reference_sample: positions, velocities, accelerations of one point."""
    z = np.zeros(len(names))
    raw = bytes(TYPESTORE.serialize_cdr(reference_sample(0, names, z, z, z), JOINT_TRAJECTORY))
    lay = _layout(raw, first_point=True)
    assert lay is not None
    return Template(raw, lay[1][:3])


def state_template(fields: Sequence[str], joints: Sequence[str]) -> Template:
    """controller_state: the data array is the message's last field."""
    n = len(fields) * len(joints)
    raw = bytes(
        TYPESTORE.serialize_cdr(controller_state(state_layout(fields, joints), np.zeros(n)), FLOAT64_MULTI_ARRAY)
    )
    return Template(raw, [(len(raw) - 8 * n, n)], stamped=False)


# --- reading a bag, including one that was never closed ----------------------------------------
# A recorder killed or stopped by a full disk leaves its MCAP without summary or footer, and no
# metadata.yaml. Its complete chunks still hold every message they were given; `open_bag` reads
# them by scanning the records from the start, as `ros2 bag reindex` does, and stops at the first
# incomplete record. Nothing is written: the damaged bag stays as it is.


@dataclass(frozen=True)
class ScannedConnection:
    """What the readers use of a rosbags Connection."""

    id: int
    topic: str
    msgtype: str


class ScannedMcap:
    """The messages of an MCAP file that has no summary, read record by record (uncompressed or
    zstd/lz4 chunks, as rosbags and rosbag2 write them). `complete` is False when the file ends
    inside a record (the messages before it are all read)."""

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2.storage_mcap import decompress

        self.path = path
        data = path.read_bytes()
        if data[:8] != b"\x89MCAP0\r\n":
            raise ValueError(f"{path}: not an MCAP file")
        self.connections: list[ScannedConnection] = []
        self._msgs: list[tuple[int, int, bytes]] = []  # (channel id, log time, data)
        schemas: dict[int, str] = {}
        self.complete = False

        def records(buf: bytes, pos: int, end: int) -> Any:
            while pos + 9 <= end:
                op = buf[pos]
                (n,) = struct.unpack_from("<Q", buf, pos + 1)
                if pos + 9 + n > end:
                    return
                yield op, buf[pos + 9 : pos + 9 + n]
                pos += 9 + n

        def string(rec: bytes, at: int) -> tuple[str, int]:
            (n,) = struct.unpack_from("<I", rec, at)
            return rec[at + 4 : at + 4 + n].decode(), at + 4 + n

        def take(op: int, rec: bytes) -> None:
            if op == 0x03:  # schema
                (sid,) = struct.unpack_from("<H", rec, 0)
                schemas[sid] = string(rec, 2)[0]
            elif op == 0x04:  # channel
                cid, sid = struct.unpack_from("<HH", rec, 0)
                topic, _ = string(rec, 4)
                if all(c.id != cid for c in self.connections):
                    self.connections.append(ScannedConnection(cid, topic, schemas.get(sid, "")))
            elif op == 0x05:  # message
                cid, _seq, log_time = struct.unpack_from("<HIQ", rec, 0)
                self._msgs.append((cid, log_time, rec[22:]))

        for op, rec in records(data, 8, len(data)):
            if op == 0x06:  # chunk: its records, decompressed
                _t0, _t1, size, crc = struct.unpack_from("<QQQI", rec, 0)
                kind, at = string(rec, 28)
                (n,) = struct.unpack_from("<Q", rec, at)
                inner = decompress(rec[at + 8 : at + 8 + n], kind, size, crc)
                for op2, rec2 in records(inner, 0, len(inner)):
                    take(op2, rec2)
            elif op == 0x02:  # footer: the file is whole
                self.complete = True
            else:
                take(op, rec)
        self.message_count = len(self._msgs)

    def messages(self, connections: Sequence[ScannedConnection] = ()) -> Any:
        """(connection, stamp [ns], raw bytes) of every message, in file order, on `connections`
        (all when empty)."""
        by_id = {c.id: c for c in connections or self.connections}
        for cid, t, raw in self._msgs:
            conn = by_id.get(cid)
            if conn is not None:
                yield conn, t, raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """One raw CDR message of type `msgtype`."""
        return TYPESTORE.deserialize_cdr(raw, msgtype)

    def __enter__(self) -> ScannedMcap:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


class NotABagError(ValueError):
    """A path that is no rosbag2 directory (the message says why)."""


def open_bag(path: Path, warn: Any = None) -> Any:
    """A reader of the rosbag2 directory `path` (rosbags' AnyReader, as a context manager). A
    directory without metadata.yaml that holds one MCAP file is read by scanning it (a bag
    whose recorder died or whose disk filled up); `warn` is told so. Raises ValueError when
    `path` is neither (NotABagError)."""
    from rosbags.highlevel import AnyReader

    if (path / "metadata.yaml").is_file():
        return AnyReader([path], default_typestore=TYPESTORE)
    mcaps = sorted(path.glob("*.mcap")) if path.is_dir() else []
    if len(mcaps) != 1:
        raise NotABagError(f"{path}: not a rosbag2 directory (no metadata.yaml, and not one .mcap file to scan)")
    scanned = ScannedMcap(mcaps[0])
    if warn is not None:
        state = "complete" if scanned.complete else "cut short; read up to the last whole chunk"
        warn(
            f"{path}: no metadata.yaml (the recording was not closed); read {scanned.message_count} messages "
            f"by scanning {mcaps[0].name} ({state})"
        )
    return scanned
