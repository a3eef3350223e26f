"""A camera that plays back the images of a recorded dataset (``camera.backend: replay``).

The dataset layout is DESIGN.md §5 (``poses.csv`` + ``images/``). ``drivers`` never imports
``huskyloc``, so the CSV is read here with :mod:`csv`, tolerantly: torn or unparsable rows and
rows whose image is missing are skipped (and counted), so a crashed capture still replays.

Timing: frame *k* is due ``(t_k - t_0) / speed`` seconds (on the injected clock) after the
first read, where ``t_k`` is the recorded ``t_mono_s``. Recorded times from another process
mean nothing now, so a frame's ``t_mono_s`` is the time it was due on *our* clock; the spacing
is the recorded one divided by ``speed``. A gap that is negative or longer than ``max_gap_s``
(a session boundary, a reboot) is replaced by the median recorded spacing. ``speed=0`` plays
as fast as the reader reads, every frame once, stamped with the read time.

Like a live camera, :meth:`read` returns the newest due frame: frames that fell due while the
reader was busy are skipped and counted in ``frames_dropped`` (``drop_late=False`` delivers
every frame in order instead, each still stamped with its due time). ``seq`` is the position
in the playback (recorded row ``seq % len(rows)``), and :meth:`recorded` gives the recorded
pose of a frame, for tests and for evaluating a localiser on recorded runs.
"""

from __future__ import annotations

import csv
import itertools
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Camera
from drivers.errors import DeviceUnavailableError
from drivers.types import Frame

__all__ = ["RecordedSample", "ReplayCamera", "read_recorded_samples"]

log = structlog.get_logger(__name__)

REQUIRED_COLUMNS = ("index", "image", "t_mono_s", "x_m", "y_m", "yaw_rad")
DEFAULT_SPACING_S = 0.1


@dataclass(frozen=True, slots=True)
class RecordedSample:
    """One replayable row of ``poses.csv``: the image and its recorded ground-truth pose."""

    index: int
    image_path: Path
    t_mono_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    session: int


def _parse_row(fields: dict[str, str], root: Path) -> RecordedSample | None:
    try:
        values = [float(fields[name]) for name in ("t_mono_s", "x_m", "y_m", "yaw_rad")]
        index = int(fields["index"])
        session = int(fields.get("session") or 0)
    except (KeyError, TypeError, ValueError):
        return None
    if not all(math.isfinite(v) for v in values):
        return None
    image = fields.get("image") or ""
    path = (root / image).resolve()
    if not image or not path.is_relative_to(root.resolve()) or not path.is_file():
        return None
    return RecordedSample(index, path, values[0], values[1], values[2], values[3], session)


def read_recorded_samples(root: str | Path) -> tuple[list[RecordedSample], int]:
    """The replayable rows of the dataset at ``root`` and how many rows were skipped."""
    root = Path(root)
    poses = root / "poses.csv"
    try:
        text = poses.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DeviceUnavailableError(f"replay dataset {root}: cannot read poses.csv: "
                                     f"{exc.strerror or exc}") from exc
    lines = text.splitlines(keepends=True)
    torn = 1 if len(lines) > 1 and not lines[-1].endswith("\n") else 0
    lines = lines[: len(lines) - torn]  # a torn last row is a crashed writer's sample in flight
    reader = csv.DictReader(lines)
    missing = [c for c in REQUIRED_COLUMNS if c not in (reader.fieldnames or ())]
    if missing:
        raise DeviceUnavailableError(f"{poses}: line 1: header lacks {', '.join(missing)}")
    samples: list[RecordedSample] = []
    skipped = 0
    for fields in reader:
        sample = _parse_row(fields, root)
        if sample is None:
            skipped += 1
        else:
            samples.append(sample)
    return samples, skipped + torn


def _playback_offsets(times_s: list[float], max_gap_s: float) -> list[float]:
    """Offsets of each frame from the first, in recorded seconds, with bad gaps replaced."""
    gaps = [b - a for a, b in itertools.pairwise(times_s)]
    good = [g for g in gaps if 0 < g <= max_gap_s]
    nominal_s = statistics.median(good) if good else DEFAULT_SPACING_S
    offsets = [0.0]
    for gap in gaps:
        offsets.append(offsets[-1] + (gap if 0 < gap <= max_gap_s else nominal_s))
    return offsets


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
        offsets = _playback_offsets([s.t_mono_s for s in samples], max_gap_s)
        self._offsets_s = offsets
        # one lap of a loop lasts the whole recording plus one nominal spacing
        self._lap_s = offsets[-1] + (offsets[-1] / (len(offsets) - 1) if len(offsets) > 1 else DEFAULT_SPACING_S)
        self._start_s: float | None = None
        self._next = 0  # playback position of the next frame to hand out

    @property
    def finished(self) -> bool:
        """True once every frame was played (never, when looping)."""
        return not self.loop and self._next >= len(self.samples)

    def recorded(self, seq: int) -> RecordedSample:
        """The recorded sample behind the frame with this ``seq``."""
        if seq < 0 or (not self.loop and seq >= len(self.samples)):
            raise IndexError(f"no frame {seq} in this replay")
        return self.samples[seq % len(self.samples)]

    def _due_s(self, position: int) -> float:
        assert self._start_s is not None
        lap, k = divmod(position, len(self.samples))
        return self._start_s + (lap * self._lap_s + self._offsets_s[k]) / self.speed

    def _newest_due(self, now_s: float) -> int:
        """The last playback position due at ``now_s`` (at least ``self._next``)."""
        position = self._next
        limit = math.inf if self.loop else len(self.samples) - 1
        while position + 1 <= limit and self._due_s(position + 1) <= now_s:
            position += 1
        return position

    def _grab(self, timeout_s: float) -> Frame | None:
        if self.finished:
            self.clock.sleep(timeout_s)
            return None
        now_s = self.clock.monotonic()
        if self._start_s is None:
            self._start_s = now_s
        if self.speed == 0:
            return self._emit(self._next, now_s)
        due_s = self._due_s(self._next)
        if due_s > now_s:
            if due_s - now_s > timeout_s:
                self.clock.sleep(timeout_s)
                return None
            self.clock.sleep(due_s - now_s)
            now_s = max(self.clock.monotonic(), due_s)
        position = self._newest_due(now_s) if self.drop_late else self._next
        self.frames_dropped += position - self._next
        return self._emit(position, self._due_s(position))

    def _emit(self, position: int, t_mono_s: float) -> Frame:
        sample = self.recorded(position)
        image = cv2.imread(str(sample.image_path), cv2.IMREAD_COLOR)
        if image is None:
            raise DeviceUnavailableError(f"{sample.image_path}: cannot read image (row {sample.index})")
        self._next = position + 1
        return Frame(image_bgr=np.asarray(image, dtype=np.uint8), t_mono_s=t_mono_s, seq=position)

    def _close(self) -> None:
        """Nothing is held open between reads."""
