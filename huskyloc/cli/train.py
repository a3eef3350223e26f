"""``huskyloc train DATASET [DATASET ...] --arch ARCH --input-size S --out RUN [options]``:
train the neural map (paper Section II) and write ``RUN/model.onnx``.

Distributed: ``torchrun --nproc_per_node=N -m huskyloc train ...`` (gloo on CPU, nccl on GPU).
Resume: ``huskyloc train --resume RUN [--max-iterations N]``. Needs the ``[train]`` extra.

A run is a directory with a checkpoint (``last.pt``): one that stopped before its first save
(too few samples, a missing image, Ctrl-C) is not a run; its config is removed on the way out,
and a later ``--out RUN`` starts it afresh.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
from pathlib import Path
from typing import Any

import structlog

from huskyloc.cli._common import non_negative_int
from huskyloc.errors import ConfigError, InputError
from huskyloc.model_meta import ARCHITECTURES

__all__ = ["register", "require_train_extra", "run"]

#: (flag, TrainConfig field, argparse kwargs); every default is None so that only options
#: actually given override the defaults (or, with --resume, the stored run config)
OPTIONS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("--arch", "arch", {"choices": ARCHITECTURES, "metavar": "ARCH",
                        "help": f"torchvision architecture, weights=None: {', '.join(ARCHITECTURES)} "
                                "(default resnet18)"}),
    ("--input-size", "input_size", {"type": int, "metavar": "S", "help": "square input side, a multiple of 32 "
                                    "(128, 256, 512; default 128)"}),
    ("--val", "val_datasets", {"action": "append", "metavar": "DATASET",
                               "help": "separate validation dataset (repeatable); default: a random share"}),
    ("--val-fraction", "val_fraction", {"type": float, "help": "held-out share without --val (default 0.1)"}),
    ("--weights", "weights", {"metavar": "FILE", "help": "local torchvision ImageNet checkpoint (default: scratch)"}),
    ("--width-mult", "width_mult", {"type": float, "help": "mobilenet_v2 width multiplier (default 1.0)"}),
    ("--head", "head", {"choices": ("sincos", "paper"), "help": "sincos (default): x, y, cos ψ, sin ψ, no seam "
                        "at ±180°; paper: x, y, yaw/π as published"}),
    ("--augment", "augment", {"choices": ("auto", "on", "off"), "help": "photometric augmentation (brightness, "
                              "contrast, colour, gamma, blur, noise, JPEG; never geometric): auto (default) = on "
                              "for captured datasets (random-walk, teleop), off for sim sample renders"}),
    ("--loss", "loss", {"choices": ("l1", "smooth_l1", "mse"), "help": "default l1 (paper)"}),
    ("--lr", "lr", {"type": float, "help": "initial learning rate (default 1e-3; the paper: 1e-4)"}),
    ("--weight-decay", "weight_decay", {"type": float, "help": "Adam weight decay (default 1e-6)"}),
    ("--batch-size", "batch_size", {"type": int, "help": "global batch (default 32)"}),
    ("--lr-decay", "lr_decay", {"type": float, "help": "decay factor per step (default 0.9998)"}),
    ("--lr-decay-every", "lr_decay_every", {"type": int, "help": "iterations per decay step (default 1000)"}),
    ("--lr-schedule", "lr_schedule", {"choices": ("exp", "cosine"),
                                      "help": "cosine (default): lr to --lr-min over the budget (--max-iterations, "
                                              "or --max-minutes by the clock); exp: the paper's decay with plateau "
                                              "resets"}),
    ("--lr-min", "lr_min", {"type": float, "help": "cosine: learning rate at the end of the budget (default 1e-6)"}),
    ("--warmup-iterations", "warmup_iterations", {"type": int,
                                                  "help": "linear warm-up to --lr over N iterations (default 0)"}),
    ("--reset-patience", "reset_patience", {"type": int, "help": "iterations without improvement before the LR "
                                            "is reset (default 10000; 0 = never)"}),
    ("--stop-patience", "stop_patience", {"type": int, "help": "further iterations without improvement before "
                                          "stopping (default 10000; 0 = never)"}),
    ("--monitor", "monitor", {"choices": ("loss", "position"), "help": "validation value that must improve "
                              "(default loss)"}),
    ("--max-iterations", "max_iterations", {"type": int, "help": "hard bound (default 200000)"}),
    ("--max-minutes", "max_minutes", {"type": float, "help": "wall-clock budget: validate, save and stop when "
                                      "it is spent (default: none)"}),
    ("--val-every", "val_every", {"type": int, "help": "iterations between validations (default 1000)"}),
    ("--val-max-samples", "val_max_samples", {"type": int, "help": "validate on at most N samples (0 = all)"}),
    ("--seed", "seed", {"type": non_negative_int, "help": "seed of split, order and initialisation (default 0)"}),
    ("--precision", "precision", {"choices": ("auto", "fp32", "bf16"), "help": "auto (default): bf16 autocast "
                                  "only where native (CUDA with bf16, AMX-BF16/AVX512-BF16 CPUs), else fp32"}),
    ("--channels-last", "channels_last", {"action": "store_const", "const": True, "help": "NHWC memory format"}),
    ("--device", "device", {"choices": ("auto", "cpu", "cuda"), "help": "auto: cuda when available (default)"}),
    ("--workers", "workers", {"type": int, "help": "data-loader processes (default: 0 with the image cache, "
                              "else one per two cores, 1 to 4)"}),
    ("--threads", "threads", {"type": int, "help": "torch threads per process (default: torch's)"}),
    ("--cache", "cache", {"choices": ("auto", "on", "off"), "help": "decoded-image cache (default auto)"}),
    ("--cache-max-gb", "cache_max_gb", {"type": float, "help": "largest cache (default 8)"}),
    ("--no-export", "export", {"action": "store_const", "const": False, "help": "do not write RUN/model.onnx"}),
    ("--progress", "progress", {"choices": ("auto", "bar", "log"), "help": "bar on a TTY, log events otherwise"}),
    ("--log-every-s", "log_every_s", {"type": float, "help": "seconds between progress events (default 10)"}),
    ("--log-all-ranks", "log_all_ranks", {"action": "store_const", "const": True,
                                          "help": "distributed: every rank logs (default: rank 0; the others "
                                          "only warnings and errors)"}),
)
FLAG_OF = {field: flag for flag, field, _ in OPTIONS}
#: what a run writes before its first checkpoint; removed when that never came
PRE_CHECKPOINT_FILES = ("config.json", ".config.json.tmp", "metrics.csv")

log = structlog.get_logger(__name__)


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("train", parents=[common], help="train the neural map ([train] extra)",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("datasets", nargs="*", metavar="DATASET", help="training dataset directories")
    parser.add_argument("--out", metavar="RUN", help="new run directory")
    parser.add_argument("--resume", metavar="RUN", help="continue the run in RUN from its last.pt")
    for flag, field, kwargs in OPTIONS:
        parser.add_argument(flag, dest=field, default=None, **kwargs)
    parser.set_defaults(func=run)


def require_train_extra(verb: str) -> None:
    """InputError (exit 2) naming the missing package when the ``[train]`` extra is absent."""
    for module in ("torch", "torchvision", "onnx"):
        try:
            importlib.import_module(module)  # the verb imports it next anyway
        except ImportError as exc:
            raise InputError(f"{verb} needs the [train] extra ({module} cannot be imported: {exc}): "
                             "pip install 'huskyloc[train]'") from None


def _given(args: argparse.Namespace) -> dict[str, Any]:
    given = {field: getattr(args, field) for _, field, _ in OPTIONS if getattr(args, field) is not None}
    for key in ("val_datasets",):
        if key in given:
            given[key] = [str(Path(p).resolve()) for p in given[key]]
    return given


def _build(data: dict[str, Any], source: str) -> Any:
    from huskyloc.train.config import TrainConfig

    try:
        return TrainConfig.from_dict(data, source)
    except ConfigError as exc:
        key, message = exc.key_path, exc.message
        if not key:  # a cross-field check: its message starts with the field name
            head, sep, rest = message.partition(": ")
            key, message = (head, rest) if sep and head in FLAG_OF else (key, message)
        flag = FLAG_OF.get(key)
        if flag is None:
            raise
        raise InputError(f"{flag}: {message}") from None


def config_from_args(args: argparse.Namespace) -> tuple[Any, Path, bool]:
    """(TrainConfig, run directory, resuming?) from the command line."""
    from huskyloc.train.config import RESUMABLE_FIELDS, load_run_config

    given = _given(args)
    if args.resume:
        if args.datasets or args.out:
            raise InputError("--resume RUN takes no DATASET and no --out (they are stored in RUN/config.json)")
        run_dir = Path(args.resume)
        if not (run_dir / "last.pt").is_file():
            what = "no such directory" if not run_dir.is_dir() else "no checkpoint (last.pt) in it"
            raise InputError(f"--resume {run_dir}: {what}, so there is nothing to resume; "
                             f"start the run with --out {run_dir}")
        stored = load_run_config(run_dir)
        changed = sorted(set(given) - RESUMABLE_FIELDS)
        if changed:
            raise InputError(f"--resume: {', '.join(FLAG_OF[c] for c in changed)} cannot change in a resumed run "
                             f"(allowed: {', '.join(sorted(FLAG_OF[f] for f in RESUMABLE_FIELDS if f in FLAG_OF))})")
        return _build({**stored.to_dict(), **given}, str(run_dir / "config.json")), run_dir, True
    if not args.out:
        raise InputError("train: --out RUN is required (or --resume RUN)")
    if not args.datasets:
        raise InputError("train: give at least one DATASET")
    given["datasets"] = [str(Path(p).resolve()) for p in args.datasets]
    run_dir = Path(args.out)
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"--out {run_dir}: is a file, not a run directory")
    parent = next((p for p in run_dir.absolute().parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(f"--out {run_dir}: {parent} is a file, not a directory")
    return _build(given, "command line"), run_dir, False


def _is_rank_zero() -> bool:
    return os.environ.get("RANK", "0") == "0"


def _remove_unsaved_run(run_dir: Path, *, created: bool) -> None:
    """A run directory without a checkpoint is not a run: remove what it wrote before the
    first save (rank 0 only; ``created``: the directory itself too, when now empty)."""
    if not _is_rank_zero() or (run_dir / "last.pt").exists():
        return
    removed = [name for name in PRE_CHECKPOINT_FILES if (run_dir / name).exists()]
    for name in removed:
        (run_dir / name).unlink(missing_ok=True)
    if created and run_dir.is_dir() and not any(run_dir.iterdir()):
        run_dir.rmdir()
    if removed:
        log.info("train.unsaved_run_removed", run_dir=str(run_dir), files=removed)


def run(args: argparse.Namespace) -> int:
    require_train_extra("huskyloc train")
    config, run_dir, resume = config_from_args(args)
    from huskyloc.train.loop import train

    created = not run_dir.exists()
    if not resume:  # leftovers of an earlier start that never saved a checkpoint
        _remove_unsaved_run(run_dir, created=False)
    try:
        result = train(config, run_dir, resume=resume)
    except BaseException:
        if not resume:
            _remove_unsaved_run(run_dir, created=created)
        raise
    if _is_rank_zero():
        summary = {"run": str(result.run_dir), "iterations": result.iterations,
                   "best_iteration": result.best_iteration, "stopped_early": result.stopped_early,
                   "best": result.best_metrics}
        model = result.run_dir / "model.onnx"
        if config.export and model.exists():
            summary["model"] = str(model)
        print(json.dumps(summary, indent=2))  # noqa: T201
    return 0
