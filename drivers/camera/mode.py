"""Pure camera-mode logic (no I/O): FOURCC codes, the check of what the device negotiated
against what was asked, and the choice of a frame's timestamp.

These are the camera's "codec": everything here is a function of plain values, so it is
tested without OpenCV or a device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "CameraMode",
    "TimestampChoice",
    "TimestampSelector",
    "fourcc_code",
    "fourcc_text",
    "frames_missed",
    "mode_problems",
]

#: relative fps deviation accepted by :func:`mode_problems` (29.97 for 30 is fine, 15 is not)
FPS_TOLERANCE = 0.05


def fourcc_code(text: str) -> int:
    """``"MJPG"`` -> the little-endian 32-bit code V4L2 and OpenCV use."""
    if len(text) != 4 or not text.isascii() or not text.isprintable():
        raise ValueError(f"FOURCC must be 4 printable ASCII characters, got {text!r}")
    return int.from_bytes(text.encode("ascii"), "little")


def fourcc_text(code: int | float) -> str:
    """The inverse of :func:`fourcc_code`; ``""`` when the backend reports 0 (unknown)."""
    value = int(code) & 0xFFFFFFFF
    if value == 0:
        return ""
    raw = value.to_bytes(4, "little")
    return raw.decode("ascii") if all(32 <= b < 127 for b in raw) else f"0x{value:08x}"


@dataclass(frozen=True, slots=True)
class CameraMode:
    """A capture mode. ``fps`` 0 and ``fourcc`` "" mean "the device did not say"."""

    width: int
    height: int
    fps: float
    fourcc: str

    def __str__(self) -> str:
        return f"{self.width}x{self.height}@{self.fps:g}fps/{self.fourcc or '?'}"


def mode_problems(asked: CameraMode, got: CameraMode, *, fps_tolerance: float = FPS_TOLERANCE) -> list[str]:
    """What the negotiated mode ``got`` fails to deliver of ``asked``; empty when it is fine.

    Size and FOURCC must match exactly. The rate may deviate by ``fps_tolerance`` (drivers
    report 29.97 or 30.0003 for 30); a device that reports no rate (0) or no FOURCC is not
    blamed for it, since the stream itself is then the only evidence.
    """
    problems: list[str] = []
    if (got.width, got.height) != (asked.width, asked.height):
        problems.append(f"size {got.width}x{got.height} instead of {asked.width}x{asked.height}")
    if got.fourcc and asked.fourcc and got.fourcc != asked.fourcc:
        problems.append(f"format {got.fourcc} instead of {asked.fourcc}")
    if got.fps > 0 and asked.fps > 0 and abs(got.fps - asked.fps) > fps_tolerance * asked.fps:
        problems.append(f"{got.fps:g} fps instead of {asked.fps:g}")
    return problems


@dataclass(frozen=True, slots=True)
class TimestampChoice:
    t_mono_s: float
    source: str  # "kernel" or "grab"


class TimestampSelector:
    """Chooses each frame's timestamp, per connection.

    ``t_grab_s`` is our clock read right after ``grab()`` returned. ``t_kernel_s`` is the V4L2
    buffer timestamp (OpenCV's ``CAP_PROP_POS_MSEC`` on the V4L2 backend), stamped by the
    driver when the frame began to arrive: closer to exposure, and not delayed when our thread
    was late. It is on our time base only if the driver stamps with ``CLOCK_MONOTONIC``
    (uvcvideo's default, flag ``V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC``) *and* our clock is the
    system monotonic clock — OpenCV does not expose the flag, so the selector checks the
    values: after ``probe_frames`` consecutive kernel stamps lying in ``[0, max_latency_s]``
    before their grab, it locks onto the kernel stamps for the rest of the connection, and
    falls back to grab times for good as soon as one is implausible (after its grab, or not
    increasing). Until locked, and in mode ``"grab"``, frames carry the grab time. Switching
    at most once per connection keeps timestamps monotonic.
    """

    def __init__(self, mode: str = "auto", *, probe_frames: int = 5, max_latency_s: float = 1.0):
        if mode not in ("auto", "grab"):
            raise ValueError(f"timestamp mode must be 'auto' or 'grab', got {mode!r}")
        self.mode = mode
        self.probe_frames = probe_frames
        self.max_latency_s = max_latency_s
        self.reset()

    def reset(self) -> None:
        """A new connection: probe again."""
        self._plausible_run = 0
        self._state = "probe" if self.mode == "auto" else "grab"
        self._last_kernel_s: float | None = None
        self._last_out_s = -math.inf

    @property
    def source(self) -> str:
        return "kernel" if self._state == "kernel" else "grab"

    def _plausible(self, t_grab_s: float, t_kernel_s: float | None) -> float | None:
        if t_kernel_s is None or not math.isfinite(t_kernel_s) or t_kernel_s <= 0:
            return None
        if not 0.0 <= t_grab_s - t_kernel_s <= self.max_latency_s:
            return None
        if self._last_kernel_s is not None and t_kernel_s <= self._last_kernel_s:
            return None
        return t_kernel_s

    def choose(self, t_grab_s: float, t_kernel_s: float | None) -> TimestampChoice:
        choice = self._choose(t_grab_s, t_kernel_s)
        self._last_out_s = choice.t_mono_s
        return choice

    def _choose(self, t_grab_s: float, t_kernel_s: float | None) -> TimestampChoice:
        if self._state == "grab":
            return TimestampChoice(t_grab_s, "grab")
        kernel_s = self._plausible(t_grab_s, t_kernel_s)
        if self._state == "kernel":
            if kernel_s is None:
                self._state = "grab"
                return TimestampChoice(t_grab_s, "grab")
            self._last_kernel_s = kernel_s
            return TimestampChoice(kernel_s, "kernel")
        if kernel_s is None:  # probing, and this one does not fit
            self._plausible_run = 0
            self._last_kernel_s = None
            return TimestampChoice(t_grab_s, "grab")
        self._last_kernel_s = kernel_s
        self._plausible_run += 1
        # switch only where it keeps the published times increasing
        if self._plausible_run >= self.probe_frames and kernel_s > self._last_out_s:
            self._state = "kernel"
            return TimestampChoice(kernel_s, "kernel")
        return TimestampChoice(t_grab_s, "grab")


def frames_missed(previous_s: float, current_s: float, fps: float) -> int:
    """Frames the device skipped between two driver timestamps of a stream at ``fps``: a gap
    of more than 1.5 periods counts as ``round(gap * fps) - 1`` missed frames."""
    if fps <= 0:
        return 0
    gap_s = current_s - previous_s
    if gap_s <= 1.5 / fps:
        return 0
    return max(0, round(gap_s * fps) - 1)
