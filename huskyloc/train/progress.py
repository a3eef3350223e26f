"""Training progress: a one-line bar on a TTY, structlog events otherwise (CI, journald, nohup)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

import structlog

__all__ = ["Progress"]

log = structlog.get_logger(__name__)


class Progress:
    """Reports loss, learning rate, throughput and the latest validation error.

    :param mode: ``"bar"``, ``"log"`` or ``"auto"`` (bar when ``stream`` is a TTY).
    :param enabled: False on the non-saving ranks of a distributed run.
    """

    def __init__(self, total_iterations: int, *, mode: str = "auto", every_s: float = 10.0,
                 stream: TextIO | None = None, enabled: bool = True):
        self.stream = stream if stream is not None else sys.stderr
        self.bar = mode == "bar" or (mode == "auto" and self.stream.isatty())
        self.total = total_iterations
        self.every_s = every_s
        self.enabled = enabled
        self.val_text = "-"
        self._last_report = time.monotonic()
        self._last_iteration: int | None = None  # set by the first step
        self._rate = 0.0

    def step(self, iteration: int, loss: float, lr: float, samples_per_iteration: int) -> None:
        """Call after each iteration (``iteration`` = iterations done)."""
        if not self.enabled:
            return
        now = time.monotonic()
        if self._last_iteration is None:
            self._last_report, self._last_iteration = now, iteration
            return
        interval = 0.5 if self.bar else self.every_s
        if now - self._last_report < interval and iteration < self.total:
            return
        if now > self._last_report:
            self._rate = (iteration - self._last_iteration) * samples_per_iteration / (now - self._last_report)
        self._last_report, self._last_iteration = now, iteration
        if self.bar:
            width = 24
            filled = int(width * min(1.0, iteration / max(1, self.total)))
            line = (f"\r[{'#' * filled}{'.' * (width - filled)}] {iteration}/{self.total} loss {loss:.4f} "
                    f"lr {lr:.2e} val {self.val_text} {self._rate:.0f} samples/s ")
            self.stream.write(line)
            self.stream.flush()
        else:
            log.info("train.progress", iteration=iteration, total=self.total, loss=round(loss, 5), lr=lr,
                     samples_per_s=round(self._rate, 1), val=self.val_text)

    def validation(self, iteration: int, **values: float | bool) -> None:
        if not self.enabled:
            return
        position = values.get("position_mean_m")
        orientation = values.get("orientation_mean_deg")
        if isinstance(position, float) and isinstance(orientation, float):
            self.val_text = f"{position:.3f} m/{orientation:.1f}°"
        if self.bar:
            self.stream.write("\n")
        log.info("train.validation", iteration=iteration, **values)

    def close(self) -> None:
        if self.enabled and self.bar:
            self.stream.write("\n")
            self.stream.flush()
