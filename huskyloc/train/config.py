"""The training configuration: one frozen dataclass, validated with :mod:`huskyloc.schema`,
stored as ``RUN/config.json`` and in the model metadata (``huskyloc.training``).

Defaults are the paper's (Holder & Shafique, Section II) where it gives a number and the
measurement here did not choose otherwise: L1 loss, Adam, weight decay 1e-6, batch 32, and for
``lr_schedule: exp`` decay 0.9998 every 1000 iterations, LR reset after 10,000 iterations without
validation improvement, stop after a further 10,000. Chosen by measurement (docs/training.md,
issue 13): the ``sincos`` head, LR 1e-3 and the cosine schedule for training from scratch on a
CPU budget (the paper's 1e-4 and decay are a fine-tuning recipe for ImageNet weights:
``--lr 1e-4 --lr-schedule exp --head paper`` reproduces it). A run stored before a choice
existed has no key for it and trained the old way: :func:`load_run_config` and the checkpoint
reader fill that in (:func:`with_stored_head`: ``head: paper``, ``augment: off``,
``lr_schedule: exp`` without warm-up), so resuming it never changes what it learns.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from huskyloc.errors import ConfigError, InputError
from huskyloc.model_meta import ARCHITECTURES
from huskyloc.schema import build, num

__all__ = ["RESUMABLE_FIELDS", "TrainConfig", "load_run_config", "save_run_config", "with_stored_head"]

Arch = Literal["resnet18", "resnet34", "resnet50", "resnet101", "resnet152", "vgg19", "mobilenet_v2",
               "mobilenet_v3_small", "mobilenet_v3_large", "efficientnet_b0", "regnet_y_400mf", "shufflenet_v2_x1_0"]

#: options that may be changed when a run is resumed (they do not change what is learned)
RESUMABLE_FIELDS = frozenset({"max_iterations", "max_minutes", "workers", "threads", "progress", "export",
                              "log_every_s", "log_all_ranks"})


@dataclass(frozen=True)
class TrainConfig:
    datasets: tuple[str, ...] = ()
    val_datasets: tuple[str, ...] = ()
    val_fraction: float = num(0.1, gt=0.0, lt=1.0, doc="held-out share when no val_datasets")
    arch: Arch = "resnet18"
    input_size: int = num(128, ge=32, le=1024)
    width_mult: float = num(1.0, gt=0.0, doc="mobilenet_v2 only")
    weights: str | None = None
    #: "sincos": (x_n, y_n, cos ψ, sin ψ), no seam at ±180°; "paper": (x_n, y_n, yaw/π) as published
    head: Literal["sincos", "paper"] = "sincos"
    loss: Literal["l1", "smooth_l1", "mse"] = "l1"
    #: photometric augmentation (huskyloc.train.augment); "auto": on for captured datasets
    #: (random-walk, teleop), off for uniform renders (sim-sample)
    augment: Literal["auto", "on", "off"] = "auto"
    lr: float = num(1e-3, gt=0.0)
    weight_decay: float = num(1e-6, ge=0.0)
    batch_size: int = num(32, ge=1)
    lr_decay: float = num(0.9998, gt=0.0, le=1.0)
    lr_decay_every: int = num(1000, ge=1)
    #: "exp": the paper's (staircase) exponential decay with plateau resets; "cosine": from lr to
    #: lr_min over the run's budget (max_iterations, or max_minutes by the clock), no resets
    lr_schedule: Literal["exp", "cosine"] = "cosine"
    lr_min: float = num(1e-6, ge=0.0, doc="cosine only: the learning rate at the end of the budget")
    warmup_iterations: int = num(0, ge=0, doc="linear warm-up from lr/warmup to lr")
    reset_patience: int = num(10_000, ge=0, doc="0 = never reset the LR")
    stop_patience: int = num(10_000, ge=0, doc="0 = never stop early")
    monitor: Literal["loss", "position"] = "loss"
    max_iterations: int = num(200_000, ge=1)
    max_minutes: float = num(0.0, ge=0.0, doc="wall-clock budget of this invocation; 0 = none")
    val_every: int = num(1000, ge=1)
    val_max_samples: int = num(0, ge=0, doc="0 = the whole validation set")
    seed: int = 0
    #: "auto": bf16 where it is native (CUDA with bf16, AMX-BF16/AVX512-BF16 CPUs), else fp32
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    channels_last: bool = False
    device: Literal["auto", "cpu", "cuda"] = "auto"
    workers: int = num(-1, ge=-1, doc="-1 = automatic")
    threads: int = num(0, ge=0, doc="torch intra-op threads; 0 = torch default")
    cache: Literal["auto", "on", "off"] = "auto"
    cache_max_gb: float = num(8.0, ge=0.0)
    export: bool = True
    progress: Literal["auto", "bar", "log"] = "auto"
    log_every_s: float = num(10.0, gt=0.0)
    log_all_ranks: bool = False

    def __post_init__(self) -> None:
        if self.arch not in ARCHITECTURES:
            raise ValueError(f"arch: must be one of {', '.join(ARCHITECTURES)}")
        if self.input_size % 32:
            raise ValueError(f"input_size: must be a multiple of 32, got {self.input_size}")
        if self.lr_schedule == "cosine" and self.lr_min >= self.lr:
            raise ValueError(f"lr_min: must be below lr ({self.lr:g}) for the cosine schedule, got {self.lr_min:g}")
        if self.width_mult != 1.0 and self.arch != "mobilenet_v2":
            raise ValueError("width_mult: only mobilenet_v2 has a width multiplier")

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        return {key: list(value) if isinstance(value, tuple) else value for key, value in data.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "training config") -> TrainConfig:
        """Validated build; raises :class:`ConfigError` naming ``source`` and the key."""
        return build(cls, data, source)


def with_stored_head(data: Mapping[str, Any]) -> dict[str, Any]:
    """A stored config (``config.json``, a checkpoint's) with ``head: paper`` where it has none:
    huskyloc wrote no head before ``sincos`` existed, and every such run trained ``paper``.
    Likewise ``augment: off`` (no run stored before augmentation existed augmented) and
    ``lr_schedule: exp`` without warm-up (the only schedule before the cosine)."""
    return {"head": "paper", "augment": "off", "lr_schedule": "exp", "warmup_iterations": 0, **data}


def save_run_config(run_dir: Path, config: TrainConfig) -> None:
    path = run_dir / "config.json"
    tmp = path.with_name(".config.json.tmp")
    tmp.write_text(json.dumps(config.to_dict(), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(path)


def load_run_config(run_dir: Path) -> TrainConfig:
    path = run_dir / "config.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read run config: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: invalid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(str(path), "", "top level must be an object")
    return TrainConfig.from_dict(with_stored_head(data), str(path))
