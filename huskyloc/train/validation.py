"""Validation of a training run: the network's raw outputs on held-out samples, their loss and
their pose errors (:func:`huskyloc.metrics.pose_errors`).

Distributed: each rank predicts its interleaved share of the validation indices and the shares
are gathered, so every rank computes the same figures and takes the same reset/stop decision.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.distributed as dist
from torch import nn

from huskyloc.metrics import pose_errors
from huskyloc.model_meta import decode_outputs, head_outputs
from huskyloc.train.config import TrainConfig
from huskyloc.train.data import ImageSet, SplitData
from huskyloc.train.runtime import Runtime, autocast

__all__ = ["LOSSES", "VAL_BATCH", "predict_outputs", "val_indices", "validate"]

VAL_BATCH = 64
LOSSES = {"l1": nn.functional.l1_loss, "smooth_l1": nn.functional.smooth_l1_loss, "mse": nn.functional.mse_loss}


def predict_outputs(model: nn.Module, images: ImageSet, indices: list[int], config: TrainConfig,
                    device: torch.device, precision: str = "fp32") -> npt.NDArray[np.float32]:
    """Raw network outputs (N, K) for samples ``indices``, in eval mode (``precision``: resolved)."""
    was_training = model.training
    model.eval()
    outs: list[npt.NDArray[np.float32]] = []
    with torch.no_grad(), autocast(precision, device):
        for start in range(0, len(indices), VAL_BATCH):
            x = torch.from_numpy(images.batch(indices[start:start + VAL_BATCH])).to(device)
            if config.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            outs.append(model(x).float().cpu().numpy())
    model.train(was_training)
    return np.concatenate(outs) if outs else np.zeros((0, head_outputs(config.head)), dtype=np.float32)


def val_indices(split: SplitData, config: TrainConfig) -> list[int]:
    """The validation samples: all, or a seeded choice of ``val_max_samples``."""
    n = len(split.val)
    if config.val_max_samples and n > config.val_max_samples:
        chosen = np.random.default_rng([config.seed, 7]).choice(n, config.val_max_samples, replace=False)
        return sorted(int(i) for i in chosen)
    return list(range(n))


def validate(model: nn.Module, split: SplitData, indices: list[int], config: TrainConfig,
             rt: Runtime) -> dict[str, float]:
    """Validation loss and errors on ``indices``; identical on every rank."""
    mine = indices[rt.rank::rt.world]
    outputs = predict_outputs(model, split.val, mine, config, rt.device, rt.precision.precision)
    if rt.world > 1:
        gathered: list[Any] = [None] * rt.world
        dist.all_gather_object(gathered, outputs)
        merged = np.zeros((len(indices), head_outputs(config.head)), dtype=np.float32)
        for rank, part in enumerate(gathered):
            merged[rank::rt.world] = part
        outputs = merged
    targets = split.targets(split.val, indices, config.head)
    loss = float(LOSSES[config.loss](torch.from_numpy(outputs), torch.from_numpy(targets)))
    errors = pose_errors(split.val.poses[np.asarray(indices)], decode_outputs(outputs, split.bounds, config.head))
    pos, ori = errors.position_stats(), errors.orientation_stats()
    return {"val_loss": loss, "position_mean_m": pos.mean, "position_median_m": pos.median,
            "orientation_mean_deg": ori.mean, "orientation_median_deg": ori.median}
