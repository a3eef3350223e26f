"""The simulated robot's true pose, from ``huskyloc sim devices`` to a sim camera in another
process (docs/simulation.md "The mixed setup").

One Unix datagram per physics step: ``HLP1`` + ``t_mono_s, x_m, y_m, yaw_rad`` (little-endian
doubles) + the world's name in UTF-8. ``t_mono_s`` is the *wall* ``time.monotonic()`` of the
step, which both processes on one machine share (each sim clock has its own epoch).

- :class:`PosePublisher` (the ``sim devices`` side) sends without blocking and without a
  receiver: nobody bound, or a full queue, drops the datagram. A newest-value channel, so the
  physics never waits on a camera.
- :class:`PoseFollower` (the camera side) binds the socket path, drains it on its own thread
  into a short history and answers :meth:`PoseFollower.pose_at`: the pose interpolated at a
  time, waiting until a step at or after that time has arrived. A silent link, a gap between
  steps or a time older than the history is ``None``, never a stale pose passed off as fresh.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import stat
import struct
import threading
from dataclasses import dataclass
from pathlib import Path

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.geometry import Pose2D, interpolate_pose
from drivers.sim.clock import SimClock
from drivers.sim.world import SimWorld
from drivers.timeseries import TimeSeries

__all__ = ["POSE_LINK_NAME", "LinkedPose", "PoseFollower", "PosePublisher", "decode_pose", "encode_pose",
           "wall_minus_sim_s"]

log = structlog.get_logger(__name__)

#: the socket's name in ``sim devices --link-dir DIR``
POSE_LINK_NAME = "pose"
MAGIC = b"HLP1"
_HEADER = struct.Struct("<4s4d")
#: sun_path is 108 bytes including the terminating NUL
MAX_SOCKET_PATH_BYTES = 107


@dataclass(frozen=True)
class LinkedPose:
    """The robot's true base pose at wall-clock ``t_mono_s`` (``time.monotonic()``)."""

    t_mono_s: float
    x_m: float
    y_m: float
    yaw_rad: float


def encode_pose(pose: LinkedPose, world: str) -> bytes:
    return _HEADER.pack(MAGIC, pose.t_mono_s, pose.x_m, pose.y_m, pose.yaw_rad) + world.encode()


def decode_pose(data: bytes) -> tuple[LinkedPose, str] | None:
    """``(pose, world name)``, or None for anything that is not a pose datagram."""
    if len(data) < _HEADER.size or data[:4] != MAGIC:
        return None
    _, t_s, x_m, y_m, yaw_rad = _HEADER.unpack_from(data)
    if not all(math.isfinite(v) for v in (t_s, x_m, y_m, yaw_rad)):
        return None
    return LinkedPose(t_s, x_m, y_m, yaw_rad), data[_HEADER.size:].decode(errors="replace")


def wall_minus_sim_s(clock: SimClock, wall: Clock = SYSTEM_CLOCK) -> float:
    """The offset that turns a real-time (``realtime_factor`` 1) sim clock's time into wall
    time. Any other pace has no fixed offset, so it is refused."""
    if clock.realtime_factor != 1.0:
        raise ValueError(f"the pose link needs a real-time world (realtime_factor 1), "
                         f"got {clock.realtime_factor}")
    return wall.monotonic() - clock.monotonic()


def _linked(pose: Pose2D, t_mono_s: float) -> LinkedPose:
    return LinkedPose(t_mono_s, pose.x_m, pose.y_m, pose.yaw_rad)


def check_socket_path(path: Path) -> None:
    """Raise ValueError when ``path`` cannot name a Unix socket."""
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        raise ValueError(f"{path}: longer than {MAX_SOCKET_PATH_BYTES} bytes, too long for a Unix socket")


class PosePublisher:
    """Sends ``world``'s true pose at every physics step to the socket at ``path``."""

    def __init__(self, world: SimWorld, path: str | Path, *, wall: Clock = SYSTEM_CLOCK):
        self.path = Path(path)
        check_socket_path(self.path)
        self.world = world
        self._offset_s = wall_minus_sim_s(world.clock, wall)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._address = os.fsencode(self.path)
        self._connected: bool | None = None  # None: not tried yet; logged on every change only
        self.sent = 0
        self.dropped = 0
        world.add_step_listener(self._on_step)

    def _on_step(self, t_s: float) -> None:
        pose = self.world.robot.pose  # the step just taken (called with the world's lock held)
        data = encode_pose(LinkedPose(t_s + self._offset_s, pose.x_m, pose.y_m, pose.yaw_rad),
                           self.world.spec.name)
        try:
            self._sock.sendto(data, self._address)
        except (BlockingIOError, FileNotFoundError, ConnectionRefusedError):
            # no camera bound (yet, any more) or it is behind: drop, never wait
            self.dropped += 1
            self._note(False)
            return
        except OSError as exc:
            self.dropped += 1
            if self._connected is not False:
                log.warning("sim.pose_link_error", path=str(self.path), error=str(exc))
            self._connected = False
            return
        self.sent += 1
        self._note(True)

    def _note(self, connected: bool) -> None:
        if connected != self._connected:
            log.info("sim.pose_link", path=str(self.path), receiver=connected, sent=self.sent,
                     dropped=self.dropped)
            self._connected = connected

    def close(self) -> None:
        self.world.remove_step_listener(self._on_step)
        self._sock.close()


