"""Running a study: each cell renders what is missing, trains, evaluates, and records itself.

Layout of ``OUT``::

    study.yaml                  the study file as first run (a later run must match its grid)
    data/NAME/                  rendered datasets, shared by cells (made under data/NAME.lock)
    cells/ID/run/               the cell's training run (``huskyloc train --out``)
    cells/ID/evaluation.json    ``huskyloc evaluate --json`` on the world's test set
    cells/ID/cell.json          written last, atomically: the cell is finished when it exists

Every step is the public CLI in a child process (``python -m huskyloc ...``), so a cell is the
same work whether ``study run`` starts it or a cluster scheduler runs the line ``study plan``
printed. Resuming is per step: a finished cell is never redone, a dataset is never re-rendered
(renders go to ``data/.partial/NAME`` and move to ``data/NAME`` when complete), and a training run that saved a
checkpoint continues with ``train --resume``. Children get SIGTERM when their parent dies
(``PR_SET_PDEATHSIG``), and a cell's lock (``cells/ID/.lock``) keeps two runners off one cell.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from huskyloc.errors import HuskylocError, InputError
from huskyloc.fileio import atomic_write_text
from huskyloc.study.spec import Cell, StudySpec

__all__ = ["CELL_FILE", "CellBusyError", "CellFailedError", "StudyRunner", "cell_command", "finished_cells"]

log = structlog.get_logger(__name__)

CELL_FILE = "cell.json"
STUDY_COPY = "study.yaml"
_PR_SET_PDEATHSIG = 1


class CellFailedError(HuskylocError):
    """A step of a cell (render, train, evaluate) exited non-zero."""


class CellBusyError(HuskylocError):
    """Another runner holds the cell's lock."""


def _die_with_parent() -> None:
    # runs in the child between fork and exec: a runner killed with SIGKILL takes its cells
    # (and their train/render children) with it instead of leaving them to race a resumed run
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _huskyloc(*args: str, config: str | None) -> list[str]:
    command = [sys.executable, "-m", "huskyloc", *args]
    return [*command, "--config", config] if config else command


def cell_command(study_path: str, out_dir: str, cell: Cell, *, config: str | None = None,
                 threads: int | None = None) -> list[str]:
    """The self-contained command that runs one cell (what ``study plan`` prints)."""
    command = ["huskyloc", "study", "run", study_path, "--out", out_dir, "--cell", cell.cell_id]
    if threads:
        command += ["--threads", str(threads)]
    return [*command, "--config", config] if config else command


def finished_cells(out_dir: Path) -> list[dict[str, Any]]:
    """The records of every finished cell under ``out_dir/cells``, sorted by cell id."""
    records = []
    for path in sorted((out_dir / "cells").glob(f"*/{CELL_FILE}")):
        try:
            records.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: unreadable cell record: {exc}") from exc
    return records


@contextmanager
def _flock(path: Path, *, wait: bool) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise CellBusyError(f"{path.parent}: another runner is working on it") from None
        yield  # closing the file drops the lock (the kernel drops it if the process dies)


