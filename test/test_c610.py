"""C610 codec: docs/design.md §6 byte vectors, round trips, saturation, refusals, fuzzing."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cdam_driver.c610 import (
    C610Error,
    Feedback,
    Frame,
    MultiTurn,
    check_config,
    decode_command,
    decode_feedback,
    encode_currents,
    encode_feedback,
)


@pytest.mark.parametrize(("amps", "hex_bytes"), [(1.0, "03E8"), (-1.0, "FC18"), (10.0, "2710"), (-10.0, "D8F0")])
def test_design_byte_vectors(amps: float, hex_bytes: str) -> None:
    cmd = encode_currents({1: amps})
    assert len(cmd.frames) == 1
    f = cmd.frames[0]
    assert f.arbitration_id == 0x200 and not f.is_extended_id
    assert f.data == bytes.fromhex(hex_bytes + "000000000000")
    assert not cmd.saturated


def test_esc_slots_and_command_ids() -> None:
    cmd = encode_currents({2: 1.0, 4: -1.0, 6: 10.0})
    by_id = {f.arbitration_id: f.data for f in cmd.frames}
    assert by_id[0x200] == bytes.fromhex("0000 03E8 0000 FC18".replace(" ", ""))
    assert by_id[0x1FF] == bytes.fromhex("0000 2710 0000 0000".replace(" ", ""))


def test_saturation_is_reported() -> None:
    cmd = encode_currents({1: 12.5, 2: -30.0, 3: 9.9994})
    assert cmd.saturated == {1, 2}
    assert struct.unpack(">4h", cmd.frames[0].data) == (10000, -10000, 9999, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_current_refused(bad: float) -> None:
    with pytest.raises(C610Error, match="not finite"):
        encode_currents({1: bad})


@given(st.dictionaries(st.integers(1, 8), st.integers(-10000, 10000), min_size=1))
def test_command_round_trip(ma: dict[int, int]) -> None:
    cmd = encode_currents({k: v / 1000.0 for k, v in ma.items()})
    decoded: dict[int, int] = {}
    for f in cmd.frames:
        decoded.update(decode_command(f))
    for k, v in ma.items():
        assert decoded[k] == v
    assert all(v == 0 for k, v in decoded.items() if k not in ma)


@given(st.integers(1, 8), st.integers(0, 8191), st.integers(-32768, 32767), st.integers(-32768, 32767))
def test_feedback_round_trip(esc: int, angle: int, rpm: int, current: int) -> None:
    fb = Feedback(esc, angle, rpm, current)
    frame = encode_feedback(fb)
    assert frame.arbitration_id == 0x200 + esc and len(frame.data) == 8
    assert decode_feedback(frame, range(1, 9)) == fb


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (Frame(0x201, bytes(6)), "DLC 6, expected 8"),
        (Frame(0x201, bytes(8), is_extended_id=True), "extended"),
        (Frame(0x201, bytes(8), is_remote_frame=True), "remote frame"),
        (Frame(0x201, bytes(8), is_error_frame=True), "error frame"),
        (Frame(0x203, bytes(8)), "not feedback from a configured ESC"),
        (Frame(0x123, bytes(8)), "not feedback from a configured ESC"),
        (Frame(0x201, bytes.fromhex("FFFF000000000000")), "outside 0-8191"),
    ],
)
def test_feedback_refusals(frame: Frame, message: str) -> None:
    with pytest.raises(C610Error, match=message):
        decode_feedback(frame, (1, 2))


@given(st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.booleans(), st.booleans(), st.booleans())
def test_fuzz_frames_only_raise_codec_errors(arb: int, data: bytes, ext: bool, rtr: bool, err: bool) -> None:
    frame = Frame(arb, data, is_extended_id=ext, is_remote_frame=rtr, is_error_frame=err)
    for fn in (lambda f: decode_feedback(f, (1, 2)), decode_command):
        try:
            fn(frame)
        except C610Error:
            pass


def test_config_rules() -> None:
    assert check_config([1, 2]) == (1, 2)
    with pytest.raises(C610Error, match="not a C610 ID"):
        check_config([0, 1])
    with pytest.raises(C610Error, match="duplicate"):
        check_config([1, 1])
    with pytest.raises(C610Error, match="collide with the GM6020"):
        check_config([1, 5], gm6020_ids=[1])
    assert check_config([1, 2], gm6020_ids=[1]) == (1, 2)


def test_multi_turn_wraps_at_8192() -> None:
    mt = MultiTurn()
    assert mt.update(8000) == 0.0  # first reading is the zero
    angle = 8000
    for _ in range(36 * 8192 // 100):  # one output turn forwards in 100-count steps
        angle = (angle + 100) % 8192
        mt.update(angle)
    assert mt.counts == 36 * 8192 // 100 * 100
    assert mt.update(angle) == pytest.approx(mt.counts * 2 * math.pi / (8192 * 36))
    # Backwards across the wrap.
    mt2 = MultiTurn(transmission_ratio=2.0, direction=-1)
    mt2.update(10)
    assert mt2.update(8180) == pytest.approx(22 * 2 * math.pi / (8192 * 72))
    assert mt2.velocity(60) == pytest.approx(-2 * math.pi / 72)
