"""A writer killed with SIGKILL at random moments loses at most the sample in flight.

A child process appends tiny samples in a loop (with fsync, the real write order) and prints
each index once ``append`` returned, i.e. once the sample is durable. The parent kills it at a
random moment, then checks the dataset: every reported sample is there with its image, at
most one more (written but not yet reported) may be, and the only damage is the in-flight
sample's leftovers. Every other round is repaired at once; the others are left for the next
writer to continue on, as after a real crash; repair must then make it consistent while
keeping every good row. SIGKILL exercises process death; power loss relies on the same order
plus the fsyncs, whose order ``test_dataset_store`` checks.
"""

from __future__ import annotations

import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from helpers import reap
from huskyloc.dataset import read_dataset
from huskyloc.dataset.check import check_dataset
from huskyloc.dataset.repairing import repair

REPO = Path(__file__).resolve().parents[2]
ROUNDS = 12
IN_FLIGHT_KINDS = {"torn_row", "orphan_image", "tmp_file", "manifest"}

CHILD = """
import sys
import numpy as np
from huskyloc.dataset.writer import DatasetWriter, Sample
writer = DatasetWriter(sys.argv[1], mode="crash-test")
rng = np.random.default_rng(int(sys.argv[2]))
print("ready", flush=True)
k = 0
while True:
    image = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    row = writer.append(Sample(image, x_m=0.01 * k, y_m=0.0, yaw_rad=0.0, t_mono_s=float(k)))
    print(row.index, flush=True)
    k += 1
"""


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        raise AssertionError(f"child said nothing within {timeout_s} s")
    return proc.stdout.readline().strip()


def _run_and_kill(root: Path, seed: int, rng: random.Random) -> set[int]:
    """Start a writer, kill it at a random moment, return the indices it reported durable."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(root), str(seed)], stdout=subprocess.PIPE,
                            text=True, env=env, cwd=REPO)
    try:
        assert _read_line(proc, 30.0) == "ready"
        first = int(_read_line(proc, 30.0))  # at least one sample in this session
        time.sleep(rng.uniform(0.0, 0.03))
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL
        assert proc.stdout is not None
        rest = proc.stdout.read()
    finally:
        reap(proc)
    return {first, *(int(x) for x in rest.split())}


@pytest.mark.timeout(120)
def test_sigkill_at_random_moments_costs_at_most_the_sample_in_flight(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    rng = random.Random(1234)
    durable: set[int] = set()
    unrepaired_rounds = 0
    mid_write = 0  # rounds whose kill caught an append half done
    for round_no in range(ROUNDS):
        before = {row.index for _, row, _ in check_dataset(root).good} if root.exists() else set()
        reported = _run_and_kill(root, round_no, rng)
        durable |= reported
        unrepaired_rounds += 1
        report = check_dataset(root)
        good = {row.index for _, row, _ in report.good}
        assert durable <= good, f"round {round_no}: lost durable samples {sorted(durable - good)}"
        assert before <= good
        assert len(good - before - reported) <= 1  # the one written but not yet reported
        assert set(report.counts()) <= IN_FLIGHT_KINDS, report.format_text()
        mid_write += bool(report.count("tmp_file") or report.count("orphan_image"))
        for kind in ("torn_row", "orphan_image", "tmp_file"):
            assert report.count(kind) <= unrepaired_rounds, report.format_text()
        if round_no % 2 == 1:
            result = repair(root)
            assert result.after.consistent, result.after.format_text()
            assert [r for _, r, _ in result.after.good] == [r for _, r, _ in report.good]
            unrepaired_rounds = 0
    # the writer spends nearly all its time inside append(), so kills land there; if none
    # did, this test would not have tested anything
    assert mid_write >= 1
    repair(root)
    dataset = read_dataset(root)
    assert {r.index for r in dataset.rows} >= durable
    assert len(dataset.manifest["sessions"]) == ROUNDS
    for row in dataset.rows:
        image = cv2.imread(str(dataset.image_path(row)))
        assert image is not None and image.shape == (8, 8, 3)
    assert check_dataset(root).consistent
