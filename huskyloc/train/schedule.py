"""The paper's learning-rate schedule with plateau reset and early stop (pure Python).

Holder & Shafique, Section II: Adam at ``lr0`` = 1e-4, "exponential decay at rate 0.9998 every
1000 iterations"; when validation has not improved for 10,000 iterations the learning rate is
reset to its initial value; when a further 10,000 iterations bring no improvement, training
stops. Read literally, the decay is staircase: ``lr = lr0 * rate ** floor(k / every)`` where
``k`` counts iterations since the start or the last reset. (With the paper's numbers that is
only -2 % per 100k iterations; ``--lr-decay-every 1`` gives a per-iteration decay instead.)

Validation happens only every ``val_every`` iterations, so "not improved for N iterations" is
judged at validation points: ``iteration - last_improvement >= patience``.

``kind="cosine"`` replaces the decay and the resets (not the early stop) with a half cosine
from ``lr0`` to ``lr_min`` over the run's budget. The budget is a progress fraction the caller
gives (iterations against ``max_iterations``, or seconds against ``max_minutes``, whichever is
further): a CPU-hour run then ends at the floor when its time does, whatever speed the machine
had. A linear warm-up (``warmup`` iterations) applies to either kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["SCHEDULES", "LrSchedule", "ValidationDecision"]

SCHEDULES = ("exp", "cosine")


@dataclass(frozen=True)
class ValidationDecision:
    """What one validation result means for the run."""

    improved: bool
    reset: bool
    stop: bool
    best: float
    since_improvement: int


class LrSchedule:
    """Learning rate per iteration, plus the reset / stop decisions from validation results.

    :param lr0: initial learning rate.
    :param decay_rate: multiplied in every ``decay_every`` iterations (staircase).
    :param decay_every: iterations per decay step.
    :param reset_patience: iterations without improvement before the LR is reset to ``lr0``
        (once per plateau; 0 disables resets).
    :param stop_patience: further iterations without improvement, after the reset, before
        training stops (0 disables early stopping).
    :param min_delta: an improvement must lower the monitored value by more than this.
    :param kind: ``"exp"`` (the paper's) or ``"cosine"`` (no resets; needs ``progress`` in :meth:`lr`).
    :param lr_min: the cosine's final learning rate.
    :param warmup: iterations of linear warm-up from ``lr0 / warmup`` (0 = none).
    """

    def __init__(self, lr0: float = 1e-4, decay_rate: float = 0.9998, decay_every: int = 1000,
                 reset_patience: int = 10_000, stop_patience: int = 10_000, min_delta: float = 0.0,
                 kind: str = "exp", lr_min: float = 0.0, warmup: int = 0):
        if not lr0 > 0.0 or not 0.0 < decay_rate <= 1.0 or decay_every < 1:
            raise ValueError("need lr0 > 0, 0 < decay_rate <= 1, decay_every >= 1")
        if reset_patience < 0 or stop_patience < 0 or min_delta < 0.0 or warmup < 0:
            raise ValueError("patience, min_delta and warmup must be >= 0")
        if kind not in SCHEDULES:
            raise ValueError(f"kind must be one of {', '.join(SCHEDULES)}, got {kind!r}")
        if kind == "cosine" and not 0.0 <= lr_min < lr0:
            raise ValueError("the cosine schedule needs 0 <= lr_min < lr0")
        self.kind = kind
        self.lr_min = lr_min
        self.warmup = warmup
        if kind == "cosine":
            reset_patience = 0  # a reset would undo the anneal the cosine exists for
        self.lr0 = lr0
        self.decay_rate = decay_rate
        self.decay_every = decay_every
        self.reset_patience = reset_patience
        self.stop_patience = stop_patience
        self.min_delta = min_delta
        self.best = math.inf
        self.best_iteration = 0
        self.decay_origin = 0
        self.reset_in_plateau = False
        self.resets = 0
        #: seconds trained before the current invocation (a resumed cosine keeps its place)
        self.trained_s = 0.0

    def lr(self, iteration: int, progress: float = 0.0) -> float:
        """The learning rate to use for ``iteration`` (0-based); ``progress`` in [0, 1] is the
        share of the budget spent (read by the cosine only)."""
        if self.kind == "cosine":
            p = min(1.0, max(0.0, progress))
            rate = self.lr_min + (self.lr0 - self.lr_min) * 0.5 * (1.0 + math.cos(math.pi * p))
        else:
            steps = max(0, iteration - self.decay_origin) // self.decay_every
            rate = self.lr0 * self.decay_rate ** steps
        if iteration < self.warmup:
            rate *= (iteration + 1) / self.warmup
        return rate

    def on_validation(self, iteration: int, value: float) -> ValidationDecision:
        """Record a validation result (lower is better) measured after ``iteration`` iterations."""
        if value < self.best - self.min_delta:
            self.best = value
            self.best_iteration = iteration
            self.reset_in_plateau = False
            return ValidationDecision(True, False, False, self.best, 0)
        since = iteration - self.best_iteration
        reset = stop = False
        if self.reset_patience and not self.reset_in_plateau and since >= self.reset_patience:
            self.decay_origin = iteration
            self.reset_in_plateau = True
            self.resets += 1
            reset = True
        elif self.stop_patience:
            # after a reset the further patience counts from the reset; without resets, from the best
            waited = iteration - self.decay_origin if self.reset_in_plateau else since
            stop = (self.reset_in_plateau or not self.reset_patience) and waited >= self.stop_patience
        return ValidationDecision(False, reset, stop, self.best, since)

    def budget_progress(self, iteration: int, max_iterations: int, elapsed_s: float, max_minutes: float) -> float:
        """The share of the budget spent: iterations against ``max_iterations`` or, with
        ``max_minutes`` (this invocation's), seconds trained in all against those trained before
        plus this invocation's budget, whichever is further."""
        share = iteration / max_iterations
        if max_minutes > 0.0:
            share = max(share, (self.trained_s + elapsed_s) / (self.trained_s + 60.0 * max_minutes))
        return min(1.0, share)

    def state_dict(self) -> dict[str, Any]:
        return {"best": self.best, "best_iteration": self.best_iteration, "decay_origin": self.decay_origin,
                "reset_in_plateau": self.reset_in_plateau, "resets": self.resets,
                "trained_s": self.trained_s}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best = float(state["best"])
        self.best_iteration = int(state["best_iteration"])
        self.decay_origin = int(state["decay_origin"])
        self.reset_in_plateau = bool(state["reset_in_plateau"])
        self.resets = int(state["resets"])
        self.trained_s = float(state.get("trained_s", 0.0))  # absent in runs saved before the cosine
