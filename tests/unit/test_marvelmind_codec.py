"""The Marvelmind codec: spec §7 golden frames, CRC vectors, flag/heading/timestamp semantics,
§2.4 resynchronisation and §9.2 faults, plus property tests over arbitrary and adversarial
streams."""

from __future__ import annotations

import itertools
import math
import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.marvelmind.codec import (
    MAX_FRAME_BYTES,
    MarvelmindCodec,
    encode,
    encode_ack,
    encode_frame,
    encode_nak,
    encode_user_data,
)
from drivers.marvelmind.crc import crc16_modbus, crc16_modbus_bitwise
from drivers.marvelmind.packets import (
    KIND_STREAM,
    KIND_USER,
    Code,
    DistanceItem,
    FusedImu,
    Packet,
    Position,
    Quality,
    RawDistances,
    RawImu,
    StationaryBeacon,
    StationaryBeacons,
    Telemetry,
    UnknownPacket,
    UserPayload,
    Waypoint,
    ZoneItem,
    decode_payload,
)
from helpers.frames import E1, E1B, E2, E2_OLD, E3, E3B, E4, E4_SPEED, E5, E6, E7, E8, E9, E10, E11

H = bytes.fromhex
G = 9.80665e-3
GYRO = math.radians(0.0175)

RT_MS = 1704067200250  # 2024-01-01T00:00:00.250Z

GOLDEN: dict[str, tuple[bytes, Packet]] = {
    "E1 mm position": (E1, Position(Code.POSITION_MM, 7, 1.234, -0.567, 0.3, 0x02, 1234, 123456, 15)),
    "E1b failed measurement": (E1B, Position(Code.POSITION_MM, 7, 0.0, 0.0, 0.0, 0x03, 0x2000, 123581, 15)),
    "E2 cm position": (E2, Position(Code.POSITION_CM, 7, 1.23, -0.57, 0.3, 0x02, 0x2000, 123456, 15)),
    "E2 old firmware": (E2_OLD, Position(Code.POSITION_CM, 7, 1.23, -0.57, 0.3, 0x00, 0x2000, 6400, 0)),
    "E3 beacons cm": (E3, StationaryBeacons(Code.BEACONS_CM, (
        StationaryBeacon(1, 0.0, 0.0, 1.8), StationaryBeacon(2, 5.0, 0.0, 1.8),
        StationaryBeacon(3, 5.0, 4.0, 1.8), StationaryBeacon(4, 0.0, 4.0, 1.8)))),
    "E3b beacons mm": (E3B, StationaryBeacons(Code.BEACONS_MM, (
        StationaryBeacon(1, 0.0, 0.0, 1.8), StationaryBeacon(2, 5.0, 0.0, 1.8),
        StationaryBeacon(3, 5.0, 4.0, 1.805), StationaryBeacon(4, -0.012, 4.0, 1.8)))),
    "E4 real-time position": (E4, Position(Code.POSITION_RT, 7, 1.234, -0.567, 0.3, 0x02, 0x1E0F, RT_MS, 12)),
    "E4 with speed": (E4_SPEED, Position(Code.POSITION_RT, 7, 1.234, -0.567, 0.3, 0x02, 0x1E0F, RT_MS, 12,
                                         speed_mps=(0.25, -0.1, 0.0))),
    "E5 raw distances": (E5, RawDistances(Code.RAW_DISTANCES, 7, (
        DistanceItem(1, 2.345), DistanceItem(2, 4.012), DistanceItem(3, 5.31), DistanceItem(4, 0.0, 0x01)),
        123456, 15)),
    "E6 telemetry": (E6, Telemetry(Code.TELEMETRY, 7, 3.987, -62)),
    "E7 quality": (E7, Quality(Code.QUALITY, 7, 87, 0)),
    "E8 fused IMU": (E8, FusedImu(Code.FUSED_IMU, 7, (1.234, -0.567, 0.3), (1.0, 0.0, 0.0, 0.0),
                                  (0.1, -0.05, 0.0), (0.0, 0.0, 0.0), 123456, 0)),
    "E9 raw IMU": (E9, RawImu(Code.RAW_IMU, 7, (12 * G, -8 * G, 1002 * G), (3 * GYRO, -2 * GYRO, 1 * GYRO),
                              (150 / 1100, -30 / 1100, 420 / 980), 123456, 0)),
    "E10 waypoint": (E10, Waypoint(Code.WAYPOINT, 6, 0, 3, 250, -120, 0)),
    "E11 user payload": (E11, UserPayload(Code.USER_PAYLOAD, RT_MS, b"\x01\x02\x03\x04")),
}


