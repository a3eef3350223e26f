"""``huskyloc study run`` / ``report`` end to end on a tiny two-cell study, and its resume
after the runner is SIGKILLed: a finished cell is never redone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers import reap, wait_until

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "huskyloc.yaml"

STUDY = {"name": "tiny", "worlds": ["apartment"],
         "grid": {"arch": ["resnet18"], "input_size": [32], "samples": [40, 60], "seed": [0]},
         "budget": {"max_iterations": 6},
         "train": {"batch_size": 8, "val_every": 3, "lr": 1.0e-3, "workers": 0},
         "render": {"size": "48x36", "seed": 1}, "test": {"samples": 12, "seed": 2}}


def _study_run(study: Path, out: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "huskyloc", "study", "run", str(study), "--out", str(out),
                             "--threads", "1", "--config", str(CONFIG)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _pids_holding(path: Path) -> bool:
    """True while some process still has ``path`` open (a cell's lock outlives its killer)."""
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            if any(os.readlink(fd) == str(path) for fd in fd_dir.iterdir()):
                return True
        except OSError:
            continue
    return False


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_study_resumes_after_sigkill_without_redoing_a_finished_cell(tmp_path: Path) -> None:
    study, out = tmp_path / "tiny.yaml", tmp_path / "study"
    study.write_text(yaml.safe_dump(STUDY))
    first_cell = out / "cells" / "apartment-resnet18-32px-n40-s0"
    second_cell = out / "cells" / "apartment-resnet18-32px-n60-s0"
    proc = _study_run(study, out)
    try:
        assert wait_until(lambda: (first_cell / "cell.json").exists() or proc.poll() is not None, timeout_s=600,
                          poll_s=0.05), "the first cell never finished"
        assert (first_cell / "cell.json").exists(), proc.communicate()[1].decode()[-3000:]
        proc.send_signal(signal.SIGKILL)  # the runner only: its cell process must die with it
        proc.wait()
    finally:
        reap(proc)
    # the second cell's process got SIGTERM from the kernel when its parent died
    assert wait_until(lambda: not _pids_holding(second_cell / ".lock"), timeout_s=60, poll_s=0.1)
    record_before = (first_cell / "cell.json").read_bytes()
    train_log_before = (first_cell / "train.log").read_bytes()
    assert not (second_cell / "cell.json").exists()

    again = _study_run(study, out)
    try:
        _, err = again.communicate(timeout=600)
    finally:
        reap(again)
    assert again.returncode == 0, err.decode()[-3000:]
    assert (first_cell / "cell.json").read_bytes() == record_before  # never redone
    assert (first_cell / "train.log").read_bytes() == train_log_before
    events = [json.loads(line) for line in err.decode().splitlines() if line.startswith("{")]
    started = [e["cell"] for e in events if e.get("event") == "study.cell_start"]
    assert started == [second_cell.name]
    record = json.loads((second_cell / "cell.json").read_text())
    assert record["cell"]["samples"] == 60 and record["iterations"] <= 6
    assert record["evaluation"]["samples"] == 12
    assert sorted(p.name for p in (out / "data").iterdir() if not p.name.endswith((".lock", ".log"))) == [
        ".partial", "apartment-test-n12-r2-48x36", "apartment-train-n40-r1-48x36", "apartment-train-n60-r1-48x36"]

    report = subprocess.run([sys.executable, "-m", "huskyloc", "study", "report", str(out), "--fps-frames", "3"],
                            cwd=REPO, capture_output=True, check=False)
    assert report.returncode == 0, report.stderr.decode()[-2000:]
    text = (out / "report.md").read_text()
    assert "Table IV: training samples" in text
    assert "| apartment | resnet18 | 32 | 40 | 1 |" in text and "| apartment | resnet18 | 32 | 60 | 1 |" in text
    assert "Table VI" in text and (out / "table_vi.csv").exists()
