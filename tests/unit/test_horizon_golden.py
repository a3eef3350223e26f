"""Horizon codec against the worked frames of spec §7 (host->MCU byte for byte) and §3."""

from __future__ import annotations

import binascii
import math

import pytest

from drivers.errors import ProtocolError
from drivers.husky.crc import crc16, crc16_table, crc16_table_driven
from drivers.husky.horizon import HorizonFrame, HorizonParser, decode_frame, encode_frame
from drivers.husky.horizon_messages import (
    FREQ_UNSUBSCRIBE,
    Ack,
    AckResult,
    DiffWheelSpeeds,
    Encoders,
    FirmwareInfo,
    MaxAccel,
    MaxSpeed,
    MessageType,
    PlatformInfo,
    PowerSystem,
    Request,
    SafetyFlag,
    SafetySystem,
    SystemStatus,
    UnknownData,
    ack_frame,
    data_frame,
    decode_host_frame,
    decode_mcu_frame,
    message_name,
    to_fixed,
)
from helpers.frames import ACK_BAD_TYPE, ACK_OK, FRAME_H, FRAME_J, FRAME_K


def hexbytes(text: str) -> bytes:
    return bytes.fromhex(text)


HOST_FRAMES = [
    ("a", DiffWheelSpeeds(0.5, 0.5, 1.0, 1.0), "AA 13 EC 00 00 00 00 00 00 00 02 55 32 00 32 00 64 00 64 00 EA AA"),
    ("b", DiffWheelSpeeds(-0.3, 0.3, 3.0, 3.0), "AA 13 EC 00 00 00 00 00 00 00 02 55 E2 FF 1E 00 2C 01 2C 01 BE 4F"),
    ("c", DiffWheelSpeeds(0.0, 0.0, 1.0, 1.0), "AA 13 EC 00 00 00 00 00 00 00 02 55 00 00 00 00 64 00 64 00 5C C7"),
    ("d", DiffWheelSpeeds(0.29, 0.29, 1.0, 1.0), "AA 13 EC 00 00 00 00 00 00 00 02 55 1C 00 1C 00 64 00 64 00 38 FA"),
    ("e", Request(MessageType.DATA_ENCODER, 10), "AA 0D F2 00 00 00 00 00 00 00 48 55 0A 00 B7 AC"),
    ("f1", Request(MessageType.DATA_ENCODER, 0), "AA 0D F2 00 00 00 00 00 00 00 48 55 00 00 7C 43"),
    ("f2", Request(MessageType.DATA_ENCODER, FREQ_UNSUBSCRIBE), "AA 0D F2 00 00 00 00 00 00 00 48 55 FF FF 73 5E"),
    ("f3", Request(MessageType.DATA_SAFETY_SYSTEM, 0), "AA 0D F2 00 00 00 00 00 00 10 40 55 00 00 E5 C2"),
    ("g1", MaxSpeed(1.0, 1.0), "AA 0F F0 00 00 00 00 00 00 10 02 55 64 00 64 00 3B D3"),
    ("g2", MaxAccel(5.0, 5.0), "AA 0F F0 00 00 00 00 00 00 11 02 55 F4 01 F4 01 3F 92"),
]



def test_crc_check_value_and_table() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert crc16_table_driven(b"123456789") == 0x29B1
    table = crc16_table()
    assert len(table) == 256 and table[1] == 0x1021 and table[255] == 0x1EF0
    data = bytes(range(256)) * 3
    assert crc16(data) == crc16_table_driven(data) == binascii.crc_hqx(data, 0xFFFF)


@pytest.mark.parametrize(("label", "message", "wire"), HOST_FRAMES, ids=[h[0] for h in HOST_FRAMES])
def test_host_frames_byte_for_byte(label: str, message: DiffWheelSpeeds | Request | MaxSpeed, wire: str) -> None:
    assert message.frame().encode() == hexbytes(wire)
    # and the fake MCU's decoder reads it back
    decoded = decode_host_frame(decode_frame(hexbytes(wire)))
    assert decoded == decode_host_frame(message.frame())


def test_truncation_toward_zero_and_negative() -> None:
    assert to_fixed(0.29, 100.0) == 28
    assert to_fixed(-0.29, 100.0) == -28
    assert to_fixed(-0.3, 100.0) == -30


def test_fixed_point_clamps_before_packing() -> None:
    frame = DiffWheelSpeeds(400.0, -400.0, math.inf, -math.inf).frame()
    decoded = DiffWheelSpeeds.decode(frame.payload)
    assert decoded == DiffWheelSpeeds(327.67, -327.68, 327.67, -327.68)
    assert to_fixed(3e9, 1000.0, bits=32) == 2**31 - 1
    with pytest.raises(ValueError, match="NaN"):
        DiffWheelSpeeds(math.nan, 0.0).encode()


def test_encoder_frame_h() -> None:
    frame = decode_frame(hexbytes(FRAME_H))
    assert frame.msg_type == 0x8800 and frame.timestamp == 123456
    message = decode_mcu_frame(frame)
    assert isinstance(message, Encoders)
    assert message.travel_m == (1.234, -0.5) and message.speed_mps == (0.5, -0.25)
    assert data_frame(message, 123456).encode() == hexbytes(FRAME_H)


