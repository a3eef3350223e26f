"""A study file (YAML): the worlds, the grid of cells, the per-cell budget and the test set.

Every error names the file and the key path (``STUDY.yaml: grid.arch[1]: ...``), before anything
renders or trains. Example (``config/studies/demo.yaml``)::

    name: demo
    worlds: [cabin]                   # names in config/worlds/ or paths
    grid:                             # every combination is one cell
      arch: [resnet18]
      input_size: [64]
      samples: [500, 1000]            # training renders per cell
      seed: [0]                       # training seed (split, order, initialisation)
    budget: {max_iterations: 300, max_minutes: 3}
    train: {lr: 1.0e-3}               # further ``huskyloc train`` options, flag names without --
    render: {size: 96x72, seed: 1}    # training renders: image size, sampler seed
    test: {samples: 200, seed: 2}     # held-out renders per world
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from huskyloc.errors import ConfigError
from huskyloc.fileio import read_yaml_mapping
from huskyloc.model_meta import ARCHITECTURES  # what ``huskyloc train --arch`` offers; re-exported

__all__ = ["ARCHITECTURES", "CONTROLLED_TRAIN_KEYS", "Cell", "StudySpec", "load_study", "parse_study"]

#: ``train`` options the study sets itself (from the grid and budget); ``train:`` may not name them
CONTROLLED_TRAIN_KEYS = frozenset({"arch", "input_size", "seed", "max_iterations", "max_minutes", "out",
                                   "resume", "no_export", "val", "threads"})
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_SIZE = re.compile(r"^([1-9][0-9]*)x([1-9][0-9]*)$")
T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Cell:
    """One trained and evaluated model: a point of the grid."""

    world: str
    arch: str
    input_size: int
    samples: int
    seed: int

    @property
    def cell_id(self) -> str:
        """Folder name under ``OUT/cells/``; stable, so a resumed study finds its cells."""
        return f"{self.world}-{self.arch}-{self.input_size}px-n{self.samples}-s{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return {"world": self.world, "arch": self.arch, "input_size": self.input_size,
                "samples": self.samples, "seed": self.seed}


@dataclass(frozen=True)
class StudySpec:
    name: str
    source: str
    worlds: tuple[str, ...]
    archs: tuple[str, ...]
    input_sizes: tuple[int, ...]
    samples: tuple[int, ...]
    seeds: tuple[int, ...]
    max_iterations: int | None
    max_minutes: float | None
    train_options: Mapping[str, Any]
    render_size: str | None
    render_seed: int
    test_samples: int
    test_seed: int
    description: str = ""

    def cells(self) -> list[Cell]:
        """Every cell, in a stable order (world, arch, input size, samples, seed)."""
        return [Cell(w, a, i, n, s) for w, a, i, n, s in
                itertools.product(self.worlds, self.archs, self.input_sizes, self.samples, self.seeds)]

    def world_label(self, world: str) -> str:
        """A world's folder-safe label: its name, or a path's file stem."""
        return Path(world).stem if world.endswith((".yaml", ".yml")) else world

    def train_dataset_name(self, world: str, samples: int) -> str:
        size = f"-{self.render_size}" if self.render_size else ""
        return f"{self.world_label(world)}-train-n{samples}-r{self.render_seed}{size}"

    def test_dataset_name(self, world: str) -> str:
        size = f"-{self.render_size}" if self.render_size else ""
        return f"{self.world_label(world)}-test-n{self.test_samples}-r{self.test_seed}{size}"


class _Keys:
    """Reads one mapping of the file, remembering the path for errors and refusing unknown keys."""

    def __init__(self, data: Mapping[str, Any], source: str, path: str):
        self.data, self.source, self.path = data, source, path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, message: str) -> ConfigError:
        return ConfigError(self.source, self.key(name), message)

    def get(self, name: str, default: T, convert: Callable[[Any, str], T]) -> T:
        self.used.add(name)
        return convert(self.data[name], self.key(name)) if name in self.data else default

    def child(self, name: str) -> _Keys:
        self.used.add(name)
        value = self.data.get(name, {})
        if not isinstance(value, Mapping):
            raise self.error(name, f"expected a mapping, got {type(value).__name__}")
        return _Keys(value, self.source, self.key(name))

    def finish(self) -> None:
        unknown = sorted(str(k) for k in self.data if k not in self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown key (known: {', '.join(sorted(self.used))})")


def parse_study(data: Mapping[str, Any], source: str) -> StudySpec:
    """Validate a parsed study file; ConfigError names ``source`` and the key path."""

    def fail(key: str, message: str) -> ConfigError:
        return ConfigError(source, key, message)

    def integer(minimum: int) -> Callable[[Any, str], int]:
        def convert(value: Any, key: str) -> int:
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise fail(key, f"expected an integer >= {minimum}, got {value!r}")
            return value
        return convert

    def positive_number(value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < float("inf"):
            raise fail(key, f"expected a positive number, got {value!r}")
        return float(value)

    def name(value: Any, key: str) -> str:
        if not isinstance(value, str) or not _NAME.match(value):
            raise fail(key, f"expected a name of letters, digits, '_', '.', '-', got {value!r}")
        return value

    def world(value: Any, key: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise fail(key, f"expected a world name or a path to a world file, got {value!r}")
        return value

    def arch(value: Any, key: str) -> str:
        if value not in ARCHITECTURES:
            raise fail(key, f"unknown architecture {value!r} (one of {', '.join(ARCHITECTURES)})")
        return str(value)

    def input_size(value: Any, key: str) -> int:
        side = integer(32)(value, key)
        if side % 32:
            raise fail(key, f"expected a multiple of 32, got {side}")
        return side

    def size(value: Any, key: str) -> str:
        if not isinstance(value, str) or not _SIZE.match(value):
            raise fail(key, f"expected WIDTHxHEIGHT (e.g. 96x72), got {value!r}")
        return value

    def text(value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise fail(key, f"expected text, got {value!r}")
        return value

    def axis(reader: _Keys, key: str, convert: Callable[[Any, str], T]) -> tuple[T, ...]:
        reader.used.add(key)
        if key not in reader.data:
            raise reader.error(key, "missing (a list of one or more values)")
        values = reader.data[key]
        values = values if isinstance(values, list) else [values]
        if not values:
            raise reader.error(key, "empty list")
        parsed = tuple(convert(v, f"{reader.key(key)}[{i}]") for i, v in enumerate(values))
        if len(set(parsed)) != len(parsed):
            raise reader.error(key, f"repeated value in {list(parsed)}")
        return parsed

    top = _Keys(data, source, "")
    worlds = axis(top, "worlds", world)
    grid = top.child("grid")
    archs = axis(grid, "arch", arch)
    input_sizes = axis(grid, "input_size", input_size)
    samples = axis(grid, "samples", integer(10))
    seeds = axis(grid, "seed", integer(0)) if "seed" in grid.data else (0,)
    grid.used.add("seed")
    grid.finish()
    budget = top.child("budget")
    max_iterations = budget.get("max_iterations", None, integer(1))
    max_minutes = budget.get("max_minutes", None, positive_number)
    budget.finish()
    if max_iterations is None and max_minutes is None:
        raise fail("budget", "give max_iterations and/or max_minutes (a cell needs a bound)")
    train = top.child("train")
    train.used.update(train.data)
    options: dict[str, Any] = {}
    for key, value in train.data.items():
        flag = str(key).replace("-", "_")
        if flag in CONTROLLED_TRAIN_KEYS:
            raise train.error(str(key), "set by the study itself (grid, budget); remove it here")
        if isinstance(value, Mapping | list):
            raise train.error(str(key), f"expected one value, got {value!r}")
        options[flag] = value
    render = top.child("render")
    render_size = render.get("size", None, size)
    render_seed = render.get("seed", 1, integer(0))
    render.finish()
    test = top.child("test")
    test_samples = test.get("samples", 500, integer(10))
    test_seed = test.get("seed", 2, integer(0))
    test.finish()
    if test_seed == render_seed:
        raise fail("test.seed", f"must differ from render.seed ({render_seed}): the test set must be held out")
    spec = StudySpec(
        name=top.get("name", Path(source).stem, name), source=source, worlds=worlds, archs=archs,
        input_sizes=input_sizes, samples=samples, seeds=seeds, max_iterations=max_iterations,
        max_minutes=max_minutes, train_options=options, render_size=render_size, render_seed=render_seed,
        test_samples=test_samples, test_seed=test_seed, description=top.get("description", "", text))
    top.finish()
    labels = [spec.world_label(w) for w in worlds]
    if len(set(labels)) != len(labels):
        raise fail("worlds", f"two worlds share a name: {labels}")
    return spec


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file (InputError/ConfigError name the file)."""
    return parse_study(read_yaml_mapping(Path(path)), str(path))
