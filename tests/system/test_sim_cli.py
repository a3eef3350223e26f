"""``huskyloc sim sample`` and ``huskyloc sim map`` end to end."""

from __future__ import annotations

import io
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import reap, renew_until, wait_until
from huskyloc.cli import main
from huskyloc.dataset import read_dataset
from huskyloc.occupancy import OccupancyMap


@pytest.mark.timeout(120)
def test_sample_writes_a_valid_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "apartment-ds"
    args = ["sim", "sample", "--world", "apartment", "--samples", "25", "--out", str(out), "--seed", "5",
            "--size", "64x48"]
    assert main(args) == 0
    assert capsys.readouterr().out.strip() == str(out)
    dataset = read_dataset(out)
    assert len(dataset.rows) == 25
    assert dataset.bounds() == (0.0, 0.0, 8.0, 8.0)
    assert dataset.manifest["camera"]["width"] == 64 and dataset.manifest["camera"]["height"] == 48
    assert dataset.manifest["world"]["name"] == "apartment"
    omap = OccupancyMap.load(out / dataset.manifest["map"])
    poses = dataset.poses()
    assert all(omap.is_free(x, y) for x, y, _ in poses)
    assert np.all(np.abs(poses[:, 2]) <= np.pi)
    images = [dataset.load_image(row) for row in dataset.rows[:5]]
    assert all(image.shape == (48, 64, 3) for image in images)
    assert not np.array_equal(images[0], images[1])
    # running again continues the dataset with a new session, never overwriting
    assert main([*args[:5], "3", *args[6:]]) == 0
    again = read_dataset(out)
    assert len(again.rows) == 28 and {r.session for r in again.rows} == {0, 1}


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_same_seed_same_poses_and_a_progress_bar_on_a_tty(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    terminal = _Terminal()
    for name in ("a", "b"):
        with monkeypatch.context() as patch:
            if name == "a":
                patch.setattr(sys, "stderr", terminal)
            assert main(["sim", "sample", "--world", "apartment", "--samples", "4", "--out", str(tmp_path / name),
                         "--seed", "9", "--size", "32x24"]) == 0
    assert np.array_equal(read_dataset(tmp_path / "a").poses(), read_dataset(tmp_path / "b").poses())
    bars = re.findall(r"\r\[([#.]{30})\] (\d+/\d+) ", terminal.getvalue())  # redrawn in place
    assert [done for _, done in bars] == ["1/4", "2/4", "3/4", "4/4"] and bars[-1][0] == "#" * 30


def test_map_verb(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "map", "--world", "cabin", "--out", str(tmp_path)]) == 0
    path = Path(capsys.readouterr().out.strip())
    assert path == tmp_path / "cabin.yaml" and (tmp_path / "cabin.pgm").is_file()
    omap = OccupancyMap.load(path)
    assert omap.is_free(3.5, 5.6) and not omap.is_free(2.4, 0.3)


def test_unknown_world_exits_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "map", "--world", "atlantis", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "atlantis" in err and "cabin" in err  # names the missing file and the known worlds


def test_bad_size_exits_two(tmp_path: Path) -> None:
    assert main(["sim", "sample", "--samples", "2", "--out", str(tmp_path), "--size", "big"]) == 2


@pytest.mark.timeout(90)
def test_devices_drive_the_real_serial_drivers(tmp_path: Path) -> None:
    """`sim devices` in a child process; the real A200 and Marvelmind drivers talk to it over
    the ptys it prints, the robot moves in the world, and SIGTERM ends it cleanly."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from drivers.husky.a200 import A200Base
    from drivers.marvelmind.reader import MarvelmindBeacon

    repo = Path(__file__).resolve().parents[2]
    child = subprocess.Popen([sys.executable, "-m", "huskyloc", "sim", "devices", "--world", "apartment",
                              "--link-dir", str(tmp_path)], cwd=repo, stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    try:
        assert child.stdout is not None
        paths = dict(child.stdout.readline().split() for _ in range(2))
        assert paths == {"husky-a200": str(tmp_path / "husky"), "marvelmind": str(tmp_path / "marvelmind")}
        with MarvelmindBeacon(paths["marvelmind"]) as beacon, A200Base(paths["husky-a200"]) as base:
            deadline = time.monotonic() + 20
            while (start := beacon.latest(1.0)) is None and time.monotonic() < deadline:
                time.sleep(0.1)
            assert start is not None
            assert (start.x_m, start.y_m) == pytest.approx((4.0, 4.0), abs=0.1)  # the world's start pose
            def moved_m() -> float:
                fix = beacon.latest(1.0)
                return -1.0 if fix is None else fix.x_m - start.x_m  # heading +x from the start

            # drive until it has moved: no real-time margin
            renew_until(lambda: base.set_velocity(0.4, 0.0), lambda: moved_m() > 0.3, 20.0, 0.05)
            base.stop()
            assert moved_m() > 0.3
            assert wait_until(lambda: base.odometry().x_m > 0.3, 10.0)
            # issue 11: stopped for longer than 3 s, the world used to recurse to death in its
            # physics or beacon thread while the process lived on, silent, and exited 0
            child.send_signal(signal.SIGSTOP)
            time.sleep(4.0)
            stopped_s = time.monotonic()
            child.send_signal(signal.SIGCONT)
            assert wait_until(lambda: (fix := beacon.latest(0.5)) is not None and fix.t_mono_s > stopped_s, 20.0)
            assert child.poll() is None
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=20) == 0
    finally:
        reap(child)
