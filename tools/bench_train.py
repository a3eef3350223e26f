#!/usr/bin/env python3
"""Training throughput (samples/s) per architecture on this CPU: fp32 against bf16 autocast in
the same run (ratio = bf16 / fp32), plus the input pipeline alone.

One measurement = ``--iterations`` timed training steps (forward, L1 loss, backward, Adam) of the
exact network ``huskyloc train`` builds, after ``--warmup`` untimed steps, on a batch taken
from the decoded-image cache through :func:`huskyloc.preprocess.normalise` (the real
pipeline); the best of ``--repeats`` rounds is reported, because the shared machine's speed
drifts. The pipeline row times ``normalise`` of a cached batch on its own.

    python tools/bench_train.py                                  # all 7 architectures at 128²
    python tools/bench_train.py --archs resnet18 mobilenet_v2 --size 64 --threads 1
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from huskyloc.model_meta import ARCHITECTURES
from huskyloc.preprocess import Preprocessing, normalise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--archs", nargs="+", default=list(ARCHITECTURES), choices=ARCHITECTURES)
    parser.add_argument("--size", type=int, default=128, help="input side (default 128)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=4, help="timed steps per round")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2, help="rounds; the best is kept")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    parser.add_argument("--channels-last", action="store_true")
    return parser


def measure(arch: str, precision: str, args: argparse.Namespace, batch: np.ndarray) -> float:
    """Best samples/s over the rounds for one architecture and precision."""
    import contextlib

    import torch

    from huskyloc.train.models import build_model

    torch.manual_seed(0)
    model = build_model(arch)
    if args.channels_last:
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-6)
    params = Preprocessing(input_size=args.size)
    target = torch.rand(args.batch_size, 3) * 2 - 1

    def step() -> None:
        x = torch.from_numpy(normalise(batch, params))
        if args.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        autocast = (torch.autocast("cpu", dtype=torch.bfloat16) if precision == "bf16"
                    else contextlib.nullcontext())
        with autocast:
            out = model(x)
        loss = torch.nn.functional.l1_loss(out.float(), target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    model.train()
    for _ in range(args.warmup):
        step()
    best = 0.0
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for _ in range(args.iterations):
            step()
        best = max(best, args.iterations * args.batch_size / (time.perf_counter() - t0))
    return best


def pipeline_rate(batch: np.ndarray, size: int) -> float:
    params = Preprocessing(input_size=size)
    t0, n = time.perf_counter(), 0
    while time.perf_counter() - t0 < 1.0:
        normalise(batch, params)
        n += len(batch)
    return n / (time.perf_counter() - t0)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    batch = rng.integers(0, 256, (args.batch_size, args.size, args.size, 3), dtype=np.uint8)
    print(f"# training throughput, {args.size}², batch {args.batch_size}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, channels_last={args.channels_last}, "
          f"best of {args.repeats} x {args.iterations} steps")
    print(f"{'architecture':14} {'fp32 samples/s':>15} {'bf16 samples/s':>15} {'bf16/fp32':>10}")
    for arch in args.archs:
        fp32 = measure(arch, "fp32", args, batch)
        bf16 = measure(arch, "bf16", args, batch)
        print(f"{arch:14} {fp32:15.1f} {bf16:15.1f} {bf16 / fp32:10.2f}", flush=True)
    rate = pipeline_rate(batch, args.size)
    print(f"{'(pipeline)':14} {rate:15.0f} samples/s: normalise() of cached {args.size}² images alone")
    return 0


if __name__ == "__main__":
    sys.exit(main())