def test_safety_frame_j() -> None:
    frame = decode_frame(hexbytes(FRAME_J))
    message = decode_mcu_frame(frame)
    assert isinstance(message, SafetySystem) and frame.timestamp == 5000
    assert message.flags == 0x0008 and message.has(SafetyFlag.ESTOP)
    assert message.named == {"timeout": False, "lockout": False, "estop": True, "cci": False,
                             "no_battery": False, "current_limit": False}
    assert data_frame(message, 5000).encode() == hexbytes(FRAME_J)


def test_system_status_frame_k() -> None:
    frame = decode_frame(hexbytes(FRAME_K))
    message = decode_mcu_frame(frame)
    assert message == SystemStatus(60000, (25.61, 25.40, 25.38), (1.20, 0.55, 0.60), (31.5, 32.0, 29.25, 30.0))
    assert data_frame(message, 60000).encode() == hexbytes(FRAME_K)


def test_acks_i() -> None:
    sent = DiffWheelSpeeds(0.5, 0.5, 1.0, 1.0).frame()
    assert ack_frame(sent).encode() == hexbytes(ACK_OK)
    assert decode_mcu_frame(decode_frame(hexbytes(ACK_OK))) == Ack(0x0200, AckResult.OK)
    bad = decode_mcu_frame(decode_frame(hexbytes(ACK_BAD_TYPE)))
    assert bad == Ack(0x0203, AckResult.BAD_TYPE) and isinstance(bad, Ack) and not bad.ok
    unsupported = HorizonFrame(MessageType.SET_ACKERMANN_SETPT, b"\x00" * 6)
    assert ack_frame(unsupported, AckResult.BAD_TYPE).encode() == hexbytes(ACK_BAD_TYPE)


def test_other_payloads_round_trip() -> None:
    messages = [
        PlatformInfo("A200", 3, 1234567),
        FirmwareInfo(1, 2, 3, 4, (24 << 21) | (6 << 17) | (15 << 11) | (13 << 6) | 45),
        PowerSystem((0.87, 0.5), (400, 200), (0xC1, 0x81)),
    ]
    for message in messages:
        assert decode_mcu_frame(data_frame(message)) == message
    info = FirmwareInfo(1, 2, 3, 4, (24 << 21) | (6 << 17) | (15 << 11) | (13 << 6) | 45)
    assert info.build_fields == {"year": 24, "month": 6, "day": 15, "hour": 13, "minute": 45}
    assert PowerSystem((0.87,), (400,), (0xC1,)).present(0)
    assert decode_mcu_frame(HorizonFrame(0x8600, b"\x01\x02")) == UnknownData(0x8600, b"\x01\x02")
    assert message_name(0x4800) == "REQUEST_ENCODER" and message_name(0x1234) == "UNKNOWN_0x1234"


@pytest.mark.parametrize(("data", "where"), [
    (hexbytes(ACK_OK)[:10], "shorter"),
    (hexbytes(ACK_OK)[:-1], "byte 1"),
    (b"\x00" + hexbytes(ACK_OK)[1:], "byte 0"),
    (hexbytes("AA 0D F3") + hexbytes(ACK_OK)[3:], "bytes 1-2"),
    (hexbytes(ACK_OK) + b"\x00", "byte 1"),
    (hexbytes(ACK_OK)[:11] + b"\x56" + hexbytes(ACK_OK)[12:], "byte 11"),
    (hexbytes(ACK_OK)[:-1] + b"\x00", "bytes 14-15"),
], ids=["short", "truncated", "soh", "length-pair", "too-long", "stx", "crc"])
def test_decode_frame_names_the_offset(data: bytes, where: str) -> None:
    with pytest.raises(ProtocolError, match=where):
        decode_frame(data)


@pytest.mark.parametrize(("msg_type", "payload"), [
    (0x8800, b""), (0x8800, b"\x02" + b"\x00" * 11), (0x8010, b"\x00"), (0x8004, b"\x00" * 6),
    (0x8004, b"\x00\x00\x00\x00\x03\x00"), (0x8005, b"\x01\x00"), (0x8001, b"\x05AB"), (0x8003, b"\x00"),
    (0x0200, b"\x00"),
])
def test_bad_payloads_raise_protocol_error(msg_type: int, payload: bytes) -> None:
    with pytest.raises(ProtocolError):
        decode_mcu_frame(HorizonFrame(msg_type, payload))


def test_request_and_frame_validation() -> None:
    with pytest.raises(ValueError):
        Request(0x4800, 10)  # a request code, not a data code
    with pytest.raises(ValueError):
        Request(0x8800, 0x10000)
    with pytest.raises(ValueError):
        encode_frame(0x10000)
    with pytest.raises(ValueError):
        encode_frame(0x8000, b"\x00" * 243)
    assert len(encode_frame(0x8000, b"\x00" * 242)) == 256


def test_parser_recovers_frame_behind_a_fake_header_on_resync() -> None:
    parser = HorizonParser()
    real = hexbytes(ACK_OK)
    assert parser.feed(hexbytes("AA F0 0F") + real) == []  # waiting for a 243-byte frame
    assert [f.encode() for f in parser.resync()] == [real]
    assert parser.pending == 0 and parser.counters.frames == 1
