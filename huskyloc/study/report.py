"""The paper's tables from whatever cells of a study have finished.

* Table II (architectures), III (input sizes), IV (training samples): one row per world ×
  architecture × input size × samples, averaged over the seeds that finished; columns μ, σ,
  max and RMSE of the position (m) and orientation (°) errors on the world's held-out renders,
  as the paper's; the paper's own mean beside it where it has one for that world and
  architecture (:mod:`huskyloc.study.paper`).
* Table VI: model size and frames per second of each architecture × input size on this
  machine's CPU (ONNX Runtime, batch 1, the exported model), the paper's i5 figure beside.
* ``cost.png``: mean position error against training minutes, one point per cell.

Written as ``report.md`` (with the budget and the CPU kind under each table), ``report.csv``
(Tables II–IV, one row each) and ``table_vi.csv``.
"""

from __future__ import annotations

import csv
import io
import math
import statistics
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from huskyloc.fileio import atomic_write_text
from huskyloc.study.paper import paper_accuracy, paper_fps
from huskyloc.study.run import finished_cells

__all__ = ["ReportRow", "aggregate", "measure_fps", "write_report"]

log = structlog.get_logger(__name__)

_STATS = ("mean", "std", "max", "rmse")
_KEY = ("world", "arch", "input_size", "samples")


@dataclass(frozen=True)
class ReportRow:
    world: str
    arch: str
    input_size: int
    samples: int
    seeds: int
    position_m: dict[str, float]
    orientation_deg: dict[str, float]
    iterations: float
    train_minutes: float
    model_bytes: int

    def key(self) -> tuple[Any, ...]:
        return (self.world, self.arch, self.input_size, self.samples)


def _mean(values: Sequence[float | None]) -> float:
    present = [v for v in values if v is not None]
    return statistics.fmean(present) if present else math.nan


