"""Run directory and checkpoints.

``RUN/`` holds ``config.json`` (the :class:`TrainConfig`), ``metrics.csv`` (one row per
validation), ``last.pt`` (everything needed to resume), ``best.pt`` (the weights with the best
validation value so far), ``summary.json`` and ``model.onnx`` once training ends.
Checkpoints are written to a temporary name and renamed, so a crash never leaves a torn one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from huskyloc.errors import InputError
from huskyloc.model_meta import ModelMetadata, PoseBounds
from huskyloc.preprocess import Preprocessing
from huskyloc.train.config import TrainConfig, with_stored_head
from huskyloc.train.models import PoseNet, build_model

__all__ = ["CHECKPOINT_FORMAT", "RESOLVED_KEYS", "Checkpoint", "load_checkpoint", "save_checkpoint"]

CHECKPOINT_FORMAT = "huskyloc-checkpoint-1"
#: keys of ``meta.training`` a run adds to its config (decided at start); kept through a checkpoint
RESOLVED_KEYS = ("augment_resolved",)


@dataclass
class Checkpoint:
    config: TrainConfig
    meta: ModelMetadata
    model_state: dict[str, torch.Tensor]
    iteration: int
    metrics: dict[str, Any]
    optimizer_state: dict[str, Any] | None = None
    schedule_state: dict[str, Any] | None = None
    rng_state: torch.Tensor | None = None

    def build_model(self) -> PoseNet:
        """The network with these weights, in eval mode, on the CPU."""
        model = build_model(self.config.arch, head=self.meta.head, width_mult=self.config.width_mult)
        model.load_state_dict(self.model_state)
        return model.eval()


def save_checkpoint(path: Path, checkpoint: Checkpoint) -> None:
    meta = checkpoint.meta
    payload: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "config": checkpoint.config.to_dict(),
        "meta": {"architecture": meta.architecture, "preprocessing": meta.preprocessing.to_dict(),
                 "bounds": meta.bounds.to_dict(), "head": meta.head, "dataset_name": meta.dataset_name,
                 "dataset_hash": meta.dataset_hash,
                 # what the run decided, beyond its config (``augment: auto`` -> on / off)
                 "training_resolved": {k: v for k, v in meta.training.items() if k in RESOLVED_KEYS}},
        "model": checkpoint.model_state,
        "iteration": checkpoint.iteration,
        "metrics": checkpoint.metrics,
    }
    if checkpoint.optimizer_state is not None:
        payload["optimizer"] = checkpoint.optimizer_state
    if checkpoint.schedule_state is not None:
        payload["schedule"] = checkpoint.schedule_state
    if checkpoint.rng_state is not None:
        payload["rng"] = checkpoint.rng_state
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`; InputError names the file."""
    if not path.is_file():
        raise InputError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises assorted errors for a damaged file
        raise InputError(f"{path}: cannot read checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{path}: not a huskyloc checkpoint (format {CHECKPOINT_FORMAT})")
    config = TrainConfig.from_dict(with_stored_head(payload["config"]), f"{path}: config")
    m = payload["meta"]
    meta = ModelMetadata(architecture=m["architecture"],
                         preprocessing=Preprocessing.from_dict(m["preprocessing"], source=f"{path}: preprocessing"),
                         bounds=PoseBounds.from_dict(m["bounds"], source=f"{path}: bounds"), head=m["head"],
                         dataset_name=m["dataset_name"], dataset_hash=m["dataset_hash"],
                         training={**config.to_dict(), **dict(m.get("training_resolved") or {})},
                         metrics=payload.get("metrics") or {})
    return Checkpoint(config=config, meta=meta, model_state=payload["model"], iteration=int(payload["iteration"]),
                      metrics=dict(payload.get("metrics") or {}), optimizer_state=payload.get("optimizer"),
                      schedule_state=payload.get("schedule"), rng_state=payload.get("rng"))
