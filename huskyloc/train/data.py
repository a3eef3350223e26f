"""Training data: datasets -> (image, target) batches, with an in-memory cache of decoded
images at the input size.

* Several datasets are concatenated; x and y are normalised over the union of their bounds
  (``dataset.yaml`` ``bounds``, else the samples' extent).
* The validation set is a separate list of datasets, or a seeded random share of the samples.
* Every image goes through :func:`huskyloc.preprocess.resize` then
  :func:`huskyloc.preprocess.normalise`, the robot's own functions. When the resized uint8
  images fit (``cache_max_gb`` and half the available memory), they are decoded once, in
  threads (OpenCV releases the GIL), and batches are sliced from one array; otherwise worker
  processes decode them on the fly.
* The order of batches is a pure function of (seed, iteration, rank), so a resumed or
  distributed run sees exactly the batches an uninterrupted one would.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import structlog

from huskyloc.dataset import Dataset, SampleRow, read_dataset
from huskyloc.errors import InputError
from huskyloc.model_meta import PoseBounds, encode_poses
from huskyloc.preprocess import Preprocessing, normalise, resize

__all__ = [
    "BatchOrder",
    "ImageSet",
    "SplitData",
    "available_memory_bytes",
    "cpu_count",
    "dataset_hash",
    "decide_cache",
    "load_split",
]

log = structlog.get_logger(__name__)


def available_memory_bytes() -> int:
    """MemAvailable from /proc/meminfo (0 when unknown)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def dataset_hash(datasets: Sequence[Dataset]) -> str:
    """``sha256:<hex>`` over every dataset's rows and image bytes, in order."""
    digest = hashlib.sha256()
    for dataset in datasets:
        digest.update((dataset.root / "poses.csv").read_bytes())
        for row in dataset.rows:
            digest.update(row.image.encode())
            try:
                with open(dataset.image_path(row), "rb") as handle:
                    digest.update(handle.read())
            except OSError as exc:  # a row whose image is gone: the dataset needs a repair
                raise InputError(f"{dataset.image_path(row)}: image of sample {row.index} cannot be read "
                                 f"({exc.strerror or exc}); check and repair the dataset with: "
                                 f"huskyloc dataset check --repair {dataset.root}") from None
    return "sha256:" + digest.hexdigest()


class ImageSet:
    """Samples from one or more datasets: their poses and their images at the input size."""

    def __init__(self, items: Sequence[tuple[Dataset, SampleRow]], preprocessing: Preprocessing):
        self.items = list(items)
        self.preprocessing = preprocessing
        self.poses = np.array([[r.x_m, r.y_m, r.yaw_rad] for _, r in self.items], dtype=np.float64).reshape(-1, 3)
        self.cache: npt.NDArray[np.uint8] | None = None

    def __len__(self) -> int:
        return len(self.items)

    def load_resized(self, index: int) -> npt.NDArray[np.uint8]:
        """Image ``index`` decoded and resized to S×S×3 uint8 BGR."""
        if self.cache is not None:
            return np.asarray(self.cache[index], dtype=np.uint8)
        dataset, row = self.items[index]
        return resize(dataset.load_image(row), self.preprocessing)

    def cache_bytes(self) -> int:
        size = self.preprocessing.input_size
        return len(self) * size * size * 3

    def build_cache(self, threads: int) -> None:
        """Decode and resize every image into one array (threads: OpenCV releases the GIL)."""
        size = self.preprocessing.input_size
        cache = np.empty((len(self), size, size, 3), dtype=np.uint8)

        def fill(index: int) -> None:
            dataset, row = self.items[index]
            cache[index] = resize(dataset.load_image(row), self.preprocessing)

        with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
            for _ in pool.map(fill, range(len(self)), chunksize=64):
                pass
        self.cache = cache

    def batch_resized(self, indices: Sequence[int]) -> npt.NDArray[np.uint8]:
        """Images ``indices`` resized, (N, S, S, 3) uint8 BGR (what augmentation works on)."""
        if self.cache is not None:
            return self.cache[np.asarray(indices, dtype=np.int64)]
        return np.stack([self.load_resized(int(i)) for i in indices])

    def batch(self, indices: Sequence[int]) -> npt.NDArray[np.float32]:
        """Images ``indices`` as the (N, 3, S, S) float32 network input."""
        return normalise(self.batch_resized(indices), self.preprocessing)

    def modes(self) -> set[str]:
        """The ``poses.csv`` modes of the samples (how they were made: ``random-walk``, ``sim-sample``)."""
        return {row.mode for _, row in self.items}

    def images_bgr(self, indices: Sequence[int]) -> list[npt.NDArray[np.uint8]]:
        """Full-resolution decoded images (for export parity and calibration)."""
        return [self.items[int(i)][0].load_image(self.items[int(i)][1]) for i in indices]


