"""A webcam stand-in for :class:`~drivers.camera.v4l2.V4L2Camera` without ``/dev/video``: an
MJPG ``.avi`` written with ``cv2.VideoWriter`` and opened through the same
:class:`~drivers.camera.transport.OpenCVTransport` the robot uses (``CAP_FFMPEG`` on a file).

Each frame carries its index in eight 16-pixel blocks (one bit each, which MJPG keeps exact),
so a test can tell which frame it got. A file yields frames as fast as they are decoded, so
:class:`PacedTransport` sleeps one frame period per grab, as a camera would block.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from drivers.camera.mode import CameraMode
from drivers.camera.transport import FrameTransport, OpenCVTransport

__all__ = ["BITS", "FPS", "HEIGHT", "WIDTH", "PacedTransport", "frame_image", "frame_index", "paced", "write_video"]

WIDTH, HEIGHT, BITS = 128, 16, 8  # eight 16x16 blocks, one bit each: MJPG keeps them exact
FPS = 30.0


def frame_image(index: int) -> npt.NDArray[np.uint8]:
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    for bit in range(BITS):
        if index >> bit & 1:
            image[:, bit * 16:(bit + 1) * 16] = 255
    return image


def frame_index(image: npt.NDArray[np.uint8]) -> int:
    return sum(1 << bit for bit in range(BITS) if image[:, bit * 16:(bit + 1) * 16].mean() > 128)


def write_video(path: Path, frames: int, *, size: tuple[int, int] = (WIDTH, HEIGHT)) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, size)
    assert writer.isOpened()
    for index in range(frames):
        image = frame_image(index)
        writer.write(image if size == (WIDTH, HEIGHT) else cv2.resize(image, size))
    writer.release()
    return path


class PacedTransport:
    """OpenCV on a file, blocking ``period_s`` per grab like a camera at that rate."""

    def __init__(self, path: str, asked: CameraMode, period_s: float):
        self._inner = OpenCVTransport(path, asked, api_preference=cv2.CAP_FFMPEG)
        self._period_s = period_s
        self.opened_path = path

    @property
    def mode(self) -> CameraMode:
        return self._inner.mode

    def grab(self) -> bool:
        time.sleep(self._period_s)
        return self._inner.grab()

    def retrieve(self) -> npt.NDArray[np.uint8] | None:
        return self._inner.retrieve()

    def kernel_timestamp_s(self) -> float | None:
        return self._inner.kernel_timestamp_s()

    def close(self) -> None:
        self._inner.close()


def paced(period_s: float, opened: list[str] | None = None) -> Callable[[str, CameraMode], FrameTransport]:
    """A transport factory of :class:`PacedTransport`; ``opened`` collects the paths opened."""
    def factory(path: str, asked: CameraMode) -> FrameTransport:
        transport = PacedTransport(path, asked, period_s)
        if opened is not None:
            opened.append(path)
        return transport
    return factory
