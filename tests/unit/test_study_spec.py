"""Study files: validation naming the key, the grid of cells, plan output, report tables."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from huskyloc.cli import main
from huskyloc.cli.study import validate_train_options
from huskyloc.errors import ConfigError, InputError
from huskyloc.study.report import aggregate, write_report
from huskyloc.study.run import StudyRunner
from huskyloc.study.spec import load_study, parse_study

REPO = Path(__file__).resolve().parents[2]

BASE: dict[str, Any] = {"name": "t", "worlds": ["cabin"],
                        "grid": {"arch": ["resnet18"], "input_size": [64], "samples": [100, 200], "seed": [0, 1]},
                        "budget": {"max_iterations": 10}, "test": {"samples": 20, "seed": 7}}


def _spec(**changes: Any) -> dict[str, Any]:
    data = json.loads(json.dumps(BASE))
    for dotted, value in changes.items():
        node = data
        *parents, leaf = dotted.split("__")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return data


def test_grid_expands_to_every_combination_with_stable_ids() -> None:
    spec = parse_study(_spec(), "s.yaml")
    ids = [c.cell_id for c in spec.cells()]
    assert ids == ["cabin-resnet18-64px-n100-s0", "cabin-resnet18-64px-n100-s1",
                   "cabin-resnet18-64px-n200-s0", "cabin-resnet18-64px-n200-s1"]
    assert spec.train_dataset_name("cabin", 100) == "cabin-train-n100-r1"
    assert spec.test_dataset_name("config/worlds/cabin.yaml") == "cabin-test-n20-r7"


@pytest.mark.parametrize(("changes", "key", "words"), [
    ({"grid__arch": ["resnet18", "alexnet"]}, "grid.arch[1]", "unknown architecture"),
    ({"grid__input_size": [100]}, "grid.input_size[0]", "multiple of 32"),
    ({"grid__samples": [5]}, "grid.samples[0]", "integer >= 10"),
    ({"grid__samples": [100, 100]}, "grid.samples", "repeated"),
    ({"grid__depth": [3]}, "grid.depth", "unknown key"),
    ({"budget": {}}, "budget", "max_iterations and/or max_minutes"),
    ({"budget__max_minutes": -1}, "budget.max_minutes", "positive number"),
    ({"train__max_iterations": 5}, "train.max_iterations", "set by the study"),
    ({"test__seed": 1}, "test.seed", "must differ from render.seed"),
    ({"render__size": "96by72"}, "render.size", "WIDTHxHEIGHT"),
    ({"colour": "red"}, "colour", "unknown key"),
])
def test_bad_study_names_the_key(changes: dict[str, Any], key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_study(_spec(**changes), "s.yaml")
    assert info.value.key_path == key and words in info.value.message


def test_vgg19_shares_a_grid_at_any_input_size() -> None:
    # VGG-19's 7 x 7 pooling exports at every multiple of 32 (huskyloc.train.pooling)
    spec = parse_study(_spec(grid__arch=["resnet18", "vgg19"], grid__input_size=[64, 128]), "s.yaml")
    assert "cabin-vgg19-64px-n100-s0" in [c.cell_id for c in spec.cells()]


@pytest.mark.parametrize(("options", "key", "words"), [
    ({"learning_rate": 0.1}, "train.learning_rate", "not a `huskyloc train` option"),
    ({"lr": "fast"}, "train.lr", "invalid value"),
    ({"head": "cosine"}, "train.head", "not one of"),
    ({"channels_last": "yes"}, "train.channels_last", "true or false"),
])
def test_train_options_are_checked_with_the_train_parser(options: dict[str, Any], key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        validate_train_options(options, "s.yaml")
    assert info.value.key_path == key and words in info.value.message


def test_valid_train_options_pass() -> None:
    validate_train_options({"lr": 1e-3, "head": "paper", "channels_last": True, "batch_size": 8}, "s.yaml")


def test_shipped_studies_are_valid() -> None:
    paths = sorted((REPO / "config" / "studies").glob("*.yaml"))
    assert any(p.name == "demo.yaml" for p in paths)
    for path in paths:
        spec = load_study(path)
        validate_train_options(dict(spec.train_options), str(path))
        assert spec.cells()


def test_plan_prints_one_command_per_pending_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    study = tmp_path / "s.yaml"
    study.write_text(yaml.safe_dump(_spec()))
    out = tmp_path / "out"
    (out / "cells" / "cabin-resnet18-64px-n100-s1").mkdir(parents=True)
    (out / "cells" / "cabin-resnet18-64px-n100-s1" / "cell.json").write_text("{}")
    assert main(["study", "plan", str(study), "--out", str(out), "--threads", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3  # the finished cell is not planned again
    assert all(line.startswith(f"huskyloc study run {study} --out {out} --cell ") for line in lines)
    assert not any("n100-s1" in line for line in lines)


def test_bad_study_exits_2_naming_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    study = tmp_path / "s.yaml"
    study.write_text(yaml.safe_dump(_spec(grid__arch=["resnet7"])))
    assert main(["study", "run", str(study), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{study}: grid.arch[0]" in err
    assert not (tmp_path / "o").exists()  # nothing made before the study is known to be good


def test_a_folder_of_another_study_is_refused(tmp_path: Path) -> None:
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text(yaml.safe_dump(_spec()))
    second.write_text(yaml.safe_dump(_spec(grid__samples=[300])))
    StudyRunner(load_study(first), str(first), tmp_path / "out").prepare()
    StudyRunner(load_study(first), str(first), tmp_path / "out").prepare()  # the same study continues
    with pytest.raises(InputError, match="another grid"):
        StudyRunner(load_study(second), str(second), tmp_path / "out").prepare()


def _record(arch: str, samples: int, seed: int, mean_m: float, world: str = "cabin") -> dict[str, Any]:
    stats = {"mean": mean_m, "std": 0.1, "max": 2 * mean_m, "rmse": mean_m * 1.1, "median": mean_m, "p95": 1.0}
    return {"cell_id": f"{world}-{arch}-64px-n{samples}-s{seed}",
            "cell": {"world": world, "arch": arch, "input_size": 64, "samples": samples, "seed": seed},
            "budget": {"max_iterations": 10, "max_minutes": None}, "iterations": 10, "train_minutes": 0.5,
            "model_bytes": 1000, "cpu": "test CPU (AVX2 only, 2 cores)",
            "evaluation": {"samples": 20, "position_m": stats, "orientation_deg": {**stats, "mean": 10.0 * seed},
                           "within_m": {}}}


def test_rows_average_over_seeds() -> None:
    rows = aggregate([_record("resnet18", 100, 0, 1.0), _record("resnet18", 100, 1, 3.0),
                      _record("resnet18", 200, 0, 0.5)])
    assert [(r.samples, r.seeds) for r in rows] == [(100, 2), (200, 1)]
    assert rows[0].position_m["mean"] == pytest.approx(2.0)
    assert rows[0].orientation_deg["mean"] == pytest.approx(5.0)
    assert math.isclose(rows[1].position_m["max"], 1.0)


def test_report_writes_the_table_of_each_varied_axis(tmp_path: Path) -> None:
    for record in (_record("resnet18", 100, 0, 1.0), _record("resnet34", 100, 0, 0.8),
                   _record("resnet18", 200, 0, 0.6)):
        cell_dir = tmp_path / "cells" / record["cell_id"]
        cell_dir.mkdir(parents=True)
        (cell_dir / "cell.json").write_text(json.dumps(record))
    written = write_report(tmp_path, fps_frames=0)
    assert written["cells"] == 3
    text = (tmp_path / "report.md").read_text()
    assert "Table II: architectures" in text and "Table IV: training samples" in text
    assert "Table III" not in text  # one input size: nothing to tabulate
    assert "0.034 m / 0.52°" in text  # the paper's cabin figure beside resnet34
    assert "≤ 10 iterations" in text and "test CPU (AVX2 only, 2 cores)" in text
    rows = (tmp_path / "report.csv").read_text().splitlines()
    assert rows[0].startswith("world,arch,input_size,samples,seeds,position_mean_m")
    assert len(rows) == 4