@dataclass
class SplitData:
    train: ImageSet
    val: ImageSet
    bounds: PoseBounds
    dataset_name: str
    dataset_hash: str

    def targets(self, images: ImageSet, indices: Sequence[int], head: str = "paper") -> npt.NDArray[np.float32]:
        """Training targets of ``head`` (:func:`huskyloc.model_meta.encode_poses`) for ``indices``."""
        return encode_poses(images.poses[np.asarray(indices, dtype=np.int64)], self.bounds, head)


def _read_all(paths: Sequence[str]) -> list[Dataset]:
    datasets = [read_dataset(p) for p in paths]
    for dataset in datasets:
        if not dataset.rows:
            raise InputError(f"{dataset.root}: dataset has no samples")
    return datasets


def _union_bounds(datasets: Sequence[Dataset]) -> PoseBounds:
    bounds: PoseBounds | None = None
    for dataset in datasets:
        try:
            b = PoseBounds(*dataset.bounds())
        except InputError as exc:
            raise InputError(f"{dataset.root}: {exc}") from None
        bounds = b if bounds is None else bounds.union(b)
    assert bounds is not None  # _read_all guarantees at least one dataset
    return bounds


def load_split(train_paths: Sequence[str], val_paths: Sequence[str], val_fraction: float, seed: int,
               preprocessing: Preprocessing, *, with_hash: bool = True) -> SplitData:
    """Read the datasets and split them into training and validation samples."""
    if not train_paths:
        raise InputError("train: give at least one DATASET")
    train_sets = _read_all(train_paths)
    items = [(d, r) for d in train_sets for r in d.rows]
    if val_paths:
        val_sets = _read_all(val_paths)
        val_items = [(d, r) for d in val_sets for r in d.rows]
    else:
        if len(items) < 2:
            raise InputError(f"{train_paths[0]}: need at least 2 samples to hold some out for validation")
        order = np.random.default_rng(seed).permutation(len(items))
        n_val = min(len(items) - 1, max(1, round(val_fraction * len(items))))
        val_items = [items[i] for i in sorted(order[:n_val])]
        items = [items[i] for i in sorted(order[n_val:])]
    bounds = _union_bounds(train_sets)
    name = "+".join(d.name for d in train_sets)
    digest = dataset_hash(train_sets) if with_hash else ""
    return SplitData(train=ImageSet(items, preprocessing), val=ImageSet(val_items, preprocessing),
                     bounds=bounds, dataset_name=name, dataset_hash=digest)


def decide_cache(split: SplitData, mode: str, max_gb: float) -> bool:
    needed = split.train.cache_bytes() + split.val.cache_bytes()
    if mode == "off":
        return False
    if mode == "on":
        return True
    available = available_memory_bytes()
    fits = needed <= max_gb * 1e9 and (available == 0 or needed <= available // 2)
    log.info("train.cache_decision", cache=fits, needed_mb=round(needed / 1e6, 1),
             available_mb=round(available / 1e6, 1), max_gb=max_gb)
    return fits


class BatchOrder:
    """Index batches for iteration ``i``: epoch ``e = i // per_epoch`` uses the permutation
    seeded by (seed, e); rank ``r`` of ``w`` takes its interleaved share of each global batch."""

    def __init__(self, n_samples: int, global_batch: int, seed: int, rank: int = 0, world: int = 1):
        if global_batch % world:
            raise InputError(f"--batch-size {global_batch} must be divisible by the {world} processes")
        if n_samples < global_batch:
            raise InputError(f"only {n_samples} training samples for a batch of {global_batch}")
        self.n_samples = n_samples
        self.global_batch = global_batch
        self.seed = seed
        self.rank = rank
        self.world = world
        self.per_epoch = n_samples // global_batch
        self._epoch = -1
        self._perm = np.arange(n_samples)

    def indices(self, iteration: int) -> list[int]:
        epoch, offset = divmod(iteration, self.per_epoch)
        if epoch != self._epoch:
            self._perm = np.random.default_rng([self.seed, epoch]).permutation(self.n_samples)
            self._epoch = epoch
        perm = self._perm
        batch = perm[offset * self.global_batch:(offset + 1) * self.global_batch]
        return [int(i) for i in batch[self.rank::self.world]]

    def iterate(self, start_iteration: int) -> Iterator[list[int]]:
        iteration = start_iteration
        while True:
            yield self.indices(iteration)
            iteration += 1


def cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
