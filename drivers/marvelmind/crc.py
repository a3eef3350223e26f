"""CRC-16/MODBUS as Marvelmind uses it (spec §2.3): polynomial 0x8005 reflected (0xA001),
initial value 0xFFFF, no final XOR, appended low byte first. Running it over a whole frame
including its two CRC bytes gives 0.

Table-driven: the codec checks every candidate frame, so the per-byte cost matters more than
the 512 bytes of table.
"""

from __future__ import annotations

__all__ = ["CRC_INIT", "BytesLike", "crc16_modbus", "crc16_modbus_bitwise"]

BytesLike = bytes | bytearray | memoryview

CRC_INIT = 0xFFFF
_POLY_REFLECTED = 0xA001


def crc16_modbus_bitwise(data: BytesLike, crc: int = CRC_INIT) -> int:
    """The textbook bit-by-bit form; the reference the table is built from and tested against."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ _POLY_REFLECTED if crc & 1 else crc >> 1
    return crc


def _build_table() -> tuple[int, ...]:
    return tuple(crc16_modbus_bitwise(bytes([i]), 0) for i in range(256))


_TABLE = _build_table()


def crc16_modbus(data: BytesLike, crc: int = CRC_INIT) -> int:
    """CRC-16/MODBUS of ``data`` (``crc16_modbus(b"123456789") == 0x4B37``)."""
    table = _TABLE
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc
