"""A dataset cannot be overwritten, mixed or mistaken: never an index that exists on disk,
a checksum that pairs each row with its own image, one place / camera size / pose frame per
dataset, and a full disk that leaves nothing half-written. ENOSPC is injected at the one
``write(2)`` the store uses (``helpers.disk.FullDisk``), so the real store code runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

import huskyloc.dataset.layout as layout
import huskyloc.fileio as fileio
from helpers.disk import FullDisk
from huskyloc.cli import main
from huskyloc.dataset import DatasetWriter, Sample, read_dataset
from huskyloc.dataset.check import check_dataset
from huskyloc.dataset.identity import DatasetIdentity, DatasetMismatchError, check_target, jpeg_size
from huskyloc.dataset.layout import POSES_COLUMNS_V1
from huskyloc.dataset.repairing import repair
from huskyloc.errors import InputError
from huskyloc.fileio import DiskFullError

APARTMENT = DatasetIdentity(place="apartment", camera=(8, 8), pose_frame="base")


def sample(k: int, width: int = 8) -> Sample:
    image = np.full((8, width, 3), (k * 37) % 256, np.uint8)
    image[0, 0] = (k, 255 - k, 7)  # every sample's JPEG differs
    return Sample(image, x_m=0.1 * k, y_m=0.2 * k, yaw_rad=0.01 * k, t_mono_s=100.0 + k)


def make(root: Path, count: int, *, identity: DatasetIdentity | None = None, start: int = 0,
         width: int = 8, manifest: dict[str, object] | None = None) -> None:
    with DatasetWriter(root, mode="teleop", fsync=False, identity=identity, manifest=manifest) as writer:
        for k in range(start, start + count):
            writer.append(sample(k, width))


def snapshot(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "images").iterdir())}


def tmp_files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*.tmp"))


# -- never an index that exists on disk --------------------------------------------------------
def test_a_lost_manifest_is_refused_with_the_repair_command_and_nothing_is_overwritten(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make(root, 3)
    images = snapshot(root)
    (root / "dataset.yaml").unlink()
    with pytest.raises(InputError, match=r"dataset\.yaml: missing: run `huskyloc dataset check .*ds --repair`"):
        DatasetWriter(root, mode="teleop", fsync=False)
    assert snapshot(root) == images and not (root / "dataset.yaml").exists()
    result = repair(root)
    assert result.manifest_rebuilt and result.after.consistent
    assert read_dataset(root).manifest["camera"] == {"width": 8, "height": 8}  # read from the images
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        assert writer.append(sample(9)).index == 3 and writer.session == 1
    assert {k: v for k, v in snapshot(root).items() if k in images} == images
    assert check_dataset(root).consistent


def test_an_unreadable_manifest_is_refused_too(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make(root, 2)
    for text in (b"\xff\xfe not UTF-8", b"sessions: [unclosed\n"):
        (root / "dataset.yaml").write_bytes(text)
        with pytest.raises(InputError, match=r"dataset\.yaml: .*--repair") as info:
            DatasetWriter(root, mode="teleop", fsync=False)
        assert "\n" not in str(info.value)  # one line


def test_the_next_index_is_past_every_name_on_disk_whatever_the_rows_say(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make(root, 3)
    images = snapshot(root)
    header = (root / "poses.csv").read_text().splitlines(keepends=True)[0]
    (root / "poses.csv").write_text(header + "6,images/000006.jpg,bad\n")  # every good row lost
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        assert writer.next_index == 7  # past the row that does not parse
    (root / "images/.000007.jpg.tmp").write_bytes(b"\xff\xd8 a crashed write")
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        (root / "images/000009.jpg").write_bytes(b"not ours")  # appears while the writer is open
        assert writer.next_index == 8
        row = writer.append(sample(5))
        assert row.index == 8
        assert writer.append(sample(6)).index == 10  # 000009.jpg is taken: skipped, not overwritten
    assert (root / "images/000009.jpg").read_bytes() == b"not ours"
    assert {k: v for k, v in snapshot(root).items() if k in images} == images


# -- a per-row image checksum --------------------------------------------------------------------
def test_rows_carry_the_crc32_of_their_image(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make(root, 2)
    rows = read_dataset(root).rows
    assert [r.image_crc32 for r in rows] == [layout.image_crc32((root / r.image).read_bytes()) for r in rows]
    assert (root / "poses.csv").read_text().splitlines()[0].endswith(",image_crc32")


def test_a_row_is_never_kept_with_an_image_that_is_not_its_own(tmp_path: Path) -> None:
    """What the old restart-at-0 bug left: old rows, new images under their names, new rows
    with the same indices. Check sees it; repair keeps only rows whose image is their own."""
    root = tmp_path / "ds"
    make(root, 3)
    first = (root / "poses.csv").read_text().splitlines(keepends=True)
    other = tmp_path / "other"
    make(other, 2, start=20)
    second = (other / "poses.csv").read_text().splitlines(keepends=True)[1:]
    for name in ("000000.jpg", "000001.jpg"):  # overwritten by the second capture
        (root / "images" / name).write_bytes((other / "images" / name).read_bytes())
    with open(root / "poses.csv", "a", encoding="utf-8") as handle:
        handle.writelines(second)
    report = check_dataset(root)
    assert report.count("image_mismatch") == 2 and [n for n, _, _ in report.good] == [4, 5, 6]
    assert "not the one written for this row" in report.format_text()
    result = repair(root)
    assert result.after.consistent
    assert (root / "poses.csv").read_text().splitlines(keepends=True)[1:] == [first[3], *second]
    for row in read_dataset(root).rows:
        assert row.image_crc32 == layout.image_crc32((root / row.image).read_bytes())
    assert "image_mismatch" in (root / "orphans/dropped-rows.csv").read_text()


def test_a_schema_1_dataset_is_read_checked_and_continued_in_its_own_format(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make(root, 2)
    old = [",".join(POSES_COLUMNS_V1) + "\n"]
    old += [line.rsplit(",", 1)[0] + "\n" for line in (root / "poses.csv").read_text().splitlines()[1:]]
    (root / "poses.csv").write_text("".join(old))
    manifest = yaml.safe_load((root / "dataset.yaml").read_text())
    (root / "dataset.yaml").write_text(yaml.safe_dump({**manifest, "schema_version": 1}))
    assert [r.image_crc32 for r in read_dataset(root).rows] == [None, None]
    assert check_dataset(root).consistent
    make(root, 1, start=5)
    text = (root / "poses.csv").read_text().splitlines()
    assert text[:3] == [line.rstrip("\n") for line in old] and text[3].count(",") == len(POSES_COLUMNS_V1) - 1
    assert yaml.safe_load((root / "dataset.yaml").read_text())["schema_version"] == 1
    assert check_dataset(root).consistent


# -- one place, one camera size, one pose frame --------------------------------------------------
@pytest.mark.parametrize(("other", "message"), [
    (DatasetIdentity("cabin", (8, 8), "base"), "world/map: dataset 'apartment', this run 'cabin'"),
    (DatasetIdentity("apartment", (16, 8), "base"), "camera size: dataset 8x8, this run 16x8"),
    (DatasetIdentity("apartment", (8, 8), "camera"), "pose frame: dataset 'base', this run 'camera'"),
])
def test_appending_other_samples_is_refused_before_anything_is_written(
        tmp_path: Path, other: DatasetIdentity, message: str) -> None:
    root = tmp_path / "ds"
    make(root, 2, identity=APARTMENT, manifest={"map": "map/apartment.yaml", "camera": {"width": 8, "height": 8}})
    before = {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    with pytest.raises(DatasetMismatchError, match=message):
        DatasetWriter(root, mode="teleop", fsync=False, identity=other)
    assert {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()} == before
    make(root, 1, identity=APARTMENT, start=2)  # the same kind of samples: a new session
    assert len(read_dataset(root).rows) == 3


def test_check_target_refuses_files_and_foreign_folders(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="exists and is not a directory"):
        check_target(tmp_path / "file")
    with pytest.raises(InputError, match="file is a file, not a directory"):
        check_target(tmp_path / "file" / "ds")
    foreign = tmp_path / "photos"
    (foreign / "images").mkdir(parents=True)
    (foreign / "images/a.jpg").write_bytes(b"somebody's")
    with pytest.raises(InputError, match=r"not empty and not a dataset .*holds images/"):
        DatasetWriter(foreign, mode="teleop", fsync=False)
    assert sorted(p.name for p in foreign.rglob("*")) == ["a.jpg", "images"]  # untouched
    (tmp_path / "empty" / "images").mkdir(parents=True)
    assert check_target(tmp_path / "empty") is False and check_target(tmp_path / "new" / "ds") is False
    lost = tmp_path / "lost"
    make(lost, 1)
    (lost / "poses.csv").unlink()
    with pytest.raises(InputError, match=r"poses\.csv: missing .*--repair"):
        check_target(lost)


def test_check_flags_a_dataset_that_is_already_mixed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "ds"
    make(root, 2)  # written without identities, as huskyloc did before it compared them
    make(root, 2, start=2, width=16)
    (root / "map").mkdir()
    for place in ("apartment", "cabin"):
        (root / "map" / f"{place}.yaml").write_text("image: x.pgm\n")
    report = check_dataset(root)
    details = [p.detail for p in report.problems if p.kind == "mixed"]
    assert report.counts() == {"mixed": 2}, report.format_text()
    assert "2 image sizes: 8x8 (2 rows from index 0), 16x8 (2 rows from index 2)" in details
    assert "map/ holds the maps of 2 places: apartment, cabin" in details
    assert "repair cannot unmix it" in report.format_text()
    result = repair(root)
    assert not result.changed and result.after.count("mixed") == 2
    assert main(["dataset", "check", str(root), "--repair"]) == 1
    assert "still inconsistent" in capsys.readouterr().err


def test_check_flags_sessions_that_recorded_different_identities(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make(root, 1, identity=APARTMENT)
    make(root, 1, start=1, identity=APARTMENT)
    manifest = yaml.safe_load((root / "dataset.yaml").read_text())
    assert [s["identity"] for s in manifest["sessions"]] == [APARTMENT.as_dict()] * 2
    manifest["sessions"][1]["identity"]["pose_frame"] = "camera"  # as a hand-edited manifest would allow
    (root / "dataset.yaml").write_text(yaml.safe_dump(manifest))
    (detail,) = [p.detail for p in check_dataset(root).problems if p.kind == "mixed"]
    assert detail.startswith("sessions recorded different identities: sessions 0: ")


def test_jpeg_size_reads_the_frame_header() -> None:
    import cv2

    ok, data = cv2.imencode(".jpg", np.zeros((9, 17, 3), np.uint8))
    assert ok and jpeg_size(data.tobytes()) == (17, 9)
    assert jpeg_size(b"\xff\xd8\xff\xd9") is None


# -- a full disk ---------------------------------------------------------------------------------
def test_enospc_on_an_image_leaves_nothing_of_the_sample(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "ds"
    writer = DatasetWriter(root, mode="teleop")
    writer.append(sample(0))
    rows_before = (root / "poses.csv").read_bytes()
    manifest_before = (root / "dataset.yaml").read_bytes()
    monkeypatch.setattr(fileio, "_os_write", FullDisk(root))
    with pytest.raises(DiskFullError, match=r"images/\.000001\.jpg\.tmp: no space left on device"):
        writer.append(sample(1))
    writer.close()  # the closing manifest update fails too: logged, not raised
    assert not writer.manifest_written
    assert (root / "poses.csv").read_bytes() == rows_before and list(snapshot(root)) == ["000000.jpg"]
    assert (root / "dataset.yaml").read_bytes() == manifest_before and tmp_files(root) == []
    monkeypatch.undo()
    assert check_dataset(root).counts() == {"manifest": 1}  # only the session's sample count
    assert repair(root).after.consistent


@pytest.mark.parametrize("short", [False, True])
def test_enospc_on_the_row_takes_the_image_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, short: bool) -> None:
    root = tmp_path / "ds"
    writer = DatasetWriter(root, mode="teleop")
    writer.append(sample(0))
    rows_before = (root / "poses.csv").read_bytes()
    monkeypatch.setattr(fileio, "_os_write", FullDisk(root, only="poses.csv", short=short))
    with pytest.raises(DiskFullError, match=r"poses\.csv: no space left on device"):
        writer.append(sample(1))
    assert (root / "poses.csv").read_bytes() == rows_before  # a short write is cut back
    assert list(snapshot(root)) == ["000000.jpg"] and tmp_files(root) == []
    monkeypatch.undo()  # space freed: the writer carries on
    assert writer.append(sample(2)).index == 1
    writer.close()
    assert check_dataset(root).consistent


def test_below_the_free_space_floor_nothing_is_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "ds"
    monkeypatch.setattr(fileio, "free_bytes", lambda path: 5_000_000)
    floor = r"5\.0 MB free, below the 10 MB floor \(capture\.min_free_mb\)"
    with (DatasetWriter(root, mode="teleop", fsync=False, min_free_bytes=10_000_000) as writer,
          pytest.raises(DiskFullError, match=floor)):
        writer.append(sample(0))
    assert list(snapshot(root)) == [] and len((root / "poses.csv").read_text().splitlines()) == 1


def test_atomic_write_on_a_full_disk_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "a.yaml"
    target.write_text("old\n")
    monkeypatch.setattr(fileio, "_os_write", FullDisk(tmp_path))
    with pytest.raises(DiskFullError, match=r"\.a\.yaml\.tmp: no space left"):
        fileio.atomic_write_text(target, "new\n")
    assert target.read_text() == "old\n" and tmp_files(tmp_path) == []
    assert DiskFullError("x").exit_code == fileio.DISK_FULL_EXIT == 4
