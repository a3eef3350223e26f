"""Distributed data parallel on the CPU: ``torchrun --nproc_per_node=2 -m huskyloc train`` (gloo),
both processes train, only rank 0 writes the run directory; two ranks logging on one stderr
never interleave their JSON lines (every line must parse)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("torchvision")
pytest.importorskip("onnx")

from train_data import write_room_dataset

from huskyloc.model_meta import read_model_metadata

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(240)
def test_two_cpu_processes_train_one_run(tmp_path: Path) -> None:
    dataset = write_room_dataset(tmp_path / "room", 80, seed=7)
    run = tmp_path / "run"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
               "-m", "huskyloc", "train", str(dataset), "--arch", "resnet18", "--input-size", "32",
               "--batch-size", "8", "--max-iterations", "6", "--val-every", "3", "--seed", "1",
               "--progress", "log", "--out", str(run),
               # both ranks log every step, so their lines race for the one stderr pipe
               "--log-all-ranks", "--log-every-s", "0.001"]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=220)
    assert done.returncode == 0, done.stderr[-3000:]
    events = []
    for number, line in enumerate(done.stderr.splitlines(), 1):
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            pytest.fail(f"stderr line {number} is not one JSON object: {line[:300]!r}")
    starts = [e for e in events if e.get("event") == "train.start"]
    assert sorted(e["rank"] for e in starts) == [0, 1] and all(e["world"] == 2 for e in starts)  # both trained
    steps = [e for e in events if e.get("event") == "train.progress"]
    assert {e["rank"] for e in steps} == {0, 1}                          # both logged, line by line
    validations = [e for e in events if e.get("event") == "train.validation" and e["rank"] == 0]
    assert [e["iteration"] for e in validations] == [3, 6]
    with open(run / "metrics.csv", newline="") as handle:
        assert [r["iteration"] for r in csv.DictReader(handle)] == ["3", "6"]
    summary = json.loads(done.stdout)                                      # one summary on stdout
    assert summary["iterations"] == 6
    meta = read_model_metadata(run / "model.onnx")
    assert meta.training["batch_size"] == 8 and meta.metrics["iteration"] in (3, 6)
