"""SLCAN (LAWICEL) text of classic CAN frames, as the A300's UDP bridge carries them (spec
§9.2): :func:`to_slcan` / :func:`from_slcan`, for debugging captures and golden tests.
Pure, no I/O.
"""

from __future__ import annotations

import re

import can

from drivers.errors import ProtocolError

__all__ = ["from_slcan", "to_slcan"]


def to_slcan(message: can.Message) -> str:
    """LAWICEL text of a classic data frame: ``T`` + 8 hex ID digits (``t`` + 3 for 11-bit),
    the DLC digit, two hex digits per byte, ``\\r``."""
    if message.is_remote_frame or message.is_error_frame or message.is_fd:
        raise ValueError("only classic data frames have an SLCAN data line")
    data = bytes(message.data[: message.dlc])
    head = f"T{message.arbitration_id:08X}" if message.is_extended_id else f"t{message.arbitration_id:03X}"
    return f"{head}{len(data):X}{data.hex().upper()}\r"


_HEX = re.compile(r"[0-9A-Fa-f]+")


def from_slcan(line: str) -> can.Message:
    """The frame of one SLCAN data line (trailing ``\\r`` optional); ProtocolError otherwise."""
    text = line.rstrip("\r")
    if not text or text[0] not in "Tt":
        raise ProtocolError(f"not an SLCAN data line: {line!r}")
    if not _HEX.fullmatch(text[1:]):
        raise ProtocolError(f"malformed SLCAN line {line!r}: not hex digits")
    id_digits = 8 if text[0] == "T" else 3
    try:
        arbitration_id = int(text[1 : 1 + id_digits], 16)
        dlc = int(text[1 + id_digits], 16)
        data = bytes.fromhex(text[2 + id_digits :])
    except (ValueError, IndexError) as exc:
        raise ProtocolError(f"malformed SLCAN line {line!r}: {exc}") from exc
    if dlc > 8 or len(data) != dlc or (id_digits == 3 and arbitration_id > 0x7FF) or arbitration_id >= 1 << 29:
        raise ProtocolError(f"malformed SLCAN line {line!r}: DLC/ID out of range")
    return can.Message(arbitration_id=arbitration_id, is_extended_id=text[0] == "T", data=data, dlc=dlc)
