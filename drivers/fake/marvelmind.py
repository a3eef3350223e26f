"""A fake Marvelmind hedgehog (or modem) that streams real frames into a pseudo-terminal.

The reader under test opens :attr:`FakeMarvelmind.path` with ``serial.serial_for_url``
exactly as it would open ``/dev/marvelmind``. Usage::

    def pose() -> tuple[float, float, float, float | None] | None:
        return x_m, y_m, z_m, heading_deg   # heading None: "not applicable"; None: no fix

    with FakeMarvelmind(pose, address=7, firmware="realtime", rate_hz=16,
                        link_path=tmp / "marvelmind") as fake:
        beacon = MarvelmindBeacon(fake.path)
        ...
        fake.unplug(); fake.replug()          # USB unplug / replug (same link path)
        fake.stall(2.0, mid_frame=True)       # line goes quiet, optionally inside a frame
        fake.nmea = True                      # the device now streams NMEA text instead

API:

- ``FakeMarvelmind(pose_fn=None, *, address=7, firmware="realtime"|"mm"|"cm", rate_hz=16.0,
  link_path=None, others=None, imu_rate_hz=0.0, raw_imu=False, raw_distances=False,
  telemetry=False, quality=False, speed_extension=False, beacons=DEFAULT_BEACONS,
  beacons_period_s=10.0, latency_ms=15, legacy_timestamps=False, faults=None, seed=0,
  clock=SYSTEM_CLOCK, epoch_unix_s=None)``.
  ``pose_fn`` is called on the fake's thread once per position period and returns
  ``(x_m, y_m, z_m, heading_deg | None)`` or ``None`` for a failed measurement (the frame is
  then sent with the "unavailable" flag, as the device does); it must be thread-safe (it is
  also called once from the caller's thread by ``stall(mid_frame=True)``). Heading is sent
  as a pair-centre orientation (bit 12); ``None`` sets "not applicable" (bit 13). ``others`` maps more hedgehog
  addresses to their pose functions (a modem streams them all; flags bit 6 is set on them).
  ``firmware`` picks the generation: ``realtime`` = V7.200+ (0x0081/0x0083/0x0084/0x0085,
  64-bit Unix-ms stamps), ``mm`` = 0x0011/0x0003/0x0004/0x0005, ``cm`` = 0x0001/0x0002.
- ``start()``, ``stop()`` (also ``close()`` and the context manager, which start and stop);
  ``path``: the port to open; ``send(packet)`` / ``write_raw(data)`` inject one frame / raw
  bytes now; ``read_host(timeout_s)``: bytes the host wrote (acks).
- Faults: ``faults`` (a :class:`~drivers.fake.marvelmind_faults.Faults`: probabilities per
  frame of a noise burst before it, a false header before it, a CRC error, a truncation),
  ``stall(duration_s, mid_frame=False)``, ``unplug()`` / ``replug()``, ``nmea`` (bool attribute).
- Statistics: ``frames_sent`` (per code, intact frames), ``corrupted_sent``,
  ``bytes_dropped`` (the host was not reading and the pty buffer was full).
"""

from __future__ import annotations

import math
import os
import random
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.fake.marvelmind_faults import Faults, apply_faults
from drivers.fake.pty import PtyPair
from drivers.marvelmind.codec import encode
from drivers.marvelmind.packets import (
    Code,
    DistanceItem,
    FusedImu,
    Packet,
    Position,
    Quality,
    RawDistances,
    RawImu,
    StationaryBeacon,
    StationaryBeacons,
    Telemetry,
)

__all__ = ["DEFAULT_BEACONS", "FakeMarvelmind", "Firmware", "PoseFn", "circle_pose"]

PoseFn = Callable[[], tuple[float, float, float, float | None] | None]
Firmware = Literal["realtime", "mm", "cm"]

#: four stationary beacons on a 5 m x 4 m rectangle at 1.8 m (spec §7.4)
DEFAULT_BEACONS: tuple[tuple[int, float, float, float], ...] = (
    (1, 0.0, 0.0, 1.8), (2, 5.0, 0.0, 1.8), (3, 5.0, 4.0, 1.8), (4, 0.0, 4.0, 1.8))
