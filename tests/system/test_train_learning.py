"""End to end on the simulated cabin (7 x 15 m): a tiny model (ResNet-18 at 32², 400 iterations)
trained on 600 rendered samples must beat the mean-pose predictor on 150 held-out renders; the
exported model must match PyTorch through ONNX Runtime, and int8 must follow fp32. Each test
runs for both heads: ``sincos`` (the default, no ``--head`` given) and ``paper``."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("torchvision")
pytest.importorskip("onnx")
pytest.importorskip("mujoco")

from huskyloc.cli import main
from huskyloc.dataset import read_dataset
from huskyloc.evaluate import PREDICTION_DECIMALS
from huskyloc.metrics import pose_errors
from huskyloc.model_meta import read_model_metadata

#: --threads 1: on a shared 2-core machine two OpenMP threads can be 10x slower than one
TINY = ["--arch", "resnet18", "--input-size", "32", "--batch-size", "16", "--lr", "1e-3", "--seed", "0",
        "--threads", "1", "--progress", "log", "--log-level", "warning"]


def _sample(out: Path, count: int, seed: int) -> Path:
    assert main(["sim", "sample", "--world", "cabin", "--samples", str(count), "--seed", str(seed),
                 "--size", "64x64", "--out", str(out), "--log-level", "warning"]) == 0
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("train")
    return {"train": _sample(root / "cabin", 600, seed=1), "test": _sample(root / "cabin-test", 150, seed=2),
            "root": root}


@pytest.fixture(scope="module", params=["sincos", "paper"])
def run_dir(data: dict[str, Path], request: pytest.FixtureRequest) -> Path:
    head = str(request.param)
    run = data["root"] / f"run-{head}"
    # the default head is sincos: only paper is asked for by name
    chosen = ["--head", head] if head != "sincos" else []
    assert main(["train", str(data["train"]), *TINY, *chosen, "--max-iterations", "400", "--val-every", "100",
                 "--out", str(run)]) == 0
    assert json.loads((run / "config.json").read_text())["head"] == head
    return run


@pytest.mark.timeout(240)
def test_trained_model_beats_the_mean_pose_on_held_out_samples(data: dict[str, Path], run_dir: Path,
                                                               tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(run_dir / "model.onnx"), str(data["test"]), "--json", str(out),
                 "--predictions", str(tmp_path / "pred.csv"), "--plot", str(tmp_path / "eval.png")]) == 0
    result = json.loads(out.read_text())
    for key in ("position_m", "orientation_deg"):
        assert set(result[key]) == {"mean", "std", "median", "max", "rmse", "p95"}
    train_poses, test_poses = read_dataset(data["train"]).poses(), read_dataset(data["test"]).poses()
    mean_pose = np.tile([*train_poses[:, :2].mean(axis=0), 0.0], (len(test_poses), 1))
    trivial = pose_errors(test_poses, mean_pose)
    assert result["samples"] == len(test_poses) and result["head"] == run_dir.name.removeprefix("run-")
    assert result["mean_pose_predictor"]["position_m"]["mean"] > result["position_m"]["mean"]
    # measured (AMD EPYC, 400 iterations): 0.80x (sincos) / 0.67x (paper) the trivial position
    # error and 0.44x / 0.51x its orientation error; the bounds leave room for another CPU's
    # rounding to take training elsewhere, and still fail a model that learned nothing (~1x)
    assert result["position_m"]["mean"] < 0.9 * trivial.position_stats().mean
    assert result["orientation_deg"]["mean"] < 0.8 * trivial.orientation_stats().mean
    with open(tmp_path / "pred.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == ["index", "x_true", "y_true", "yaw_true", "x_pred", "y_pred", "yaw_pred"]
    recomputed = pose_errors([[float(r["x_true"]), float(r["y_true"]), float(r["yaw_true"])] for r in rows],
                             [[float(r["x_pred"]), float(r["y_pred"]), float(r["yaw_pred"])] for r in rows])
    assert recomputed.position_stats().mean == pytest.approx(result["position_m"]["mean"], abs=1e-5)
    # the CSV holds 6 decimals: the largest yaw it can write inside [−π, π) is π rounded down
    yaw_limit = math.floor(math.pi * 10**PREDICTION_DECIMALS) / 10**PREDICTION_DECIMALS
    assert all(-yaw_limit <= float(r["yaw_pred"]) <= yaw_limit for r in rows)
    assert all(len(r["yaw_pred"].partition(".")[2]) == PREDICTION_DECIMALS for r in rows)
    assert (tmp_path / "eval.png").stat().st_size > 10_000        # map, error lines and CDFs


def test_run_directory_and_model_metadata(data: dict[str, Path], run_dir: Path) -> None:
    with open(run_dir / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["iteration"]) for r in rows] == [100, 200, 300, 400]
    assert {"train_loss", "lr", "val_loss", "val_position_mean_m", "val_orientation_mean_deg"} <= set(rows[0])
    meta = read_model_metadata(run_dir / "model.onnx")
    assert meta.architecture == "resnet18" and meta.input_size == 32
    assert meta.head == run_dir.name.removeprefix("run-") == meta.training["head"]
    manifest_bounds = read_dataset(data["train"]).manifest["bounds"]
    assert meta.bounds.to_dict() == {k: float(v) for k, v in manifest_bounds.items()}
    assert meta.dataset_name == "cabin" and meta.dataset_hash.startswith("sha256:")
    assert meta.training["lr"] == 1e-3 and meta.training["batch_size"] == 16
    best = min(rows, key=lambda r: float(r["val_loss"]))
    assert meta.metrics["iteration"] == int(best["iteration"])
    assert meta.metrics["position_mean_m"] == pytest.approx(float(best["val_position_mean_m"]), abs=1e-4)


@pytest.mark.timeout(120)
def test_export_checks_parity_and_quantises(run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    out = tmp_path / "m.onnx"
    assert main(["export", str(run_dir), "--out", str(out), "--int8", "--calibration-samples", "64",
                 "--log-level", "warning"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["parity_max_abs_diff"] <= 1e-4 and report["parity_images"] == 16
    int8 = Path(report["int8_model"])
    assert int8.name == "m.int8.onnx" and read_model_metadata(int8).precision == "int8"
    assert read_model_metadata(out).precision == "fp32"
    check = report["int8"]
    assert check["samples"] == 60                                   # the whole validation split
    assert check["int8_vs_fp32"]["position_mean_m"] < 0.5           # int8 follows fp32 closely


def test_export_fails_loudly_when_onnx_disagrees(run_dir: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """Inject an exporter fault (weights perturbed on the way out): the check must refuse."""
    import torch

    from huskyloc.train import export

    real = export.export_onnx

    def faulty(model: torch.nn.Module, meta: object, out: Path) -> None:
        import copy

        broken = copy.deepcopy(model)
        with torch.no_grad():
            for p in broken.parameters():
                p.add_(0.05)
        real(broken, meta, out)  # type: ignore[arg-type]

    monkeypatch.setattr(export, "export_onnx", faulty)
    out = tmp_path / "bad.onnx"
    with pytest.raises(export.ExportParityError, match="differs from PyTorch"):
        export.export_run(run_dir, out)
    assert not out.exists() and not list(tmp_path.iterdir())
