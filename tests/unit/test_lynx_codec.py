"""Lynx CAN codec (spec §9.3): the worked frames of §9.5 byte for byte, round-trips, fuzzing;
and the A300 body -> wheel demand mapping (§9.4) that produces those frames."""

from __future__ import annotations

import dataclasses
import math
import struct

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.errors import ProtocolError
from drivers.husky.a300 import A300Params, command_sides, wheel_demands
from drivers.husky.lynx import (
    CalibrationCancel,
    CalibrationIteration,
    CalibrationOffset,
    CalibrationRequest,
    DataRequest,
    Debug,
    Feedback,
    FeedbackIndex,
    FirmwareVersion,
    LynxApi,
    LynxFrame,
    MotorProtection,
    OtherFrame,
    ProtectionState,
    StatusFlags,
    StatusIndex,
    SystemProtection,
    Temperature,
    VelocityDemand,
    can_id,
    decode,
    encode,
    split_id,
)
from drivers.husky.slcan import from_slcan, to_slcan
from drivers.types import VelocityCommand

R_M = 0.1625

# spec §9.5: (frame, 29-bit ID, data, SLCAN line)
GOLDEN: list[tuple[LynxFrame, int, str, str]] = [
    (VelocityDemand(101, 0.5 / R_M), 0x003035E5, "4F EC 44 40", "T003035E544FEC4440\r"),
    (VelocityDemand(103, -0.5 / R_M), 0x003035E7, "4F EC 44 C0", "T003035E744FEC44C0\r"),
    (VelocityDemand(101, 0.0), 0x003035E5, "00 00 00 00", "T003035E5400000000\r"),
    (SystemProtection(101, ProtectionState.NORMAL), 0x00600065, "00", "T00600065100\r"),
    (Feedback(102, FeedbackIndex.VELOCITY_RADPS, 3.0), 0x00380066, "02 00 00 40 40", "T0038006650200004040\r"),
    (FirmwareVersion(104, 1, 0, 1), 0x003800E8, "00 00 01 00 01", "T003800E850000010001\r"),
]


@pytest.mark.parametrize(("frame", "arbitration_id", "data", "slcan"), GOLDEN)
def test_golden_frames_encode_byte_for_byte(frame: LynxFrame, arbitration_id: int, data: str, slcan: str) -> None:
    message = encode(frame)
    assert message.is_extended_id
    assert message.arbitration_id == arbitration_id
    assert bytes(message.data) == bytes.fromhex(data)
    assert message.dlc == len(bytes.fromhex(data))
    assert to_slcan(message) == slcan


@pytest.mark.parametrize(("frame", "arbitration_id", "data", "slcan"), GOLDEN)
def test_golden_frames_decode(frame: LynxFrame, arbitration_id: int, data: str, slcan: str) -> None:
    decoded = decode(from_slcan(slcan))
    expected = frame
    if isinstance(frame, VelocityDemand):  # the wire carries float32
        expected = VelocityDemand(frame.node_id, struct.unpack("<f", struct.pack("<f", frame.velocity_radps))[0])
    assert decoded == expected
    assert decode(can.Message(arbitration_id=arbitration_id, is_extended_id=True,
                              data=bytes.fromhex(data))) == expected


def test_body_command_gives_the_golden_wheel_frames() -> None:
    """0.5 m/s forward: +3.0769 rad/s on the left nodes, the right ones reversed (§9.4, §9.5)."""
    demands = wheel_demands(command_sides(VelocityCommand(0.5, 0.0), A300Params()), A300Params())
    frames = {d.node_id: encode(d) for d in demands}
    assert sorted(frames) == [101, 102, 103, 104]
    assert to_slcan(frames[101]) == "T003035E544FEC4440\r"
    assert to_slcan(frames[103]) == "T003035E744FEC44C0\r"
    assert bytes(frames[102].data) == bytes(frames[101].data)
    assert bytes(frames[104].data) == bytes(frames[103].data)


