"""Training batches: the DataLoader over :class:`~huskyloc.train.data.BatchOrder`, one item per
iteration, with the photometric augmentation of :mod:`huskyloc.train.augment` applied to the
resized uint8 images before they are normalised.

Each item is indexed by ``(iteration, sample indices)``, so the augmentation of a sample is a
function of (seed, iteration, index) alone: the same batches in a resumed run, with worker
processes or without.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Generator, Iterator

import torch

from huskyloc.preprocess import normalise
from huskyloc.train.augment import Augmentation
from huskyloc.train.data import BatchOrder, ImageSet, SplitData

__all__ = ["BatchSet", "training_batches"]

Key = tuple[int, list[int]]


class BatchSet(torch.utils.data.Dataset[tuple[torch.Tensor, torch.Tensor]]):
    """Map-style dataset indexed by ``(iteration, indices)`` of a whole batch (one numpy call per batch)."""

    def __init__(self, images: ImageSet, split: SplitData, head: str, augmentation: Augmentation | None = None):
        self.images = images
        self.split = split
        self.head = head
        self.augmentation = augmentation

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, key: Key) -> tuple[torch.Tensor, torch.Tensor]:
        iteration, indices = key
        images = self.images.batch_resized(indices)
        if self.augmentation is not None:
            images = self.augmentation(images, iteration, indices)
        return (torch.from_numpy(normalise(images, self.images.preprocessing)),
                torch.from_numpy(self.split.targets(self.images, indices, self.head)))


def _keys(order: BatchOrder, start: int) -> Iterator[Key]:
    yield from enumerate(order.iterate(start), start=start)


def _worker_init(_worker_id: int) -> None:
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def training_batches(split: SplitData, order: BatchOrder, start: int, workers: int, head: str,
                     augmentation: Augmentation | None = None) -> Generator[tuple[torch.Tensor, ...]]:
    """(x, y) of iterations ``start, start + 1, ...`` (``workers`` loader processes; 0: this one)."""
    # workers start from a fresh interpreter (forkserver), never by forking this process: a fork
    # inherits OpenMP / OpenCV / ONNX Runtime thread pools mid-state and can hang in the child
    context = None
    if augmentation is not None and not workers:
        import cv2

        # augmenting here: OpenCV's own thread pool would wake on every 64² blur / colour
        # conversion and then spin beside torch's threads (measured: 0.65x the steps/s, with
        # only 3 % of the step waiting for data); the images are too small to split anyway
        cv2.setNumThreads(1)
    if workers:
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    loader = torch.utils.data.DataLoader(BatchSet(split.train, split, head, augmentation), batch_size=None,
                                         sampler=_keys(order, start), num_workers=workers,
                                         worker_init_fn=_worker_init if workers else None,
                                         multiprocessing_context=context,
                                         prefetch_factor=4 if workers else None, persistent_workers=False)
    yield from loader