def decode(data: bytes, **kwargs: bool) -> tuple[list[Packet], MarvelmindCodec]:
    codec = MarvelmindCodec(**kwargs)
    return codec.feed(data), codec


# -- CRC ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("data", "crc"), [
    (H("FF 03 10 41 00 00"), 0xC004),   # [IF] §3.4.1, printed in the PDF
    (H("FF 03 00 50 00 00"), 0x0550),   # [IF] §3.4.2.1
    (b"123456789", 0x4B37),             # CRC-16/MODBUS check value
])
def test_crc_vectors(data: bytes, crc: int) -> None:
    assert crc16_modbus(data) == crc == crc16_modbus_bitwise(data)
    assert crc16_modbus(data + crc.to_bytes(2, "little")) == 0


@given(st.binary(max_size=300))
def test_crc_table_matches_bitwise(data: bytes) -> None:
    assert crc16_modbus(data) == crc16_modbus_bitwise(data)


# -- golden frames -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(GOLDEN))
def test_golden_frame_decodes_and_encodes(name: str) -> None:
    frame, expected = GOLDEN[name]
    packets, codec = decode(frame)
    assert packets == [expected]
    assert encode(expected) == frame
    assert codec.counters.frames == {expected.code: 1}
    assert codec.counters.noise_bytes == 0 and codec.pending_bytes == 0


def test_host_frames() -> None:
    assert encode_ack(7, Code.WAYPOINT) == H("07 4A 01 02 A0 D7")
    assert encode_nak(7, Code.WAYPOINT, 6) == H("07 CA 01 02 06 7E BA")
    assert encode_user_data(b"hello") == H("00 49 00 02 05 68 65 6C 6C 6F DA 35")
    with pytest.raises(ValueError, match="128"):
        encode_user_data(bytes(129))


# -- field semantics ---------------------------------------------------------------------------
def test_heading_flags_and_units() -> None:
    e1, e1b, e2, e4 = (decode(f)[0][0] for f in (E1, E1B, E2, E4))
    assert isinstance(e1, Position) and isinstance(e1b, Position)
    assert isinstance(e2, Position) and isinstance(e4, Position)
    assert e1.valid and e1.heading_deg == pytest.approx(123.4) and not e1.pair_centre
    assert not e1b.valid and e1b.heading_deg is None and e1b.heading_rad is None
    assert e2.heading_deg is None  # bit 13: "not applicable" is None, never 0
    assert e4.heading_deg == pytest.approx(359.9) and e4.pair_centre
    assert e4.heading_rad == pytest.approx(math.radians(-0.1))  # wrapped to (-pi, pi]
    assert e1.t_device_s == pytest.approx(123.456) and not e1.realtime
    assert e4.realtime and e4.t_device_s == pytest.approx(1704067200.25)


def test_orientation_3600_is_zero_and_other_hedgehog_flag() -> None:
    p = Position(Code.POSITION_MM, 5, 0.0, 0.0, 0.0, 0x42, 3600, 0, 0)
    (decoded,), _ = decode(encode(p))
    assert isinstance(decoded, Position)
    assert decoded.heading_deg == 0.0 and decoded.about_other


@pytest.mark.parametrize("orientation", [3601, 0x0FFF, 0x1FFF, 0x1E11])
def test_orientation_beyond_a_full_turn_is_no_heading(orientation: int) -> None:
    """Decidegrees above 3600 are not a heading; wrapping 0x1FFF modulo 3600 gave 49.5°."""
    (decoded,), _ = decode(encode(Position(Code.POSITION_MM, 5, 1.0, 2.0, 0.0, 0x02, orientation, 0, 0)))
    assert isinstance(decoded, Position) and decoded.valid
    assert decoded.heading_deg is None and decoded.heading_rad is None
    assert decoded.pair_centre == bool(orientation & 0x1000)  # the other bits still count


def test_old_firmware_timestamps_are_sixty_fourths() -> None:
    (p,), _ = decode(E2_OLD)
    assert isinstance(p, Position) and p.t_device_s == pytest.approx(100.0)


