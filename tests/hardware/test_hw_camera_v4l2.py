"""Real webcam: ``pytest -m hardware tests/hardware/test_hw_camera_v4l2.py --camera /dev/video0``
(or a ``/dev/v4l/by-id/...`` link). Skipped without ``--camera``. Asks for 640x480 MJPG at
30 fps; for a camera that cannot, name a mode it can do:
``HUSKYLOC_TEST_CAMERA_MODE=1280x720@30/MJPG``."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator

import numpy as np
import pytest

from drivers.camera.v4l2 import V4L2Camera
from drivers.errors import DeviceUnavailableError

pytestmark = pytest.mark.hardware


def _mode() -> tuple[int, int, float, str]:
    text = os.environ.get("HUSKYLOC_TEST_CAMERA_MODE", "640x480@30/MJPG")
    match = re.fullmatch(r"(\d+)x(\d+)@([\d.]+)/(\w{4})", text)
    if match is None:
        raise pytest.UsageError(f"HUSKYLOC_TEST_CAMERA_MODE: expected WxH@FPS/FOURCC, got {text!r}")
    return int(match[1]), int(match[2]), float(match[3]), match[4]


@pytest.fixture
def camera(request: pytest.FixtureRequest) -> Iterator[V4L2Camera]:
    device = request.config.getoption("--camera")
    if not device:
        pytest.skip("give --camera /dev/videoN to run against a real webcam")
    width, height, fps, fourcc = _mode()
    with V4L2Camera(str(device), width=width, height=height, fps=fps, fourcc=fourcc) as cam:
        yield cam


@pytest.mark.timeout(60)
def test_real_camera_streams_fresh_frames_at_its_rate(camera: V4L2Camera) -> None:
    camera.read(5.0)  # the first frames of a UVC camera can take a while
    frames = [camera.read(2.0) for _ in range(60)]
    times = np.array([f.t_mono_s for f in frames])
    assert np.all(np.diff(times) > 0)
    assert all(f.image_bgr.shape == (camera.mode.height, camera.mode.width, 3) for f in frames)
    measured_fps = (len(frames) - 1) / (times[-1] - times[0])
    assert measured_fps == pytest.approx(camera.mode.fps, rel=0.25)
    assert time.monotonic() - times[-1] < 0.5  # stamped on this process's monotonic clock
    print(f"mode {camera.mode}, {measured_fps:.1f} fps measured, timestamps from "
          f"{camera.timestamp_source}, dropped {camera.frames_dropped}")


@pytest.mark.timeout(60)
def test_real_camera_read_after_a_pause_is_fresh(camera: V4L2Camera) -> None:
    camera.read(5.0)
    time.sleep(1.0)
    frame = camera.read(2.0)
    assert time.monotonic() - frame.t_mono_s < 3.0 / camera.mode.fps + 0.1


def test_real_camera_refuses_an_impossible_mode(request: pytest.FixtureRequest) -> None:
    device = request.config.getoption("--camera")
    if not device:
        pytest.skip("give --camera /dev/videoN to run against a real webcam")
    with pytest.raises(DeviceUnavailableError, match="cannot do"):
        V4L2Camera(str(device), width=7, height=5)