_CODES: dict[str, dict[str, int]] = {
    "realtime": {"pos": Code.POSITION_RT, "imu": Code.RAW_IMU_RT, "dist": Code.RAW_DISTANCES_RT,
                 "fused": Code.FUSED_IMU_RT, "beacons": Code.BEACONS_MM},
    "mm": {"pos": Code.POSITION_MM, "imu": Code.RAW_IMU, "dist": Code.RAW_DISTANCES,
           "fused": Code.FUSED_IMU, "beacons": Code.BEACONS_MM},
    "cm": {"pos": Code.POSITION_CM, "imu": Code.RAW_IMU, "dist": Code.RAW_DISTANCES,
           "fused": Code.FUSED_IMU, "beacons": Code.BEACONS_CM},
}


def circle_pose(clock: Clock = SYSTEM_CLOCK, *, centre_m: tuple[float, float] = (2.5, 2.0),
                radius_m: float = 1.0, angular_radps: float = 0.2, z_m: float = 0.3) -> PoseFn:
    """A pose function driving slowly round a circle, heading along the tangent."""
    t0_s = clock.monotonic()

    def pose() -> tuple[float, float, float, float | None]:
        angle = angular_radps * (clock.monotonic() - t0_s)
        heading_deg = math.degrees(angle + math.pi / 2) % 360.0
        return (centre_m[0] + radius_m * math.cos(angle), centre_m[1] + radius_m * math.sin(angle),
                z_m, heading_deg)

    return pose


@dataclass
class _Hedgehog:
    address: int
    pose_fn: PoseFn
    other: bool
    last: tuple[float, float, float] | None = None
    last_t_s: float | None = None
    velocity_mps: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))