def test_distances_by_address_skip_unavailable_and_empty() -> None:
    (d,), _ = decode(E5)
    assert isinstance(d, RawDistances)
    assert d.distances_m == {1: 2.345, 2: 4.012, 3: 5.31}
    assert not DistanceItem(0, 1.0).valid


def test_distances_are_unsigned_and_coordinates_signed() -> None:
    """Spec §8.15: a reader decoding distances as signed turns long ones negative."""
    payload = bytearray(E5[5:-2])
    payload[2:6] = (0x8000_0000).to_bytes(4, "little")  # first item's distance, top bit set
    (d,), _ = decode(encode_frame(KIND_STREAM, Code.RAW_DISTANCES, bytes(payload)))
    assert isinstance(d, RawDistances) and d.items[0].distance_m == pytest.approx(2**31 / 1000)
    (p,), _ = decode(E1)
    assert isinstance(p, Position) and p.y_m == pytest.approx(-0.567)


def test_unavailable_imu_parts_are_none() -> None:
    fused = FusedImu(Code.FUSED_IMU_RT, 7, None, None, (0.1, 0.0, 0.0), None, RT_MS, 0x0B)
    (decoded,), _ = decode(encode(fused))
    assert decoded == fused
    assert isinstance(decoded, FusedImu) and decoded.yaw_rad is None
    raw = RawImu(Code.RAW_IMU_RT, 7, None, (0.0, 0.0, 0.0), None, RT_MS, 0x05)
    assert decode(encode(raw))[0] == [raw]


