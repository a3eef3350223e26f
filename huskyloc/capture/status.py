"""Capture progress for people: a live status line on a TTY (samples, rate, coverage, pose
age, elapsed), periodic ``capture.progress`` structlog events otherwise (journald)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TextIO

import structlog

__all__ = ["Progress", "StatusReporter", "format_progress"]

log = structlog.get_logger(__name__)

#: off a TTY, progress events are rarer than line redraws
LOG_INTERVAL_FACTOR = 20.0


@dataclass(frozen=True)
class Progress:
    samples: int
    target: int | None
    rate_sps: float
    coverage: float | None
    pose_age_s: float | None
    elapsed_s: float
    state: str


def _clock(seconds: float) -> str:
    seconds = max(0, int(seconds))
    return f"{seconds // 3600:02d}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def format_progress(p: Progress) -> str:
    samples = f"{p.samples}/{p.target}" if p.target else str(p.samples)
    coverage = f"{100.0 * p.coverage:5.1f}%" if p.coverage is not None else "  n/a"
    known = p.pose_age_s is not None and math.isfinite(p.pose_age_s)
    pose = f"pose {p.pose_age_s:5.2f}s" if known else "pose  none"
    return (f"samples {samples} | {p.rate_sps:4.1f}/s | coverage {coverage} | {pose} | "
            f"{_clock(p.elapsed_s)} | {p.state}")


class StatusReporter:
    """Rate-limited progress output; ``update`` is cheap to call every frame."""

    def __init__(self, stream: TextIO | None, *, interval_s: float, tty: bool | None = None):
        self.stream = stream
        self.tty = bool(stream is not None and stream.isatty()) if tty is None else tty
        self.interval_s = interval_s if self.tty else interval_s * LOG_INTERVAL_FACTOR
        self._last_s = -math.inf

    def due(self, now_s: float) -> bool:
        """True when :meth:`update` would print (so the caller builds the progress only then)."""
        return now_s - self._last_s >= self.interval_s

    def update(self, progress: Progress, now_s: float, *, force: bool = False) -> None:
        if not force and not self.due(now_s):
            return
        self._last_s = now_s
        if self.tty and self.stream is not None:
            # clear, draw, return to column 0: a log line printed next overwrites it cleanly
            self.stream.write("\x1b[K" + format_progress(progress) + "\r")
            self.stream.flush()
        else:
            log.info("capture.progress", samples=progress.samples, target=progress.target,
                     rate_sps=round(progress.rate_sps, 2),
                     coverage=None if progress.coverage is None else round(progress.coverage, 4),
                     pose_age_s=None if progress.pose_age_s is None or not math.isfinite(progress.pose_age_s)
                     else round(progress.pose_age_s, 3),
                     elapsed_s=round(progress.elapsed_s, 1), state=progress.state)

    def finish(self, progress: Progress) -> None:
        """The final line stays on screen."""
        if self.tty and self.stream is not None:
            self.stream.write("\x1b[K" + format_progress(progress) + "\n")
            self.stream.flush()