def test_turn_in_place_signs_and_zero_is_positive_zero() -> None:
    params = A300Params()
    demands = {d.node_id: d.velocity_radps for d in wheel_demands(command_sides(VelocityCommand(0.0, 1.0), params),
                                                                  params)}
    # counter-clockwise: left wheels backwards, right forwards; the right motors are mounted
    # reversed, so every motor turns the same way
    expected = -(1.0 * 0.562 * 1.75 / 2) / R_M
    assert demands == pytest.approx({101: expected, 102: expected, 103: expected, 104: expected})
    stopped = wheel_demands(command_sides(VelocityCommand(0.0, 0.0), params), params)
    assert all(bytes(encode(d).data) == b"\x00\x00\x00\x00" for d in stopped)  # never -0.0


def test_limits_deadband_and_curvature() -> None:
    params = A300Params(max_linear_mps=1.0, max_angular_radps=2.0)
    sides = command_sides(VelocityCommand(5.0, 0.0), params)
    assert (sides.left_mps, sides.right_mps) == (1.0, 1.0)
    sides = command_sides(VelocityCommand(1.0, 1.0), params)
    assert max(abs(sides.left_mps), abs(sides.right_mps)) == pytest.approx(1.0)
    # ratio kept: the same curvature, slower
    unclamped = (1.0 - 0.562 * 1.75 / 2) / (1.0 + 0.562 * 1.75 / 2)
    assert sides.left_mps / sides.right_mps == pytest.approx(unclamped)
    tiny = wheel_demands(command_sides(VelocityCommand(0.001, 0.0), params), params)
    assert all(d.velocity_radps == 0.0 for d in tiny)  # |w| < 0.01 rad/s is sent as 0
    nan = command_sides(VelocityCommand(math.nan, 0.0), params)
    assert (nan.left_mps, nan.right_mps) == (0.0, 0.0)


def test_id_rule() -> None:
    assert can_id(LynxApi.VELOCITY_DEMAND, 101) == (0x606B << 7) | 101
    assert split_id(0x003800E8) == (LynxApi.STATUS, 104)
    with pytest.raises(ValueError):
        can_id(LynxApi.FEEDBACK, 128)
    with pytest.raises(ValueError):
        can_id(1 << 22, 1)


@pytest.mark.parametrize("bad", [
    VelocityDemand(101, math.nan), VelocityDemand(101, math.inf), VelocityDemand(101, 1e39),
    VelocityDemand(200, 1.0), StatusFlags(101, StatusIndex.ERROR_FLAGS, 1 << 32),
    StatusFlags(101, StatusIndex.MOTOR_TEMPERATURE, 1), Temperature(101, StatusIndex.VERSION, 1.0),
    Feedback(101, 256, 1.0), Debug(101, 0, b"\x00"), CalibrationIteration(101, 70000),
    FirmwareVersion(101, 256, 0, 0), OtherFrame(101, 0x9000, bytes(9)),
])
def test_encode_rejects_values_that_do_not_fit(bad: LynxFrame) -> None:
    with pytest.raises(ValueError):
        encode(bad)


def _msg(arbitration_id: int, data: bytes, *, extended: bool = True, **kwargs: bool) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=data, **kwargs)


@pytest.mark.parametrize(("message", "fragment"), [
    (_msg(0x003035E5, b"\x00\x00\x00"), "DLC 3, expected 4"),
    (_msg(0x00380066, b"\x02\x00\x00\x40"), "DLC 4, expected 5"),
    (_msg(0x003800E8, b"\x07\x00\x00\x00\x00"), "unknown index 7"),
    (_msg(can_id(LynxApi.PROTECTION_MOTOR_STATE, 101), b"\x04"), "not 0..3"),
    (_msg(can_id(LynxApi.CALIBRATION_REQUEST, 101), b"\x01"), "expected 0"),
    (_msg(0x123, b"\x00", extended=False), "extended"),
    (_msg(0x003035E5, b"", is_remote_frame=True), "extended"),
    (_msg(0x003035E5, b"", is_error_frame=True), "extended"),
])
def test_decode_rejects_malformed_frames(message: can.Message, fragment: str) -> None:
    with pytest.raises(ProtocolError, match=fragment):
        decode(message)


