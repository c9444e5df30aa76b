"""A joint trajectory as a controller receives it (the content of a trajectory_msgs/
JointTrajectory): validated against the joints, the limits and the rates, then sampled in time
(`JointTrajectorySampler`); and the motion checks a reference is held to before it is sent.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Sample = tuple[FloatArray, FloatArray, FloatArray]


# One trajectory message holds at most this many points: 2000 s at 100 Hz (the controller
# refuses a longer one before parsing it; reference_node before building it).
MAX_TRAJECTORY_POINTS = 200_000


class TrajectoryError(ValueError):
    """A joint trajectory that cannot be followed; the message says why."""


def check_motion(
    t: FloatArray,
    q: FloatArray,
    torque: FloatArray,
    lower: Sequence[float],
    upper: Sequence[float],
    torque_limit: Sequence[float],
) -> None:
    """Refuse a motion that leaves [lower, upper] or needs more than the torque limit (`torque`:
    what the plant model says the motion takes), naming the joint, the time and the figure."""
    for j in range(q.shape[1]):
        for bad, what, bound in (
            (q[:, j] < lower[j], "below joint_lower", lower[j]),
            (q[:, j] > upper[j], "above joint_upper", upper[j]),
        ):
            if np.any(bad):
                k = int(np.argmax(bad))
                raise TrajectoryError(
                    f"joint {j + 1} would go {what} ({q[k, j]:.3f} rad at t = {t[k]:.2f} s; bound {bound:.3f} rad)"
                )
        k = int(np.argmax(np.abs(torque[:, j])))
        if abs(torque[k, j]) > torque_limit[j]:
            raise TrajectoryError(
                f"joint {j + 1} would need {abs(torque[k, j]):.2f} N m at t = {t[k]:.2f} s "
                f"(torque_limit {torque_limit[j]:g} N m on the plant model): lower the amplitude or the band"
            )


def check_rates(
    joints: Sequence[str],
    t: FloatArray,
    pos: FloatArray,
    vel: FloatArray | None,
    acc: FloatArray | None,
    max_velocity: float | None,
    max_acceleration: float | None,
) -> None:
    """Refuse a trajectory faster than the limits, in its points or between them."""

    def worst(a: FloatArray) -> tuple[float, int, int]:
        k, j = np.unravel_index(int(np.argmax(np.abs(a))), a.shape)
        return float(abs(a[k, j])), int(k), int(j)

    dt = np.diff(t)[:, None]
    vmax = ("max_velocity", max_velocity, "rad/s")
    amax = ("max_acceleration", max_acceleration, "rad/s^2")
    checks: list[tuple[str, FloatArray, tuple[str, float | None, str]]] = []
    if len(t) > 1:
        checks.append(("moves at {v} {unit} between points {k} and {k1}", np.diff(pos, axis=0) / dt, vmax))
    if vel is not None:
        checks.append(("has velocity {v} {unit} at point {k}", vel, vmax))
        if len(t) > 1:
            checks.append(
                ("changes velocity at {v} {unit} between points {k} and {k1}", np.diff(vel, axis=0) / dt, amax)
            )
    if acc is not None:
        checks.append(("has acceleration {v} {unit} at point {k}", acc, amax))
    for text, a, (name, limit, unit) in checks:
        if limit is None or a.size == 0:
            continue
        v, k, j = worst(a)
        if not v <= limit:
            what = text.format(v=f"{v:.4g}", unit=unit, k=k, k1=k + 1)
            raise TrajectoryError(f"{joints[j]} {what}: above {name} {limit:g} {unit}")


@dataclass(frozen=True)
class JointTrajectorySampler:
    """Samples a joint trajectory (the content of a trajectory_msgs/JointTrajectory) in time.

    Between points: quintic when positions, velocities and accelerations are given, cubic with
    positions and velocities, linear with positions only (as ros2_control's
    JointTrajectoryController). A first point later than t = 0 is reached from `start` (position,
    at rest). After the last point the trajectory holds its position.
    Times are seconds from the trajectory's start; arrays are ordered as `joints`.
    """

    times: FloatArray  # (N,)
    positions: FloatArray  # (N, J)
    velocities: FloatArray | None = None
    accelerations: FloatArray | None = None
    # A first point later than t = 0 is reached from `lead_in` (position, at rest); None: not
    # yet known (`starting_from` sets it, the controller at the tick that starts the trajectory).
    lead_in: FloatArray | None = None
    limits: tuple[float | None, float | None] = (None, None)  # max velocity, max acceleration
    joints: tuple[str, ...] = ()
    # Joined while under way (`joining`): (t_a, t_b, the pose joined from, and the trajectory's
    # position, velocity and acceleration at t_b); None: followed from its start.
    join: tuple[float, float, FloatArray, FloatArray, FloatArray, FloatArray] | None = None

    @classmethod
    def from_points(
        cls,
        joint_names: list[str],
        joints: tuple[str, ...],
        times: Sequence[float] | FloatArray,
        positions: Sequence[Sequence[float]] | FloatArray,
        velocities: Sequence[Sequence[float]] | FloatArray,
        accelerations: Sequence[Sequence[float]] | FloatArray,
        start: ArrayLike | None,
        limits: tuple[ArrayLike, ArrayLike] | None = None,
        max_velocity: float | None = None,
        max_acceleration: float | None = None,
    ) -> JointTrajectorySampler:
        """Validate and reorder a trajectory to `joints`; raise TrajectoryError with the reason.
        `limits` = (lower, upper) joint positions [rad]: a point outside is refused.
        `max_velocity` [rad/s], `max_acceleration` [rad/s²]: a trajectory that asks for more — in
        its points, or between them (position change over the time between points; velocity
        change likewise; from `start` at rest to the first point) — is refused."""
        if len(set(joint_names)) != len(joint_names):
            raise TrajectoryError(f"duplicate joint names {joint_names}")
        unknown = [j for j in joint_names if j not in joints]
        if unknown:
            raise TrajectoryError(f"unknown joint(s) {unknown}; this controller has {list(joints)}")
        missing = [j for j in joints if j not in joint_names]
        if missing:
            raise TrajectoryError(f"joint(s) {missing} missing from joint_names")
        if len(times) == 0:
            raise TrajectoryError("no points")
        n_j = len(joint_names)
        order = [joint_names.index(j) for j in joints]

        def table(rows: Sequence[Sequence[float]] | FloatArray, what: str, required: bool) -> FloatArray | None:
            lengths = {rows.shape[1]} if isinstance(rows, np.ndarray) and rows.ndim == 2 else {len(r) for r in rows}
            if lengths == {0} and not required:
                return None
            if lengths != {n_j}:
                raise TrajectoryError(
                    f"every point needs {n_j} {what} (one per joint name), got lengths {sorted(lengths)}"
                )
            a = np.asarray(rows, dtype=float)[:, order]
            if not np.all(np.isfinite(a)):
                raise TrajectoryError(f"non-finite {what}")
            return a

        pos = table(positions, "positions", True)
        vel = table(velocities, "velocities", False)
        acc = table(accelerations, "accelerations", False)
        t = np.asarray(times, dtype=float)
        if not np.all(np.isfinite(t)) or t[0] < 0:
            raise TrajectoryError("time_from_start must be finite and >= 0")
        if np.any(np.diff(t) <= 0):
            raise TrajectoryError("time_from_start must be strictly increasing")
        if acc is not None and vel is None:
            raise TrajectoryError("accelerations given without velocities")
        assert pos is not None
        if limits is not None:
            lo, hi = np.asarray(limits[0], dtype=float), np.asarray(limits[1], dtype=float)
            bad = np.nonzero((pos < lo) | (pos > hi))
            if bad[0].size:
                k, j = int(bad[0][0]), int(bad[1][0])
                raise TrajectoryError(
                    f"point {k}: {joints[j]} = {pos[k, j]:.4g} rad is outside the joint limits "
                    f"[{lo[j]:.4g}, {hi[j]:.4g}]"
                )
        check_rates(joints, t, pos, vel, acc, max_velocity, max_acceleration)
        out = cls(t, pos, vel, acc, limits=(max_velocity, max_acceleration), joints=tuple(joints))
        return out if start is None else out.starting_from(start)

    def starting_from(self, start: ArrayLike) -> JointTrajectorySampler:
        """The same trajectory reached from `start` (at rest) when its first point is later than
        t = 0; the lead-in obeys the same rate limits. O(1): the points are not copied."""
        start = np.asarray(start, dtype=float)
        if self.times[0] <= 0:
            return self
        v1 = None if self.velocities is None else self.velocities[0]
        a1 = None if self.accelerations is None else self.accelerations[0]
        self._check_from_rest(
            start, self.positions[0], v1, a1, float(self.times[0]), "from the reference in force to the first point"
        )
        return replace(self, lead_in=start)

    def _check_from_rest(
        self,
        start: FloatArray,
        p1: FloatArray,
        v1: FloatArray | None,
        a1: FloatArray | None,
        duration: float,
        what: str,
    ) -> None:
        """A segment from `start` at rest to (p1, v1, a1) over `duration` keeps the rate limits
        (the lead-in's and a join's); TrajectoryError saying `what` otherwise."""
        z = np.zeros_like(start)
        vel = None if v1 is None else np.stack([z, v1])
        acc = None if a1 is None else np.stack([z, a1])
        try:
            check_rates(self.joints, np.array([0.0, duration]), np.stack([start, p1]), vel, acc, *self.limits)
        except TrajectoryError as exc:
            raise TrajectoryError(f"{what}: {exc}") from None

    def joining(self, start: ArrayLike, at: float, duration: float) -> JointTrajectorySampler:
        """This trajectory, under way at `at` [s], joined from `start` (at rest): a segment from
        `start` at `at` to the trajectory's own position, velocity and acceleration at `at` +
        `duration`, then the trajectory in its own time. The segment obeys the same rate limits
        (TrajectoryError otherwise). O(1): the points are not copied."""
        start = np.asarray(start, dtype=float)
        t_b = at + duration
        p, v, a = self.sample(t_b)
        self._check_from_rest(
            start,
            p,
            None if self.velocities is None else v,
            None if self.accelerations is None else a,
            duration,
            f"joining it from the reference in force over {duration:g} s",
        )
        return replace(self, join=(float(at), float(t_b), start, p, v, a))

    @property
    def duration(self) -> float:
        """The time of the last point [s]."""
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and acceleration at `t` [s] from the trajectory's start."""
        times, pos = self.times, self.positions
        n_j = pos.shape[1]
        j = self.join
        if j is not None and t <= j[0]:  # joined: at rest where it was joined from, until then
            z = np.zeros(n_j)
            return j[2].copy(), z, z.copy()
        if j is not None and t < j[1]:  # the join segment
            k, t0 = -2, j[0]
        elif t < times[0] and self.lead_in is not None:  # the lead-in from the start, at rest
            k, t0 = -1, 0.0
        elif t >= times[-1] or len(times) == 1:
            z = np.zeros(n_j)
            return pos[-1].copy(), z, z.copy()
        else:
            t = max(t, float(times[0]))
            k = int(np.searchsorted(times, t, side="right")) - 1
            t0 = float(times[k])
        tau = t - t0
        # one matrix product: the segment's polynomial coefficients (computed once per segment;
        # a 1 kHz tick samples each segment many times) times the powers of tau
        rows = self._coefficients(k)
        out = rows @ np.array((1.0, tau, tau * tau, tau**3, tau**4, tau**5))
        return out[:n_j], out[n_j : 2 * n_j], out[2 * n_j :]

    def _coefficients(self, k: int) -> FloatArray:
        """(3·J, 6): position, velocity and acceleration of segment `k` (-1: the lead-in, -2: the
        join) as polynomials in the time since its start, cached for the last segment asked for."""
        cached = self.__dict__.get("_segment_cache")
        if cached is not None and cached[0] == k:
            return cached[1]
        times, pos, v, a = self.times, self.positions, self.velocities, self.accelerations
        z = np.zeros(pos.shape[1])
        args: tuple[Any, ...]
        if k == -2:  # the join segment
            assert self.join is not None
            t_a, t_b, p0, p1, vb, ab = self.join
            v0, v1 = (None, None) if v is None else (z, vb)
            a0, a1 = (None, None) if a is None else (z, ab)
            args = (t_a, t_b, p0, p1, v0, v1, a0, a1)
        elif k < 0:
            assert self.lead_in is not None
            v1 = None if v is None else v[0]
            a1 = None if a is None else a[0]
            args = (0.0, float(times[0]), self.lead_in, pos[0], None if v1 is None else z, v1, z, a1)
        else:
            args = (
                float(times[k]),
                float(times[k + 1]),
                pos[k],
                pos[k + 1],
                None if v is None else v[k],
                None if v is None else v[k + 1],
                None if a is None else a[k],
                None if a is None else a[k + 1],
            )
        rows = self._polynomial(*args)
        object.__setattr__(self, "_segment_cache", (k, rows))
        return rows

    @staticmethod
    def _polynomial(
        t0: float,
        t1: float,
        p0: FloatArray,
        p1: FloatArray,
        v0: FloatArray | None,
        v1: FloatArray | None,
        a0: FloatArray | None,
        a1: FloatArray | None,
    ) -> FloatArray:
        """Linear without velocities, cubic Hermite with, quintic with accelerations too: the
        position's coefficients c0..c5 per joint, and those of its two derivatives."""
        n_j = p0.shape[0]
        T = t1 - t0
        c = np.zeros((6, n_j))
        c[0] = p0
        if v0 is None or v1 is None:
            c[1] = (p1 - p0) / T
        elif a0 is None or a1 is None:  # cubic Hermite
            c[1] = v0
            c[2] = (3 * (p1 - p0) - (2 * v0 + v1) * T) / T**2
            c[3] = (2 * (p0 - p1) + (v0 + v1) * T) / T**3
        else:  # quintic matching position, velocity and acceleration at both ends
            d = p1 - p0
            c[1] = v0
            c[2] = 0.5 * a0
            c[3] = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
            c[4] = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
            c[5] = (12 * d - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5)
        rows = np.zeros((3 * n_j, 6))
        n = np.arange(6.0)
        rows[:n_j] = c.T
        rows[n_j : 2 * n_j, :5] = (c[1:] * n[1:, None]).T  # d/dtau
        rows[2 * n_j :, :4] = (c[2:] * (n[2:] * (n[2:] - 1))[:, None]).T
        return rows
