"""Evaluate a ``model.onnx`` on a dataset through the robot's own inference path
(:class:`huskyloc.localiser.Localiser`: ONNX Runtime + :func:`huskyloc.preprocess.preprocess`).

Outputs: the metrics of :mod:`huskyloc.metrics` as JSON (``position_m`` and
``orientation_deg`` objects with mean, std, median, max, rmse, p95; ``within_m`` shares), a
predictions CSV (``index,x_true,y_true,yaw_true,x_pred,y_pred,yaw_pred``, metres and radians)
(``yaw_pred`` rounded to the 6 decimals written, then wrapped into [−π, π) by
:func:`huskyloc.localiser.round_wrap_yaw`, so every written value is a valid yaw) and a figure:
truth and predictions on the map joined by error lines (the paper's Figures 5
and 6) beside the cumulative distributions of both errors. matplotlib is imported only to plot.

Beside the model's figures come those of the *mean-pose predictor* (``mean_pose_predictor``):
a "model" that answers every image with the test set's mean position and circular-mean yaw.
It knows the test set, so it is a generous baseline; a model that does not beat it clearly has
learned nothing from the images. The JSON and the table also name the model's output head.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog

from huskyloc.dataset import Dataset, read_dataset
from huskyloc.errors import InputError
from huskyloc.metrics import PoseErrors, pose_errors
from huskyloc.model_map import check_model_map
from huskyloc.model_meta import ModelMetadata, PoseBounds
from huskyloc.preprocess import preprocess_batch

__all__ = ["PREDICTION_COLUMNS", "PREDICTION_DECIMALS", "Evaluation", "check_model_on_dataset", "evaluate_model",
           "find_map", "mean_pose", "plot_evaluation", "write_json", "write_predictions"]

log = structlog.get_logger(__name__)

PREDICTION_COLUMNS = ("index", "x_true", "y_true", "yaw_true", "x_pred", "y_pred", "yaw_pred")
#: digits after the point of every value in the predictions CSV (1 µm, 1 µrad)
PREDICTION_DECIMALS = 6


@dataclass(frozen=True)
class Evaluation:
    model: Path
    dataset: Dataset
    metadata: ModelMetadata
    indices: npt.NDArray[np.int64]
    truth: npt.NDArray[np.float64]
    predicted: npt.NDArray[np.float64]
    errors: PoseErrors
    inference_s: float
    #: why the model may not belong to the dataset's map (:func:`huskyloc.model_map.check_model_map`)
    map_problems: tuple[str, ...] = ()
    #: evaluated samples whose true position lies outside the model's bounds (it cannot predict them)
    poses_outside_bounds: int = 0

    @property
    def mean_pose(self) -> npt.NDArray[np.float64]:
        """The constant answer of the mean-pose predictor: (x_m, y_m, yaw_rad)."""
        return mean_pose(self.truth)

    @property
    def mean_pose_errors(self) -> PoseErrors:
        """The errors of the mean-pose predictor on the same samples."""
        return pose_errors(self.truth, np.tile(self.mean_pose, (len(self.truth), 1)))

    def to_dict(self) -> dict[str, Any]:
        meta = self.metadata
        x_m, y_m, yaw_rad = (float(v) for v in self.mean_pose)
        baseline = {"pose": {"x_m": x_m, "y_m": y_m, "yaw_rad": yaw_rad}, **self.mean_pose_errors.to_dict()}
        return {"model": str(self.model), "dataset": str(self.dataset.root), "dataset_name": self.dataset.name,
                "architecture": meta.architecture, "input_size": meta.input_size, "precision": meta.precision,
                "head": meta.head, "samples": self.errors.count, **self.errors.to_dict(),
                "mean_pose_predictor": baseline,
                "model_map_problems": list(self.map_problems), "poses_outside_model_bounds": self.poses_outside_bounds,
                "inference_images_per_s": (self.errors.count / self.inference_s) if self.inference_s > 0 else None}


def mean_pose(truth: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Mean x, y and circular-mean yaw of (N, 3) poses (yaw 0 when the headings cancel out)."""
    t = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    yaw = float(np.arctan2(np.sin(t[:, 2]).mean(), np.cos(t[:, 2]).mean())) if len(t) else 0.0
    return np.array([t[:, 0].mean(), t[:, 1].mean(), yaw], dtype=np.float64)


