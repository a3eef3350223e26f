"""A recorded run as the replay backends read it: the rows of a dataset's ``poses.csv``
(DESIGN.md §5) and the playback schedule both replays keep.

``drivers`` never imports ``huskyloc``, so the CSV is read here with :mod:`csv`, tolerantly:
torn or unparsable rows (and, for a camera, rows whose image is missing) are skipped and
counted, so a crashed capture still replays.

Timing (:class:`Playback`): item *k* is due ``(t_k - t_0) / speed`` seconds after playback
starts, where ``t_k`` is the recorded time. Recorded times from another process mean nothing
now, so a replayed item is stamped with the time it was due on *our* clock; the spacing is the
recorded one divided by ``speed``. A gap that is negative or longer than ``max_gap_s`` (a
session boundary, a reboot) is replaced by the median recorded spacing. A looping playback
starts a new lap one nominal spacing after the last item.
"""

from __future__ import annotations

import csv
import itertools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import DeviceUnavailableError

__all__ = [
    "DEFAULT_SPACING_S",
    "REQUIRED_COLUMNS",
    "Playback",
    "RecordedSample",
    "playback_offsets",
    "read_recorded_samples",
]

REQUIRED_COLUMNS = ("index", "image", "t_mono_s", "x_m", "y_m", "yaw_rad")
#: the spacing assumed when a recording has no usable gap at all (one item, or all gaps bad)
DEFAULT_SPACING_S = 0.1


@dataclass(frozen=True, slots=True)
class RecordedSample:
    """One replayable row of ``poses.csv``: the image and its recorded ground-truth pose
    (the base centre in the map frame at the image's time)."""

    index: int
    image_path: Path
    t_mono_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    session: int


def _parse_row(fields: dict[str, str], root: Path, require_image: bool) -> RecordedSample | None:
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
    if require_image and (not image or not path.is_relative_to(root.resolve()) or not path.is_file()):
        return None
    return RecordedSample(index, path, values[0], values[1], values[2], values[3], session)


def read_recorded_samples(root: str | Path, *, require_images: bool = True) -> tuple[list[RecordedSample], int]:
    """The replayable rows of the dataset at ``root`` and how many rows were skipped.

    ``require_images=False`` keeps rows whose image is missing (a pose replay needs none).
    Raises :class:`DeviceUnavailableError` naming the file when ``poses.csv`` cannot be read
    or its header lacks a column.
    """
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
        sample = _parse_row(fields, root, require_images)
        if sample is None:
            skipped += 1
        else:
            samples.append(sample)
    return samples, skipped + torn


def playback_offsets(times_s: Sequence[float], max_gap_s: float) -> list[float]:
    """Offsets of each item from the first, in recorded seconds, with bad gaps replaced."""
    gaps = [b - a for a, b in itertools.pairwise(times_s)]
    good = [g for g in gaps if 0 < g <= max_gap_s]
    nominal_s = statistics.median(good) if good else DEFAULT_SPACING_S
    offsets = [0.0]
    for gap in gaps:
        offsets.append(offsets[-1] + (gap if 0 < gap <= max_gap_s else nominal_s))
    return offsets


class Playback:
    """When each of ``len(times_s)`` recorded items is due on the replaying clock.

    A playback position counts items across laps (``position % count`` is the recorded item).
    :meth:`start` fixes time zero; ``speed`` must be > 0 here (a camera's "as fast as read",
    speed 0, has no schedule and does not ask for one).
    """

    def __init__(self, times_s: Sequence[float], *, speed: float, loop: bool, max_gap_s: float):
        if not times_s:
            raise ValueError("a playback needs at least one recorded item")
        if speed < 0 or not math.isfinite(speed):
            raise ValueError(f"speed must be >= 0, got {speed}")
        self.count = len(times_s)
        self.speed = speed
        self.loop = loop
        self.offsets_s = playback_offsets(times_s, max_gap_s)
        last_s = self.offsets_s[-1]
        # one lap of a loop lasts the whole recording plus one nominal spacing
        self.lap_s = last_s + (last_s / (self.count - 1) if self.count > 1 else DEFAULT_SPACING_S)
        self.start_s: float | None = None

    def start(self, now_s: float) -> None:
        """Time zero of the playback (the first call wins)."""
        if self.start_s is None:
            self.start_s = now_s

    def ended(self, position: int) -> bool:
        """True when ``position`` is past the end (never, when looping)."""
        return not self.loop and position >= self.count

    def due_s(self, position: int) -> float:
        """When ``position`` is due on the replaying clock (after :meth:`start`, speed > 0)."""
        if self.start_s is None:
            raise RuntimeError("playback not started")
        lap, k = divmod(position, self.count)
        return self.start_s + (lap * self.lap_s + self.offsets_s[k]) / self.speed

    def newest_due(self, position: int, now_s: float) -> int:
        """The last position due at ``now_s``, at least ``position``."""
        limit = math.inf if self.loop else self.count - 1
        while position + 1 <= limit and self.due_s(position + 1) <= now_s:
            position += 1
        return position
