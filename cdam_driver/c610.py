"""RoboMaster C610 (M2006 P36) CAN protocol, as a pure codec: bytes in, numbers out.

No python-can here: a `Frame` is the codec's own view of a classic CAN frame, so the codec is
tested without a bus and the driver converts at its edge (docs/design.md §6):

* command 0x200 → ESC IDs 1–4, 0x1FF → IDs 5–8; ESC k uses bytes 2(k−1) (high) and 2(k−1)+1
  (low), int16 big-endian, −10000…10000 ↔ −10…10 A (1 mA per unit);
* feedback 0x200 + ESC ID: bytes 0–1 rotor angle uint16 0…8191 (one rotor turn, before the
  36:1 gearbox), 2–3 rotor speed int16 rpm, 4–5 torque current int16 mA, 6–7 unused.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

COUNTS_PER_TURN = 8192  # rotor encoder counts per rotor turn
GEAR_RATIO = 36.0  # M2006 P36 gearbox
TORQUE_CONSTANT = 0.18  # N·m/A at the M2006 P36's output shaft
CURRENT_LIMIT = 10.0  # A, the C610's
# The largest cable reduction (joint torque per motor output torque) the driver accepts.
MAX_TRANSMISSION = 10.0
MAX_CURRENT_MA = 10_000
COMMAND_ID_LOW = 0x200  # ESC IDs 1–4
COMMAND_ID_HIGH = 0x1FF  # ESC IDs 5–8
FEEDBACK_BASE = 0x200
ESC_IDS = range(1, 9)
COMMAND_IDS = (COMMAND_ID_LOW, COMMAND_ID_HIGH)

# The M2006 P36's units through the C610, converted here and nowhere else: the driver, the CAN
# plant simulator and the offline rig all use these.
CURRENT_STEP = 1e-3  # A per unit of a command's or a feedback frame's current (1 mA)
# One rotor count, and one rotor rpm, at the gearbox's output shaft [rad], [rad/s].
OUTPUT_RAD_PER_COUNT = 2.0 * math.pi / (COUNTS_PER_TURN * GEAR_RATIO)
OUTPUT_RAD_S_PER_RPM = 2.0 * math.pi / 60.0 / GEAR_RATIO


def to_milliamps(amps: float) -> int:
    """A current [A] in the frames' units (mA, rounded to the nearest step)."""
    return round(amps * 1000.0)


def from_milliamps(ma: int) -> float:
    """A frame's current [mA] in amperes."""
    return ma * CURRENT_STEP


def current_for_torque(tau: float, torque_constant: float, ratio: float = 1.0, direction: int = 1) -> float:
    """The current [A] that gives joint torque `tau` [N·m] through a cable of reduction `ratio`
    (joint torque per motor output torque), with the motor mounted `direction` (±1)."""
    return direction * tau / (torque_constant * ratio)


def torque_of_current(amps: float, torque_constant: float, ratio: float = 1.0, direction: int = 1) -> float:
    """The joint torque [N·m] of a motor current [A]: the inverse of `current_for_torque`."""
    return direction * amps * torque_constant * ratio


class C610Error(ValueError):
    """A frame or configuration the codec refuses; the message says what and why, `reason` is a
    short category for counting (dlc, extended, remote, error_frame, unknown_id, range, config,
    value)."""

    def __init__(self, message: str, reason: str = "value") -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Frame:
    """One CAN frame as the codec sees it, free of python-can."""

    arbitration_id: int
    data: bytes
    is_extended_id: bool = False
    is_remote_frame: bool = False
    is_error_frame: bool = False


@dataclass(frozen=True)
class Feedback:
    """One C610 feedback frame decoded: rotor angle [counts], rotor speed [rpm], current [mA]."""

    esc_id: int
    angle: int  # rotor counts 0…8191
    rpm: int  # rotor speed
    current_ma: int


@dataclass(frozen=True)
class CommandFrames:
    """The command frames for a set of ESC currents, and which of those were clipped."""

    frames: tuple[Frame, ...]
    saturated: frozenset[int]  # ESC IDs whose request exceeded ±10 A and was clipped


def check_config(esc_ids: Iterable[int], gm6020_ids: Iterable[int] = ()) -> tuple[int, ...]:
    """Validate the ESC IDs on the bus. C610 IDs 5–8 share command 0x1FF and feedback
    0x205–0x208 with GM6020 motors, so a bus with both is refused."""
    ids = tuple(esc_ids)
    if not ids:
        raise C610Error("esc_ids: at least one ESC ID is needed", "config")
    for i in ids:
        if isinstance(i, bool) or not isinstance(i, int) or i not in ESC_IDS:
            raise C610Error(f"esc_ids: {i!r} is not a C610 ID (1-8)", "config")
    if len(set(ids)) != len(ids):
        raise C610Error(f"esc_ids: duplicate IDs in {list(ids)}", "config")
    gm = tuple(gm6020_ids)
    high = [i for i in ids if i >= 5]
    if gm and high:
        raise C610Error(
            f"esc_ids: C610 IDs {high} use command 0x1FF and feedback 0x205-0x208, which collide with the "
            f"GM6020 motors {list(gm)} on this bus; use C610 IDs 1-4",
            "config",
        )
    return ids


