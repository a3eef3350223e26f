"""Photometric augmentation (huskyloc.train.augment): deterministic per (seed, iteration, index),
photometric only (no pixel moves), torchvision's colour definitions, ``auto`` by how the data
was made, and the training batches it feeds (same batch for an iteration whatever the start)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
tvf = pytest.importorskip("torchvision.transforms.v2.functional")
cv2 = pytest.importorskip("cv2")

from huskyloc.dataset import DatasetWriter, Sample  # noqa: E402
from huskyloc.preprocess import Preprocessing  # noqa: E402
from huskyloc.train.augment import (  # noqa: E402
    Augmentation,
    AugmentParams,
    _brightness,
    _contrast,
    _hue,
    _saturation,
    resolve_augment,
)
from huskyloc.train.batches import training_batches  # noqa: E402
from huskyloc.train.config import TrainConfig, with_stored_head  # noqa: E402
from huskyloc.train.data import BatchOrder, load_split  # noqa: E402


def _images(count: int, size: int = 48, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (count, 6, 6, 3), dtype=np.uint8)
    return np.stack([cv2.resize(s, (size, size), interpolation=cv2.INTER_CUBIC) for s in small])


def test_same_seed_iteration_and_index_give_the_same_image_whatever_the_batch() -> None:
    images = _images(4)
    aug = Augmentation(seed=7)
    whole = aug(images, 12, [10, 11, 12, 13])
    alone = aug(images[2:3], 12, [12])
    assert np.array_equal(whole[2], alone[0])
    assert np.array_equal(whole, Augmentation(seed=7)(images, 12, [10, 11, 12, 13]))
    assert not np.array_equal(whole, images)  # it did change something
    assert not np.array_equal(whole, aug(images, 13, [10, 11, 12, 13]))  # another iteration, other draws
    assert not np.array_equal(whole, Augmentation(seed=8)(images, 12, [10, 11, 12, 13]))


def test_the_input_batch_is_left_unchanged() -> None:
    images = _images(3)
    before = images.copy()
    Augmentation(0)(images, 0, [0, 1, 2])
    assert np.array_equal(images, before)


def test_no_pixel_moves_a_bright_square_stays_where_it_was() -> None:
    """A geometric change (flip, crop, shift) would move the square and falsify the pose label."""
    image = np.full((1, 64, 64, 3), 40, dtype=np.uint8)
    image[0, 10:20, 40:50] = 220
    aug = Augmentation(3)
    for iteration in range(20):
        out = aug(image, iteration, [0])[0].astype(np.float64).mean(axis=2)
        inside, outside = out[12:18, 42:48].mean(), np.delete(out, np.s_[8:22], axis=0).mean()
        assert inside > outside + 40, iteration
        ys, xs = np.nonzero(out > (inside + outside) / 2)
        assert abs(ys.mean() - 14.5) <= 1.5 and abs(xs.mean() - 44.5) <= 1.5, iteration


@pytest.mark.parametrize(("ours", "theirs", "factor"), [
    (_brightness, tvf.adjust_brightness, 1.3), (_brightness, tvf.adjust_brightness, 0.6),
    (_contrast, tvf.adjust_contrast, 0.7), (_contrast, tvf.adjust_contrast, 1.3),
    (_saturation, tvf.adjust_saturation, 1.4), (_saturation, tvf.adjust_saturation, 0.5),
])
def test_colour_operations_are_torchvisions_within_two_grey_levels(ours: Any, theirs: Any, factor: float) -> None:
    image = _images(1)[0]
    rgb = torch.from_numpy(np.ascontiguousarray(image[:, :, ::-1])).permute(2, 0, 1)
    expected = theirs(rgb, factor).permute(1, 2, 0).numpy()[:, :, ::-1].astype(int)
    assert np.abs(ours(image, factor).astype(int) - expected).max() <= 2


def test_hue_rotation_is_torchvisions_on_average() -> None:
    image = _images(1)[0]
    rgb = torch.from_numpy(np.ascontiguousarray(image[:, :, ::-1])).permute(2, 0, 1)
    expected = tvf.adjust_hue(rgb, 0.04).permute(1, 2, 0).numpy()[:, :, ::-1].astype(int)
    # OpenCV's uint8 HSV quantises the hue: a few levels on a few pixels, not on average
    assert np.abs(_hue(image, 0.04).astype(int) - expected).mean() <= 2.0
    assert np.abs(_hue(image, 0.04).astype(int) - image.astype(int)).mean() > 2.0


def test_zero_ranges_leave_the_image_as_it_was() -> None:
    identity = AugmentParams(brightness=(1, 1), contrast=(1, 1), saturation=(1, 1), hue=(0, 0), gamma=(1, 1),
                             blur_p=0, noise_p=0, jpeg_p=0)
    images = _images(2)
    out = Augmentation(0, identity)(images, 0, [0, 1])
    assert np.abs(out.astype(int) - images.astype(int)).max() <= 1


@pytest.mark.parametrize(("mode", "modes", "expected"), [
    ("auto", {"random-walk"}, True), ("auto", {"teleop", "sim-sample"}, True), ("auto", {"sim-sample"}, False),
    ("on", {"sim-sample"}, True), ("off", {"random-walk"}, False),
])
def test_auto_augments_captured_data_only(mode: str, modes: set[str], expected: bool) -> None:
    augment, why = resolve_augment(mode, modes)
    assert augment is expected
    assert why


def test_a_run_stored_before_augmentation_existed_resumes_without_it() -> None:
    stored = {k: v for k, v in TrainConfig(datasets=("d",)).to_dict().items() if k != "augment"}
    assert TrainConfig.from_dict(with_stored_head(stored)).augment == "off"
    assert TrainConfig().augment == "auto"


def _dataset(root: Path, count: int, mode: str) -> Path:
    images = _images(count, size=40, seed=1)
    with DatasetWriter(root, mode=mode, name="aug", fsync=False) as writer:
        for i, image in enumerate(images):
            writer.append(Sample(image, 1.0 + 0.1 * i, 2.0 - 0.05 * i, 0.1 * i - 1.0, float(i)))
    return root


def test_batches_of_an_iteration_are_the_same_from_any_start(tmp_path: Path) -> None:
    """What a resumed run relies on: iteration 5's augmented batch does not depend on where the
    loader started (nor on the draws of the iterations before it)."""
    root = _dataset(tmp_path / "d", 24, "random-walk")
    split = load_split([str(root)], [], 0.25, 0, Preprocessing(input_size=32))
    assert split.train.modes() == {"random-walk"}
    order = BatchOrder(len(split.train), 4, seed=0)
    aug = Augmentation(0)
    from_zero = training_batches(split, order, 0, 0, "sincos", aug)
    x0 = [next(from_zero)[0] for _ in range(6)]
    from_zero.close()
    from_five = training_batches(split, order, 5, 0, "sincos", aug)
    x5, y5 = next(from_five)
    from_five.close()
    assert torch.equal(x0[5], x5)
    plain = training_batches(split, order, 5, 0, "sincos", None)
    xp, yp = next(plain)
    plain.close()
    assert not torch.equal(xp, x5)  # augmented
    assert torch.equal(yp, y5)  # the labels never change


def test_the_resolved_choice_survives_a_checkpoint_into_the_model_metadata(tmp_path: Path) -> None:
    from huskyloc.model_meta import ModelMetadata, PoseBounds
    from huskyloc.train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

    config = TrainConfig(datasets=("d",), input_size=32)  # augment: auto
    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32),
                         bounds=PoseBounds(0.0, 0.0, 4.0, 4.0), head="sincos", dataset_name="d",
                         dataset_hash="sha256:0", training={**config.to_dict(), "augment_resolved": "on"})
    save_checkpoint(tmp_path / "last.pt", Checkpoint(config=config, meta=meta, model_state={}, iteration=3,
                                                     metrics={}))
    loaded = load_checkpoint(tmp_path / "last.pt")
    assert loaded.meta.training["augment"] == "auto"
    assert loaded.meta.training["augment_resolved"] == "on"
