"""Reading the bags: the signals the fit needs, resampled on one clock, and their checks."""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cdam_control.identify.thresholds import IDLE_END, MIN_SECONDS, FloatArray


class IdentifyError(Exception):
    """A bag that cannot be identified from; the message names the bag and the problem."""


@dataclass
class Recording:
    """One bag on a uniform time grid: link angle q, motor angle θ (relative: zero at start-up),
    the joint torque u the motors produced; `y` is the raw joint-encoder reading."""

    path: Path
    dt: float
    q: FloatArray  # (n, 2) the angle the identification takes as the link angle
    theta: FloatArray | None  # (n, 2) motor side, or None for a rig without joint encoders
    u: FloatArray  # (n, 2) about each state's instant (the mean of the held torques either side)
    angle: str
    u_held: FloatArray | None = None  # (n, 2) the torque held from each instant on (for simulation)
    q_r: FloatArray | None = None  # (n, 2) the controller's reference, in a closed-loop bag
    # (n, 2) the commanded torque (torque_command) where `u` is the measured one (motor_states'
    # effort): an open-loop excitation repeats exactly in its command, in its measurement only to
    # within the current loop's lag, the feedback's stamps and the sensor's noise
    u_command: FloatArray | None = None
    note: str = ""  # what was cut from the bag on reading (`without_idle_end`, `without_still_reference_end`)


# --- reading ---------------------------------------------------------------------------------


def _decode(reader: Any, conn: Any, reference: bool = False) -> list[tuple[int, list[str], list[Any]]]:
    """Every message of one topic (bag.decode): a JointState's, or a reference_sample's point."""
    from cdam_control.bag import decode

    return decode(reader, conn.msgtype, [bytes(raw) for _, _, raw in reader.messages(connections=[conn])], reference)


def _series(
    batch: list[tuple[int, list[str], list[Any]]], conn: Any, joints: list[str], path: Path, what: int
) -> tuple[FloatArray, FloatArray]:
    """(stamps [s], values (n, 2)) of a decoded topic; `what` 0/1/2 = position/velocity/effort."""
    t, rows = [], []
    for st, names, arrays in batch:
        missing = [j for j in joints if j not in names]
        if missing:
            raise IdentifyError(
                f"{path}: '{conn.topic}' names joints {', '.join(names)}; asked for {', '.join(joints)} (--joints)"
            )
        arr = arrays[what]
        if len(arr) != len(names):
            continue
        t.append(st * 1e-9)
        rows.append([float(arr[names.index(j)]) for j in joints])
    return np.array(t), np.array(rows).reshape(-1, 2)


