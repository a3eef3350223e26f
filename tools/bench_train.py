#!/usr/bin/env python3
"""Training throughput on this machine, one setting changed at a time against a baseline measured
in the same run: precision (fp32 / bf16), torch threads (1 / all cores), ``channels_last``, data
workers (0 / 1), the decoded-image cache and photometric augmentation (``--augment on``, in the
main process or in one worker), each with its data-loading share of step time.

Every row runs the real training path: :class:`huskyloc.train.loop.Trainer` built from a
:class:`~huskyloc.train.config.TrainConfig` (cache, model, Adam, autocast), its batch generator
(the DataLoader ``huskyloc train`` uses) and its ``_step``. "data" is the time spent waiting for
the next batch; its share of the step time should stay at or below 10 %. The baseline is
measured first and again last: on a shared machine the difference between the two is the noise
to read the ratios against. A synthetic dataset (random 320×240 JPEGs) is written to a temporary
folder unless ``--dataset`` names a real one.

    .venv/bin/python tools/bench_train.py --quick          # ~1.5 min on a 2-core CPU
    .venv/bin/python tools/bench_train.py --arch resnet18 --size 128 --iterations 8
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from huskyloc.model_meta import ARCHITECTURES

#: (row name, TrainConfig overrides of the baseline); "threads" 0 in the baseline = every core
ROWS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("baseline", {}),
    ("bf16 autocast", {"precision": "bf16"}),
    ("threads 1", {"threads": 1}),
    ("channels_last", {"channels_last": True}),
    ("workers 1", {"workers": 1}),
    ("no cache, workers 0", {"cache": "off", "workers": 0}),
    ("no cache, workers 1", {"cache": "off", "workers": 1}),
    ("augment", {"augment": "on"}),
    ("augment, workers 1", {"augment": "on", "workers": 1}),
    ("baseline (again)", {}),
)


@dataclass(frozen=True)
class Measurement:
    samples_per_s: float
    data_share: float
    steps: int


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arch", default="resnet18", choices=ARCHITECTURES)
    parser.add_argument("--size", type=int, default=64, help="input side (default 64, the README's recipe)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=6, help="timed steps per row (default 6)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps per row (default 2)")
    parser.add_argument("--max-s", type=float, default=20.0,
                        help="stop a row's timed steps after this many seconds (at least one step; default 20)")
    parser.add_argument("--quick", action="store_true", help="3 timed steps after 1 warm-up, at most 10 s a row")
    parser.add_argument("--rows", nargs="+", metavar="ROW", help="only these rows (names as printed, quoted)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="run the rows this many times, interleaved, and report each row's median "
                             "(with its range): drift on a shared machine then hits every row alike")
    parser.add_argument("--dataset", metavar="DIR", help="a real dataset instead of the synthetic one")
    parser.add_argument("--samples", type=int, default=256, help="synthetic dataset size (default 256)")
    return parser


def cpu_kind() -> str:
    from huskyloc.train.hardware import cpu_description

    return cpu_description()


def write_synthetic(root: Path, count: int) -> Path:
    """``count`` random smooth 320×240 frames (JPEG sizes like renders) with poses in a 8 × 8 m room."""
    import cv2

    from huskyloc.dataset import DatasetWriter, Sample

    rng = np.random.default_rng(0)
    with DatasetWriter(root, mode="sim", name="bench", fsync=False) as writer:
        for i in range(count):
            small = rng.integers(0, 256, (15, 20, 3), dtype=np.uint8)
            image = cv2.resize(small, (320, 240), interpolation=cv2.INTER_CUBIC)
            x, y, yaw = rng.uniform(0.5, 7.5), rng.uniform(0.5, 7.5), rng.uniform(-np.pi, np.pi)
            writer.append(Sample(image, float(x), float(y), float(yaw), float(i)))
    return root


def measure(dataset: Path, run_dir: Path, overrides: dict[str, Any], args: argparse.Namespace) -> Measurement:
    """Steps of the real trainer for one configuration: samples/s and the data-wait share."""
    from huskyloc.train.config import TrainConfig
    from huskyloc.train.data import cpu_count
    from huskyloc.train.loop import Trainer
    from huskyloc.train.runtime import setup_runtime

    settings: dict[str, Any] = {"precision": "fp32", "threads": cpu_count(), "channels_last": False,
                                "workers": 0, "cache": "on", "augment": "off", **overrides}
    config = TrainConfig(datasets=(str(dataset),), arch=args.arch, input_size=args.size,
                         batch_size=args.batch_size, export=False, progress="log", **settings)
    runtime = setup_runtime(config)
    trainer = Trainer(config, run_dir, runtime)
    trainer.net.train()
    batches = trainer.batches(0)
    data_s = total_s = 0.0
    steps = 0
    try:
        for _ in range(args.warmup):
            x, y = next(batches)
            trainer._step(x, y, config.lr)
        started = time.perf_counter()
        while steps < args.iterations and (steps == 0 or time.perf_counter() - started < args.max_s):
            t0 = time.perf_counter()
            x, y = next(batches)
            t1 = time.perf_counter()
            trainer._step(x, y, config.lr)
            t2 = time.perf_counter()
            data_s, total_s, steps = data_s + t1 - t0, total_s + t2 - t0, steps + 1
    finally:
        batches.close()
    return Measurement(steps * args.batch_size / total_s, data_s / total_s, steps)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.quick:
        args.iterations, args.warmup, args.max_s = 3, 1, 10.0
    import torch

    from huskyloc.logging import configure_logging

    configure_logging("warning")
    rows = [r for r in ROWS if not args.rows or r[0] in args.rows]
    with tempfile.TemporaryDirectory(prefix="bench-train-") as tmp:
        dataset = Path(args.dataset) if args.dataset else write_synthetic(Path(tmp) / "data", args.samples)
        print(f"# {cpu_kind()}; torch {torch.__version__}")
        print(f"# {args.arch} @{args.size}², batch {args.batch_size}, {args.warmup} warm-up + up to "
              f"{args.iterations} timed steps a row (at most {args.max_s:g} s); baseline: fp32, every core, "
              "NCHW, image cache, workers 0, no augmentation")
        # the process's first steps pay one-off costs (oneDNN kernel creation, allocator growth):
        # pay them before the first row, or the baseline would look several times slower
        t0 = time.perf_counter()
        measure(dataset, Path(tmp) / "prime", {}, argparse.Namespace(**{**vars(args), "iterations": 1, "warmup": 3}))
        print(f"# process warm-up (3 + 1 baseline steps, not counted): {time.perf_counter() - t0:.1f} s")
        print(f"{'setting':22} {'samples/s':>10} {'x baseline':>10} {'data share':>10} {'steps':>6}"
              + ("  range of samples/s" if args.repeats > 1 else ""), flush=True)
        results: dict[str, list[Measurement]] = {name: [] for name, _ in rows}
        for round_ in range(args.repeats):
            for number, (name, overrides) in enumerate(rows):
                results[name].append(measure(dataset, Path(tmp) / f"run{round_}-{number}", overrides, args))
                if args.repeats == 1:
                    _print_row(name, results[name], results[rows[0][0]])
        if args.repeats > 1:
            for name, _ in rows:
                _print_row(name, results[name], results[rows[0][0]])
    return 0


def _print_row(name: str, runs: list[Measurement], baseline_runs: list[Measurement]) -> None:
    rate = float(np.median([m.samples_per_s for m in runs]))
    baseline = float(np.median([m.samples_per_s for m in baseline_runs]))
    share = float(np.median([m.data_share for m in runs]))
    spread = (f"  {min(m.samples_per_s for m in runs):.1f}-{max(m.samples_per_s for m in runs):.1f}"
              if len(runs) > 1 else "")
    print(f"{name:22} {rate:10.1f} {rate / baseline:10.2f} {100 * share:9.1f}% {sum(m.steps for m in runs):6d}"
          f"{spread}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
