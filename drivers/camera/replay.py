"""A camera that plays back the images of a recorded dataset (``camera.backend: replay``).

The dataset layout is DESIGN.md §5 (``poses.csv`` + ``images/``), read tolerantly by
:mod:`drivers.recording` (torn rows and rows whose image is missing are skipped and counted,
so a crashed capture still replays), which also keeps the timing: frame *k* is due
``(t_k - t_0) / speed`` seconds (on the injected clock) after the first read and is stamped
with that due time, bad gaps (session boundaries) replaced by the median spacing.
``speed=0`` plays as fast as the reader reads, every frame once, stamped with the read time.

Like a live camera, :meth:`read` returns the newest due frame: frames that fell due while the
reader was busy are skipped and counted in ``frames_dropped`` (``drop_late=False`` delivers
every frame in order instead, each still stamped with its due time). ``seq`` is the position
in the playback (recorded row ``seq % len(rows)``), and :meth:`recorded` gives the recorded
pose of a frame, for tests and for evaluating a localiser on recorded runs.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Camera
from drivers.errors import DeviceUnavailableError
from drivers.recording import Playback, RecordedSample, read_recorded_samples
from drivers.types import Frame

__all__ = ["RecordedSample", "ReplayCamera", "read_recorded_samples"]

log = structlog.get_logger(__name__)


class ReplayCamera(Camera):
    """Replays ``dataset`` (a directory with ``poses.csv`` and ``images/``).

    ``speed`` scales time (2.0 = twice as fast; 0 = as fast as read); ``loop`` starts over at
    the end instead of running dry (reads then time out); ``session`` limits playback to one
    recorded session.
    """

    def __init__(self, dataset: str | Path, *, speed: float = 1.0, loop: bool = False,
                 drop_late: bool = True, max_gap_s: float = 1.0, session: int | None = None,
                 clock: Clock = SYSTEM_CLOCK):
        super().__init__(clock=clock)
        if speed < 0 or not math.isfinite(speed):
            raise ValueError(f"speed must be >= 0, got {speed}")
        self.root = Path(dataset)
        samples, self.rows_skipped = read_recorded_samples(self.root)
        if session is not None:
            samples = [s for s in samples if s.session == session]
        if not samples:
            which = f" in session {session}" if session is not None else ""
            raise DeviceUnavailableError(f"replay dataset {self.root}: no replayable samples{which}")
        if self.rows_skipped:
            log.warning("replay.rows_skipped", dataset=str(self.root), skipped=self.rows_skipped)
        self.samples: tuple[RecordedSample, ...] = tuple(samples)
        self.speed = speed
        self.loop = loop
        self.drop_late = drop_late
        self._playback = Playback([s.t_mono_s for s in samples], speed=speed, loop=loop, max_gap_s=max_gap_s)
        self._next = 0  # playback position of the next frame to hand out

    @property
    def finished(self) -> bool:
        """True once every frame was played (never, when looping)."""
        return self._playback.ended(self._next)

    def recorded(self, seq: int) -> RecordedSample:
        """The recorded sample behind the frame with this ``seq``."""
        if seq < 0 or (not self.loop and seq >= len(self.samples)):
            raise IndexError(f"no frame {seq} in this replay")
        return self.samples[seq % len(self.samples)]

    def _grab(self, timeout_s: float) -> Frame | None:
        if self.closed:
            return None  # a closed camera gives no frame (as V4L2Camera): read() times out
        if self.finished:
            self.clock.sleep(timeout_s)
            return None
        now_s = self.clock.monotonic()
        self._playback.start(now_s)
        if self.speed == 0:
            return self._emit(self._next, now_s)
        due_s = self._playback.due_s(self._next)
        if due_s > now_s:
            if due_s - now_s > timeout_s:
                self.clock.sleep(timeout_s)
                return None
            self.clock.sleep(due_s - now_s)
            now_s = max(self.clock.monotonic(), due_s)
        position = self._playback.newest_due(self._next, now_s) if self.drop_late else self._next
        self.frames_dropped += position - self._next
        return self._emit(position, self._playback.due_s(position))

    def _emit(self, position: int, t_mono_s: float) -> Frame:
        sample = self.recorded(position)
        image = cv2.imread(str(sample.image_path), cv2.IMREAD_COLOR)
        if image is None:
            raise DeviceUnavailableError(f"{sample.image_path}: cannot read image (row {sample.index})")
        self._next = position + 1
        return Frame(image_bgr=np.asarray(image, dtype=np.uint8), t_mono_s=t_mono_s, seq=position)

    def _close(self) -> None:
        """Nothing is held open between reads."""