def test_fused_yaw_from_quaternion() -> None:
    half = math.radians(30.0) / 2
    fused = FusedImu(Code.FUSED_IMU, 7, (0.0, 0.0, 0.0), (math.cos(half), 0.0, 0.0, math.sin(half)),
                     (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, 0)
    (decoded,), _ = decode(encode(fused))
    assert isinstance(decoded, FusedImu)
    assert decoded.yaw_rad == pytest.approx(math.radians(30.0), abs=1e-3)


def test_zone_item_round_trip() -> None:
    zone = ZoneItem(Code.ZONE, 1, 6, 4, 0x0A, 2, ((1.0, 2.0), (-3.5, 0.25), (0.0, 0.0), (0.0, 0.0)))
    (decoded,), _ = decode(encode(zone))
    assert decoded == zone
    assert isinstance(decoded, ZoneItem) and decoded.points_in_frame == ((1.0, 2.0), (-3.5, 0.25))


def test_unknown_code_is_skipped_and_counted() -> None:
    unknown = encode_frame(KIND_STREAM, 0x0019, b"\x01\x02\x03")
    packets, codec = decode(unknown + E1)
    assert [p.code for p in packets] == [Code.POSITION_MM]
    assert codec.counters.unknown == {0x0019: 1}
    packets, _ = decode(unknown, emit_unknown=True)
    assert packets == [UnknownPacket(KIND_STREAM, 0x0019, b"\x01\x02\x03")]


def test_malformed_beacon_maps_are_rejected() -> None:
    bad_n = encode_frame(KIND_STREAM, Code.BEACONS_CM, bytes(10))          # N != 1 + 8n
    packets, codec = decode(bad_n + E1)
    assert [p.code for p in packets] == [Code.POSITION_MM] and codec.counters.header_rejects >= 1
    mismatch = encode_frame(KIND_STREAM, Code.BEACONS_CM, b"\x02" + bytes(8))  # says 2, holds 1
    packets, codec = decode(mismatch + E1)
    assert [p.code for p in packets] == [Code.POSITION_MM] and codec.counters.malformed == 1


def test_short_fixed_size_payload_is_a_header_reject() -> None:
    short = encode_frame(KIND_STREAM, Code.POSITION_MM, bytes(20))
    packets, codec = decode(short)
    assert packets == [] and codec.counters.header_rejects == 1


def test_user_frame_codes_need_type_4a() -> None:
    assert decode(encode_frame(KIND_STREAM, Code.WAYPOINT, E10[5:-2]))[0] == []
    assert decode(encode_frame(KIND_USER, Code.POSITION_MM, E1[5:-2]))[0] == []


# -- resynchronisation (spec §2.4, §9.2) -------------------------------------------------------
@pytest.mark.parametrize("junk", [
    b"\xff", b"\xff\x47", b"\xff\x4a", b"\xff\x47\x11\x00", b"\xff\x47\x11\x00\x16",
    H("FF 47 81 00 FA"), H("FF 47 02 00 F1"), b"\x00\x13\x11\xff\xff\xff",
], ids=lambda j: j.hex())
def test_frame_after_junk_is_decoded(junk: bytes) -> None:
    """Junk that reads as a header with a large N holds the frames back until the stall."""
    packets, codec = decode(junk + E1 + E4)
    packets += codec.stall()
    assert [p.code for p in packets] == [Code.POSITION_MM, Code.POSITION_RT]
    assert codec.counters.noise_bytes == len(junk)


def test_crc_error_loses_only_that_frame() -> None:
    bad = bytearray(E1)
    bad[10] ^= 0x04
    packets, codec = decode(bytes(bad) + E4 + E6)  # the good ones in the same chunk
    assert [p.code for p in packets] == [Code.POSITION_RT, Code.TELEMETRY]
    assert codec.counters.crc_failures >= 1


@pytest.mark.parametrize("cut", [1, 5, 14, len(E4) - 1])
def test_truncated_frame_loses_only_itself(cut: int) -> None:
    packets, _ = decode(E4[:cut] + E1 + E6 + E7)
    assert [p.code for p in packets] == [Code.POSITION_MM, Code.TELEMETRY, Code.QUALITY]


def test_false_header_loses_nothing() -> None:
    """A fake big-N header holds back the frames in its claimed span until the line stalls
    (guard b) or the span fills and its CRC fails; none of them is lost."""
    codec = MarvelmindCodec()
    assert codec.feed(H("FF 47 81 00 FA")) == []
    assert codec.feed(E1) == [] and codec.feed(E6) == []  # inside the candidate's span
    assert [p.code for p in codec.stall()] == [Code.POSITION_MM, Code.TELEMETRY]
    assert codec.counters.abandoned == 1 and codec.pending_bytes == 0
    codec = MarvelmindCodec()
    assert codec.feed(H("FF 47 81 00 FA") + E1) == []
    frames = E6 * 10  # 230 bytes: the fake span (257) fills inside the ninth
    got = [p.code for i in range(0, len(frames), len(E6)) for p in codec.feed(frames[i:i + len(E6)])]
    assert got == [Code.POSITION_MM] + [Code.TELEMETRY] * 10
    assert codec.counters.crc_failures == 1 and codec.counters.abandoned == 0


#: issue 11: a 0x0280 user payload that carries a whole 0x0011 frame (hedgehog 9, x = 4.321 m)
NESTED = H("ff4a80022bfaf451c28c0100004142ff471100162a000000e1100000e803000000000000020900200000eb01"
           "7461696c5bcc")


def test_user_payload_carrying_a_frame_is_one_packet_in_every_chunking() -> None:
    (outer,), _ = decode(NESTED)
    assert isinstance(outer, UserPayload) and outer.data[2:31] == NESTED[15:44]
    assert decode(NESTED[15:44])[0][0].x_m == pytest.approx(4.321)  # type: ignore[union-attr]
    for cut in range(1, len(NESTED)):
        codec = MarvelmindCodec()
        assert codec.feed(NESTED[:cut]) + codec.feed(NESTED[cut:]) + codec.stall() == [outer], cut
    codec = MarvelmindCodec()
    assert [p for i in range(len(NESTED)) for p in codec.feed(NESTED[i:i + 1])] == [outer]
    assert codec.counters.abandoned == 0 and codec.counters.noise_bytes == 0


def test_frame_is_delivered_by_its_last_byte() -> None:
    codec = MarvelmindCodec()
    assert codec.feed(E1[:-1]) == []
    assert codec.feed(E1[-1:]) == [GOLDEN["E1 mm position"][1]]


def test_split_delivery_matches_one_shot() -> None:
    stream = b"\xff\x47" + E1 + E3 + b"\x00\xff" + E4_SPEED + E10 + E11
    expected, _ = decode(stream)
    assert len(expected) == 5
    for cut in range(1, len(stream)):
        codec = MarvelmindCodec()
        assert codec.feed(stream[:cut]) + codec.feed(stream[cut:]) == expected, cut
    codec = MarvelmindCodec()
    assert [p for i in range(len(stream)) for p in codec.feed(stream[i:i + 1])] == expected


def test_burst_of_a_hundred_frames() -> None:
    frames = [encode(Position(Code.POSITION_MM, 7, i / 1000, 0.0, 0.0, 2, 0x2000, i, 0)) for i in range(100)]
    packets, _ = decode(b"".join(frames))
    assert [p.timestamp for p in packets if isinstance(p, Position)] == list(range(100))


def test_stall_abandons_the_incomplete_candidate() -> None:
    codec = MarvelmindCodec()
    codec.feed(E1[:12])
    assert codec.pending_bytes == 12
    assert codec.stall() == [] and codec.pending_bytes == 0 and codec.counters.stalls == 1
    assert codec.counters.noise_bytes == 12
    assert codec.feed(E1[12:] + E4) == [GOLDEN["E4 real-time position"][1]]
    assert codec.stall() == [] and codec.counters.stalls == 1


def test_nmea_sentences_are_counted_not_crc_errors() -> None:
    gga = b"$GPGGA,000000.00,5001.2340,N,01000.5670,E,1,08,1.0,0.3,M,0.0,M,,*"
    body = gga[1:-1]
    checksum = 0
    for byte in body:
        checksum ^= byte
    line = gga + f"{checksum:02X}\r\n".encode()
    codec = MarvelmindCodec()
    codec.feed(line[:20])
    codec.feed(line[20:] + line)
    assert codec.counters.nmea_sentences == 2
    codec.feed(line.replace(b"*", b"*0")[:-3] + b"\r\n")  # bad checksum: not counted
    assert codec.counters.nmea_sentences == 2
    assert codec.counters.crc_failures == 0 and codec.counters.frames_total == 0
    assert [p.code for p in codec.feed(line + E1 + line)] == [Code.POSITION_MM]  # interleaved
    assert codec.counters.nmea_sentences == 4


def test_buffer_stays_bounded_on_random_input() -> None:
    rng = random.Random(1)
    codec = MarvelmindCodec()
    for _ in range(64):
        codec.feed(bytes(rng.choice((0xFF, 0x47, 0x00, rng.randrange(256))) for _ in range(4096)))
        assert codec.pending_bytes < MAX_FRAME_BYTES


# -- property tests ----------------------------------------------------------------------------
_SIZES = {Code.POSITION_CM: 16, Code.POSITION_MM: 22, Code.POSITION_RT: 26, Code.RAW_IMU: 32,
          Code.RAW_IMU_RT: 36, Code.RAW_DISTANCES: 32, Code.RAW_DISTANCES_RT: 36, Code.FUSED_IMU: 42,
          Code.FUSED_IMU_RT: 46, Code.TELEMETRY: 16, Code.QUALITY: 16, Code.WAYPOINT: 12, Code.ZONE: 37}


@st.composite
def intact_frames(draw: st.DrawFn) -> tuple[bytes, Packet]:
    """A genuine frame of any §3 code with a random payload, and what it must decode to."""
    code = draw(st.sampled_from([*_SIZES, Code.BEACONS_CM, Code.BEACONS_MM, Code.USER_PAYLOAD]))
    if code in (Code.BEACONS_CM, Code.BEACONS_MM):
        record = 8 if code == Code.BEACONS_CM else 14
        count = draw(st.integers(0, 6))
        payload = bytes([count]) + draw(st.binary(min_size=record * count, max_size=record * count))
    elif code == Code.USER_PAYLOAD:
        payload = draw(st.binary(min_size=8, max_size=40))
    else:
        extra = draw(st.binary(max_size=10)) if code in Position.CODES else b""
        payload = draw(st.binary(min_size=_SIZES[code], max_size=_SIZES[code])) + extra
    packet = decode_payload(code, payload)
    assert packet is not None
    kind = KIND_USER if code >= 0x0200 else KIND_STREAM
    return encode_frame(kind, code, payload), packet


_NOISE = st.one_of(
    st.binary(min_size=1, max_size=12),
    st.sampled_from([b"\xff", b"\xff\x47", b"\xff\x4a", b"\xff\x47\x11\x00", H("FF 47 81 00 FA"),
                     H("FF 47 02 00 F1"), H("FF 4A 80 02 FF"), b"$GPVTG,0.0,T,,M,0.0,N,0.0,K,A*0D\r\n"]),
    st.tuples(st.sampled_from([0x47, 0x4A]), st.integers(0, 0x2FF), st.integers(0, 255)).map(
        lambda t: struct.pack("<BBHB", 0xFF, *t)),  # random header, no body
)


@st.composite
def nesting_frames(draw: st.DrawFn) -> tuple[bytes, Packet]:
    """A genuine frame whose payload carries other frames, whole or cut, among random bytes
    (a 0x0280 user payload relaying Marvelmind data, or any code whose fields happen to)."""
    inner = b"".join(draw(st.lists(st.one_of(intact_frames().map(lambda f: f[0]), damaged_frames(), _NOISE),
                                   min_size=1, max_size=4)))
    code = draw(st.sampled_from([Code.USER_PAYLOAD, Code.USER_PAYLOAD, Code.POSITION_RT, Code.FUSED_IMU]))
    head = draw(st.binary(min_size=8, max_size=12))
    payload = (head + inner + draw(st.binary(max_size=8)))[:255]
    if code == Code.FUSED_IMU:  # fixed size, so the inner frames sit in its fields
        payload = (payload + bytes(42))[:42]
    elif len(payload) < _MIN_SIZE[code]:
        payload += bytes(_MIN_SIZE[code] - len(payload))
    packet = decode_payload(code, payload)
    assert packet is not None
    kind = KIND_USER if code >= 0x0200 else KIND_STREAM
    return encode_frame(kind, code, payload), packet


_MIN_SIZE = {Code.USER_PAYLOAD: 8, Code.POSITION_RT: 26, Code.FUSED_IMU: 42}


@st.composite
def damaged_frames(draw: st.DrawFn) -> bytes:
    frame, _ = draw(intact_frames())
    if draw(st.booleans()):
        cut = draw(st.integers(1, len(frame) - 1))
        return frame[:cut]
    damaged = bytearray(frame)
    damaged[draw(st.integers(0, len(frame) - 1))] ^= 1 << draw(st.integers(0, 7))
    return bytes(damaged)


_GENUINE = st.one_of(intact_frames(), intact_frames(), nesting_frames())


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2048), st.lists(st.integers(0, 4096), max_size=8))
def test_arbitrary_bytes_never_raise_and_only_valid_frames_are_accepted(data: bytes, cuts: list[int]) -> None:
    codec = MarvelmindCodec(emit_unknown=True)
    accepted = [op for chunk in _chunks(data, cuts) for op in codec.feed_with_offsets(chunk)]
    for offset, _packet in accepted:
        length = data[offset + 4]
        assert crc16_modbus(data[offset:offset + 7 + length]) == 0
    assert codec.pending_bytes < MAX_FRAME_BYTES
    codec.stall()
    assert codec.counters.bytes_in == len(data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(_GENUINE, _NOISE.map(lambda n: (n, None)), damaged_frames().map(lambda d: (d, None))),
                max_size=25),
       st.lists(st.integers(0, 8192), max_size=10))
