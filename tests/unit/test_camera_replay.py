"""ReplayCamera: a recorded dataset played back with its own timing, on a scripted clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.camera.replay import ReplayCamera, read_recorded_samples
from drivers.errors import DeviceTimeoutError, DeviceUnavailableError
from helpers import ScriptedClock
from huskyloc.config import load_config
from huskyloc.dataset import DatasetWriter, Sample
from huskyloc.devices import open_devices


def replay_clock() -> ScriptedClock:
    """Time moves only when someone sleeps (a simulator at realtime_factor 0 behaves so)."""
    return ScriptedClock(5000.0, step_s=None)


RECORDED_T_S = [100.0, 100.1, 100.25, 100.3, 100.7, 101.0]


def gray(index: int) -> np.ndarray:
    return np.full((24, 32, 3), 20 + 30 * index, np.uint8)


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    root = tmp_path / "run"
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        for k, t_s in enumerate(RECORDED_T_S):
            writer.append(Sample(gray(k), x_m=0.1 * k, y_m=-0.2 * k, yaw_rad=0.05 * k, t_mono_s=t_s))
    return root


def test_frames_keep_the_recorded_spacing_divided_by_speed(dataset: Path) -> None:
    clock = replay_clock()
    with ReplayCamera(dataset, speed=2.0, clock=clock) as camera:
        frames = [camera.read(5.0) for _ in RECORDED_T_S]
        assert camera.finished
    spacing = np.diff([f.t_mono_s for f in frames])
    assert spacing == pytest.approx(np.diff(RECORDED_T_S) / 2.0)
    assert frames[0].t_mono_s == 5000.0  # stamped on our clock, not the recording's
    assert [f.seq for f in frames] == list(range(len(RECORDED_T_S)))
    assert clock.now_s == pytest.approx(5000.0 + (RECORDED_T_S[-1] - RECORDED_T_S[0]) / 2.0)


def test_each_frame_exposes_its_recorded_pose_and_image(dataset: Path) -> None:
    with ReplayCamera(dataset, clock=replay_clock()) as camera:
        for k in range(len(RECORDED_T_S)):
            frame = camera.read(5.0)
            pose = camera.recorded(frame.seq)
            assert (pose.index, pose.x_m, pose.y_m, pose.yaw_rad) == pytest.approx((k, 0.1 * k, -0.2 * k, 0.05 * k))
            assert pose.t_mono_s == pytest.approx(RECORDED_T_S[k])
            assert abs(float(frame.image_bgr.mean()) - (20 + 30 * k)) < 2.0


def test_a_slow_reader_gets_the_newest_due_frame(dataset: Path) -> None:
    clock = replay_clock()
    with ReplayCamera(dataset, clock=clock) as camera:
        assert camera.read(1.0).seq == 0
        clock.now_s += 0.32  # busy: frames 1, 2 and 3 fell due meanwhile
        frame = camera.read(1.0)
        assert frame.seq == 3 and camera.frames_dropped == 2
        assert frame.t_mono_s == pytest.approx(5000.0 + 0.3)  # when it was due, not when read


def test_drop_late_false_delivers_every_frame(dataset: Path) -> None:
    clock = replay_clock()
    with ReplayCamera(dataset, drop_late=False, clock=clock) as camera:
        camera.read(1.0)
        clock.now_s += 10.0
        assert [camera.read(1.0).seq for _ in range(5)] == [1, 2, 3, 4, 5]
        assert camera.frames_dropped == 0


def test_a_frame_not_due_within_the_timeout_times_out(dataset: Path) -> None:
    clock = replay_clock()
    with ReplayCamera(dataset, clock=clock) as camera:
        camera.read(1.0)
        camera.read(1.0)  # frame 1, 0.1 s later
        with pytest.raises(DeviceTimeoutError):
            camera.read(0.1)  # frame 2 is due 0.15 s after frame 1
        assert camera.read(1.0).seq == 2


def test_end_of_recording_times_out_unless_looping(dataset: Path) -> None:
    clock = replay_clock()
    with ReplayCamera(dataset, speed=0, clock=clock) as camera:
        seqs = [camera.read(1.0).seq for _ in RECORDED_T_S]
        assert seqs == list(range(6))
        with pytest.raises(DeviceTimeoutError):
            camera.read(0.5)
    with ReplayCamera(dataset, speed=0, loop=True, clock=replay_clock()) as camera:
        frames = [camera.read(1.0) for _ in range(8)]
        assert camera.recorded(frames[7].seq).index == 1 and not camera.finished


def test_session_boundaries_do_not_stall_playback(tmp_path: Path) -> None:
    root = tmp_path / "two-sessions"
    for start_s in (500.0, 20.0):  # second run after a reboot: monotonic time went backwards
        with DatasetWriter(root, mode="random-walk", fsync=False) as writer:
            for k in range(3):
                writer.append(Sample(gray(k), 0.0, 0.0, 0.0, t_mono_s=start_s + 0.1 * k))
    clock = replay_clock()
    with ReplayCamera(root, clock=clock) as camera:
        times = [camera.read(1.0).t_mono_s for _ in range(6)]
    assert np.diff(times) == pytest.approx([0.1] * 5)
    with ReplayCamera(root, session=1, clock=replay_clock()) as camera:
        assert len(camera.samples) == 3 and camera.samples[0].session == 1


def test_torn_rows_and_missing_images_are_skipped(dataset: Path) -> None:
    (dataset / "images" / "000002.jpg").unlink()
    with open(dataset / "poses.csv", "a", encoding="utf-8") as handle:
        handle.write("6,images/000006.jpg,1.0,101.2,0.5,0.5")  # a crash mid-append
    samples, skipped = read_recorded_samples(dataset)
    assert [s.index for s in samples] == [0, 1, 3, 4, 5] and skipped == 2


def test_empty_or_absent_dataset_is_unavailable(tmp_path: Path) -> None:
    with pytest.raises(DeviceUnavailableError, match=r"cannot read poses\.csv"):
        ReplayCamera(tmp_path / "nothing")
    DatasetWriter(tmp_path / "empty", mode="teleop", fsync=False).close()
    with pytest.raises(DeviceUnavailableError, match="no replayable samples"):
        ReplayCamera(tmp_path / "empty")


def test_config_builds_the_replay_camera(dataset: Path) -> None:
    config = load_config(None, ["camera.backend=replay", f"camera.replay_dataset={dataset}",
                                "camera.replay_speed=0"])
    with open_devices(config, base=False, beacon=False) as devices:
        assert isinstance(devices.camera, ReplayCamera)
        assert devices.camera.read(1.0).seq == 0


def test_config_without_dataset_names_the_key() -> None:
    from huskyloc.errors import ConfigError

    config = load_config(None, ["camera.backend=replay"])
    with pytest.raises(ConfigError, match=r"camera\.replay_dataset"), \
            open_devices(config, base=False, beacon=False):
        pass


def test_config_builds_v4l2_and_reports_a_missing_camera(tmp_path: Path) -> None:
    config = load_config(None, ["camera.backend=v4l2", f"camera.device={tmp_path / 'video0'}"])
    with pytest.raises(DeviceUnavailableError, match="no such device"), \
            open_devices(config, base=False, beacon=False):
        pass
