"""Line faults of the fake Marvelmind (:class:`Faults`, probabilities per frame) and
:func:`apply_faults`, which draws them for one frame: a noise burst or a false header (spec
§9.2: large N, a reader must not let it swallow frames) before it, a flipped bit, a cut.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

__all__ = ["FAKE_HEADERS", "Faults", "apply_faults"]

#: false headers with large N (spec §9.2) that a reader must not let swallow frames
FAKE_HEADERS: tuple[bytes, ...] = (bytes.fromhex("FF478100FA"), bytes.fromhex("FF470200F1"),
                                   bytes.fromhex("FF471100F0"), bytes.fromhex("FF4A01020C"))
_NOISE_PIECES = (b"\xff", b"\xff\x47", b"\xff\x4a", b"\xff\x47\x11\x00")


@dataclass(frozen=True)
class Faults:
    """Per-frame fault probabilities (0 = never)."""

    noise_prob: float = 0.0
    noise_max_bytes: int = 24
    fake_header_prob: float = 0.0
    crc_error_prob: float = 0.0
    truncate_prob: float = 0.0


def apply_faults(frame: bytes, faults: Faults, rng: random.Random) -> tuple[bytes, bool]:
    """What goes on the wire for ``frame`` under ``faults``, and whether the frame itself
    arrives intact (noise or a false header before it leave it intact)."""
    f = faults
    out = bytearray()
    if f.noise_prob and rng.random() < f.noise_prob:
        out += _noise(rng, f.noise_max_bytes)
    if f.fake_header_prob and rng.random() < f.fake_header_prob:
        out += rng.choice(FAKE_HEADERS)
    if f.crc_error_prob and rng.random() < f.crc_error_prob:
        corrupted = bytearray(frame)
        corrupted[rng.randrange(len(corrupted))] ^= 1 << rng.randrange(8)
        out += corrupted
        return bytes(out), False
    if f.truncate_prob and rng.random() < f.truncate_prob:
        out += frame[: rng.randrange(1, len(frame))]
        return bytes(out), False
    out += frame
    return bytes(out), True


def _noise(rng: random.Random, max_bytes: int) -> bytes:
    out = bytearray()
    for _ in range(rng.randint(1, max(1, max_bytes))):
        if rng.random() < 0.3:
            out += rng.choice(_NOISE_PIECES)
        else:
            out.append(rng.randrange(256))
    return bytes(out)
