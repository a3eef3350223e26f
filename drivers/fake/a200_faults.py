"""The fake A200's fault switches (:class:`FakeA200Faults`, flipped at any time while it
runs) and :func:`garble`, what two of them do to a frame on its way to the wire. The others
act where the fake answers (dropped, late or doubled ACKs, silence, NAKs, lost host frames).
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from drivers.husky.horizon import SOH

__all__ = ["FakeA200Faults", "garble"]


@dataclass
class FakeA200Faults:
    """Fault switches; flip them at any time (read by the fake's thread)."""

    drop_acks: bool = False
    ack_delay_s: float = 0.0
    duplicate_acks: bool = False
    #: flip a bit in the CRC of every frame the fake sends
    corrupt_crc: bool = False
    #: answer nothing and stream nothing (the MCU hung; the port stays open)
    silent: bool = False
    #: noise, including a stray 0xAA, between the frames the fake sends
    garbage: bool = False
    #: write one byte per write() call instead of whole frames
    byte_at_a_time: bool = False
    #: send a one-shot's DATA before its ACK
    data_before_ack: bool = False
    #: answer a host frame that failed its CRC with ACK 0x0001 (real firmware: UNCONFIRMED)
    nak_bad_crc: bool = False
    #: line noise host -> MCU: this many of the next host frames fail their CRC here (not
    #: handled; NAKed when ``nak_bad_crc``); counts down to 0
    corrupt_rx_frames: int = 0


def garble(frame: bytes, faults: FakeA200Faults, rng: random.Random) -> bytearray:
    """``frame`` as it goes out under ``faults``: a bit of its CRC flipped (``corrupt_crc``),
    noise and a stray start-of-header in front of it (``garbage``)."""
    data = bytearray(frame)
    if faults.corrupt_crc:
        data[-1] ^= 0x01
    if faults.garbage:
        noise = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
        data[0:0] = noise + bytes([SOH, rng.randrange(256)])
    return data