def evaluate_model(model_path: str | Path, dataset_path: str | Path, *, batch_size: int = 32, threads: int = 0,
                   limit: int = 0) -> Evaluation:
    """Run ``model_path`` over every sample of ``dataset_path`` (the first ``limit`` if > 0)."""
    from huskyloc.localiser import Localiser

    dataset = read_dataset(dataset_path)
    rows = dataset.rows[:limit] if limit > 0 else dataset.rows
    if not rows:
        raise InputError(f"{dataset.root}: dataset has no samples")
    localiser = Localiser(model_path, threads=threads, warmup_runs=1)
    meta = localiser.metadata
    map_problems, outside = check_model_on_dataset(Path(model_path), meta, dataset, rows)
    predictions: list[npt.NDArray[np.float64]] = []
    inference_s = 0.0
    for start in range(0, len(rows), batch_size):
        chunk = rows[start:start + batch_size]
        batch = preprocess_batch([dataset.load_image(r) for r in chunk], meta.preprocessing)
        t0 = time.perf_counter()
        predictions.append(localiser.infer(batch))
        inference_s += time.perf_counter() - t0
    truth = np.array([[r.x_m, r.y_m, r.yaw_rad] for r in rows], dtype=np.float64)
    predicted = np.concatenate(predictions)
    errors = pose_errors(truth, predicted)
    log.info("evaluate.done", model=str(model_path), dataset=str(dataset.root), samples=len(rows), head=meta.head,
             position_mean_m=round(errors.position_stats().mean, 4),
             orientation_mean_deg=round(errors.orientation_stats().mean, 3))
    return Evaluation(model=Path(model_path), dataset=dataset, metadata=meta,
                      indices=np.array([r.index for r in rows], dtype=np.int64), truth=truth, predicted=predicted,
                      errors=errors, inference_s=inference_s, map_problems=map_problems,
                      poses_outside_bounds=outside)


def check_model_on_dataset(model_path: Path, meta: ModelMetadata, dataset: Dataset,
                           rows: Sequence[Any]) -> tuple[tuple[str, ...], int]:
    """Warn (not refuse: evaluating a model elsewhere is a legitimate experiment) when the
    model does not belong to the dataset's map, and count the test poses outside its bounds.
    Returns (problems, poses outside the bounds)."""
    inside = meta.bounds.contains([r.x_m for r in rows], [r.y_m for r in rows])
    outside = int(np.count_nonzero(~inside))
    if outside:
        log.warning("evaluate.poses_outside_model_bounds", model=str(model_path), dataset=str(dataset.root),
                    outside=outside, samples=len(rows), bounds=meta.bounds.describe(),
                    detail=f"{outside} of {len(rows)} test poses lie outside the model's bounds")
    map_yaml = find_map(dataset)
    if map_yaml is None:
        log.info("evaluate.map_unchecked", model=str(model_path), dataset=str(dataset.root),
                    note="dataset.yaml names no map: the model's map was not compared")
        return (), outside
    from huskyloc.occupancy import OccupancyMap

    check = check_model_map(meta, OccupancyMap.load(map_yaml))
    for note in check.notes:
        log.warning("evaluate.model_map_unchecked", model=str(model_path), map=str(map_yaml), note=note)
    if not check.ok:
        log.warning("evaluate.foreign_model", model=str(model_path), model_dataset=meta.dataset_name,
                    dataset=str(dataset.root), map=str(map_yaml), problems=list(check.problems),
                    outside=outside, samples=len(rows))
    return check.problems, outside


def write_json(evaluation: Evaluation, path: str | Path) -> None:
    Path(path).write_text(json.dumps(evaluation.to_dict(), indent=2, allow_nan=False) + "\n", encoding="utf-8")


def write_predictions(evaluation: Evaluation, path: str | Path) -> None:
    from huskyloc.localiser import round_wrap_yaw

    digits = PREDICTION_DECIMALS
    yaw_pred = round_wrap_yaw(evaluation.predicted[:, 2], digits)
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(PREDICTION_COLUMNS)
        for index, t, p, yaw in zip(evaluation.indices, evaluation.truth, evaluation.predicted, yaw_pred,
                                    strict=True):
            writer.writerow([int(index), *(f"{v:.{digits}f}" for v in t), *(f"{v:.{digits}f}" for v in p[:2]),
                             f"{yaw:.{digits}f}"])


