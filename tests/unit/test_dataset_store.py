"""DatasetWriter: durability order, sessions on re-run, the writer lock, crash leftovers."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from huskyloc.dataset import DatasetWriter, Sample, read_dataset
from huskyloc.dataset.lock import DatasetBusyError, lock_held
from huskyloc.dataset.reader import iter_rows


def sample(k: int) -> Sample:
    image = np.full((8, 8, 3), (k * 37) % 256, np.uint8)
    return Sample(image, x_m=0.1 * k, y_m=0.2 * k, yaw_rad=0.01 * k, t_mono_s=100.0 + k)


def test_image_is_durable_under_its_name_before_its_row_is_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "ds"
    writer = DatasetWriter(root, mode="teleop")
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def poses_has_row() -> bool:
        return len((root / "poses.csv").read_text().splitlines()) > 1

    def fsync(fd: int) -> None:
        target = Path(os.readlink(f"/proc/self/fd/{fd}"))
        name = target.relative_to(root.resolve()).as_posix() if target != root.resolve() else "."
        if name == "poses.csv":
            # the row is flushed, and the image is complete under its final name
            assert poses_has_row()
            assert (root / "images/000000.jpg").read_bytes().endswith(b"\xff\xd9")
        else:
            assert not poses_has_row()
        events.append(("fsync", name))
        real_fsync(fd)

    def replace(src: Any, dst: Any) -> None:
        assert not poses_has_row()
        events.append(("rename", f"{Path(src).name} -> {Path(dst).name}"))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    writer.append(sample(0))
    monkeypatch.undo()
    writer.close()
    assert events == [("fsync", "images/.000000.jpg.tmp"),
                      ("rename", ".000000.jpg.tmp -> 000000.jpg"),
                      ("fsync", "images"),
                      ("fsync", "poses.csv")]


def test_rerun_adds_a_session_and_overwrites_nothing(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, mode="random-walk", manifest={"camera": {"width": 8}}) as writer:
        for k in range(3):
            writer.append(sample(k))
    first_bytes = {p.name: p.read_bytes() for p in (root / "images").iterdir()}
    first_lines = (root / "poses.csv").read_text().splitlines()
    with DatasetWriter(root, mode="teleop") as writer:
        assert writer.session == 1
        for k in range(3, 5):
            writer.append(sample(k))
    dataset = read_dataset(root)
    assert [r.index for r in dataset.rows] == [0, 1, 2, 3, 4]
    assert [r.session for r in dataset.rows] == [0, 0, 0, 1, 1]
    assert [r.mode for r in dataset.rows] == ["random-walk"] * 3 + ["teleop"] * 2
    assert (root / "poses.csv").read_text().splitlines()[:4] == first_lines
    assert all((root / "images" / name).read_bytes() == data for name, data in first_bytes.items())
    sessions = dataset.manifest["sessions"]
    assert [(s["session"], s["mode"], s["samples"]) for s in sessions] == [(0, "random-walk", 3), (1, "teleop", 2)]
    assert dataset.manifest["camera"] == {"width": 8}  # kept from the first run


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, mode="teleop", fsync=False):
        assert lock_held(root)
        with pytest.raises(DatasetBusyError, match="another process is writing"):
            DatasetWriter(root, mode="teleop", fsync=False)
    assert not lock_held(root)
    DatasetWriter(root, mode="teleop", fsync=False).close()


def test_reopening_after_a_crash_cuts_the_torn_row_and_skips_used_names(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        for k in range(3):
            writer.append(sample(k))
    with open(root / "poses.csv", "a", encoding="utf-8") as handle:
        handle.write("3,images/000003.jpg,17000")  # the row in flight
    (root / "images/000003.jpg").write_bytes((root / "images/000002.jpg").read_bytes())
    (root / "orphans").mkdir()
    (root / "orphans/000004.jpg").write_bytes(b"moved by an earlier repair")
    assert len(read_dataset(root).rows) == 3  # a torn last row is ignored on reading
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        row = writer.append(sample(9))
    assert row.index == 5  # neither the orphan's name nor the moved one is reused
    numbers = [n for n, r, _ in iter_rows(root, strict=False) if r is not None]
    assert len(numbers) == 4 and [r.index for r in read_dataset(root).rows] == [0, 1, 2, 5]


def test_torn_row_in_the_middle_is_an_error_naming_the_line(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        writer.append(sample(0))
    text = (root / "poses.csv").read_text()
    (root / "poses.csv").write_text(text + "garbage\n" + text.splitlines()[1] + "\n")
    from huskyloc.errors import InputError

    with pytest.raises(InputError, match="line 3: torn or bad row"):
        read_dataset(root)


def test_manifest_is_yaml_with_schema_and_sessions(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    DatasetWriter(root, mode="teleop", name="kitchen", fsync=False).close()
    manifest = yaml.safe_load((root / "dataset.yaml").read_text())
    assert manifest["schema_version"] == 2 and manifest["name"] == "kitchen"
    assert manifest["sessions"][0]["samples"] == 0 and "ended" in manifest["sessions"][0]
