"""The Camera contract (``drivers/contracts.py``, DESIGN.md §3), one suite for every backend:

- ``v4l2``: the real :class:`V4L2Camera` through OpenCV on an MJPG file (``helpers.video``:
  there is no ``/dev/video`` here), paced like a camera;
- ``sim``: the MuJoCo-rendered camera on a stepped world (time passes when the test steps it);
- ``replay``: :class:`ReplayCamera` on a recorded dataset, on a scripted clock;
- ``v4l2-hardware``: a real webcam, with ``-m hardware --camera=/dev/videoN`` (mode from
  ``HUSKYLOC_TEST_CAMERA_MODE``, as ``tests/hardware``; tests that starve the camera skip).

What the contract promises: ``read(timeout_s)`` returns a :class:`Frame` — a BGR ``uint8``
image of the camera's size, a ``t_mono_s`` on the camera's clock (never ahead of it) that
increases from read to read, a ``seq`` that increases (never the same frame twice) — and it
is the *newest* frame: frames that went by unread are skipped and counted in
``frames_dropped``; no frame within ``timeout_s`` raises :class:`DeviceTimeoutError`;
``frames_read`` counts the reads; ``close()`` is idempotent and a closed camera gives no frame.

No assertion rests on a real-time margin: frames going by are waited for (real time, generous
deadlines) or stepped (scripted and sim clocks).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.contracts import Camera
from drivers.errors import DeviceTimeoutError
from drivers.types import Frame
from helpers import ScriptedClock, wait_until
from helpers.worlds import CRATE_ROOM

pytestmark = pytest.mark.timeout(60)


@dataclass
class CameraRig:
    name: str
    camera: Camera
    #: (height, width) the frames must have
    shape: tuple[int, int]
    #: returns once at least ``count`` more frames than ``frame`` exist (unread)
    let_frames_pass: Callable[[Frame, int], None]
    #: make frames stop coming (None: not possible from here); then a read of ``starved_timeout_s`` times out
    starve: Callable[[], None] | None = None
    starved_timeout_s: float = 0.2


# -- backends ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def v4l2_rig(tmp_path: Path, device: str | None = None) -> Iterator[CameraRig]:
    from drivers.camera.v4l2 import V4L2Camera
    from helpers.video import FPS, HEIGHT, WIDTH, paced, write_video

    if device is None:
        video = write_video(tmp_path / "camera.avi", 400)
        camera = V4L2Camera(str(video), width=WIDTH, height=HEIGHT, fps=FPS, reconnect_backoff_s=0.02,
                            reconnect_backoff_max_s=0.05, transport_factory=paced(0.005))
    else:
        width, height, fps, fourcc = _hardware_mode()
        camera = V4L2Camera(device, width=width, height=height, fps=fps, fourcc=fourcc)
        camera.read(5.0)  # the first frames of a UVC camera can take a while

    def let_frames_pass(frame: Frame, count: int) -> None:
        assert wait_until(lambda: camera.frames_captured >= frame.seq + 1 + count, 20.0)

    def starve() -> None:
        os.rename(video, tmp_path / "unplugged.avi")  # the file ends and cannot be reopened
        assert wait_until(lambda: not camera.connected, 20.0)

    with camera:
        yield CameraRig("v4l2" if device is None else "v4l2-hardware", camera,
                        (camera.mode.height, camera.mode.width), let_frames_pass,
                        starve if device is None else None)


def _hardware_mode() -> tuple[int, int, float, str]:
    text = os.environ.get("HUSKYLOC_TEST_CAMERA_MODE", "640x480@30/MJPG")
    match = re.fullmatch(r"(\d+)x(\d+)@([\d.]+)/(\w{4})", text)
    if match is None:
        raise pytest.UsageError(f"HUSKYLOC_TEST_CAMERA_MODE: expected WxH@FPS/FOURCC, got {text!r}")
    return int(match[1]), int(match[2]), float(match[3]), match[4]


ROOM = CRATE_ROOM


@contextlib.contextmanager
def sim_rig(tmp_path: Path) -> Iterator[CameraRig]:
    from drivers.sim.devices import SimCamera
    from drivers.sim.spec import parse_world
    from drivers.sim.world import WorldOptions, open_world

    with open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=0)) as world, \
            SimCamera(world, width=32, height=24, fps=20.0) as camera:
        def let_frames_pass(frame: Frame, count: int) -> None:
            world.clock.sleep(count * camera.period_s)

        # a sim camera always has a next frame: a read shorter than the frame period times out
        yield CameraRig("sim", camera, (24, 32), let_frames_pass, lambda: None,
                        starved_timeout_s=0.3 * camera.period_s)


REPLAY_SPACING_S = 0.05


@contextlib.contextmanager
def replay_rig(tmp_path: Path) -> Iterator[CameraRig]:
    from drivers.camera.replay import ReplayCamera
    from huskyloc.dataset import DatasetWriter, Sample

    root = tmp_path / "run"
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        for k in range(40):
            image = np.full((24, 32, 3), 5 * k, np.uint8)
            writer.append(Sample(image, x_m=0.1 * k, y_m=0.0, yaw_rad=0.0, t_mono_s=300.0 + REPLAY_SPACING_S * k))
    clock = ScriptedClock(7000.0, step_s=None)
    with ReplayCamera(root, clock=clock) as camera:
        def let_frames_pass(frame: Frame, count: int) -> None:
            clock.advance(count * REPLAY_SPACING_S)

        def starve() -> None:  # play to the end of the recording
            while not camera.finished:
                camera.read(1.0)

        yield CameraRig("replay", camera, (24, 32), let_frames_pass, starve)


RIGS: dict[str, Callable[[Path], contextlib.AbstractContextManager[CameraRig]]] = {
    "v4l2": v4l2_rig,
    "sim": sim_rig,
    "replay": replay_rig,
}
#: backends that still hand out frames after close() (a gap in the contract, kept visible)
RENDERS_AFTER_CLOSE: dict[str, str] = {}  # backend -> why it still renders after close() (none today)


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "camera_backend" not in metafunc.fixturenames:
        return
    params: list[Any] = [pytest.param(name, id=name) for name in RIGS]
    if metafunc.config.getoption("--camera") is not None:
        params.append(pytest.param("v4l2-hardware", id="v4l2-hardware", marks=pytest.mark.hardware))
    metafunc.parametrize("camera_backend", params)


@pytest.fixture
def rig(camera_backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[CameraRig]:
    if camera_backend == "v4l2-hardware":
        if "hardware" not in (request.config.option.markexpr or ""):
            pytest.skip("real hardware runs only with -m hardware")
        with v4l2_rig(tmp_path, str(request.config.getoption("--camera"))) as hardware:
            yield hardware
        return
    with RIGS[camera_backend](tmp_path) as made:
        yield made


# -- the suite -------------------------------------------------------------------------------------
def test_frames_are_bgr_uint8_of_the_camera_size(rig: CameraRig) -> None:
    for _ in range(5):
        frame = rig.camera.read(10.0)
        assert isinstance(frame.image_bgr, np.ndarray) and frame.image_bgr.dtype == np.uint8
        assert frame.image_bgr.shape == (*rig.shape, 3)


def test_timestamps_and_seq_increase_on_the_camera_clock(rig: CameraRig) -> None:
    frames = []
    for _ in range(8):
        frame = rig.camera.read(10.0)
        assert frame.t_mono_s <= rig.camera.clock.monotonic() + 1e-6  # never ahead of the clock
        frames.append(frame)
    assert all(b.t_mono_s > a.t_mono_s for a, b in itertools.pairwise(frames))
    assert all(b.seq > a.seq for a, b in itertools.pairwise(frames))  # never the same frame twice
    assert rig.camera.frames_read == 8


def test_read_returns_the_newest_frame_and_counts_the_skipped(rig: CameraRig) -> None:
    first = rig.camera.read(10.0)
    dropped_before = rig.camera.frames_dropped
    rig.let_frames_pass(first, 5)  # a slow consumer: frames go by unread
    newest = rig.camera.read(10.0)
    # not the next queued one: at least the four between were skipped and counted (``seq``
    # says nothing here: SimCamera numbers the frames it hands out, the others every frame)
    assert rig.camera.frames_dropped - dropped_before >= 4
    assert newest.seq > first.seq and newest.t_mono_s > first.t_mono_s
    again = rig.camera.read(10.0)
    assert again.seq > newest.seq


def test_no_frame_within_the_timeout_raises(rig: CameraRig) -> None:
    if rig.starve is None:
        pytest.skip(f"{rig.name} cannot be starved from here")
    rig.camera.read(10.0)
    rig.starve()
    reads_before = rig.camera.frames_read
    with pytest.raises(DeviceTimeoutError):
        for _ in range(100):  # what was grabbed before the end may still be handed out
            rig.camera.read(rig.starved_timeout_s)
    assert rig.camera.frames_read - reads_before < 100


def test_close_is_idempotent_and_a_closed_camera_gives_no_frame(rig: CameraRig,
                                                                 request: pytest.FixtureRequest) -> None:
    if rig.name in RENDERS_AFTER_CLOSE:
        request.applymarker(pytest.mark.xfail(reason=RENDERS_AFTER_CLOSE[rig.name], strict=True))
    rig.camera.read(10.0)
    rig.camera.close()
    rig.camera.close()
    assert rig.camera.closed
    with pytest.raises(DeviceTimeoutError):
        rig.camera.read(0.1)


def test_the_context_manager_closes(rig: CameraRig) -> None:
    with rig.camera as camera:
        assert camera is rig.camera
        camera.read(10.0)
    assert rig.camera.closed
