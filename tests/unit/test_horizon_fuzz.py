"""Property tests of the Horizon push parser and payload codecs (hypothesis)."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import ProtocolError
from drivers.husky.horizon import SOH, HorizonFrame, HorizonParser, encode_frame
from drivers.husky.horizon_messages import (
    DiffWheelSpeeds,
    Encoders,
    PowerSystem,
    SystemStatus,
    data_frame,
    decode_mcu_frame,
)

# deterministic: a random truncated frame completes into a valid one with p = 2^-16, and a
# CI run must not depend on that coin
FUZZ = settings(derandomize=True, max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

frames_st = st.builds(
    HorizonFrame,
    msg_type=st.integers(0, 0xFFFF),
    payload=st.binary(max_size=40),
    timestamp=st.integers(0, 0xFFFFFFFF),
    flags=st.integers(0, 1),
)


def chunked(data: bytes, sizes: list[int]) -> list[bytes]:
    chunks, pos = [], 0
    for size in sizes:
        if pos >= len(data):
            break
        chunks.append(data[pos:pos + size])
        pos += size
    chunks.append(data[pos:])
    return chunks


@FUZZ
@given(noise=st.binary(max_size=600), sizes=st.lists(st.integers(1, 64), max_size=40))
def test_noise_never_raises_and_counts_every_byte(noise: bytes, sizes: list[int]) -> None:
    parser = HorizonParser()
    frames = []
    for chunk in chunked(noise, sizes):
        frames += parser.feed(chunk)
    frames += parser.resync()
    parser.flush()
    c = parser.counters
    assert c.bytes_in == len(noise)
    consumed = sum(len(f.payload) + 14 for f in frames)
    assert c.skipped_bytes + consumed == len(noise)


def damaged(frame: bytes, how: int, where: int) -> bytes:
    """A corrupted copy of ``frame`` (how: 0 flip a byte, 1 truncate, 2 a fake header)."""
    if how == 0:
        i = where % len(frame)
        return frame[:i] + bytes([frame[i] ^ 0x5A]) + frame[i + 1:]
    if how == 1:
        return frame[: max(1, where % len(frame))]
    length = 11 + where % 200
    return bytes([SOH, length, 0xFF - length]) + frame[3: 3 + where % 9]


segment_st = st.one_of(
    st.tuples(st.just("noise"), st.binary(max_size=30), st.just(0), st.just(0)),
    st.tuples(st.just("bad"), frames_st.map(HorizonFrame.encode), st.integers(0, 2), st.integers(0, 10_000)),
)


@FUZZ
@given(
    good=st.lists(frames_st, min_size=1, max_size=8),
    junk=st.lists(st.lists(segment_st, max_size=3), min_size=9, max_size=9),
    sizes=st.lists(st.integers(1, 50), max_size=60),
    soh_noise=st.booleans(),
)
def test_intact_frames_among_junk_are_all_recovered(good: list[HorizonFrame], junk: list[list[tuple[str, bytes, int,
                                                    int]]], sizes: list[int], soh_noise: bool) -> None:
    stream = bytearray()
    for i, frame in enumerate(good):
        for kind, data, how, where in junk[i]:
            stream += data if kind == "noise" else damaged(data, how, where)
            if soh_noise:
                stream.append(SOH)
        stream += frame.encode()
    parser = HorizonParser()
    out: list[HorizonFrame] = []
    for chunk in chunked(bytes(stream), sizes):
        out += parser.feed(chunk)
    while parser.pending:  # the line went quiet: what a fake header held back comes out
        out += parser.resync()
    assert out == good


@FUZZ
@given(frame=frames_st)
def test_frame_round_trip_byte_at_a_time(frame: HorizonFrame) -> None:
    parser = HorizonParser()
    out = []
    for byte in frame.encode():
        out += parser.feed(bytes([byte]))
    assert out == [frame] and parser.pending == 0
    assert encode_frame(frame.msg_type, frame.payload, timestamp=frame.timestamp, flags=frame.flags) == frame.encode()


speed_st = st.floats(-327.0, 327.0, allow_nan=False)


@FUZZ
@given(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=0, max_size=6), st.data())
def test_encoders_round_trip(travel: list[int], data: st.DataObject) -> None:
    speeds = data.draw(st.lists(st.integers(-(2**15), 2**15 - 1), min_size=len(travel), max_size=len(travel)))
    message = Encoders(tuple(travel), tuple(speeds))
    assert decode_mcu_frame(data_frame(message)) == message


@FUZZ
@given(speed_st, speed_st, speed_st, speed_st)
def test_wheel_speeds_quantise_within_one_lsb(left: float, right: float, la: float, ra: float) -> None:
    decoded = DiffWheelSpeeds.decode(DiffWheelSpeeds(left, right, la, ra).encode())
    for sent, got in zip((left, right, la, ra), (decoded.left_mps, decoded.right_mps, decoded.left_accel_mps2,
                                                 decoded.right_accel_mps2), strict=True):
        assert abs(sent - got) < 0.0100001 and abs(got) <= abs(sent) + 1e-9  # truncation toward zero


@FUZZ
@given(st.integers(0, 2**32 - 1), st.lists(speed_st, max_size=5), st.lists(speed_st, max_size=5),
       st.lists(speed_st, max_size=5))
def test_system_status_round_trip(uptime: int, volts: list[float], amps: list[float], temps: list[float]) -> None:
    message = SystemStatus(uptime, tuple(volts), tuple(amps), tuple(temps))
    decoded = decode_mcu_frame(data_frame(message))
    assert isinstance(decoded, SystemStatus) and decoded.uptime_ms == uptime
    assert len(decoded.voltages_v) == len(volts) and len(decoded.temperatures_c) == len(temps)


@FUZZ
@given(st.binary(max_size=30), st.sampled_from([0x8001, 0x8002, 0x8003, 0x8004, 0x8005, 0x8010, 0x8200, 0x8800]))
def test_payload_decoders_only_raise_protocol_error(payload: bytes, msg_type: int) -> None:
    with contextlib.suppress(ProtocolError):  # anything else propagates and fails
        decode_mcu_frame(HorizonFrame(msg_type, payload))


def test_power_system_length_mismatch_rejected() -> None:
    with pytest.raises(ValueError):
        PowerSystem((0.5,), (1, 2), (0,))