def aggregate(records: Sequence[dict[str, Any]]) -> list[ReportRow]:
    """One row per world × arch × input size × samples, each figure averaged over seeds."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        groups[tuple(record["cell"][k] for k in _KEY)].append(record)
    rows = []
    for key, group in sorted(groups.items()):
        evaluations = [r["evaluation"] for r in group]
        rows.append(ReportRow(
            world=key[0], arch=key[1], input_size=key[2], samples=key[3], seeds=len(group),
            position_m={s: _mean([e["position_m"][s] for e in evaluations]) for s in _STATS},
            orientation_deg={s: _mean([e["orientation_deg"][s] for e in evaluations]) for s in _STATS},
            iterations=_mean([r["iterations"] for r in group]),
            train_minutes=_mean([r["train_minutes"] for r in group]),
            model_bytes=int(group[0]["model_bytes"])))
    return rows


def _fmt(value: float, digits: int) -> str:
    return "—" if math.isnan(value) else f"{value:.{digits}f}"


def _accuracy_table(rows: Sequence[ReportRow], order: str) -> str:
    header = ("| world | architecture | input | samples | seeds | pos μ (m) | pos σ | pos max | pos RMSE "
              "| ori μ (°) | ori σ | ori max | ori RMSE | iterations | minutes | paper pos μ / ori μ |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    sort_keys = {"arch": lambda r: (r.world, r.arch, r.input_size, r.samples),
                 "input_size": lambda r: (r.world, r.input_size, r.arch, r.samples),
                 "samples": lambda r: (r.world, r.samples, r.arch, r.input_size)}
    for row in sorted(rows, key=sort_keys[order]):
        paper = paper_accuracy(row.world, row.arch)
        paper_text = "—" if paper is None else (
            f"{paper.position_mean_m:.3f} m / "
            + ("—" if paper.orientation_mean_deg is None else f"{paper.orientation_mean_deg:.2f}°") + " ¹")
        cells = [row.world, row.arch, str(row.input_size), str(row.samples), str(row.seeds),
                 *(_fmt(row.position_m[s], 3) for s in _STATS), *(_fmt(row.orientation_deg[s], 1) for s in _STATS),
                 _fmt(row.iterations, 0), _fmt(row.train_minutes, 1), paper_text]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def measure_fps(model_path: Path, frames: int, threads: int = 0) -> float:
    """Frames per second of ``model_path`` in ONNX Runtime, batch 1, best of three rounds."""
    import numpy as np
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(str(model_path), options, providers=["CPUExecutionProvider"])
    spec = session.get_inputs()[0]
    shape = [1 if not isinstance(d, int) else d for d in spec.shape]
    shape[0] = 1
    image = np.random.default_rng(0).random(shape, dtype=np.float32)
    for _ in range(3):
        session.run(None, {spec.name: image})
    best_s = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(frames):
            session.run(None, {spec.name: image})
        best_s = min(best_s, (time.perf_counter() - t0) / frames)
    return 1.0 / best_s


def _speed_table(out_dir: Path, records: Sequence[dict[str, Any]], fps_frames: int) -> tuple[str, list[list[str]]]:
    seen: dict[tuple[str, int], dict[str, Any]] = {}
    for record in records:
        seen.setdefault((record["cell"]["arch"], record["cell"]["input_size"]), record)
    lines = ["| architecture | input | model (MB) | fps, this CPU | paper fps (i5) |", "|---|---|---|---|---|"]
    csv_rows = []
    for (arch, size), record in sorted(seen.items()):
        model = out_dir / "cells" / record["cell_id"] / "run" / "model.onnx"
        fps = measure_fps(model, fps_frames) if fps_frames and model.exists() else math.nan
        paper = paper_fps(arch, size)
        mb = record["model_bytes"] / 1e6
        lines.append(f"| {arch} | {size} | {mb:.1f} | {_fmt(fps, 1)} | {'—' if paper is None else f'{paper:g}'} |")
        csv_rows.append([arch, str(size), f"{mb:.3f}", _fmt(fps, 2), "" if paper is None else f"{paper:g}"])
    return "\n".join(lines), csv_rows


def _budget_line(records: Sequence[dict[str, Any]]) -> str:
    budgets = sorted({(r["budget"]["max_iterations"], r["budget"]["max_minutes"]) for r in records},
                     key=str)
    cpus = sorted({r["cpu"] for r in records})
    parts = []
    for iterations, minutes in budgets:
        bounds = ([f"≤ {iterations} iterations"] if iterations is not None else []) + (
            [f"≤ {minutes:g} min"] if minutes is not None else [])
        parts.append(", ".join(bounds))
    text = "; ".join(parts)
    return f"Budget per cell: {text}. CPU: {', '.join(cpus)}."


def _plot(rows_records: Sequence[dict[str, Any]], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("study.report_no_plot", reason="matplotlib missing (install the [plot] extra)")
        return False
    figure, axes = plt.subplots(figsize=(6.4, 4.2))
    for record in rows_records:
        cell = record["cell"]
        axes.scatter(record["train_minutes"], record["evaluation"]["position_m"]["mean"], s=24)
        axes.annotate(f"{cell['arch']}@{cell['input_size']} n{cell['samples']}",
                      (record["train_minutes"], record["evaluation"]["position_m"]["mean"]),
                      fontsize=7, xytext=(3, 3), textcoords="offset points")
    axes.set_xlabel("training minutes per cell")
    axes.set_ylabel("mean position error (m), held-out renders")
    axes.set_title("accuracy against cost")
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return True


def write_report(out_dir: Path, *, fps_frames: int = 50) -> dict[str, Any]:
    """Write ``report.md``, ``report.csv`` and ``cost.png`` for the finished cells of
    ``out_dir``; returns what was written."""
    records = finished_cells(out_dir)
    rows = aggregate(records)
    sections = [f"# Study report: {out_dir}", "",
                f"{len(records)} finished cells." + (" No cell has finished yet." if not records else "")]
    if records:
        budget = _budget_line(records)
        varying = [axis for axis, values in (("arch", {r.arch for r in rows}),
                                             ("input_size", {r.input_size for r in rows}),
                                             ("samples", {r.samples for r in rows})) if len(values) > 1]
        titles = {"arch": "Table II: architectures", "input_size": "Table III: input size",
                  "samples": "Table IV: training samples"}
        for axis in varying or ["arch"]:
            sections += ["", f"## {titles[axis]}", "", _accuracy_table(rows, axis), "", budget]
        sections += ["", "¹ the paper's figure for that world and architecture, trained differently: "
                     "compare the trend, not the absolute."]
        speed_md, speed_rows = _speed_table(out_dir, records, fps_frames)
        sections += ["", "## Table VI: model size and speed", "", speed_md, "",
                     "ONNX Runtime fp32, batch 1, all cores; " + budget.split(". ", 1)[1]]
        speed_csv = io.StringIO()
        csv.writer(speed_csv).writerows([["arch", "input_size", "model_mb", "fps_this_cpu", "paper_fps_i5"],
                                         *speed_rows])
        atomic_write_text(out_dir / "table_vi.csv", speed_csv.getvalue())
        if _plot(records, out_dir / "cost.png"):
            sections += ["", "![accuracy against cost](cost.png)"]
    atomic_write_text(out_dir / "report.md", "\n".join(sections) + "\n")
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["world", "arch", "input_size", "samples", "seeds",
                     *(f"position_{s}_m" for s in _STATS), *(f"orientation_{s}_deg" for s in _STATS),
                     "iterations", "train_minutes", "model_bytes"])
    for row in rows:
        writer.writerow([row.world, row.arch, row.input_size, row.samples, row.seeds,
                         *(f"{row.position_m[s]:.6g}" for s in _STATS),
                         *(f"{row.orientation_deg[s]:.6g}" for s in _STATS),
                         f"{row.iterations:.6g}", f"{row.train_minutes:.6g}", row.model_bytes])
    atomic_write_text(out_dir / "report.csv", buffer.getvalue())
    log.info("study.report", out=str(out_dir), cells=len(records), rows=len(rows))
    return {"cells": len(records), "rows": len(rows), "markdown": str(out_dir / "report.md"),
            "csv": str(out_dir / "report.csv")}