def load_recording(
    path: str | Path, joints: list[str], angle: str = "joint", joint_offsets: tuple[float, float] | None = None
) -> Recording:
    """`angle` "joint": q from joint_states (joint encoders), θ from motor_states. "motor" (a
    rig without joint encoders): q is the motor-side angle, from motor_states + `joint_offsets`
    (the joint angles at start-up) when given, else from joint_states as driver_node publishes
    them for such a rig (publish_joint_states)."""
    from cdam_control.bag import NotABagError, open_bag

    p = Path(path)
    if not p.is_dir():
        raise IdentifyError(f"{p}: not a rosbag2 directory (give the directory that holds metadata.yaml)")
    try:
        with open_bag(p, lambda text: print(f"warning: {text}", file=sys.stderr)) as reader:
            conns = {c.topic.lstrip("/"): c for c in reader.connections}
            from_joint_states = angle == "joint" or joint_offsets is None
            need = ["motor_states"] + (["joint_states"] if from_joint_states else [])
            missing = [n for n in need if n not in conns]
            if missing:
                hint = (
                    "joint_states and motor_states are needed"
                    if angle == "joint"
                    else "with --angle motor, give --joint-offsets or record the driver's joint_states"
                )
                raise IdentifyError(
                    f"{p}: no '{', '.join(missing)}' topic (has: {', '.join(sorted(conns)) or 'none'}); {hint}"
                )
            motor = _decode(reader, conns["motor_states"])
            t_m, theta = _series(motor, conns["motor_states"], joints, p, 0)
            _, effort = _series(motor, conns["motor_states"], joints, p, 2)
            command = None
            if "torque_command" in conns and conns["torque_command"].msgcount > 1:
                command = _series(_decode(reader, conns["torque_command"]), conns["torque_command"], joints, p, 2)
            if effort.shape[0] != t_m.shape[0] or not np.any(effort):
                if command is None:
                    raise IdentifyError(f"{p}: 'motor_states' carries no effort and there is no 'torque_command'")
                t_u, u_raw = command
                measured = False
            else:
                t_u, u_raw = t_m, effort
                measured = True
            reference = None  # a closed-loop bag: where the excitation repeats is where its reference does
            # A topic recorded by name but never published (an open-loop run recorded with the
            # closed loop's topic list) is an open-loop bag, not a damaged reference.
            if "reference_sample" in conns and conns["reference_sample"].msgcount > 0:
                decoded = _decode(reader, conns["reference_sample"], True)
                sent = conns["reference_sample"].msgcount
                if len(decoded) < sent:
                    raise IdentifyError(
                        f"{p}: {sent - len(decoded)} of {sent} 'reference_sample' messages carry no point: the "
                        "controller publishes one point per tick, so the recording is damaged"
                    )
                reference = _series(decoded, conns["reference_sample"], joints, p, 0)
            if from_joint_states:
                t_q, q_raw = _series(_decode(reader, conns["joint_states"]), conns["joint_states"], joints, p, 0)
            else:
                assert joint_offsets is not None
                t_q, q_raw = t_m, theta + np.asarray(joint_offsets, dtype=float)
    except IdentifyError:
        raise
    except NotABagError as exc:
        raise IdentifyError(str(exc)) from None
    except Exception as exc:  # rosbags raises several types for damaged files
        raise IdentifyError(f"{p}: unreadable or truncated bag ({type(exc).__name__}: {exc})") from None
    series = [("joint/motor states", t_q, q_raw), ("motor_states", t_m, theta), ("torque", t_u, u_raw)]
    if reference is not None:
        series.append(("reference_sample", reference[0], np.zeros((len(reference[0]), 2))))  # (its values below)
    for name, t, values in series:
        if len(t) < 2:
            raise IdentifyError(f"{p}: '{name}' holds fewer than two samples")
        _check_series(p, name, t, values)
    # The grid's step: the stamps' median interval to the microsecond. A loop stamped by its
    # wake-ups has a median interval off its period by tens of ns (0.999928 ms at 1 kHz), which
    # would make a period of the excitation a fraction of a sample off a whole number of them.
    dt = round(float(np.median(np.diff(t_q))), 6)
    if not dt > 0:
        raise IdentifyError(f"{p}: the joint-state stamps do not increase")
    start, end = max(t_q[0], t_m[0], t_u[0]), min(t_q[-1], t_m[-1], t_u[-1])
    if end - start < MIN_SECONDS:
        raise IdentifyError(
            f"{p}: too short: {max(end - start, 0):.1f} s of overlapping data, at least {MIN_SECONDS:g} s"
        )
    grid = start + dt * np.arange(int((end - start) / dt + 1e-6) + 1)
    q = np.column_stack([np.interp(grid, t_q, q_raw[:, j]) for j in range(2)])
    th = np.column_stack([np.interp(grid, t_m, theta[:, j]) for j in range(2)])
    u = _about_instants(grid, t_u, u_raw, measured)
    dt_u = float(np.median(np.diff(t_u)))
    after = grid + (dt_u if measured else 0.0) + 1e-6 * dt
    held = u_raw[np.clip(np.searchsorted(t_u, after, side="right") - 1, 0, len(t_u) - 1)]
    if not np.all(np.isfinite(u)):
        raise IdentifyError(f"{p}: non-finite torques")
    q_r = None
    if reference is not None:
        t_r, r_raw = reference
        finite = np.all(np.isfinite(r_raw), axis=1)
        if not finite.all():  # the controller's reference, not a measurement: what is finite is still it
            print(
                f"warning: {p}: {int((~finite).sum())} of {len(finite)} reference_sample messages are not finite "
                "and are left out",
                file=sys.stderr,
            )
            t_r, r_raw = t_r[finite], r_raw[finite]
        if len(t_r) >= 2:
            q_r = np.column_stack([np.interp(grid, t_r, r_raw[:, j]) for j in range(2)])
    u_command = None
    if measured and command is not None and len(command[0]) >= 2 and np.all(np.isfinite(command[1])):
        u_command = _about_instants(grid, *command, measured=False)
    rec = Recording(p, dt, q, th if angle == "joint" else None, u, angle, held, q_r, u_command)
    rec = without_still_reference_end(without_idle_end(rec))
    if rec.q_r is not None:
        # on the run itself: after a guard's stop the arm hangs wherever the reference goes, and
        # would match it best at some other lag
        _check_reference_clock(p, rec.q, rec.q_r, dt)
    return rec


