"""OpenCV ``VideoCapture`` behind a small seam.

:class:`FrameTransport` is all the camera facade needs from a capture source: negotiated mode,
blocking ``grab()``, ``retrieve()`` and the backend's frame timestamp. :class:`OpenCVTransport`
implements it for any OpenCV backend: ``CAP_V4L2`` on the robot, or ``CAP_FFMPEG`` on a video
file in tests, which exercises OpenCV's real capture code without a ``/dev/video`` device.
OpenCV errors are translated into :mod:`drivers.errors` here, at the boundary.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from typing import Any, Protocol

import cv2
import numpy as np
import numpy.typing as npt
import structlog

from drivers.camera.mode import CameraMode, fourcc_code, fourcc_text
from drivers.errors import DeviceUnavailableError, TransportError

__all__ = [
    "FrameTransport",
    "OpenCVTransport",
    "TransportFactory",
    "check_video_device",
    "v4l2_transport_factory",
]

log = structlog.get_logger(__name__)


class FrameTransport(Protocol):
    """One opened capture source. Not thread-safe: the grabber thread alone uses it."""

    @property
    def mode(self) -> CameraMode:
        """The mode the source actually delivers (after negotiation)."""
        ...

    def grab(self) -> bool:
        """Block until the next frame is in; False when the source is gone or stalled."""
        ...

    def retrieve(self) -> npt.NDArray[np.uint8] | None:
        """Decode the grabbed frame to BGR; None if it is corrupt."""
        ...

    def kernel_timestamp_s(self) -> float | None:
        """The driver's timestamp of the grabbed frame in seconds, or None if unknown."""
        ...

    def close(self) -> None: ...


#: (resolved device path, asked mode) -> an opened transport; raises DeviceUnavailableError
TransportFactory = Callable[[str, CameraMode], FrameTransport]


class OpenCVTransport:
    """``cv2.VideoCapture(path, api_preference)`` configured for ``asked``.

    Properties are set in the order V4L2 needs: FOURCC first (it decides which sizes exist),
    then size, then rate; the negotiated values are read back, never assumed.
    """

    def __init__(self, path: str, asked: CameraMode, *, api_preference: int = cv2.CAP_V4L2,
                 buffers: int | None = 2, grab_timeout_s: float | None = 2.0):
        self.path = path
        self.api_preference = api_preference
        try:
            capture = cv2.VideoCapture(path, api_preference)
        except cv2.error as exc:
            raise DeviceUnavailableError(f"{path}: OpenCV cannot open it: {exc}") from exc
        if not capture.isOpened():
            capture.release()
            raise DeviceUnavailableError(f"{path}: OpenCV cannot open it as a video capture device")
        self._capture: Any = capture
        self._is_v4l2 = capture.getBackendName() == "V4L2"
        if asked.fourcc:
            capture.set(cv2.CAP_PROP_FOURCC, fourcc_code(asked.fourcc))
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, asked.width)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, asked.height)
        if asked.fps > 0:
            capture.set(cv2.CAP_PROP_FPS, asked.fps)
        if buffers is not None:
            # the grabber drains the queue continuously; a short queue bounds how old a
            # frame can be when the thread was late
            capture.set(cv2.CAP_PROP_BUFFERSIZE, buffers)
        if grab_timeout_s is not None:
            capture.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, grab_timeout_s * 1000.0)
        self._mode = CameraMode(
            width=int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            height=int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            fps=float(capture.get(cv2.CAP_PROP_FPS) or 0.0),
            fourcc=fourcc_text(capture.get(cv2.CAP_PROP_FOURCC)),
        )

    @property
    def mode(self) -> CameraMode:
        return self._mode

    def grab(self) -> bool:
        try:
            return bool(self._capture.grab())
        except cv2.error as exc:
            raise TransportError(f"{self.path}: grab failed: {exc}") from exc

    def retrieve(self) -> npt.NDArray[np.uint8] | None:
        try:
            ok, image = self._capture.retrieve()
        except cv2.error as exc:
            raise TransportError(f"{self.path}: retrieve failed: {exc}") from exc
        if not ok or image is None or image.size == 0:
            return None
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        return np.ascontiguousarray(image, dtype=np.uint8)

    def kernel_timestamp_s(self) -> float | None:
        # Only V4L2's POS_MSEC is a driver timestamp (v4l2_buffer.timestamp); on a file it is
        # the media position, which is no clock at all.
        if not self._is_v4l2:
            return None
        msec = float(self._capture.get(cv2.CAP_PROP_POS_MSEC))
        return msec / 1000.0 if msec > 0 else None

    def close(self) -> None:
        self._capture.release()


def check_video_device(path: str) -> None:
    """Raise :class:`DeviceUnavailableError` unless ``path`` is a character device we may
    open; OpenCV itself only says "cannot open"."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise DeviceUnavailableError(f"{path}: no such device") from None
    except OSError as exc:
        raise DeviceUnavailableError(f"{path}: {exc.strerror or exc}") from exc
    if not stat.S_ISCHR(info.st_mode):
        raise DeviceUnavailableError(f"{path}: not a character device (not a V4L2 camera)")
    if not os.access(path, os.R_OK | os.W_OK):
        raise DeviceUnavailableError(f"{path}: permission denied (is the user in the 'video' group?)")


def v4l2_transport_factory(*, buffers: int | None = 2, grab_timeout_s: float | None = 2.0) -> TransportFactory:
    """The production factory: check the device node, then open it with ``CAP_V4L2``."""
    def open_v4l2(path: str, asked: CameraMode) -> FrameTransport:
        check_video_device(path)
        return OpenCVTransport(path, asked, api_preference=cv2.CAP_V4L2, buffers=buffers,
                               grab_timeout_s=grab_timeout_s)
    return open_v4l2
