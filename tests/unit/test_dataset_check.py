"""dataset check / repair: every kind of damage is found, and repair keeps every good sample."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
import yaml

from huskyloc.cli import main
from huskyloc.dataset import DatasetWriter, Sample, read_dataset
from huskyloc.dataset.check import check_dataset
from huskyloc.dataset.lock import DatasetBusyError
from huskyloc.dataset.repairing import repair
from huskyloc.errors import InputError


def make_dataset(root: Path, samples: int = 6, sessions: int = 1) -> Path:
    k = 0
    for _ in range(sessions):
        with DatasetWriter(root, mode="teleop", fsync=False) as writer:
            for _ in range(samples):
                image = np.full((8, 8, 3), (k * 29) % 256, np.uint8)
                writer.append(Sample(image, 0.1 * k, 0.0, 0.0, t_mono_s=float(k)))
                k += 1
    return root


def lines(root: Path) -> list[str]:
    return (root / "poses.csv").read_text().splitlines(keepends=True)


def kinds(root: Path) -> dict[str, int]:
    return check_dataset(root).counts()


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    return make_dataset(tmp_path / "ds")


def test_a_clean_dataset_is_consistent(ds: Path) -> None:
    report = check_dataset(ds)
    assert report.consistent and report.rows_good == 6 and report.images == 6
    assert "consistent" in report.format_text()


def test_torn_last_row(ds: Path) -> None:
    with open(ds / "poses.csv", "a", encoding="utf-8") as handle:
        handle.write(lines(ds)[-1][:25])
    report = check_dataset(ds)
    assert report.counts() == {"torn_row": 1}
    assert report.problems[0].line == 8 and report.rows_good == 6


def test_nul_tail_after_a_power_cut_is_a_torn_row(ds: Path) -> None:
    with open(ds / "poses.csv", "ab") as handle:
        handle.write(b"\x00" * 40 + b"\n" + b"\x00" * 20)
    assert kinds(ds) == {"torn_row": 2}


def test_orphan_image(ds: Path) -> None:
    (ds / "images/000006.jpg").write_bytes((ds / "images/000005.jpg").read_bytes())
    report = check_dataset(ds)
    assert report.counts() == {"orphan_image": 1} and report.problems[0].path == "images/000006.jpg"


def test_missing_image(ds: Path) -> None:
    (ds / "images/000002.jpg").unlink()
    report = check_dataset(ds)
    assert report.counts() == {"missing_image": 1, "manifest": 1}  # session 0 now has 5 good rows
    assert report.problems[0].line == 4


def test_tmp_files_bad_rows_duplicates_and_corrupt_images(ds: Path) -> None:
    (ds / "images/.000006.jpg.tmp").write_bytes(b"\xff\xd8 half")
    (ds / ".dataset.yaml.tmp").write_text("schema_version: 1\n")
    rows = lines(ds)
    bad = rows[2].replace(",0.100000,", ",zero point one,")
    dup_index = rows[3]
    dup_image = "99" + rows[4][1:]
    (ds / "poses.csv").write_text("".join([*rows[:2], bad, *rows[3:], dup_index, dup_image, "\n"]))
    (ds / "images/000005.jpg").write_bytes(b"\xff\xd8\xff\xe0 truncated")
    counts = kinds(ds)
    assert counts["tmp_file"] == 2 and counts["bad_row"] == 2 and counts["duplicate_index"] == 1
    assert counts["duplicate_image"] == 1 and counts["corrupt_image"] == 1
    assert counts["orphan_image"] == 2  # the bad row's and the corrupt row's images


def test_rows_cannot_point_outside_the_dataset(ds: Path) -> None:
    rows = lines(ds)
    rows[1] = rows[1].replace("images/000000.jpg", "../../etc/passwd")
    (ds / "poses.csv").write_text("".join(rows))
    assert kinds(ds)["unsafe_path"] == 1


def test_manifest_problems(ds: Path) -> None:
    manifest = yaml.safe_load((ds / "dataset.yaml").read_text())
    manifest["sessions"][0]["samples"] = 2
    (ds / "dataset.yaml").write_text(yaml.safe_dump(manifest))
    assert kinds(ds) == {"manifest": 1}
    (ds / "dataset.yaml").write_text("sessions: [unclosed\n")
    assert kinds(ds) == {"manifest": 1}
    (ds / "dataset.yaml").unlink()
    assert kinds(ds) == {"manifest": 1}


def test_not_a_dataset(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not a dataset"):
        check_dataset(tmp_path)


def test_repair_fixes_everything_and_keeps_every_good_sample(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds", samples=10, sessions=2)
    good_lines = lines(ds)[1:]
    (ds / "images/000003.jpg").unlink()                                   # missing image
    (ds / "images/000020.jpg").write_bytes((ds / "images/000001.jpg").read_bytes())  # orphan
    (ds / "images/.000021.jpg.tmp").write_bytes(b"\xff")                   # tmp
    with open(ds / "poses.csv", "a", encoding="utf-8") as handle:
        handle.write("21,images/000021.jpg,1")                            # torn
    expected = [line for line in good_lines if "images/000003.jpg" not in line]
    result = repair(ds)
    assert result.after.consistent, result.after.format_text()
    assert lines(ds)[1:] == expected  # byte for byte, in order
    assert sorted(p.name for p in (ds / "orphans").iterdir()) == ["000020.jpg", "dropped-rows.csv"]
    assert not (ds / "images/.000021.jpg.tmp").exists()
    dropped = (ds / "orphans/dropped-rows.csv").read_text()
    assert "images/000003.jpg" in dropped and "21,images/000021.jpg,1" in dropped
    dataset = read_dataset(ds)
    assert len(dataset.rows) == 19 and all(dataset.image_path(r).is_file() for r in dataset.rows)
    manifest = dataset.manifest
    assert [s["samples"] for s in manifest["sessions"]] == [9, 10]
    assert manifest["repairs"][-1]["problems"]["torn_row"] == 1
    assert manifest["repairs"][-1]["good_rows_kept"] == 19
    again = repair(ds)
    assert not again.changed  # idempotent


@pytest.mark.parametrize("seed", range(8))
def test_repair_keeps_every_good_sample_under_random_damage(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    ds = make_dataset(tmp_path / "ds", samples=12)
    rows = lines(ds)
    damaged: set[int] = set()
    for _ in range(rng.randint(1, 5)):
        k = rng.randrange(12)
        damaged.add(k)
        how = rng.choice(["unlink", "corrupt", "garble"])
        if how == "unlink":
            (ds / f"images/{k:06d}.jpg").unlink(missing_ok=True)
        elif how == "corrupt":
            (ds / f"images/{k:06d}.jpg").write_bytes(b"")
        else:
            rows[k + 1] = rows[k + 1].replace(",teleop,", ",teleop,x,")
    (ds / "poses.csv").write_text("".join(rows))
    if rng.random() < 0.5:
        with open(ds / "poses.csv", "a", encoding="utf-8") as handle:
            handle.write(rows[-1][: rng.randrange(1, len(rows[-1]) - 1)])
    good = [rows[k + 1] for k in range(12) if k not in damaged]
    images_before = {p.name: p.read_bytes() for p in (ds / "images").glob("*.jpg")}
    result = repair(ds)
    assert result.after.consistent
    assert lines(ds)[1:] == good
    dataset = read_dataset(ds)
    assert all(dataset.load_image(r).shape == (8, 8, 3) for r in dataset.rows)
    # no image was deleted: each is still in images/ or was moved, unchanged, to orphans/
    for name, data in images_before.items():
        kept = ds / "images" / name
        assert (kept if kept.exists() else ds / "orphans" / name).read_bytes() == data


def test_repair_rebuilds_a_missing_or_unreadable_manifest(ds: Path) -> None:
    (ds / "dataset.yaml").write_text("sessions: [unclosed\n")
    result = repair(ds)
    assert result.manifest_rebuilt and result.after.consistent
    assert list(ds.glob("dataset.yaml.unreadable-*"))  # kept for a human
    assert read_dataset(ds).manifest["sessions"][0]["samples"] == 6


def test_repair_refuses_while_a_writer_is_active(ds: Path) -> None:
    with DatasetWriter(ds, mode="teleop", fsync=False):
        assert check_dataset(ds).writer_active
        with pytest.raises(DatasetBusyError):
            repair(ds)


def test_repair_does_not_guess_about_an_unknown_schema(ds: Path) -> None:
    (ds / "images/000099.jpg").write_bytes(b"x")
    text = (ds / "dataset.yaml").read_text().replace("schema_version: 2", "schema_version: 7")
    (ds / "dataset.yaml").write_text(text)
    with pytest.raises(InputError, match="schema_version 7"):
        repair(ds)
    assert (ds / "images/000099.jpg").exists()


def test_cli_check_exit_codes_and_json(ds: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "check", str(ds)]) == 0
    (ds / "images/000002.jpg").unlink()
    capsys.readouterr()
    assert main(["dataset", "check", str(ds), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["consistent"] is False and report["counts"]["missing_image"] == 1
    assert main(["dataset", "check", str(ds), "--repair", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["after"]["consistent"] and len(out["repair"]["dropped_rows"]) == 1
    assert main(["dataset", "check", str(ds)]) == 0
    assert main(["dataset", "check", str(ds / "nothing")]) == 2
    assert main(["dataset", "check", str(ds / "nothing"), "--repair"]) == 2
    assert not (ds / "nothing").exists()
