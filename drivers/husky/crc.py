"""CRC-16/CCITT-FALSE as used by Horizon (spec §3): polynomial 0x1021, initial 0xFFFF, no
reflection, no final XOR; stored low byte first on the wire. Check value: ``0x29B1`` for
``b"123456789"``.

:func:`crc16` is the one the codec uses (``binascii.crc_hqx``, implemented in C, computes
exactly this function); :func:`crc16_table_driven` is the byte-wise table method of the
reference library, kept as an independent oracle for the tests and the benchmark.
"""

from __future__ import annotations

import binascii

__all__ = ["CRC_INITIAL", "CRC_POLYNOMIAL", "crc16", "crc16_table", "crc16_table_driven"]

CRC_POLYNOMIAL = 0x1021
CRC_INITIAL = 0xFFFF


def crc16(data: bytes | bytearray | memoryview, initial: int = CRC_INITIAL) -> int:
    """CRC-16/CCITT-FALSE of ``data``."""
    return binascii.crc_hqx(data, initial)


def crc16_table() -> tuple[int, ...]:
    """The 256-entry non-reflected table for polynomial 0x1021 (entry 1 is 0x1021)."""
    table = []
    for index in range(256):
        register = index << 8
        for _ in range(8):
            register = ((register << 1) ^ CRC_POLYNOMIAL) if register & 0x8000 else (register << 1)
        table.append(register & 0xFFFF)
    return tuple(table)


_TABLE = crc16_table()


def crc16_table_driven(data: bytes | bytearray | memoryview, initial: int = CRC_INITIAL) -> int:
    """The reference library's byte-wise table algorithm (pure Python, slow)."""
    register = initial
    for byte in bytes(data):
        register = ((register << 8) & 0xFFFF) ^ _TABLE[(register >> 8) ^ byte]
    return register