def without_idle_end(rec: Recording) -> Recording:
    """The recording up to its last commanded torque: a bag that goes on after the torque went
    to zero for good (excitation_node's end before the recorder was stopped, or a controller
    whose guard stopped the arm) is cut there, and `note` says so. What follows the last torque
    is the arm at rest or falling, not the run, and the held-out validation would be made on it.
    A bag that never commands a torque is left whole (`check_excitation` refuses it)."""
    cmd = rec.u_command if rec.u_command is not None else rec.u
    busy = np.flatnonzero(np.any(cmd != 0.0, axis=1))
    if busy.size == 0:
        return rec
    return _cut_after(rec, int(busy[-1]) + 1, "the torque is zero", " (the run stopped: its controller's guard, say)")


def without_still_reference_end(rec: Recording) -> Recording:
    """A closed-loop recording up to where its reference last moved: a bag recorded on after
    the excitation's trajectory ended holds the arm at the trajectory's last point, which is not
    the excitation (and the held-out validation, made on the bag's end, would be made on that
    hold). Cut there where the reference stays still for more than IDLE_END, with a note; an
    open-loop bag, or one whose reference never moves, is left whole."""
    if rec.q_r is None:
        return rec
    moving = np.flatnonzero(np.any(np.abs(np.diff(rec.q_r, axis=0)) > 1e-12, axis=1))
    if moving.size == 0:
        return rec
    return _cut_after(rec, int(moving[-1]) + 2, "the reference stays still", " (the trajectory over)")


def _cut_after(rec: Recording, end: int, what: str, why: str) -> Recording:
    """`rec`'s first `end` samples where `what` holds for more than IDLE_END after them, with a
    note added to its notes; refused (IdentifyError) where that leaves less than MIN_SECONDS."""
    n = len(rec.q)
    if n - end < round(IDLE_END / rec.dt):
        return rec
    t = end * rec.dt
    if t < MIN_SECONDS:
        raise IdentifyError(
            f"{rec.path}: {what} from t = {t:.2f} s on{why}: {t:.1f} s of run, at least {MIN_SECONDS:g} s are needed"
        )
    tail = (n - end) * rec.dt
    note = f"{rec.path}: {what} from t = {t:.2f} s to the end ({tail:.1f} s): the run is taken up to there"
    series = ("q", "theta", "u", "u_held", "q_r", "u_command")
    cut = {name: getattr(rec, name)[:end] for name in series if getattr(rec, name) is not None}
    return replace(rec, **cut, note="; ".join(x for x in (rec.note, note) if x))


def _about_instants(grid: FloatArray, t: FloatArray, raw: FloatArray, measured: bool) -> FloatArray:
    """A torque series about each instant of `grid`: the mean of the held torques either side.
    A command (torque_command) holds from its stamp on; a measured current (motor_states, the
    C610's feedback) is what flowed over the period before its stamp."""
    half = 0.5 * float(np.median(np.diff(t)))
    return np.column_stack([np.interp(grid + (half if measured else -half), t, raw[:, j]) for j in range(2)])


