"""A beacon that plays a recorded run back (``beacon.backend: replay``), as
:class:`~drivers.camera.replay.ReplayCamera` does for frames.

What it replays is a plain sequence of stamped fixes (:class:`RecordedFix`), built from

- a dataset (:class:`DatasetReplayBeacon`, DESIGN.md §5, the registered ``replay`` backend):
  each row's ground-truth pose
  (base centre, map frame) turned into what the hedgehog would have reported — the mounting
  offset added, the map-from-beacon transform undone (:func:`beacon_from_map`) — so a pose
  source configured with the same ``pose.*`` values recovers the recorded poses; or
- a raw byte capture of the serial line (:meth:`ReplayBeacon.from_capture`, what
  ``huskyloc decode marvelmind`` reads), decoded by the real codec, timed by the device clock.

Timing is :class:`drivers.recording.Playback`'s: fix *k* is due ``(t_k - t_0) / speed``
seconds after :meth:`start` on the injected clock and is published stamped with that due time
(``t_mono_s``); ``t_device_s`` carries the recorded time, so a test can find the recorded
sample behind every fix. Unlike a camera, a beacon delivers every fix, late ones too (a
reader that fell behind still decodes every frame), each with its own due time.

A reader thread (``start=True``, the default) publishes fixes as they fall due, polling the
clock every ``poll_s`` of real time. Tests on a scripted clock pass ``start=False`` and call
:meth:`pump` (``latest()`` pumps too, as :class:`~drivers.sim.devices.SimBeacon` syncs its
world). At the end of a recording the beacon falls silent (``loop=False``), so ``latest()``
goes stale as a real beacon's would. A closed replay publishes nothing and has no latest fix.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Beacon
from drivers.errors import DeviceUnavailableError
from drivers.geometry import beacon_from_map
from drivers.marvelmind.codec import MarvelmindCodec
from drivers.marvelmind.packets import Position
from drivers.recording import Playback, read_recorded_samples
from drivers.types import BeaconFix

__all__ = [
    "DEFAULT_REPLAY_ADDRESS",
    "DatasetReplayBeacon",
    "RecordedFix",
    "ReplayBeacon",
    "read_capture_fixes",
]

log = structlog.get_logger(__name__)

#: the hedgehog address of fixes built from a dataset (which records none), as the sim beacon's
DEFAULT_REPLAY_ADDRESS = 5


@dataclass(frozen=True, slots=True)
class RecordedFix:
    """One recorded fix in the beacon system's frame; ``t_s`` is its recorded time on any
    clock (only the spacing matters)."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float = 0.0
    heading_rad: float | None = None
    valid: bool = True
    address: int = DEFAULT_REPLAY_ADDRESS