def _map_background(ax: Any, map_yaml: Path | None, bounds: PoseBounds) -> None:
    """The occupancy map (free white, occupied dark, unknown grey), else the model's bounds."""
    if map_yaml is None:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((bounds.x_min, bounds.y_min), bounds.x_max - bounds.x_min,
                               bounds.y_max - bounds.y_min, fill=False, edgecolor="black", linewidth=1.0))
        return
    from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap

    grid_map = OccupancyMap.load(map_yaml)
    x0, y0, x1, y1 = grid_map.bounds()
    shade = np.full(grid_map.grid.shape, 0.75)
    shade[grid_map.grid == FREE] = 1.0
    shade[grid_map.grid == OCCUPIED] = 0.2
    ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, extent=(x0, x1, y0, y1), origin="upper",
              interpolation="nearest")


def find_map(dataset: Dataset) -> Path | None:
    """The occupancy map YAML a dataset's manifest names (``map: path`` or ``map: {yaml: ...}``;
    one rule with ``dataset info`` and the exporter's map fingerprint), if the file exists."""
    from huskyloc.dataset.info import manifest_map_path

    path = manifest_map_path(dataset.root, dataset.manifest)
    return path if path is not None and path.is_file() else None


def _cdf(ax: Any, errors: npt.NDArray[np.float64], label: str, marks: Sequence[float] = ()) -> None:
    ordered = np.sort(errors)
    ax.plot(ordered, np.arange(1, ordered.size + 1) / ordered.size)
    for mark in marks:
        ax.axvline(mark, color="grey", linestyle=":", linewidth=0.8)
    if ordered.size:
        # a few gross outliers would squash the curve: show up to 1.5 x the 99th percentile
        right = min(max([1.5 * float(np.percentile(ordered, 99.0)), *marks]), 1.02 * float(ordered[-1]))
        ax.set_xlim(0.0, right if right > 0 else 1.0)
    ax.set_xlabel(label)
    ax.set_ylabel("share of samples")
    ax.set_ylim(0.0, 1.0)
    ax.grid(True, alpha=0.3)


def plot_evaluation(evaluation: Evaluation, path: str | Path, map_yaml: str | Path | None = None) -> None:
    """Truth vs prediction on the map (error lines) and the CDFs of both errors, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    b = evaluation.metadata.bounds
    map_ratio = float(np.clip(1.2 * (b.x_max - b.x_min) / (b.y_max - b.y_min), 0.6, 2.0))  # follow the map's shape
    fig, axes = plt.subplots(1, 3, figsize=(5.5 * (map_ratio + 2), 5.5),
                             gridspec_kw={"width_ratios": [map_ratio, 1, 1]})
    ax = axes[0]
    _map_background(ax, Path(map_yaml) if map_yaml else find_map(evaluation.dataset), evaluation.metadata.bounds)
    t, p = evaluation.truth, evaluation.predicted
    ax.add_collection(LineCollection(list(np.stack([t[:, :2], p[:, :2]], axis=1)), colors="red", linewidths=0.6,
                                     alpha=0.6))
    ax.scatter(t[:, 0], t[:, 1], s=5, c="tab:blue", label="ground truth")
    ax.scatter(p[:, 0], p[:, 1], s=5, c="tab:orange", label="prediction")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    pos = evaluation.errors.position_stats()
    ori = evaluation.errors.orientation_stats()
    fig.suptitle(f"{evaluation.dataset.name}: {evaluation.metadata.architecture} @{evaluation.metadata.input_size} "
                 f"{evaluation.metadata.precision} {evaluation.metadata.head}, n={evaluation.errors.count}: "
                 f"position mean {pos.mean:.3f} m, "
                 f"median {pos.median:.3f} m; orientation mean {ori.mean:.1f}°, median {ori.median:.1f}°")
    ax.legend(loc="upper right", fontsize=8)
    _cdf(axes[1], evaluation.errors.position_m, "position error (m)", evaluation.errors.thresholds_m)
    _cdf(axes[2], evaluation.errors.orientation_deg, "orientation error (deg)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
