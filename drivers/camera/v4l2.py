"""USB webcam through OpenCV's V4L2 backend (``camera.backend: v4l2``).

A grabber thread owns the capture: it grabs continuously, so the driver queue never fills with
old frames, and keeps only the newest decoded frame in a one-frame slot. :meth:`read` hands out
each frame at most once and always the newest one, waiting for a fresh frame when the last one
was already read. Per frame:

- ``seq`` counts every frame the grabber received, across reconnects, so a gap in ``seq`` is a
  frame the reader never saw (it was overwritten in the slot);
- ``t_mono_s`` is chosen by :class:`~drivers.camera.mode.TimestampSelector`: the V4L2 driver's
  own timestamp when it is provably on our monotonic clock, else our clock read right after
  ``grab()`` returned (before decoding);
- ``frames_dropped`` = frames overwritten before a read took them + frames the device skipped
  (gaps in the driver timestamps; only measurable when those are in use).

When the camera disappears (grab fails, or too many corrupt frames in a row) the transport is
closed and re-opened with exponential backoff (:class:`drivers.link.ReconnectingReader` with a
:class:`drivers.link.Backoff`); the device path is resolved again each time, so
a ``/dev/v4l/by-id/...`` link that now points at another ``/dev/videoN`` is followed. Reads
time out with :class:`~drivers.errors.DeviceTimeoutError` while it is away.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import numpy.typing as npt
import structlog

from drivers.camera.mode import CameraMode, TimestampSelector, fourcc_code, frames_missed, mode_problems
from drivers.camera.transport import FrameTransport, TransportFactory
from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Camera
from drivers.errors import DeviceUnavailableError, DriverError
from drivers.link import Backoff, LinkLostError, ReconnectingReader
from drivers.types import Frame

__all__ = ["V4L2Camera", "resolve_device"]

log = structlog.get_logger(__name__)

#: corrupt frames in a row after which the camera is treated as gone
MAX_BAD_FRAMES = 30
JOIN_TIMEOUT_S = 5.0


def resolve_device(device: str) -> str:
    """``"0"`` -> ``/dev/video0``; a symlink (``/dev/v4l/by-id/...``, a udev name) -> its target.

    Raises :class:`DeviceUnavailableError` when nothing is there, naming the link and target.
    """
    path = f"/dev/video{device}" if device.isdigit() else device
    resolved = os.path.realpath(path)
    if not os.path.exists(resolved):
        via = f" (link to {resolved})" if resolved != os.path.abspath(path) else ""
        raise DeviceUnavailableError(f"camera {device}: no such device{via}")
    return resolved


class V4L2Camera(Camera):
    """A V4L2 webcam. Opening is synchronous: a missing device or a mode the device cannot do
    raises :class:`DeviceUnavailableError` from the constructor.

    ``transport_factory`` opens the capture (default: OpenCV ``CAP_V4L2``); tests give one
    that opens a video file with OpenCV instead. ``strict_mode=False`` accepts whatever mode
    the device negotiated (logged as a warning).
    """

    def __init__(self, device: str = "/dev/video0", *, width: int = 640, height: int = 480,
                 fps: float = 30.0, fourcc: str = "MJPG", buffers: int = 2,
                 strict_mode: bool = True, timestamp: str = "auto",
                 reconnect_backoff_s: float = 0.5, reconnect_backoff_max_s: float = 5.0,
                 grab_timeout_s: float = 2.0, clock: Clock = SYSTEM_CLOCK,
                 transport_factory: TransportFactory | None = None):
        super().__init__(clock=clock)
        self.backoff = Backoff.from_fields(reconnect_backoff_s, reconnect_backoff_max_s)  # ValueError if it cannot work
        fourcc_code(fourcc)  # a bad FOURCC is a ValueError now, not a failed open later
        self.device = device
        self.asked = CameraMode(width, height, float(fps), fourcc)
        self.strict_mode = strict_mode
        if transport_factory is None:
            from drivers.camera.transport import v4l2_transport_factory

            transport_factory = v4l2_transport_factory(buffers=buffers, grab_timeout_s=grab_timeout_s)
        self._factory = transport_factory
        self._timestamps = TimestampSelector(timestamp)
        self.path = ""
        self.mode = self.asked
        self.frames_captured = 0
        self.frames_overwritten = 0
        self.frames_lost = 0
        self.reconnects = 0
        self._cond = threading.Condition()
        self._slot: Frame | None = None
        self._slot_taken = True
        self._next_seq = 0
        self._connected = False
        self._bad_in_row = 0  # this connection: corrupt frames in a row, last driver timestamp
        self._last_kernel_s: float | None = None
        self._grabber: ReconnectingReader[FrameTransport] = ReconnectingReader(
            open=self._connect, read=self._grab_one, close=self._close_transport, backoff=self.backoff,
            name=f"camera-grabber {device}", connection_made=self._reconnected,
            connection_lost=self._lost, open_failed=self._reconnect_failed)
        self._grabber.start(self._connect())

    # -- public ----------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def timestamp_source(self) -> str:
        """``"kernel"`` or ``"grab"``: where the current connection's timestamps come from."""
        return self._timestamps.source

    # -- Camera hooks ----------------------------------------------------------------------
    def _grab(self, timeout_s: float) -> Frame | None:
        deadline_s = time.monotonic() + timeout_s  # a real wait, whatever clock stamps frames
        with self._cond:
            while self._closed or self._slot is None or self._slot_taken:
                remaining_s = deadline_s - time.monotonic()
                if self._closed or remaining_s <= 0:
                    return None
                self._cond.wait(remaining_s)
            self._slot_taken = True
            return self._slot

    def _close(self) -> None:
        with self._cond:
            self._cond.notify_all()
        if not self._grabber.stop(join_timeout_s=JOIN_TIMEOUT_S):
            log.warning("camera.grabber_stuck", device=self.device)

    # -- connection ------------------------------------------------------------------------
    def _connect(self) -> FrameTransport:
        path = resolve_device(self.device)
        transport = self._factory(path, self.asked)
        problems = mode_problems(self.asked, transport.mode)
        if problems:
            if self.strict_mode:
                transport.close()
                where = self.device if path == self.device else f"{self.device} ({path})"
                raise DeviceUnavailableError(f"camera {where} cannot do {self.asked}: {'; '.join(problems)}")
            log.warning("camera.mode_differs", device=self.device, asked=str(self.asked),
                        got=str(transport.mode), problems=problems)
        self.path = path
        self.mode = transport.mode
        self._timestamps.reset()
        self._connected = True
        log.info("camera.opened", device=self.device, path=path, mode=str(transport.mode))
        return transport

    def _reconnected(self, transport: FrameTransport) -> None:
        self.reconnects += 1
        log.info("camera.reconnected", device=self.device, reconnects=self.reconnects)

    def _reconnect_failed(self, exc: BaseException, attempts: int) -> None:
        if attempts == 1 or attempts % 10 == 0:
            log.warning("camera.reconnect_failed", device=self.device, error=str(exc), attempts=attempts)

    def _lost(self, exc: BaseException) -> None:
        if not isinstance(exc, DriverError):  # a bug or an odd OpenCV failure must not end capture for good
            log.error("camera.grabber_failed", device=self.device, error=str(exc), error_type=type(exc).__name__)
        log.warning("camera.lost", device=self.device, path=self.path, reason=str(exc))

    def _close_transport(self, transport: FrameTransport) -> None:
        self._connected = False
        self._bad_in_row, self._last_kernel_s = 0, None
        transport.close()

    # -- grabber thread (drivers.link.ReconnectingReader) ------------------------------------
    def _grab_one(self, transport: FrameTransport) -> None:
        """Grab one frame into the slot; raises LinkLostError (or DriverError) when the source fails."""
        if not transport.grab():
            raise LinkLostError("grab failed")
        t_grab_s = self.clock.monotonic()
        t_kernel_s = transport.kernel_timestamp_s()
        image = transport.retrieve()
        if image is None:
            self._bad_in_row += 1
            with self._cond:
                self.frames_lost += 1
                self.frames_dropped = self.frames_overwritten + self.frames_lost
            if self._bad_in_row >= MAX_BAD_FRAMES:
                raise LinkLostError(f"{self._bad_in_row} corrupt frames in a row")
            return
        self._bad_in_row = 0
        choice = self._timestamps.choose(t_grab_s, t_kernel_s)
        missed = 0
        if choice.source == "kernel":
            if self._last_kernel_s is not None:
                missed = frames_missed(self._last_kernel_s, choice.t_mono_s, self.mode.fps)
            self._last_kernel_s = choice.t_mono_s
        self._publish(image, choice.t_mono_s, missed)

    def _publish(self, image: npt.NDArray[np.uint8], t_mono_s: float, missed: int) -> None:
        with self._cond:
            if self._slot is not None and not self._slot_taken:
                self.frames_overwritten += 1
            self.frames_lost += missed
            self.frames_dropped = self.frames_overwritten + self.frames_lost
            self._slot = Frame(image_bgr=image, t_mono_s=t_mono_s, seq=self._next_seq)
            self._slot_taken = False
            self._next_seq += 1
            self.frames_captured += 1
            self._cond.notify_all()