def test_every_intact_frame_is_recovered_in_order(segments: list[tuple[bytes, Packet | None]],
                                                  cuts: list[int]) -> None:
    """Intact frames (some carrying other frames in their payload) between noise, fake
    headers, corrupted and truncated frames, delivered in arbitrary chunks and then a stall:
    all of them come out, in order, and nothing else (no damaged or inner frame)."""
    stream = bytearray()
    expected: list[Packet] = []
    for data, packet in segments:
        stream += data
        if packet is not None:
            expected.append(packet)
    codec = MarvelmindCodec()
    got = [p for chunk in _chunks(bytes(stream), cuts) for p in codec.feed(chunk)] + codec.stall()
    assert got == expected
    codec = MarvelmindCodec()
    assert codec.feed(bytes(stream)) + codec.stall() == expected


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(_GENUINE, _NOISE.map(lambda n: (n, None)), damaged_frames().map(lambda d: (d, None))),
                max_size=12),
       st.lists(st.integers(0, 4096), max_size=12), st.lists(st.integers(0, 4096), max_size=12))
def test_any_two_chunkings_give_the_same_output(segments: list[tuple[bytes, Packet | None]],
                                                cuts_a: list[int], cuts_b: list[int]) -> None:
    """Spec §9.2 split delivery, on any stream (also ones where a damaged frame precedes a
    nesting one): the output and the counters do not depend on where chunks are cut."""
    stream = b"".join(data for data, _ in segments)
    results = []
    for cuts in (cuts_a, cuts_b, list(range(len(stream)))):
        codec = MarvelmindCodec(emit_unknown=True)
        got = [op for chunk in _chunks(stream, cuts) for op in codec.feed_with_offsets(chunk)]
        results.append((got + codec.stall_with_offsets(), codec.counters.as_dict()))
    assert results[0] == results[1] == results[2]
