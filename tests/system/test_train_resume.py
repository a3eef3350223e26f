"""Determinism (--seed), exact resume (--resume RUN) and the train/export CLI's bad-input paths."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("torch")
pytest.importorskip("torchvision")
pytest.importorskip("onnx")

from train_data import write_room_dataset

from huskyloc.cli import main
from huskyloc.train.hardware import read_cpu_flags
from huskyloc.train.loop import THROUGHPUT_STEPS

# exp: a resumed run given a larger --max-iterations continues exactly (a cosine would anneal
# over the new budget, by design)
TINY = ["--arch", "resnet18", "--input-size", "32", "--batch-size", "8", "--lr", "1e-3", "--lr-schedule", "exp",
        "--seed", "3",
        "--threads", "1", "--val-every", "5", "--no-export", "--progress", "log", "--log-level", "warning"]
LEARNED = ("iteration", "train_loss", "lr", "val_loss", "val_position_mean_m", "val_orientation_mean_deg",
           "improved")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_room_dataset(tmp_path_factory.mktemp("room") / "room", 120, seed=5)


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as handle:
        return [{k: r[k] for k in LEARNED} for r in csv.DictReader(handle)]


@pytest.mark.timeout(180)
def test_same_seed_same_run_and_resume_continues_exactly(dataset: Path, tmp_path: Path) -> None:
    import torch

    straight, again, resumed = tmp_path / "straight", tmp_path / "again", tmp_path / "resumed"
    assert main(["train", str(dataset), *TINY, "--max-iterations", "15", "--out", str(straight)]) == 0
    assert main(["train", str(dataset), *TINY, "--max-iterations", "15", "--out", str(again)]) == 0
    assert _rows(straight) == _rows(again)
    assert main(["train", str(dataset), *TINY, "--max-iterations", "10", "--out", str(resumed)]) == 0
    assert [r["iteration"] for r in _rows(resumed)] == ["5", "10"]
    assert main(["train", "--resume", str(resumed), "--max-iterations", "15", "--log-level", "warning"]) == 0
    assert _rows(resumed) == _rows(straight)
    a = torch.load(straight / "last.pt", weights_only=True)["model"]
    b = torch.load(resumed / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.timeout(120)
def test_uncached_worker_pipeline_feeds_the_same_pixels(dataset: Path, tmp_path: Path) -> None:
    """Worker processes decoding on the fly must give the cached run's exact losses."""
    cached, streamed = tmp_path / "cached", tmp_path / "streamed"
    assert main(["train", str(dataset), *TINY, "--max-iterations", "5", "--out", str(cached)]) == 0
    assert main(["train", str(dataset), *TINY, "--max-iterations", "5", "--cache", "off", "--workers", "2",
                 "--out", str(streamed)]) == 0
    assert _rows(streamed) == _rows(cached)


def _events(err: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in err.splitlines() if line.startswith("{")]


