"""Photometric augmentation of training images (issue 13 §3): what changes in a real room between
the day its dataset was captured and the day the robot drives by it, and nothing that moves a
pixel, since a geometric change (crop, flip, rotation, perspective) would falsify the pose label.

Per image, in the order a camera applies them (scene light, then optics, then sensor, then
compression): brightness, contrast, saturation, hue, gamma, Gaussian blur, Gaussian sensor
noise, JPEG re-compression. The colour operations are torchvision's definitions
(``transforms.v2.functional.adjust_*``) computed by OpenCV, which also blurs and re-compresses
(see :func:`_hue` for why not torchvision itself). Their *parameters* are drawn here from a
numpy generator seeded by ``(seed, iteration, sample index)``, never from torch's global
generator, so the augmented batch of an iteration is the same in a resumed, a distributed or a
worker-loaded run.

The images are the resized S×S uint8 BGR inputs of :class:`huskyloc.train.data.ImageSet`:
augmenting after the resize costs ~2-5 ms a batch of 32 at 64-128 px (``tools/bench_train.py``,
rows ``augment``), blur sigmas are in pixels of that input.

``--augment auto`` (the default) turns it on when a training dataset was captured
(``random-walk`` / ``teleop`` rows: real rooms, or sim capture standing in for one) and off for
uniform renders (``sim-sample``), where train and test share the lighting by construction.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import structlog

__all__ = ["CAPTURED_MODES", "AugmentParams", "Augmentation", "resolve_augment"]

log = structlog.get_logger(__name__)

#: ``poses.csv`` modes of captured (not uniformly rendered) samples
CAPTURED_MODES = frozenset({"random-walk", "teleop"})
#: a stream of its own in the seed sequence, apart from the batch order's
_SEED_STREAM = 0xA6


@dataclass(frozen=True)
class AugmentParams:
    """Ranges of the per-image draws (factors are multiplicative, 1 = unchanged)."""

    brightness: tuple[float, float] = (0.65, 1.35)
    contrast: tuple[float, float] = (0.7, 1.3)
    saturation: tuple[float, float] = (0.6, 1.4)
    hue: tuple[float, float] = (-0.04, 0.04)  # of a full turn
    gamma: tuple[float, float] = (0.7, 1.4)  # drawn log-uniform
    blur_p: float = 0.3
    blur_sigma_px: tuple[float, float] = (0.3, 1.2)
    noise_p: float = 0.5
    noise_std: tuple[float, float] = (1.0, 8.0)  # grey levels of 255
    jpeg_p: float = 0.5
    jpeg_quality: tuple[int, int] = (35, 95)


class Augmentation:
    """``Augmentation(seed)(images_bgr, iteration, indices)`` -> augmented copies (N, S, S, 3) uint8."""

    def __init__(self, seed: int, params: AugmentParams = AugmentParams()):
        self.seed = seed
        self.params = params

    def rng(self, iteration: int, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, _SEED_STREAM, iteration, index])

    def __call__(self, images_bgr: npt.NDArray[np.uint8], iteration: int,
                 indices: Sequence[int]) -> npt.NDArray[np.uint8]:
        if len(images_bgr) != len(indices):
            raise ValueError(f"{len(images_bgr)} images for {len(indices)} indices")
        out = np.empty_like(images_bgr)
        for k, index in enumerate(indices):
            out[k] = self.one(images_bgr[k], self.rng(iteration, int(index)))
        return out

    def one(self, image_bgr: npt.NDArray[np.uint8], rng: np.random.Generator) -> npt.NDArray[np.uint8]:
        """One H×W×3 BGR image under the draws of ``rng``."""
        p = self.params
        # every draw is made, in the same order, whether or not its operation applies: the
        # parameters of an (iteration, index) never depend on the image or on another draw
        factors = [float(rng.uniform(*r)) for r in (p.brightness, p.contrast, p.saturation)]
        hue = float(rng.uniform(*p.hue))
        gamma = float(np.exp(rng.uniform(np.log(p.gamma[0]), np.log(p.gamma[1]))))
        blur, blur_sigma = rng.random() < p.blur_p, float(rng.uniform(*p.blur_sigma_px))
        noisy, noise_std = rng.random() < p.noise_p, float(rng.uniform(*p.noise_std))
        compress, quality = rng.random() < p.jpeg_p, int(rng.integers(p.jpeg_quality[0], p.jpeg_quality[1] + 1))
        order = rng.permutation(4)  # colour operations in a random order, as ColorJitter does
        noise = rng.normal(0.0, noise_std, image_bgr.shape).astype(np.float32) if noisy else None
        image: npt.NDArray[Any] = image_bgr
        for op in order:
            if op == 0:
                image = _brightness(image, factors[0])
            elif op == 1:
                image = _contrast(image, factors[1])
            elif op == 2:
                image = _saturation(image, factors[2])
            else:
                image = _hue(image, hue)
        image = cv2.LUT(image, _gamma_lut(gamma))
        if blur:
            image = cv2.GaussianBlur(image, (0, 0), sigmaX=blur_sigma, sigmaY=blur_sigma)
        if noise is not None:
            image = np.clip(image.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        if compress:
            ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            decoded = cv2.imdecode(encoded, cv2.IMREAD_COLOR) if ok else None
            if decoded is not None:
                image = decoded
        return np.ascontiguousarray(image, dtype=np.uint8)


# The colour operations are torchvision's definitions (transforms.v2.functional.adjust_*: a blend
# with black, with the grey mean, with the grey image; a hue rotation) computed by OpenCV on the
# BGR uint8 image: the same result within a grey level (tests/unit/test_train_augment.py) at a
# tenth of the time (torchvision's adjust_hue alone takes ~1 ms per 64² image here, OpenCV's HSV
# round trip ~10 µs) and with no BGR->RGB tensor round trip.
def _brightness(image: npt.NDArray[np.uint8], factor: float) -> npt.NDArray[np.uint8]:
    return np.asarray(cv2.convertScaleAbs(image, alpha=factor), dtype=np.uint8)


def _grey(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)


def _contrast(image: npt.NDArray[np.uint8], factor: float) -> npt.NDArray[np.uint8]:
    mean = float(_grey(image).mean())
    return np.asarray(cv2.addWeighted(image, factor, image, 0.0, (1.0 - factor) * mean), dtype=np.uint8)


def _saturation(image: npt.NDArray[np.uint8], factor: float) -> npt.NDArray[np.uint8]:
    grey = cv2.cvtColor(_grey(image), cv2.COLOR_GRAY2BGR)
    return np.asarray(cv2.addWeighted(image, factor, grey, 1.0 - factor, 0.0), dtype=np.uint8)


def _hue(image: npt.NDArray[np.uint8], turn: float) -> npt.NDArray[np.uint8]:
    # OpenCV's full-range HSV keeps hue in 0-255 for a full turn; its uint8 round trip is not
    # lossless on saturated pixels, so no rotation means no round trip
    shift = round(turn * 256)
    if shift == 0:
        return image
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV_FULL)
    hsv[:, :, 0] = (hsv[:, :, 0].astype(np.int16) + shift).astype(np.uint8)
    return np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR_FULL), dtype=np.uint8)


def _gamma_lut(gamma: float) -> npt.NDArray[np.uint8]:
    """torchvision's adjust_gamma (gain 1) as a 256-entry table."""
    return np.clip(255.0 * (np.arange(256) / 255.0) ** gamma + 0.5, 0, 255).astype(np.uint8)


def resolve_augment(mode: str, sample_modes: Iterable[str]) -> tuple[bool, str]:
    """(augment?, why) for ``--augment mode`` and the ``poses.csv`` modes of the training samples."""
    if mode == "on":
        return True, "--augment on"
    if mode == "off":
        return False, "--augment off"
    modes = set(sample_modes)
    captured = sorted(modes & CAPTURED_MODES)
    if captured:
        return True, f"captured samples ({', '.join(captured)})"
    return False, f"uniform renders only ({', '.join(sorted(modes)) or 'no samples'})"
