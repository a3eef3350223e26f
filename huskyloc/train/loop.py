"""The training loop (paper Section II): L1 on the head's targets (``sincos``: x_n, y_n, cos ψ,
sin ψ; ``paper``: x_n, y_n, yaw/π), Adam, the schedule of
:mod:`huskyloc.train.schedule`, periodic validation, best checkpoint, resume, DDP.

Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1, :mod:`huskyloc.train.runtime`) each process
trains on its share of every global batch (``batch_size / world``) and DDP averages gradients.
Validation (:mod:`huskyloc.train.validation`) is sharded and gathered, so every rank takes the
same reset/stop decision; only rank 0 writes the run directory.

Batches come from :mod:`huskyloc.train.batches`, augmented (:mod:`huskyloc.train.augment`) when
``augment`` resolves to on; the resolved choice is logged (``train.augment``) and recorded in
the model metadata (``training.augment_resolved``).

Precision: ``auto`` resolves through :func:`huskyloc.train.hardware.resolve_precision` (bf16
only where native). Throughput: the first iterations after :data:`THROUGHPUT_SKIP` are timed
(data loading included) and ``train.throughput`` reports samples/s and the iterations expected
within ``max_minutes``; an explicit bf16 on a CPU that emulates it is a WARNING with that rate.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog
import torch
import torch.distributed as dist
from torch import nn

from huskyloc.errors import InputError
from huskyloc.model_meta import ModelMetadata
from huskyloc.preprocess import Preprocessing
from huskyloc.train.augment import Augmentation, resolve_augment
from huskyloc.train.batches import training_batches
from huskyloc.train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from huskyloc.train.config import TrainConfig, save_run_config
from huskyloc.train.data import BatchOrder, cpu_count, decide_cache, load_split
from huskyloc.train.models import PoseNet, build_model
from huskyloc.train.progress import Progress
from huskyloc.train.runtime import Runtime, autocast, setup_runtime
from huskyloc.train.schedule import LrSchedule
from huskyloc.train.validation import LOSSES, val_indices, validate

__all__ = ["METRICS_COLUMNS", "THROUGHPUT_SKIP", "THROUGHPUT_STEPS", "TrainResult", "Trainer",
           "expected_iterations", "train"]

log = structlog.get_logger(__name__)

METRICS_COLUMNS = ("iteration", "epoch", "train_loss", "lr", "val_loss", "val_position_mean_m",
                   "val_position_median_m", "val_orientation_mean_deg", "val_orientation_median_deg",
                   "improved", "lr_reset", "samples_per_s", "elapsed_s")
#: untimed first iterations (lazy initialisation, the data loader starting) and timed ones after
#: them: the throughput estimate logged at start (an emulated bf16 step takes ~20 s, so few)
THROUGHPUT_SKIP = 1
THROUGHPUT_STEPS = 4


@dataclass(frozen=True)
class TrainResult:
    run_dir: Path
    iterations: int
    best_iteration: int
    best_metrics: dict[str, Any]
    stopped_early: bool


def expected_iterations(samples_per_s: float, batch_size: int, done: int, max_iterations: int,
                        max_minutes: float, elapsed_s: float) -> int:
    """Iterations a run will have reached at its end, at ``samples_per_s`` (validation not counted)."""
    if not max_minutes:
        return max_iterations
    left_s = max(0.0, 60.0 * max_minutes - elapsed_s)
    return min(max_iterations, done + int(left_s * samples_per_s / batch_size))


def _trim_metrics(path: Path, iteration: int) -> None:
    """Drop rows logged after the checkpoint a resumed run restarts from."""
    if not path.exists():
        return
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    kept = [rows[0], *(r for r in rows[1:] if r and int(r[0]) <= iteration)] if rows else []
    with open(path, "w", newline="", encoding="utf-8") as handle:
        csv.writer(handle, lineterminator="\n").writerows(kept)


class Trainer:
    """One training run in ``run_dir`` (created, or resumed from its ``last.pt``)."""

    def __init__(self, config: TrainConfig, run_dir: Path, rt: Runtime, resume: Checkpoint | None = None):
        self.config, self.run_dir, self.rt = config, run_dir, rt
        prep = Preprocessing(input_size=config.input_size)
        self.split = load_split(config.datasets, config.val_datasets, config.val_fraction, config.seed, prep,
                                with_hash=rt.saves)
        if resume is not None and rt.saves and resume.meta.dataset_hash != self.split.dataset_hash:
            raise InputError(f"{run_dir}: the training data changed since this run started "
                             f"({resume.meta.dataset_hash} -> {self.split.dataset_hash}); start a new run")
        self.cached = decide_cache(self.split, config.cache, config.cache_max_gb)
        if self.cached:
            started = time.monotonic()
            self.split.train.build_cache(cpu_count())
            self.split.val.build_cache(cpu_count())
            log.info("train.cache_built", samples=len(self.split.train) + len(self.split.val),
                     seconds=round(time.monotonic() - started, 1))
        torch.manual_seed(config.seed)
        self.model: PoseNet = build_model(config.arch, head=config.head, width_mult=config.width_mult,
                                          weights_path=config.weights)
        self.schedule = LrSchedule(config.lr, config.lr_decay, config.lr_decay_every, config.reset_patience,
                                   config.stop_patience, kind=config.lr_schedule, lr_min=config.lr_min,
                                   warmup=config.warmup_iterations)
        self.start = 0
        self._agreed_s = 0.0  # rank 0's clock, last agreed (see _agreed_elapsed_s)
        if resume is not None:
            self.model.load_state_dict(resume.model_state)
        self.model.to(rt.device)
        if config.channels_last:
            self.model.to(memory_format=torch.channels_last)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        if resume is not None:
            self._restore(resume)
        self.net: nn.Module = self.model
        if rt.world > 1:
            self.net = nn.parallel.DistributedDataParallel(self.model)
        augment, why = resolve_augment(config.augment, self.split.train.modes())
        self.augmentation = Augmentation(config.seed) if augment else None
        log.info("train.augment", augment=augment, requested=config.augment, reason=why)
        self.meta = ModelMetadata(architecture=config.arch, preprocessing=prep, bounds=self.split.bounds,
                                  head=config.head,
                                  dataset_name=self.split.dataset_name, dataset_hash=self.split.dataset_hash,
                                  training={**config.to_dict(), "augment_resolved": "on" if augment else "off"})
        self.order = BatchOrder(len(self.split.train), config.batch_size, config.seed, rt.rank, rt.world)
        self.best_metrics: dict[str, Any] = dict(resume.metrics) if resume is not None else {}

    def _restore(self, resume: Checkpoint) -> None:
        if resume.optimizer_state is not None:
            self.optimizer.load_state_dict(resume.optimizer_state)
        if resume.schedule_state is not None:
            self.schedule.load_state_dict(resume.schedule_state)
        if resume.rng_state is not None:
            torch.set_rng_state(resume.rng_state)
        self.start = resume.iteration
        log.info("train.resumed", iteration=self.start, best=self.schedule.best)

    def batches(self, start: int) -> Generator[tuple[torch.Tensor, ...]]:
        """The (x, y) batches of iterations ``start, start + 1, ...``, augmented if chosen."""
        return training_batches(self.split, self.order, start, self._workers(), self.config.head,
                                self.augmentation)

    def _workers(self) -> int:
        if self.config.workers >= 0:
            return self.config.workers
        # cached: slicing a batch is ~1 % of a step (tools/bench_train.py), a worker only competes
        # for the cores; uncached: one worker per two cores, measured on a 2-core AVX2 EPYC to cut the
        # data wait from ~2-6 % (workers 0) to < 1 % where two workers would take a training core
        return 0 if self.cached else max(1, min(4, cpu_count() // 2))

    def _step(self, x: torch.Tensor, y: torch.Tensor, lr: float) -> float:
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        x, y = x.to(self.rt.device, non_blocking=True), y.to(self.rt.device, non_blocking=True)
        if self.config.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with autocast(self.rt.precision.precision, self.rt.device):
            out = self.net(x)
        loss = LOSSES[self.config.loss](out.float(), y)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        self.optimizer.step()
        return float(loss.detach())

    def _mean_across_ranks(self, value: float) -> float:
        if self.rt.world == 1:
            return value
        tensor = torch.tensor([value], dtype=torch.float64, device=self.rt.device)
        dist.all_reduce(tensor)
        return float(tensor.item()) / self.rt.world

    def _agreed_elapsed_s(self, started: float, iteration: int) -> float:
        """Seconds since ``started`` by rank 0's clock, so that all ranks stop together and use
        the same (clock-driven) learning rate. Ranks agree every 10 iterations only, since each
        agreement is a collective; in between the last agreed value holds."""
        if self.rt.world == 1:
            return time.monotonic() - started
        if (iteration - self.start) % 10 == 0:
            clock = torch.tensor([time.monotonic() - started], dtype=torch.float64, device=self.rt.device)
            dist.broadcast(clock, src=0)
            self._agreed_s = float(clock.item())
        return self._agreed_s

    def _checkpoint(self, iteration: int, metrics: dict[str, Any], full: bool) -> Checkpoint:
        state = {k: v.detach().cpu() for k, v in self.model.state_dict().items()}
        return Checkpoint(config=self.config, meta=self.meta, model_state=state, iteration=iteration, metrics=metrics,
                          optimizer_state=self.optimizer.state_dict() if full else None,
                          schedule_state=self.schedule.state_dict() if full else None,
                          rng_state=torch.get_rng_state() if full else None)

    def _report_throughput(self, iterations_per_s: float, iteration: int, started: float) -> None:
        """The measured rate and what it means for ``max_minutes``; a warning for emulated bf16."""
        cfg = self.config
        rate = iterations_per_s * cfg.batch_size
        expected = expected_iterations(rate, cfg.batch_size, iteration, cfg.max_iterations, cfg.max_minutes,
                                       time.monotonic() - started)
        log.info("train.throughput", samples_per_s=round(rate, 2), iterations_per_s=round(iterations_per_s, 3),
                 measured_iterations=THROUGHPUT_STEPS, expected_iterations=expected,
                 max_minutes=cfg.max_minutes, max_iterations=cfg.max_iterations)
        if self.rt.precision.emulated_bf16:
            log.warning("train.bf16_emulated", samples_per_s=round(rate, 2), device=self.rt.device.type,
                        reason=self.rt.precision.reason,
                        hint="bf16 is not native here (emulated: far slower than fp32); "
                             "use --precision auto or fp32")

    def _log_row(self, row: dict[str, Any]) -> None:
        path = self.run_dir / "metrics.csv"
        new = not path.exists()
        with open(path, "a", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            if new:
                writer.writerow(METRICS_COLUMNS)
            writer.writerow([row[c] for c in METRICS_COLUMNS])

    def _validation_point(self, iteration: int, train_loss: float, lr: float, samples_per_s: float,
                          elapsed_s: float, progress: Progress) -> bool:
        """Validate, log, checkpoint; True when training should stop."""
        values = validate(self.net, self.split, self._val_idx, self.config, self.rt)
        monitored = values["val_loss"] if self.config.monitor == "loss" else values["position_mean_m"]
        decision = self.schedule.on_validation(iteration, monitored)
        metrics = {"iteration": iteration, **values}
        if decision.improved:
            self.best_metrics = metrics
        if self.rt.saves:
            self._log_row({"iteration": iteration, "epoch": round(iteration / self.order.per_epoch, 3),
                           "train_loss": f"{train_loss:.6f}", "lr": f"{lr:.6g}",
                           "val_loss": f"{values['val_loss']:.6f}",
                           "val_position_mean_m": f"{values['position_mean_m']:.4f}",
                           "val_position_median_m": f"{values['position_median_m']:.4f}",
                           "val_orientation_mean_deg": f"{values['orientation_mean_deg']:.3f}",
                           "val_orientation_median_deg": f"{values['orientation_median_deg']:.3f}",
                           "improved": int(decision.improved), "lr_reset": int(decision.reset),
                           "samples_per_s": f"{samples_per_s:.1f}", "elapsed_s": f"{elapsed_s:.1f}"})
            if decision.improved:
                save_checkpoint(self.run_dir / "best.pt", self._checkpoint(iteration, metrics, full=False))
            save_checkpoint(self.run_dir / "last.pt", self._checkpoint(iteration, self.best_metrics, full=True))
        progress.validation(iteration, train_loss=round(train_loss, 5), improved=decision.improved,
                            lr_reset=decision.reset, **{k: round(v, 5) for k, v in values.items()})
        if decision.reset:
            log.info("train.lr_reset", iteration=iteration, lr=self.config.lr,
                     since_improvement=decision.since_improvement)
        if decision.stop:
            log.info("train.early_stop", iteration=iteration, best_iteration=self.schedule.best_iteration)
        return decision.stop

    def run(self) -> TrainResult:
        cfg = self.config
        self._val_idx = val_indices(self.split, cfg)
        progress = Progress(cfg.max_iterations, mode=cfg.progress, every_s=cfg.log_every_s,
                            enabled=self.rt.saves or cfg.log_all_ranks)
        log.info("train.start", arch=cfg.arch, head=cfg.head, input_size=cfg.input_size, train=len(self.split.train),
                 val=len(self._val_idx), world=self.rt.world, iteration=self.start, max_iterations=cfg.max_iterations,
                 cached=self.cached, augment=self.augmentation is not None, workers=self._workers(),
                 threads=torch.get_num_threads(), channels_last=cfg.channels_last,
                 precision=self.rt.precision.precision,
                 precision_requested=cfg.precision, precision_reason=self.rt.precision.reason)
        probe_t = 0.0  # when the timed throughput window began
        iteration, stopped = self.start, False
        loss_sum, loss_n = 0.0, 0
        window_t, window_it, started = time.monotonic(), iteration, time.monotonic()
        self.net.train()
        batches = self.batches(iteration)
        try:
            while iteration < cfg.max_iterations and not stopped:
                x, y = next(batches)
                elapsed_s = self._agreed_elapsed_s(started, iteration) if cfg.max_minutes else 0.0
                lr = self.schedule.lr(iteration, self.schedule.budget_progress(
                    iteration, cfg.max_iterations, elapsed_s, cfg.max_minutes))
                loss = self._step(x, y, lr)
                iteration += 1
                if iteration == self.start + THROUGHPUT_SKIP:
                    probe_t = time.monotonic()
                elif iteration == self.start + THROUGHPUT_SKIP + THROUGHPUT_STEPS:
                    self._report_throughput(THROUGHPUT_STEPS / (time.monotonic() - probe_t), iteration, started)
                loss_sum, loss_n = loss_sum + loss, loss_n + 1
                progress.step(iteration, loss, lr, cfg.batch_size)
                out_of_time = bool(cfg.max_minutes) and elapsed_s >= 60.0 * cfg.max_minutes
                if iteration % cfg.val_every == 0 or iteration == cfg.max_iterations or out_of_time:
                    now = time.monotonic()
                    trained_before = self.schedule.trained_s
                    self.schedule.trained_s = trained_before + (now - started)  # saved with last.pt
                    rate = (iteration - window_it) * cfg.batch_size / max(1e-9, now - window_t)
                    stopped = self._validation_point(iteration, self._mean_across_ranks(loss_sum / loss_n), lr,
                                                     rate, now - started, progress)
                    self.schedule.trained_s = trained_before
                    loss_sum, loss_n = 0.0, 0
                    window_t, window_it = time.monotonic(), iteration
                    if out_of_time:
                        log.info("train.time_budget_spent", iteration=iteration, max_minutes=cfg.max_minutes)
                        break
        finally:
            batches.close()
            progress.close()
        return TrainResult(run_dir=self.run_dir, iterations=iteration, best_iteration=self.schedule.best_iteration,
                           best_metrics=self.best_metrics, stopped_early=stopped)


def _prepare_run_dir(config: TrainConfig, run_dir: Path, resume: bool, rt: Runtime) -> Checkpoint | None:
    """Check (every rank), then write (rank 0); the barrier keeps rank 0's writes from racing
    another rank's check."""
    checkpoint = load_checkpoint(run_dir / "last.pt") if resume else None
    if not resume and ((run_dir / "config.json").exists() or (run_dir / "last.pt").exists()):
        raise InputError(f"{run_dir}: already holds a run; resume it with --resume {run_dir} or choose another --out")
    if rt.world > 1:
        dist.barrier()
    if checkpoint is not None:
        if rt.saves:
            _trim_metrics(run_dir / "metrics.csv", checkpoint.iteration)
            save_run_config(run_dir, config)
        return checkpoint
    if rt.saves:
        run_dir.mkdir(parents=True, exist_ok=True)
        save_run_config(run_dir, config)
    return None


def train(config: TrainConfig, run_dir: Path, *, resume: bool = False) -> TrainResult:
    """Train (or resume) a run; rank 0 writes ``run_dir`` and, if ``config.export``, ``model.onnx``."""
    rt = setup_runtime(config)
    try:
        checkpoint = _prepare_run_dir(config, run_dir, resume, rt)
        if rt.world > 1:
            dist.barrier()
        trainer = Trainer(config, run_dir, rt, checkpoint)
        result = trainer.run()
        if rt.saves:
            summary = {"iterations": result.iterations, "best_iteration": result.best_iteration,
                       "stopped_early": result.stopped_early, "best": result.best_metrics}
            (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
            if config.export:
                from huskyloc.train.export import export_run

                val = trainer.split.val
                export_run(run_dir, run_dir / "model.onnx",
                           parity_images=val.images_bgr(range(min(16, len(val)))))
        if rt.world > 1:
            dist.barrier()
        return result
    finally:
        if rt.world > 1 and dist.is_initialized():
            dist.destroy_process_group()
