"""Localisation error metrics (pure numpy), as the paper's Tables II and V plus median and p95.

* position error: Euclidean distance in metres between true and predicted (x, y);
* orientation error: absolute yaw difference in degrees, wrapped to [0, 180] (359° vs 1° is 2°);
* per error: mean, std (population, ddof=0), median, max, RMSE, p95 (:func:`percentile`);
* share of samples whose position error is within 0.10 / 0.25 / 0.50 m (``<=``).

:func:`percentile` is the one percentile of the tree (evaluation, capture latency statistics,
``tools/bench_*.py``), so a p99 means the same thing in every report.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.geometry import wrap_angles

__all__ = [
    "WITHIN_THRESHOLDS_M",
    "ErrorStats",
    "PoseErrors",
    "orientation_errors_deg",
    "percentile",
    "pose_errors",
    "position_errors_m",
    "summarise",
]

WITHIN_THRESHOLDS_M: tuple[float, ...] = (0.10, 0.25, 0.50)


def percentile(values: npt.ArrayLike, percent: float) -> float:
    """The ``percent``-th percentile (0 to 100) of ``values``; NaN when there are none.

    Convention: numpy's default ``linear`` method (Hyndman & Fan type 7): the value at rank
    ``percent / 100 * (n - 1)`` of the sorted values, interpolated linearly between the two
    neighbouring samples, so p0 is the minimum, p50 the median and p100 the maximum.
    """
    if not 0.0 <= percent <= 100.0:
        raise ValueError(f"percent must be in [0, 100], got {percent}")
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if array.size == 0:
        return float("nan")
    return float(np.percentile(array, percent))


def _poses(poses: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    array = np.asarray(poses, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] < 2:
        raise ValueError(f"{name}: expected an (N, 2) or (N, 3) array, got shape {array.shape}")
    return array


def position_errors_m(true_xy: npt.ArrayLike, pred_xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(N,) Euclidean distance between the first two columns of ``true_xy`` and ``pred_xy``."""
    t, p = _poses(true_xy, "true"), _poses(pred_xy, "pred")
    if t.shape[0] != p.shape[0]:
        raise ValueError(f"true has {t.shape[0]} rows, pred {p.shape[0]}")
    return np.asarray(np.hypot(t[:, 0] - p[:, 0], t[:, 1] - p[:, 1]), dtype=np.float64)


def orientation_errors_deg(true_yaw_rad: npt.ArrayLike, pred_yaw_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(N,) absolute yaw difference in degrees, wrapped to [0, 180]."""
    t = np.asarray(true_yaw_rad, dtype=np.float64).reshape(-1)
    p = np.asarray(pred_yaw_rad, dtype=np.float64).reshape(-1)
    if t.shape != p.shape:
        raise ValueError(f"true has {t.size} angles, pred {p.size}")
    diff = np.abs(wrap_angles(p - t))
    return np.asarray(np.degrees(np.minimum(diff, math.pi)), dtype=np.float64)


@dataclass(frozen=True)
class ErrorStats:
    """Summary of one error distribution; NaN everywhere for an empty one."""

    mean: float
    std: float
    median: float
    max: float
    rmse: float
    p95: float

    def to_dict(self) -> dict[str, float | None]:
        """JSON-ready: NaN becomes None (JSON has no NaN)."""
        return {key: (None if math.isnan(value) else value) for key, value in
                (("mean", self.mean), ("std", self.std), ("median", self.median),
                 ("max", self.max), ("rmse", self.rmse), ("p95", self.p95))}


def summarise(errors: npt.ArrayLike) -> ErrorStats:
    """mean, std (ddof=0), median, max, RMSE and p95 of a 1-D error array."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if e.size == 0:
        nan = float("nan")
        return ErrorStats(nan, nan, nan, nan, nan, nan)
    return ErrorStats(mean=float(e.mean()), std=float(e.std()), median=float(np.median(e)),
                      max=float(e.max()), rmse=float(np.sqrt(np.mean(e * e))),
                      p95=percentile(e, 95.0))


@dataclass(frozen=True)
class PoseErrors:
    """Per-sample errors and their summaries for one evaluation."""

    position_m: npt.NDArray[np.float64]
    orientation_deg: npt.NDArray[np.float64]
    thresholds_m: tuple[float, ...] = WITHIN_THRESHOLDS_M

    @property
    def count(self) -> int:
        return int(self.position_m.size)

    def position_stats(self) -> ErrorStats:
        return summarise(self.position_m)

    def orientation_stats(self) -> ErrorStats:
        return summarise(self.orientation_deg)

    def within_m(self) -> dict[str, float | None]:
        """``{"0.10": share, ...}``: share of samples with position error <= threshold."""
        shares: dict[str, float | None] = {}
        for threshold in self.thresholds_m:
            shares[f"{threshold:.2f}"] = (float(np.mean(self.position_m <= threshold + 1e-12))
                                          if self.count else None)
        return shares

    def to_dict(self) -> dict[str, Any]:
        """The evaluation JSON's metric part: ``position_m``, ``orientation_deg``, ``within_m``, ``count``."""
        return {"count": self.count, "position_m": self.position_stats().to_dict(),
                "orientation_deg": self.orientation_stats().to_dict(), "within_m": self.within_m()}


def pose_errors(true_poses: npt.ArrayLike, pred_poses: npt.ArrayLike,
                thresholds_m: Sequence[float] = WITHIN_THRESHOLDS_M) -> PoseErrors:
    """Errors between (N, 3) arrays of x_m, y_m, yaw_rad."""
    t, p = _poses(true_poses, "true"), _poses(pred_poses, "pred")
    if t.shape[1] < 3 or p.shape[1] < 3:
        raise ValueError("pose_errors needs (N, 3) arrays of x_m, y_m, yaw_rad")
    return PoseErrors(position_m=position_errors_m(t, p),
                      orientation_deg=orientation_errors_deg(t[:, 2], p[:, 2]),
                      thresholds_m=tuple(float(v) for v in thresholds_m))