class PoseFollower:
    """Receives the poses a :class:`PosePublisher` sends to ``path``.

    ``world``: the expected world name; datagrams from another world are ignored (with one
    warning), since rendering one room at another's poses would be a plausible-looking lie.
    ``max_gap_s``: two steps further apart than this are not interpolated between.

    The steps sit in a :class:`~drivers.timeseries.TimeSeries` (ordered: a repeat is dropped;
    no hold: a time before the history is unknown), serialised under the condition that
    :meth:`pose_at` waits on.
    """

    def __init__(self, path: str | Path, *, world: str | None = None, history_s: float = 2.0,
                 max_gap_s: float = 0.1, wall: Clock = SYSTEM_CLOCK):
        self.path = Path(path)
        check_socket_path(self.path)
        self.world = world
        self.max_gap_s = max_gap_s
        self.history_s = history_s
        self._wall = wall
        self._cond = threading.Condition()
        # the steps as stamped poses (t_mono_s = the step's wall time); ValueError for a bad gap
        self._poses: TimeSeries[Pose2D] = TimeSeries(interpolate_pose, max_gap_s=max_gap_s,
                                                     history_s=history_s, ordered=True)
        self._closed = False
        self.received = 0
        self.rejected = 0
        self._sock = self._bind(self.path)
        self._sock.settimeout(0.1)  # bounds close() latency
        self._thread = threading.Thread(target=self._receive, name="sim-pose-link", daemon=True)
        self._thread.start()
        log.info("sim.pose_link_bound", path=str(self.path), world=world)

    @staticmethod
    def _bind(path: Path) -> socket.socket:
        if not path.parent.is_dir():
            raise ValueError(f"{path}: the folder {path.parent} does not exist (start `huskyloc sim devices "
                             f"--link-dir {path.parent}` first)")
        if path.exists() or path.is_symlink():
            if not stat.S_ISSOCK(os.lstat(path).st_mode):
                raise ValueError(f"{path}: exists and is not a socket")
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            try:
                probe.connect(os.fsencode(path))
            except ConnectionRefusedError:
                os.unlink(path)  # left by a camera that died: nobody reads it
            else:
                raise ValueError(f"{path}: another process is already following this pose link")
            finally:
                probe.close()
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            sock.bind(os.fsencode(path))
        except OSError as exc:
            sock.close()
            raise ValueError(f"{path}: cannot bind: {exc.strerror or exc}") from exc
        return sock

    def _receive(self) -> None:
        warned = False
        while not self._closed:
            try:
                data = self._sock.recv(512)
            except TimeoutError:
                continue
            except OSError:
                if self._closed:
                    return
                raise
            decoded = decode_pose(data)
            if decoded is None or (self.world is not None and decoded[1] != self.world):
                self.rejected += 1
                if not warned:
                    log.warning("sim.pose_link_rejected", path=str(self.path), expected_world=self.world,
                                got_world=None if decoded is None else decoded[1])
                    warned = True
                continue
            pose = decoded[0]
            with self._cond:
                if not self._poses.add(pose.t_mono_s, Pose2D(pose.x_m, pose.y_m, pose.yaw_rad, pose.t_mono_s)):
                    continue  # a repeat (a second publisher on the same path): keep time increasing
                self.received += 1
                self._cond.notify_all()

    def newest(self) -> LinkedPose | None:
        with self._cond:
            newest = self._poses.newest()
        return None if newest is None or newest.value is None else _linked(newest.value, newest.t_mono_s)

    def pose_at(self, t_mono_s: float, timeout_s: float) -> LinkedPose | None:
        """The pose at wall time ``t_mono_s``, interpolated between the two steps around it;
        waits up to ``timeout_s`` for a step at or after it. None when none came, when the
        steps around it are more than ``max_gap_s`` apart, or when it is older than the history."""
        deadline_s = self._wall.monotonic() + max(timeout_s, 0.0)
        with self._cond:
            while (newest := self._poses.newest()) is None or newest.t_mono_s < t_mono_s:
                remaining_s = deadline_s - self._wall.monotonic()
                if remaining_s <= 0 or self._closed:
                    return None
                self._cond.wait(remaining_s)
            # a step at or after t_mono_s is in: an exact step, two around it, or (before the
            # history: we cannot know where it was; across a gap) None
            found = self._poses.at(t_mono_s)
        # stamped with the time asked for (exact: the step's own), not interpolate_pose's sum
        return None if found is None else _linked(found[0], t_mono_s)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)
        self._sock.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)

    def __enter__(self) -> PoseFollower:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