def test_decode_requests_and_other_apis() -> None:
    assert decode(_msg(can_id(LynxApi.FEEDBACK, 102), b"")) == DataRequest(102, LynxApi.FEEDBACK)
    gains = decode(_msg(can_id(LynxApi.SPEED_GAINS, 102), b"\x01\x02"))
    assert gains == OtherFrame(102, LynxApi.SPEED_GAINS, b"\x01\x02")
    assert decode(_msg(can_id(0x1234, 5), b"\xff")) == OtherFrame(5, 0x1234, b"\xff")
    assert decode(_msg(can_id(LynxApi.CALIBRATION_CANCEL, 7), b"")) == CalibrationCancel(7)
    assert FirmwareVersion(1, 1, 2, 3, build=1).debug_build


# -- properties ---------------------------------------------------------------------------------
nodes = st.integers(0, 0x7F)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
u32 = st.integers(0, 0xFFFFFFFF)
frames: st.SearchStrategy[LynxFrame] = st.one_of(
    st.builds(VelocityDemand, nodes, f32),
    st.builds(Feedback, nodes, st.integers(0, 255), f32),
    st.builds(FirmwareVersion, nodes, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255),
              st.integers(0, 255)),
    st.builds(Temperature, nodes, st.sampled_from([StatusIndex.MOTOR_TEMPERATURE, StatusIndex.MCU_TEMPERATURE,
                                                   StatusIndex.PCB_TEMPERATURE]), f32),
    st.builds(StatusFlags, nodes, st.sampled_from([StatusIndex.STATUS_FLAGS, StatusIndex.WARNING_FLAGS,
                                                   StatusIndex.ERROR_FLAGS]), u32),
    st.builds(Debug, nodes, st.integers(0, 255), st.binary(min_size=4, max_size=4)),
    st.builds(CalibrationRequest, nodes), st.builds(CalibrationCancel, nodes),
    st.builds(CalibrationIteration, nodes, st.integers(0, 0xFFFF)), st.builds(CalibrationOffset, nodes, f32),
    st.builds(SystemProtection, nodes, st.sampled_from(ProtectionState)),
    st.builds(MotorProtection, nodes, st.sampled_from(ProtectionState)),
    st.builds(DataRequest, nodes, st.sampled_from([LynxApi.FEEDBACK, LynxApi.STATUS, LynxApi.VELOCITY_DEMAND])),
    st.builds(OtherFrame, nodes, st.sampled_from([LynxApi.FLUX_GAINS, LynxApi.BOOT_DATA, 0x1234]),
              st.binary(max_size=8)),
)


@given(frames)
def test_round_trip(frame: LynxFrame) -> None:
    message = encode(frame)
    assert decode(message) == frame
    assert decode(from_slcan(to_slcan(message))) == frame


@given(st.integers(0, (1 << 29) - 1), st.booleans(), st.binary(max_size=8), st.booleans())
def test_decode_never_raises_anything_but_protocol_error(arbitration_id: int, extended: bool, data: bytes,
                                                          remote: bool) -> None:
    if not extended:
        arbitration_id &= 0x7FF
    message = can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=b"" if remote else data,
                          dlc=len(data), is_remote_frame=remote)
    try:
        frame = decode(message)
    except ProtocolError:
        return
    assert frame.node_id == arbitration_id & 0x7F
    floats = [getattr(frame, f.name) for f in dataclasses.fields(frame) if isinstance(getattr(frame, f.name), float)]
    if all(math.isfinite(x) for x in floats) and not isinstance(frame, DataRequest):
        assert bytes(encode(frame).data) == data  # what decodes re-encodes to the same bytes


@given(st.text(max_size=30))
def test_slcan_parser_never_raises_anything_but_protocol_error(line: str) -> None:
    try:
        message = from_slcan(line)
    except ProtocolError:
        return
    assert to_slcan(message).rstrip("\r").upper() == line.rstrip("\r").upper()