def test_bf16_channels_last_trains(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from huskyloc.train.hardware import cpu_has_native_bf16

    run = tmp_path / "bf16"
    capsys.readouterr()
    assert main(["train", str(dataset), *TINY, "--max-iterations", "5", "--precision", "bf16",
                 "--channels-last", "--out", str(run)]) == 0
    (row,) = _rows(run)
    assert 0.0 < float(row["train_loss"]) < 2.0 and 0.0 < float(row["val_loss"]) < 2.0
    warnings = [e for e in _events(capsys.readouterr().err) if e["event"] == "train.bf16_emulated"]
    if cpu_has_native_bf16(read_cpu_flags()):
        assert warnings == []
    else:  # an explicit bf16 on a CPU that emulates it: one warning with the rate it measured
        assert len(warnings) == 1 and warnings[0]["level"] == "warning" and warnings[0]["samples_per_s"] > 0


def test_auto_precision_and_the_throughput_estimate_at_start(dataset: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    from huskyloc.train.hardware import resolve_precision

    capsys.readouterr()
    assert main(["train", str(dataset), *TINY, "--max-iterations", "6", "--max-minutes", "10", "--log-level", "info",
                 "--device", "cpu", "--out", str(tmp_path / "auto")]) == 0
    events = _events(capsys.readouterr().err)
    (start,) = [e for e in events if e["event"] == "train.start"]
    assert start["precision_requested"] == "auto"                          # the default
    assert start["precision"] == resolve_precision("auto", "cpu", cpu_flags=read_cpu_flags()).precision
    (throughput,) = [e for e in events if e["event"] == "train.throughput"]
    assert throughput["samples_per_s"] > 0 and throughput["measured_iterations"] == THROUGHPUT_STEPS
    assert throughput["expected_iterations"] == 6                          # max_iterations comes first
    assert not [e for e in events if e["event"] == "train.bf16_emulated"]


def test_bad_input_exits_two_and_names_the_option(dataset: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert main(["train", str(dataset), "--input-size", "100", "--out", str(run)]) == 2
    assert "--input-size" in capsys.readouterr().err
    assert main(["train", str(dataset), "--lr", "-1", "--out", str(run)]) == 2
    assert "--lr" in capsys.readouterr().err
    assert main(["train", str(tmp_path / "missing"), "--out", str(run)]) == 2
    assert "missing" in capsys.readouterr().err
    assert main(["train", str(dataset)]) == 2
    assert "--out RUN is required" in capsys.readouterr().err


def test_existing_run_is_never_overwritten_and_resume_guards_options(dataset: Path, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert main(["train", str(dataset), *TINY, "--max-iterations", "5", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["train", str(dataset), *TINY, "--max-iterations", "5", "--out", str(run)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--lr", "0.1"]) == 2
    assert "--lr cannot change" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nothing")]) == 2
    assert "no best.pt" in capsys.readouterr().err


def test_missing_train_extra_is_a_clear_exit_two(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['torch'] = None; from huskyloc.cli import main; "
            f"sys.exit(main(['train', {str(tmp_path)!r}, '--out', {str(tmp_path / 'run')!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "[train] extra" in done.stderr and "torch" in done.stderr


@pytest.mark.timeout(120)
def test_a_run_stored_before_heads_existed_resumes_as_paper(dataset: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """A run from before ``--head`` stores no head (its config.json and last.pt lack the key) and
    trained ``paper``: resuming it must stay ``paper``, not switch to today's default."""
    import torch

    run = tmp_path / "old"
    assert main(["train", str(dataset), *TINY, "--head", "paper", "--max-iterations", "5", "--out", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    for key in ("head", "lr_schedule", "lr_min", "warmup_iterations"):   # as huskyloc wrote it at 846961e
        del config[key]
    (run / "config.json").write_text(json.dumps(config))
    payload = torch.load(run / "last.pt", weights_only=True)
    for key in ("head", "lr_schedule", "lr_min", "warmup_iterations"):
        del payload["config"][key]
    torch.save(payload, run / "last.pt")
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--head", "sincos", "--log-level", "warning"]) == 2
    assert "--head cannot change in a resumed run" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--max-iterations", "10", "--log-level", "warning"]) == 0
    resumed = torch.load(run / "last.pt", weights_only=True)
    assert resumed["config"]["head"] == "paper" == resumed["meta"]["head"] and resumed["iteration"] == 10
    # nor its schedule: the only one before the cosine, without warm-up
    assert (resumed["config"]["lr_schedule"], resumed["config"]["warmup_iterations"]) == ("exp", 0)
    assert resumed["model"]["backbone.fc.weight"].shape == (3, 512)


@pytest.mark.timeout(120)
def test_cosine_anneals_to_lr_min_over_the_iteration_budget(dataset: Path, tmp_path: Path) -> None:
    run = tmp_path / "cosine"
    assert main(["train", str(dataset), *TINY, "--max-iterations", "15", "--lr-schedule", "cosine",
                 "--lr-min", "1e-6", "--warmup-iterations", "3", "--out", str(run)]) == 0
    lrs = [float(r["lr"]) for r in _rows(run)]  # the rate of iterations 5, 10 and 15
    assert lrs[0] > lrs[1] > lrs[2] and lrs[2] < 0.02 * 1e-3
    config = json.loads((run / "config.json").read_text())
    assert (config["lr_schedule"], config["lr_min"], config["warmup_iterations"]) == ("cosine", 1e-6, 3)
    assert main(["train", str(dataset), *TINY, "--lr-schedule", "cosine", "--lr-min", "1e-3",
                 "--out", str(tmp_path / "bad")]) == 2
