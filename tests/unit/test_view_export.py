"""``huskyloc dataset export-mcap``: every sample's image, pose and position and the dataset's map,
read back with the ``mcap`` reader library; bad input exits 2 before anything is written."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest

from huskyloc.cli import main
from huskyloc.dataset import DatasetWriter, Sample, read_dataset
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.view.readback import read_recording


def room_map(tmp_path: Path) -> Path:
    grid = np.full((40, 80), FREE, np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    return OccupancyMap(grid=grid, resolution_m=0.05, origin=(-1.0, -1.0, 0.0)).save(tmp_path / "room.yaml")


def two_sessions(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    map_path = room_map(tmp_path)
    for session, start_unix_s in enumerate((1_797_000_000.0, 1_797_000_100.0)):
        manifest = {"map": str(map_path)} if session == 0 else None
        with DatasetWriter(root, mode="random-walk", fsync=False, manifest=manifest) as writer:
            for k in range(5):
                # each session has its own monotonic clock: wall time orders them
                writer.append(Sample(np.full((16, 24, 3), 10 * k, np.uint8), 0.1 * k + session, 0.2, 0.05 * k,
                                     t_mono_s=50.0 + k, t_unix_s=start_unix_s + 0.5 * k))
    return root


def test_export_has_every_image_pose_and_the_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = two_sessions(tmp_path)
    out = tmp_path / "out" / "ds.mcap"
    assert main(["dataset", "export-mcap", str(root), "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["samples"] == 10 and summary["out"] == str(out)
    rows = sorted(read_dataset(root).rows, key=lambda r: r.t_unix_s)
    rec = read_recording(out)
    assert rec.complete
    assert rec.count("/camera/image") == rec.count("/pose/truth") == 10
    assert rec.count("/map") == 1 and rec.count("/pose/estimate") == 0
    stamps = [round(r.t_unix_s * 1e9) for r in rows]
    assert [m.log_time_ns for m in rec.messages["/pose/truth"]] == stamps
    assert [m.log_time_ns for m in rec.messages["/camera/image"]] == stamps
    images = [m.fields["data"] for m in rec.messages["/camera/image"]]
    assert [base64.b64decode(i) for i in images] == [(root / r.image).read_bytes() for r in rows]  # as stored
    xs = [m.fields["pose"]["position"]["x"] for m in rec.messages["/pose/truth"]]
    assert xs == [r.x_m for r in rows]
    samples = [s for m in rec.messages["/scene/samples"] for e in m.fields["entities"] for s in e["spheres"]]
    assert len(samples) == 10
    assert rec.messages["/map"][0].log_time_ns == stamps[0]
    assert min(m.log_time_ns for ms in rec.messages.values() for m in ms) == stamps[0]


def test_export_refuses_an_existing_recording_and_a_missing_dataset(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    root = two_sessions(tmp_path)
    out = tmp_path / "ds.mcap"
    out.write_bytes(b"keep me")
    assert main(["dataset", "export-mcap", str(root), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_bytes() == b"keep me"
    assert main(["dataset", "export-mcap", str(tmp_path / "nope"), "--out", str(tmp_path / "n.mcap")]) == 2
    assert not (tmp_path / "n.mcap").exists()
    (root / "images" / read_dataset(root).rows[3].image.split("/")[-1]).unlink()
    assert main(["dataset", "export-mcap", str(root), "--out", str(tmp_path / "m.mcap")]) == 2
    assert "missing image" in capsys.readouterr().err
    assert not (tmp_path / "m.mcap").exists()


def test_a_recording_draws_as_a_layout_picture(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from huskyloc.view.figure import plot_recording

    out = tmp_path / "ds.mcap"
    assert main(["dataset", "export-mcap", str(two_sessions(tmp_path)), "--out", str(out)]) == 0
    png = plot_recording(out, tmp_path / "fig" / "view.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