class FakeMarvelmind:
    """See the module docstring for the full API."""

    def __init__(
        self,
        pose_fn: PoseFn | None = None,
        *,
        address: int = 7,
        firmware: Firmware = "realtime",
        rate_hz: float = 16.0,
        link_path: str | Path | None = None,
        others: Mapping[int, PoseFn] | None = None,
        imu_rate_hz: float = 0.0,
        raw_imu: bool = False,
        raw_distances: bool = False,
        telemetry: bool = False,
        quality: bool = False,
        speed_extension: bool = False,
        beacons: Sequence[tuple[int, float, float, float]] = DEFAULT_BEACONS,
        beacons_period_s: float = 10.0,
        latency_ms: int = 15,
        legacy_timestamps: bool = False,
        faults: Faults | None = None,
        seed: int = 0,
        clock: Clock = SYSTEM_CLOCK,
        epoch_unix_s: float | None = None,
    ):
        if firmware not in _CODES:
            raise ValueError(f"firmware must be one of {sorted(_CODES)}, got {firmware!r}")
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.firmware: Firmware = firmware
        self.rate_hz = rate_hz
        self.imu_rate_hz = imu_rate_hz
        self.raw_imu = raw_imu
        self.raw_distances = raw_distances
        self.telemetry = telemetry
        self.quality = quality
        self.speed_extension = speed_extension
        self.beacons = tuple(beacons)
        self.beacons_period_s = beacons_period_s
        self.latency_ms = latency_ms
        self.legacy_timestamps = legacy_timestamps
        self.faults = faults if faults is not None else Faults()
        self.clock = clock
        self.nmea = False
        self.frames_sent: dict[int, int] = {}
        self.corrupted_sent = 0
        self.bytes_dropped = 0
        self._codes = _CODES[firmware]
        self._hedgehogs = [_Hedgehog(address, pose_fn or circle_pose(clock), other=False)]
        self._hedgehogs += [_Hedgehog(a, fn, other=True) for a, fn in (others or {}).items()]
        self._rng = random.Random(seed)
        self._epoch_unix_s = epoch_unix_s
        self._t0_s = clock.monotonic()  # wake-up: 32-bit device clocks restart on replug
        self._rt_t0_s = self._t0_s  # the real-time (Unix) clock keeps running
        self._io_lock = threading.Lock()
        self._stop = threading.Event()
        self._pause_until_s = -math.inf
        self._held_tail = b""
        self._pty = PtyPair(link_path)
        os.set_blocking(self._pty.master_fd, False)
        self._thread: threading.Thread | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    @property
    def path(self) -> str:
        """The port a reader opens (the stable link when one was given)."""
        return self._pty.path

    @property
    def plugged(self) -> bool:
        return self._pty.is_open

    def start(self) -> None:
        if self._thread is None:
            if self._epoch_unix_s is None:
                self._epoch_unix_s = time.time()  # a fake device's own real-time clock
            self._thread = threading.Thread(target=self._run, name="fake-marvelmind", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._io_lock:
            self._pty.close()

    close = stop

    def __enter__(self) -> FakeMarvelmind:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- fault injection ----------------------------------------------------------------------
    def unplug(self) -> None:
        """Close the pty (the reader's reads fail) and remove the link, like a USB unplug."""
        with self._io_lock:
            self._pty.hang_up()

    def replug(self) -> None:
        """A fresh pty at the same link path; streaming resumes with the wake-up clock reset."""
        with self._io_lock:
            self._pty.reopen()
            os.set_blocking(self._pty.master_fd, False)
            self._t0_s = self.clock.monotonic()

    def stall(self, duration_s: float, *, mid_frame: bool = False) -> None:
        """Write nothing for ``duration_s``; with ``mid_frame`` the next position frame is cut
        in two around the pause."""
        self._pause_until_s = self.clock.monotonic() + duration_s
        if mid_frame:
            frame = self._position_frame(self._hedgehogs[0], self.clock.monotonic())
            half = len(frame) // 2
            self._write(frame[:half])
            self._held_tail = frame[half:]

    def send(self, packet: Packet) -> None:
        """Write one intact frame now."""
        self._write(encode(packet))
        self.frames_sent[packet.code] = self.frames_sent.get(packet.code, 0) + 1

    def write_raw(self, data: bytes) -> None:
        self._write(data)

    def read_host(self, timeout_s: float) -> bytes:
        """What the host wrote to the device (acknowledgements) within ``timeout_s``."""
        with self._io_lock:
            fd = self._pty.master_fd
        if fd < 0:
            return b""
        return self._pty.read(timeout_s)

    # -- streaming ----------------------------------------------------------------------------
    def _run(self) -> None:
        now_s = self.clock.monotonic()
        next_pos_s = next_imu_s = next_beacons_s = now_s
        while not self._stop.is_set():
            now_s = self.clock.monotonic()
            if now_s < self._pause_until_s:
                self.clock.sleep(min(0.01, self._pause_until_s - now_s))
                continue
            if self._held_tail:
                self._write(self._held_tail)
                self._held_tail = b""
            if now_s >= next_beacons_s:
                self._emit_beacons()
                next_beacons_s = _next(next_beacons_s, self.beacons_period_s, now_s)
            if now_s >= next_pos_s:
                self._emit_positions(now_s)
                next_pos_s = _next(next_pos_s, 1.0 / self.rate_hz, now_s)
            if self.imu_rate_hz > 0 and now_s >= next_imu_s:
                self._emit_imu(now_s)
                next_imu_s = _next(next_imu_s, 1.0 / self.imu_rate_hz, now_s)
            wake_s = min(next_pos_s, next_beacons_s, next_imu_s if self.imu_rate_hz > 0 else math.inf)
            self.clock.sleep(max(0.0, min(0.02, wake_s - self.clock.monotonic())))

    def _emit_positions(self, now_s: float) -> None:
        if self.nmea:
            self._write(_nmea_sentences(self._hedgehogs[0].pose_fn()))
            return
        for hedgehog in self._hedgehogs:
            self._emit(self._position_frame(hedgehog, now_s), self._codes["pos"])
            if self.raw_distances and hedgehog.last is not None:
                self._emit(encode(self._distances(hedgehog, now_s)), self._codes["dist"])
            if self.telemetry:
                self._emit(encode(Telemetry(Code.TELEMETRY, hedgehog.address, 3.987, -62)), Code.TELEMETRY)
            if self.quality:
                self._emit(encode(Quality(Code.QUALITY, hedgehog.address, 87, 0)), Code.QUALITY)

    def _position_frame(self, hedgehog: _Hedgehog, now_s: float) -> bytes:
        pose = hedgehog.pose_fn()
        flags = 0x00 if self.legacy_timestamps else 0x02
        if hedgehog.other:
            flags |= 0x40
        speed: tuple[float, float, float] | None = None
        if pose is None:
            x_m = y_m = z_m = 0.0
            flags |= 0x01
            orientation = 0x2000
        else:
            x_m, y_m, z_m, heading_deg = pose
            orientation = 0x2000 if heading_deg is None else (round(heading_deg * 10.0) % 3600) | 0x1000
            self._track(hedgehog, (x_m, y_m, z_m), now_s)
            if self.speed_extension and self.firmware == "realtime":
                speed = hedgehog.velocity_mps
        position = Position(self._codes["pos"], hedgehog.address, x_m, y_m, z_m, flags, orientation,
                            self._timestamp(now_s, realtime=self.firmware == "realtime"), self.latency_ms,
                            speed_mps=speed)
        return encode(position)

    def _track(self, hedgehog: _Hedgehog, xyz: tuple[float, float, float], now_s: float) -> None:
        if hedgehog.last is not None and hedgehog.last_t_s is not None and now_s > hedgehog.last_t_s:
            dt_s = now_s - hedgehog.last_t_s
            vx, vy, vz = ((a - b) / dt_s for a, b in zip(xyz, hedgehog.last, strict=True))
            hedgehog.velocity_mps = (vx, vy, vz)
        hedgehog.last, hedgehog.last_t_s = xyz, now_s

    def _timestamp(self, now_s: float, *, realtime: bool) -> int:
        if realtime:
            return round(((self._epoch_unix_s or 0.0) + now_s - self._rt_t0_s) * 1000.0)
        elapsed_s = now_s - self._t0_s
        units = elapsed_s * (64.0 if self.legacy_timestamps else 1000.0)
        return int(units) & 0xFFFFFFFF

    def _distances(self, hedgehog: _Hedgehog, now_s: float) -> RawDistances:
        assert hedgehog.last is not None
        items = [DistanceItem(a, math.dist(hedgehog.last, (x, y, z)), 0) for a, x, y, z in self.beacons[:4]]
        items += [DistanceItem(0, 0.0, 0x01)] * (4 - len(items))
        realtime = self.firmware == "realtime"
        return RawDistances(self._codes["dist"], hedgehog.address, (items[0], items[1], items[2], items[3]),
                            self._timestamp(now_s, realtime=realtime), self.latency_ms)

    def _emit_beacons(self) -> None:
        if self.nmea or not self.beacons:
            return
        code = self._codes["beacons"]
        packet = StationaryBeacons(code, tuple(StationaryBeacon(a, x, y, z) for a, x, y, z in self.beacons))
        self._emit(encode(packet), code)

    def _emit_imu(self, now_s: float) -> None:
        if self.nmea:
            return
        hedgehog = self._hedgehogs[0]
        pose = hedgehog.pose_fn()
        if pose is None:
            return
        x_m, y_m, z_m, heading_deg = pose
        realtime = self.firmware == "realtime"
        ts = self._timestamp(now_s, realtime=realtime)
        half = math.radians(heading_deg or 0.0) / 2.0
        fused = FusedImu(self._codes["fused"], hedgehog.address, (x_m, y_m, z_m),
                         (math.cos(half), 0.0, 0.0, math.sin(half)), hedgehog.velocity_mps, (0.0, 0.0, 0.0),
                         ts, 0x02 if heading_deg is None else 0x00)
        self._emit(encode(fused), fused.code)
        if self.raw_imu:
            raw = RawImu(self._codes["imu"], hedgehog.address, (0.0, 0.0, 9.80665), (0.0, 0.0, 0.0),
                         (0.2, 0.0, 0.4), ts, 0)
            self._emit(encode(raw), raw.code)

    def _emit(self, frame: bytes, code: int) -> None:
        """Write ``frame`` with the configured faults applied around it."""
        out, intact = apply_faults(frame, self.faults, self._rng)
        if intact:
            self.frames_sent[code] = self.frames_sent.get(code, 0) + 1
        else:
            self.corrupted_sent += 1
        self._write(out)

    def _write(self, data: bytes) -> None:
        with self._io_lock:
            fd = self._pty.master_fd
            if fd < 0:
                return  # unplugged: the bytes go nowhere, as on a real cable
            view = memoryview(data)
            while view:
                try:
                    written = os.write(fd, view)
                except BlockingIOError:
                    self.bytes_dropped += len(view)  # host not reading: the device overflows
                    return
                except OSError:
                    return
                view = view[written:]


def _next(previous_s: float, period_s: float, now_s: float) -> float:
    """The next deadline; skips missed periods instead of bursting to catch up."""
    nxt = previous_s + period_s
    return nxt if nxt > now_s else now_s + period_s


def _nmea_sentences(pose: tuple[float, float, float, float | None] | None) -> bytes:
    """A GGA + VTG pair as Marvelmind's NMEA mode would stream (content is illustrative)."""
    x_m, y_m = (pose[0], pose[1]) if pose is not None else (0.0, 0.0)
    bodies = [f"GPGGA,000000.00,{5000 + y_m:09.4f},N,{1000 + x_m:010.4f},E,1,08,1.0,0.3,M,0.0,M,,",
              "GPVTG,0.0,T,,M,0.0,N,0.0,K,A"]
    out = bytearray()
    for body in bodies:
        checksum = 0
        for byte in body.encode("ascii"):
            checksum ^= byte
        out += f"${body}*{checksum:02X}\r\n".encode("ascii")
    return bytes(out)
