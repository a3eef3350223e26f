"""The paper's learning-rate schedule with plateau reset and early stop (pure Python).

Holder & Shafique, Section II: Adam at ``lr0`` = 1e-4, "exponential decay at rate 0.9998 every
1000 iterations"; when validation has not improved for 10,000 iterations the learning rate is
reset to its initial value; when a further 10,000 iterations bring no improvement, training
stops. Read literally, the decay is staircase: ``lr = lr0 * rate ** floor(k / every)`` where
``k`` counts iterations since the start or the last reset. (With the paper's numbers that is
only -2 % per 100k iterations; ``--lr-decay-every 1`` gives a per-iteration decay instead.)

Validation happens only every ``val_every`` iterations, so "not improved for N iterations" is
judged at validation points: ``iteration - last_improvement >= patience``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["LrSchedule", "ValidationDecision"]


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
    """

    def __init__(self, lr0: float = 1e-4, decay_rate: float = 0.9998, decay_every: int = 1000,
                 reset_patience: int = 10_000, stop_patience: int = 10_000, min_delta: float = 0.0):
        if not lr0 > 0.0 or not 0.0 < decay_rate <= 1.0 or decay_every < 1:
            raise ValueError("need lr0 > 0, 0 < decay_rate <= 1, decay_every >= 1")
        if reset_patience < 0 or stop_patience < 0 or min_delta < 0.0:
            raise ValueError("patience and min_delta must be >= 0")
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

    def lr(self, iteration: int) -> float:
        """The learning rate to use for ``iteration`` (0-based)."""
        steps = max(0, iteration - self.decay_origin) // self.decay_every
        return self.lr0 * self.decay_rate ** steps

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

    def state_dict(self) -> dict[str, Any]:
        return {"best": self.best, "best_iteration": self.best_iteration, "decay_origin": self.decay_origin,
                "reset_in_plateau": self.reset_in_plateau, "resets": self.resets}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best = float(state["best"])
        self.best_iteration = int(state["best_iteration"])
        self.decay_origin = int(state["decay_origin"])
        self.reset_in_plateau = bool(state["reset_in_plateau"])
        self.resets = int(state["resets"])