def encode_currents(currents_a: Mapping[int, float]) -> CommandFrames:
    """Command frames for per-ESC currents [A]. Non-finite requests are refused; requests beyond
    ±10 A are clipped and reported in `saturated`. ESCs not named get 0 A in their frame."""
    slots = {COMMAND_ID_LOW: [0, 0, 0, 0], COMMAND_ID_HIGH: [0, 0, 0, 0]}
    used: set[int] = set()
    saturated = set()
    for esc, amps in currents_a.items():
        if esc not in ESC_IDS:
            raise C610Error(f"ESC ID {esc!r} is outside 1-8")
        a = float(amps)
        if not math.isfinite(a):
            raise C610Error(f"ESC {esc}: current {amps!r} is not finite")
        ma = to_milliamps(a)
        if abs(ma) > MAX_CURRENT_MA:
            saturated.add(esc)
            ma = MAX_CURRENT_MA if ma > 0 else -MAX_CURRENT_MA
        cid = COMMAND_ID_LOW if esc <= 4 else COMMAND_ID_HIGH
        used.add(cid)
        slots[cid][(esc - 1) % 4] = ma
    frames = tuple(
        Frame(cid, struct.pack(">4h", *slots[cid])) for cid in (COMMAND_ID_LOW, COMMAND_ID_HIGH) if cid in used
    )
    return CommandFrames(frames, frozenset(saturated))


def decode_command(frame: Frame) -> dict[int, int]:
    """Per-ESC current [mA] of a command frame (what an ESC reads; used by the plant simulator)."""
    _check_classic(frame)
    if frame.arbitration_id not in (COMMAND_ID_LOW, COMMAND_ID_HIGH):
        raise C610Error(f"id 0x{frame.arbitration_id:03X} is not a C610 command (0x200, 0x1FF)", "unknown_id")
    first = 1 if frame.arbitration_id == COMMAND_ID_LOW else 5
    return {first + k: v for k, v in enumerate(struct.unpack(">4h", frame.data))}


def encode_feedback(fb: Feedback) -> Frame:
    """The CAN frame a C610 sends for `fb` (what the simulated rig plays); C610Error for values out
    of range."""
    if fb.esc_id not in ESC_IDS or not 0 <= fb.angle < COUNTS_PER_TURN:
        raise C610Error(f"feedback out of range: {fb}")
    return Frame(FEEDBACK_BASE + fb.esc_id, struct.pack(">Hhh2x", fb.angle, fb.rpm, fb.current_ma))


def decode_feedback(frame: Frame, esc_ids: Iterable[int]) -> Feedback:
    """Feedback of one of the configured ESCs; anything else is refused with the reason."""
    _check_classic(frame)
    esc = frame.arbitration_id - FEEDBACK_BASE
    if esc not in set(esc_ids):
        raise C610Error(f"id 0x{frame.arbitration_id:03X} is not feedback from a configured ESC", "unknown_id")
    angle, rpm, current = struct.unpack(">Hhh", frame.data[:6])
    if angle >= COUNTS_PER_TURN:
        raise C610Error(f"id 0x{frame.arbitration_id:03X}: rotor angle {angle} is outside 0-8191", "range")
    return Feedback(esc, angle, rpm, current)


def _check_classic(frame: Frame) -> None:
    if frame.is_error_frame:
        raise C610Error("error frame", "error_frame")
    if frame.is_remote_frame:
        raise C610Error(f"id 0x{frame.arbitration_id:03X}: remote frame", "remote")
    if frame.is_extended_id:
        raise C610Error(f"id 0x{frame.arbitration_id:08X}: extended (29-bit) id; the C610 uses 11-bit ids", "extended")
    if len(frame.data) != 8:
        raise C610Error(f"id 0x{frame.arbitration_id:03X}: DLC {len(frame.data)}, expected 8", "dlc")


class MultiTurn:
    """Unwraps the rotor angle across turns (8192 counts per turn, not 8191) and converts it to
    the joint: θ_joint = direction · counts / 8192 · 2π / (36 · transmission_ratio).
    The first sample is the zero: the rotor encoder is not absolute."""

    def __init__(self, transmission_ratio: float = 1.0, direction: int = 1) -> None:
        if not (math.isfinite(transmission_ratio) and transmission_ratio > 0):
            raise C610Error(f"transmission_ratio must be > 0, got {transmission_ratio!r}")
        if direction not in (1, -1):
            raise C610Error(f"direction must be 1 or -1, got {direction!r}")
        self._scale = direction * 2.0 * math.pi / (COUNTS_PER_TURN * GEAR_RATIO * transmission_ratio)
        self._rpm_scale = direction * 2.0 * math.pi / 60.0 / (GEAR_RATIO * transmission_ratio)
        self._last: int | None = None
        self.counts = 0

    def update(self, angle: int) -> float:
        """Joint angle [rad] after a new rotor angle reading (moves of < half a turn per sample)."""
        if self._last is not None:
            delta = (angle - self._last + COUNTS_PER_TURN // 2) % COUNTS_PER_TURN - COUNTS_PER_TURN // 2
            self.counts += delta
        self._last = angle
        return self.counts * self._scale

    def velocity(self, rpm: int) -> float:
        """Joint velocity [rad/s] from the rotor speed."""
        return rpm * self._rpm_scale

    def home(self) -> None:
        """Make the current position the zero."""
        self.counts = 0