def read_capture_fixes(path: str | Path) -> list[RecordedFix]:
    """The position fixes in a raw Marvelmind byte capture, timed by the device clock
    (``t_device_s``). Raises :class:`DeviceUnavailableError` naming the file when it cannot
    be read."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise DeviceUnavailableError(f"replay capture {path}: cannot read: {exc.strerror or exc}") from exc
    codec = MarvelmindCodec()
    return [RecordedFix(p.t_device_s, p.x_m, p.y_m, p.z_m, p.heading_rad, p.valid, p.address)
            for p in [*codec.feed(data), *codec.stall()] if isinstance(p, Position)]


class ReplayBeacon(Beacon):
    """Publishes ``fixes`` with their recorded spacing divided by ``speed`` (> 0).

    ``loop`` starts over at the end instead of falling silent; ``address`` selects what
    ``latest()`` returns, as for every beacon.
    """

    def __init__(self, fixes: Sequence[RecordedFix], *, address: int | None = None, speed: float = 1.0,
                 loop: bool = False, max_gap_s: float = 1.0, clock: Clock = SYSTEM_CLOCK,
                 start: bool = True, poll_s: float = 0.005, source: str = "<fixes>"):
        if not speed > 0 or not math.isfinite(speed):
            raise ValueError(f"speed must be > 0, got {speed}")
        if not fixes:
            raise DeviceUnavailableError(f"replay {source}: no fixes to replay")
        super().__init__(address=address, clock=clock)
        self.fixes: tuple[RecordedFix, ...] = tuple(fixes)
        self.source = source
        self.speed = speed
        self.loop = loop
        self.poll_s = poll_s
        self.fixes_published = 0
        self._playback = Playback([f.t_s for f in self.fixes], speed=speed, loop=loop, max_gap_s=max_gap_s)
        self._next = 0  # playback position of the next fix to publish
        self._play_lock = threading.RLock()  # re-entrant: a listener may call latest()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"replay-beacon:{source}", daemon=True)
        if start:
            self.start()

    @classmethod
    def from_capture(cls, path: str | Path, *, address: int | None = None, speed: float = 1.0,
                     loop: bool = False, max_gap_s: float = 1.0, clock: Clock = SYSTEM_CLOCK,
                     start: bool = True) -> Self:
        """The position frames of a raw byte capture of the serial line."""
        return cls(read_capture_fixes(path), address=address, speed=speed, loop=loop, max_gap_s=max_gap_s,
                   clock=clock, start=start, source=str(path))

    # -- public API -------------------------------------------------------------------------
    def start(self) -> None:
        """Start the publishing thread (playback time zero is the first pump)."""
        if not self._thread.is_alive() and not self._stop.is_set():
            self._thread.start()

    @property
    def finished(self) -> bool:
        """True once every fix was published (never, when looping)."""
        return self._playback.ended(self._next)

    def pump(self) -> int:
        """Publish every fix due by now on the clock; returns how many (0 once closed)."""
        with self._play_lock:
            if self.closed:
                return 0
            now_s = self.clock.monotonic()
            self._playback.start(now_s)
            published = 0
            while not self._playback.ended(self._next) and self._playback.due_s(self._next) <= now_s:
                self._publish(self._fix(self._next))
                self._next += 1
                published += 1
            self.fixes_published += published
            return published

    def latest(self, max_age_s: float, address: int | None = None) -> BeaconFix | None:
        self.pump()
        return super().latest(max_age_s, address)

    # -- internals --------------------------------------------------------------------------
    def _fix(self, position: int) -> BeaconFix:
        recorded = self.fixes[position % len(self.fixes)]
        return BeaconFix(x_m=recorded.x_m, y_m=recorded.y_m, z_m=recorded.z_m, heading_rad=recorded.heading_rad,
                         valid=recorded.valid, address=recorded.address, t_device_s=recorded.t_s,
                         t_mono_s=self._playback.due_s(position))

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.pump()
            except Exception:  # the thread must outlive a bad listener or clock; log and go on
                log.exception("replay_beacon.pump_failed", source=self.source)
            if self.finished:
                log.info("replay_beacon.finished", source=self.source, fixes=self.fixes_published)
                return
            self._stop.wait(self.poll_s)

    def _close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._play_lock, self._lock:
            self._latest.clear()  # a closed beacon has no current position


class DatasetReplayBeacon(ReplayBeacon):
    """The ground-truth poses of a dataset's ``poses.csv`` replayed as the fixes of hedgehog
    ``address`` (default :data:`DEFAULT_REPLAY_ADDRESS`) mounted at ``mount_offset_m`` in a
    beacon frame ``map_from_beacon`` away from the map (give the ``pose.*`` values the pose
    source uses); images are not needed. Rows that do not parse are skipped and counted;
    ``session`` limits playback to one recorded session.
    """

    def __init__(self, dataset: str | Path, *, session: int | None = None,
                 mount_offset_m: tuple[float, float] = (0.0, 0.0),
                 map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 heading_offset_deg: float = 0.0, z_m: float = 0.0, address: int | None = None,
                 speed: float = 1.0, loop: bool = False, max_gap_s: float = 1.0,
                 clock: Clock = SYSTEM_CLOCK, start: bool = True):
        if not speed > 0 or not math.isfinite(speed):  # before any file is read
            raise ValueError(f"speed must be > 0, got {speed}")
        self.root = Path(dataset)
        samples, self.rows_skipped = read_recorded_samples(self.root, require_images=False)
        if session is not None:
            samples = [s for s in samples if s.session == session]
        if self.rows_skipped:
            log.warning("replay_beacon.rows_skipped", dataset=str(self.root), skipped=self.rows_skipped)
        fix_address = DEFAULT_REPLAY_ADDRESS if address is None else address
        fixes = []
        for sample in samples:
            x_m, y_m, heading_rad = beacon_from_map(sample.x_m, sample.y_m, sample.yaw_rad,
                                                    mount_offset_m=mount_offset_m, map_from_beacon=map_from_beacon,
                                                    heading_offset_rad=math.radians(heading_offset_deg))
            fixes.append(RecordedFix(sample.t_mono_s, x_m, y_m, z_m, heading_rad, True, fix_address))
        which = f" (session {session})" if session is not None else ""
        super().__init__(fixes, address=address, speed=speed, loop=loop, max_gap_s=max_gap_s, clock=clock,
                         start=start, source=f"dataset {self.root}{which}")
