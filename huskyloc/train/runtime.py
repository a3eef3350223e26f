"""Where and how a training process runs: rank and world under ``torchrun``, the device, the
resolved precision (:func:`huskyloc.train.hardware.resolve_precision`), torch threads, and the
autocast context every forward pass uses.

Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1) each process is one rank (gloo on the CPU,
nccl on GPUs); only rank 0 logs below WARNING unless ``log_all_ranks`` (then every event
carries ``rank``).
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from typing import Any

import structlog
import torch
import torch.distributed as dist

from huskyloc.train.config import TrainConfig
from huskyloc.train.data import cpu_count
from huskyloc.train.hardware import PrecisionChoice, read_cpu_flags, resolve_precision

__all__ = ["Runtime", "autocast", "rank_logging", "setup_runtime"]


@dataclass(frozen=True)
class Runtime:
    rank: int
    world: int
    device: torch.device
    precision: PrecisionChoice

    @property
    def saves(self) -> bool:
        return self.rank == 0


def setup_runtime(config: TrainConfig) -> Runtime:
    use_cuda = config.device == "cuda" or (config.device == "auto" and torch.cuda.is_available())
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    rank = dist.get_rank() if world > 1 else 0
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device(f"cuda:{local_rank}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(device)
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
    threads = config.threads or (max(1, cpu_count() // local_world) if world > 1 else 0)
    if threads:
        torch.set_num_threads(threads)
    if world > 1:
        rank_logging(rank, config.log_all_ranks)
    precision = resolve_precision(config.precision, device.type,
                                  cuda_bf16=use_cuda and torch.cuda.is_bf16_supported(),
                                  cpu_flags=() if use_cuda else read_cpu_flags())
    return Runtime(rank=rank, world=world, device=device, precision=precision)


def rank_logging(rank: int, all_ranks: bool) -> None:
    """Every event names its rank; ranks other than 0 keep only warnings and errors unless asked."""
    structlog.contextvars.bind_contextvars(rank=rank)
    if rank and not all_ranks:
        level = int(getattr(structlog.get_logger().bind(), "get_effective_level", lambda: 0)())
        # only ever raise the level: --log-level error stays error
        structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(max(level, logging.WARNING)))


def autocast(precision: str, device: torch.device) -> contextlib.AbstractContextManager[Any]:
    """bf16 autocast for the resolved precision ``bf16``; nothing for ``fp32``."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
