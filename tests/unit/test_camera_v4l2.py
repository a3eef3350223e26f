"""V4L2Camera's grabber, newest-frame slot, reconnect and errors, on OpenCV's own capture code.

There is no ``/dev/video`` here (no v4l2loopback), so the transport factory opens an MJPG
``.avi`` written with ``cv2.VideoWriter`` through ``cv2.VideoCapture(path, CAP_FFMPEG)``: the
same :class:`OpenCVTransport` the robot uses, on a file. A file yields frames as fast as they
are decoded, so :class:`PacedTransport` sleeps one frame period per grab, as a camera would
block (`helpers.video`). End of file looks like a camera that went away; renaming the file away and back is a
camera unplugged and plugged in again.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from drivers.camera.mode import CameraMode
from drivers.camera.v4l2 import V4L2Camera, resolve_device
from drivers.errors import DeviceTimeoutError, DeviceUnavailableError
from helpers import wait_until
from helpers.video import FPS, HEIGHT, WIDTH, frame_index, paced, write_video


def captured_at_least(camera: V4L2Camera, count: int) -> bool:
    """Wait (generously: the grabber may be slow on a loaded machine) for ``count`` grabs."""
    return bool(wait_until(lambda: camera.frames_captured >= count, 20.0))


@pytest.fixture
def video(tmp_path: Path) -> Path:
    return write_video(tmp_path / "camera.avi", 200)


@pytest.fixture
def open_camera() -> Iterator[Callable[..., V4L2Camera]]:
    cameras: list[V4L2Camera] = []

    def make(device: Path | str, **kwargs: object) -> V4L2Camera:
        kwargs.setdefault("width", WIDTH)
        kwargs.setdefault("height", HEIGHT)
        kwargs.setdefault("fps", FPS)
        kwargs.setdefault("reconnect_backoff_s", 0.02)
        kwargs.setdefault("reconnect_backoff_max_s", 0.05)
        kwargs.setdefault("transport_factory", paced(0.005))
        camera = V4L2Camera(str(device), **kwargs)  # type: ignore[arg-type]
        cameras.append(camera)
        return camera

    yield make
    for camera in cameras:
        camera.close()


@pytest.mark.timeout(30)
def test_frames_arrive_in_order_with_seq_and_monotonic_time(
        video: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    opened_s = time.monotonic()
    camera = open_camera(video)
    frames = [camera.read(10.0) for _ in range(15)]
    read_s = time.monotonic()
    seqs = [f.seq for f in frames]
    times = [f.t_mono_s for f in frames]
    indices = [frame_index(f.image_bgr) for f in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == 15
    assert all(b > a for a, b in itertools.pairwise(times))
    assert indices == sorted(indices)
    assert all(f.image_bgr.shape == (HEIGHT, WIDTH, 3) and f.image_bgr.dtype == np.uint8 for f in frames)
    assert opened_s < times[0] and times[-1] <= read_s  # stamped on our monotonic clock
    assert camera.timestamp_source == "grab"  # a file has no driver timestamps
    assert camera.mode == CameraMode(WIDTH, HEIGHT, FPS, "MJPG")
    assert camera.frames_read == 15


@pytest.mark.timeout(30)
def test_read_returns_the_newest_frame_not_a_queued_one(
        video: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    camera = open_camera(video)
    first = camera.read(10.0)
    # a slow consumer: frames go by while it is busy (waited for, not slept: the grabber may be slow)
    assert wait_until(lambda: camera.frames_captured > first.seq + 25, 20.0)
    captured_before = camera.frames_captured
    newest = camera.read(10.0)
    # at least the newest frame that had been captured when read() was called
    assert newest.seq >= captured_before - 1
    assert newest.seq - first.seq > 20
    assert frame_index(newest.image_bgr) - frame_index(first.image_bgr) == newest.seq - first.seq
    assert camera.frames_dropped >= newest.seq - first.seq - 2
    again = camera.read(10.0)
    assert again.seq > newest.seq  # never the same frame twice


@pytest.mark.timeout(30)
def test_frames_dropped_counts_exactly_the_frames_never_read(
        video: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    camera = open_camera(video)
    seen = []
    for _ in range(10):
        seen.append(camera.read(10.0).seq)
        assert captured_at_least(camera, camera.frames_captured + 3)  # some go by unread
    camera.close()
    before_first = seen[0]
    between = seen[-1] - seen[0] + 1 - len(seen)
    after_last = max(0, camera.frames_captured - seen[-1] - 2)  # the last one stays in the slot
    assert between > 0
    assert camera.frames_overwritten == before_first + between + after_last
    assert camera.frames_lost == 0
    assert camera.frames_dropped == camera.frames_overwritten


@pytest.mark.timeout(30)
def test_camera_that_vanishes_and_returns_is_reconnected(
        tmp_path: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    video = write_video(tmp_path / "camera.avi", 40)
    away = tmp_path / "unplugged.avi"
    camera = open_camera(video)
    before = camera.read(10.0)
    os.rename(video, away)  # unplugged: the file ends soon and cannot be reopened
    assert wait_until(lambda: not camera.connected, 20.0)
    with pytest.raises(DeviceTimeoutError):
        for _ in range(100):  # drain what was grabbed before the end
            camera.read(0.2)
    os.rename(away, video)  # plugged in again
    after = camera.read(10.0)
    assert camera.connected and camera.reconnects >= 1
    assert after.seq > before.seq  # sequence numbers carry on across reconnects
    assert after.t_mono_s > before.t_mono_s


@pytest.mark.timeout(30)
def test_by_id_link_is_resolved_again_on_reconnect(
        tmp_path: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    first = write_video(tmp_path / "video0.avi", 20)
    second = write_video(tmp_path / "video1.avi", 200)
    by_id = tmp_path / "usb-Logitech_Webcam-video-index0"
    by_id.symlink_to(first)
    opened: list[str] = []
    camera = open_camera(by_id, transport_factory=paced(0.005, opened))
    assert camera.path == str(first)
    by_id.unlink()
    by_id.symlink_to(second)  # re-enumerated as another /dev/videoN
    assert wait_until(lambda: str(second) in opened, 20.0)
    assert opened[0] == str(first)
    camera.read(10.0)
    assert camera.path == str(second)


def test_missing_device_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DeviceUnavailableError, match="no such device"):
        V4L2Camera(str(tmp_path / "video9"))
    dangling = tmp_path / "usb-Cam-video-index0"
    dangling.symlink_to(tmp_path / "video9")
    with pytest.raises(DeviceUnavailableError, match=r"no such device \(link to .*video9\)"):
        V4L2Camera(str(dangling))


def test_non_camera_paths_are_refused(tmp_path: Path) -> None:
    plain = tmp_path / "video0"
    plain.write_bytes(b"not a device")
    with pytest.raises(DeviceUnavailableError, match="not a character device"):
        V4L2Camera(str(plain))
    # a character device that is no camera: OpenCV's V4L2 backend itself refuses it
    with pytest.raises(DeviceUnavailableError, match="/dev/null: OpenCV cannot open"):
        V4L2Camera("/dev/null")


def test_device_index_means_dev_video(tmp_path: Path) -> None:
    with pytest.raises(DeviceUnavailableError, match="camera 57: no such device"):
        resolve_device("57")


def test_mode_the_device_cannot_do_is_refused(video: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    with pytest.raises(DeviceUnavailableError, match=r"cannot do 640x480@30fps/MJPG: size 128x16 instead"):
        open_camera(video, width=640, height=480)
    with pytest.raises(DeviceUnavailableError, match="30 fps instead of 60"):
        open_camera(video, fps=60.0)


@pytest.mark.timeout(30)
def test_lenient_mode_accepts_what_was_negotiated(video: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    camera = open_camera(video, width=640, height=480, strict_mode=False)
    assert camera.mode.width == WIDTH and camera.mode.height == HEIGHT
    assert camera.read(10.0).image_bgr.shape == (HEIGHT, WIDTH, 3)


def test_bad_fourcc_is_rejected_before_opening(video: Path) -> None:
    with pytest.raises(ValueError, match="FOURCC"):
        V4L2Camera(str(video), fourcc="MJPEG")


@pytest.mark.timeout(30)
def test_close_is_idempotent_and_stops_the_grabber(video: Path, open_camera: Callable[..., V4L2Camera]) -> None:
    camera = open_camera(video)
    camera.read(10.0)
    camera.close()
    camera.close()
    assert camera.closed and not camera.connected
    captured = camera.frames_captured
    time.sleep(0.05)
    assert camera.frames_captured == captured
    with pytest.raises(DeviceTimeoutError):
        camera.read(0.05)