# A reference leads the measured angle by the loop's lag, milliseconds to a few tenths of a second
# for a soft arm; one that is seconds off was stamped on another clock.
MAX_REFERENCE_LAG = 0.5  # s
REFERENCE_MATCH_MARGIN = 0.2  # of the correlation coefficient


def _check_series(p: Path, name: str, t: FloatArray, values: FloatArray) -> None:
    """Refuse a topic whose stamps go back or whose values are not finite, naming where: either
    is a fault of the recording (a clock stepped, a sensor failed), which no fit should absorb."""
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0])
        raise IdentifyError(
            f"{p}: '{name}' stamps go back {t[i] - t[i + 1]:.3g} s at message {i + 1} of {len(t)} "
            f"({back.size} times in all): the clock stepped during the recording; identify needs one time base"
        )
    bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if bad.size:
        raise IdentifyError(
            f"{p}: '{name}' holds {bad.size} non-finite samples (the first at t = {t[bad[0]] - t[0]:.3f} s into it): "
            "a sensor or driver fault in the recording; identify from a clean run"
        )


def _check_reference_clock(p: Path, q: FloatArray, q_r: FloatArray, dt: float) -> None:
    """Refuse a reference stamped on another clock than the joint states: the measured angle of
    the joint that moves most must match it better within ±MAX_REFERENCE_LAG than at any other
    lag (correlation over the overlap, by FFT; a periodic reference matches at whole periods too,
    which is why the rule compares rather than takes the best lag)."""
    j = int(np.argmax(np.ptp(q_r, axis=0)))
    r, y = q_r[:, j] - q_r[:, j].mean(), q[:, j] - q[:, j].mean()
    if not (np.ptp(r) > 0 and np.ptp(y) > 0):
        return
    n = len(r)
    size = 1 << int(2 * n - 1).bit_length()
    xc = np.fft.irfft(np.fft.rfft(y, size) * np.conj(np.fft.rfft(r, size)), size)
    lags = np.concatenate([np.arange(0, n), np.arange(-(n - 1), 0)])
    xc = np.concatenate([xc[:n], xc[size - (n - 1) :]])
    # Pearson's coefficient over each lag's overlap: y[i + lag] with r[i]
    c1, c2 = (np.concatenate([[0.0], np.cumsum(v)]) for v in (y, y * y))
    d1, d2 = (np.concatenate([[0.0], np.cumsum(v)]) for v in (r, r * r))
    y0, y1 = np.maximum(lags, 0), n + np.minimum(lags, 0)
    r0, r1 = np.maximum(-lags, 0), n - np.maximum(lags, 0)
    m = (y1 - y0).astype(float)
    sy, sr = c1[y1] - c1[y0], d1[r1] - d1[r0]
    var = np.maximum((c2[y1] - c2[y0] - sy * sy / m) * (d2[r1] - d2[r0] - sr * sr / m), 1e-300)
    corr = (xc - sy * sr / m) / np.sqrt(var)
    near = np.abs(lags) * dt <= MAX_REFERENCE_LAG
    far = ~near & (np.abs(lags) <= n // 2)  # at least half the run overlapping
    if not far.any():
        return
    best_far = int(np.argmax(np.where(far, corr, -np.inf)))
    if corr[best_far] > float(corr[near].max()) + REFERENCE_MATCH_MARGIN:
        raise IdentifyError(
            f"{p}: joint {j + 1}'s angle follows 'reference_sample' {lags[best_far] * dt:+.2f} s off (correlation "
            f"{corr[best_far]:.2f} there, {float(corr[near].max()):.2f} within ±{MAX_REFERENCE_LAG:g} s, "
            "a loop's lag): "
            "the reference was stamped on another clock than the joint states"
        )