@dataclass
class StudyRunner:
    """Runs the cells of ``spec`` under ``out_dir``; ``config`` is passed on to every child."""

    spec: StudySpec
    study_path: str
    out_dir: Path
    config: str | None = None
    threads: int | None = None

    def prepare(self) -> None:
        """Make ``out_dir`` and keep the study file in it; refuse a different grid in an
        existing one (its finished cells would be mixed with another study's)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        copy = self.out_dir / STUDY_COPY
        text = Path(self.study_path).read_text(encoding="utf-8")
        if not copy.exists():
            atomic_write_text(copy, text)
            return
        from huskyloc.study.spec import load_study

        previous = load_study(copy)
        if previous.cells() != self.spec.cells() or _budget(previous) != _budget(self.spec):
            raise InputError(f"{self.out_dir}: holds study {previous.name!r} with another grid or budget "
                             f"({copy}); choose another --out")

    def pending(self) -> list[Cell]:
        return [c for c in self.spec.cells() if not (self.cell_dir(c) / CELL_FILE).exists()]

    def cell_dir(self, cell: Cell) -> Path:
        return self.out_dir / "cells" / cell.cell_id

    def find(self, cell_id: str) -> Cell:
        for cell in self.spec.cells():
            if cell.cell_id == cell_id:
                return cell
        raise InputError(f"{self.study_path}: no cell {cell_id!r} (run `huskyloc study plan` for the list)")

    # --- many cells ---------------------------------------------------------------------------

    def run_all(self, jobs: int) -> list[str]:
        """Run every pending cell, ``jobs`` at a time, each in its own process; returns the ids
        of cells that failed (the others are finished)."""
        pending = self.pending()
        total = len(self.spec.cells())
        log.info("study.start", study=self.spec.name, cells=total, pending=len(pending), jobs=jobs)
        threads = self.threads or max(1, (os.cpu_count() or 1) // jobs)
        running: dict[subprocess.Popen[bytes], Cell] = {}
        failed: list[str] = []
        queue = list(pending)
        done = total - len(pending)
        try:
            while queue or running:
                while queue and len(running) < jobs:
                    cell = queue.pop(0)
                    command = _huskyloc("study", "run", self.study_path, "--out", str(self.out_dir),
                                        "--cell", cell.cell_id, "--threads", str(threads), config=self.config)
                    log.info("study.cell_start", cell=cell.cell_id)
                    running[subprocess.Popen(command, preexec_fn=_die_with_parent)] = cell
                finished = [p for p in running if p.poll() is not None]
                if not finished:
                    time.sleep(0.2)
                for proc in finished:
                    cell = running.pop(proc)
                    if proc.returncode == 0:
                        done += 1
                        log.info("study.cell_done", cell=cell.cell_id, finished=done, cells=total)
                    else:
                        failed.append(cell.cell_id)
                        log.error("study.cell_failed", cell=cell.cell_id, exit_status=proc.returncode)
        finally:
            for proc in running:
                proc.terminate()
            for proc in running:
                proc.wait()
        log.info("study.end", study=self.spec.name, finished=done, failed=len(failed), cells=total)
        return failed

    # --- one cell -----------------------------------------------------------------------------

    def run_cell(self, cell: Cell) -> dict[str, Any]:
        """Render, train, evaluate and record one cell (or return its record if finished)."""
        cell_dir = self.cell_dir(cell)
        record_path = cell_dir / CELL_FILE
        with _flock(cell_dir / ".lock", wait=False):
            if record_path.exists():
                log.info("study.cell_finished_before", cell=cell.cell_id)
                return dict(json.loads(record_path.read_text(encoding="utf-8")))
            train_data = self._dataset(cell.world, self.spec.train_dataset_name(cell.world, cell.samples),
                                       cell.samples, self.spec.render_seed)
            test_data = self._dataset(cell.world, self.spec.test_dataset_name(cell.world),
                                      self.spec.test_samples, self.spec.test_seed)
            train_s = self._train(cell, cell_dir / "run", train_data)
            evaluation_path = cell_dir / "evaluation.json"
            self._step("evaluate", _huskyloc("evaluate", str(cell_dir / "run" / "model.onnx"), str(test_data),
                                             "--json", str(evaluation_path), "--log-level", "warning",
                                             *self._threads_args(), config=self.config),
                       cell_dir / "evaluate.log")
            record = self._record(cell, cell_dir, train_s, evaluation_path)
            atomic_write_text(record_path, json.dumps(record, indent=2, allow_nan=False) + "\n")
            log.info("study.cell_recorded", cell=cell.cell_id,
                     position_mean_m=record["evaluation"]["position_m"]["mean"])
            return record

    def _threads_args(self) -> list[str]:
        return ["--threads", str(self.threads)] if self.threads else []

    def _dataset(self, world: str, name: str, samples: int, seed: int) -> Path:
        """``data/NAME``, rendered if missing; one renderer at a time per dataset (others wait)."""
        data_dir = self.out_dir / "data"
        final = data_dir / name
        with _flock(data_dir / f"{name}.lock", wait=True):
            if final.exists():
                return final
            # rendered under .partial/ with its final folder name (the dataset is named after it)
            partial = data_dir / ".partial" / name
            if partial.exists():  # a render killed part-way: its samples are not worth sorting out
                shutil.rmtree(partial)
            partial.parent.mkdir(parents=True, exist_ok=True)
            args = ["sim", "sample", "--world", world, "--samples", str(samples), "--out", str(partial),
                    "--seed", str(seed), "--log-level", "warning"]
            if self.spec.render_size:
                args += ["--size", self.spec.render_size]
            self._step("render", _huskyloc(*args, config=self.config), data_dir / f"{name}.log")
            partial.rename(final)
        return final

    def _train(self, cell: Cell, run_dir: Path, train_data: Path) -> float:
        """Train (or resume) the cell's run; returns this cell's training seconds so far."""
        seconds_path = run_dir.parent / "train_seconds.json"
        spent_s = float(json.loads(seconds_path.read_text())["seconds"]) if seconds_path.exists() else 0.0
        if (run_dir / "summary.json").exists() and (run_dir / "model.onnx").exists():
            return spent_s
        budget = []
        if self.spec.max_iterations is not None:
            budget += ["--max-iterations", str(self.spec.max_iterations)]
        if self.spec.max_minutes is not None:
            budget += ["--max-minutes", f"{self.spec.max_minutes:g}"]
        if (run_dir / "last.pt").exists():
            args = ["train", "--resume", str(run_dir), *budget]
        else:
            if run_dir.exists():  # a run that stopped before its first checkpoint is not a run
                shutil.rmtree(run_dir)
            args = ["train", str(train_data), "--out", str(run_dir), "--arch", cell.arch,
                    "--input-size", str(cell.input_size), "--seed", str(cell.seed), *budget,
                    *_train_options(self.spec.train_options)]
        args += ["--progress", "log", "--log-level", "warning", *self._threads_args()]
        t0_s = time.monotonic()
        try:
            self._step("train", _huskyloc(*args, config=self.config), run_dir.parent / "train.log")
        finally:
            spent_s += time.monotonic() - t0_s
            atomic_write_text(seconds_path, json.dumps({"seconds": round(spent_s, 3)}) + "\n")
        return spent_s

    def _step(self, what: str, command: Sequence[str], output: Path) -> None:
        """Run one step; its stdout (the verb's report) goes to ``output``, appended, and its
        stderr (log events, errors) passes through."""
        log.info("study.step", step=what, command=" ".join(command[2:]), output=str(output))
        output.parent.mkdir(parents=True, exist_ok=True)
        with open(output, "ab") as stdout:
            result = subprocess.run(command, stdout=stdout, preexec_fn=_die_with_parent, check=False)
        if result.returncode != 0:
            raise CellFailedError(f"{what} failed with exit status {result.returncode} (output: {output}): "
                                  f"{' '.join(command)}")

    def _record(self, cell: Cell, cell_dir: Path, train_s: float, evaluation_path: Path) -> dict[str, Any]:
        run_dir = cell_dir / "run"
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
        evaluation = json.loads(evaluation_path.read_text(encoding="utf-8"))
        return {"study": self.spec.name, "cell_id": cell.cell_id, "cell": cell.to_dict(),
                "budget": {"max_iterations": self.spec.max_iterations, "max_minutes": self.spec.max_minutes},
                "train_options": dict(self.spec.train_options), "iterations": summary["iterations"],
                "train_minutes": round(train_s / 60.0, 3), "model_bytes": (run_dir / "model.onnx").stat().st_size,
                "evaluation": {k: evaluation[k] for k in ("samples", "position_m", "orientation_deg", "within_m")},
                "cpu": _cpu_model(), "finished_unix_s": round(time.time(), 3)}


def _budget(spec: StudySpec) -> tuple[Any, ...]:
    return (spec.max_iterations, spec.max_minutes, sorted(spec.train_options.items()), spec.render_size,
            spec.render_seed, spec.test_samples, spec.test_seed)


def _train_options(options: dict[str, Any] | Any) -> list[str]:
    args: list[str] = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            args.append(flag)
        elif value is not False and value is not None:
            args += [flag, str(value)]
    return args


def _cpu_model() -> str:
    from huskyloc.train.hardware import cpu_description  # torch-free module

    return cpu_description()
