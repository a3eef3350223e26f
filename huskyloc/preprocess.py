"""The one image preprocessing of huskyloc: a BGR uint8 camera frame to the model's input.

Training (``huskyloc/train/``), export parity checks, evaluation and the robot's localiser all
call these functions, so the pixels a model sees on the robot are the pixels it was trained on,
by construction. The parameters travel inside ``model.onnx`` (see :mod:`huskyloc.model_meta`).

The pipeline, in order (:func:`preprocess` = :func:`normalise` ∘ :func:`resize`):

1. :func:`resize`: ``cv2.resize`` of the whole frame (no crop, aspect ratio not kept) to
   ``input_size × input_size`` with a fixed interpolation (``area`` by default: the right
   filter for downscaling a 640×480 frame, and deterministic across OpenCV builds).
   Output: HxWx3 uint8, still BGR. Training caches images at this stage.
2. :func:`normalise`: BGR → RGB, ``x * scale``, ``(x - mean) / std`` per RGB channel,
   HWC → CHW, float32. Output: ``(N, 3, S, S)`` float32, C-contiguous.

Only numpy and OpenCV are used (no torch): the robot has neither torch nor torchvision.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from huskyloc.errors import InputError

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "INTERPOLATIONS",
    "Preprocessing",
    "normalise",
    "preprocess",
    "preprocess_batch",
    "resize",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

#: names accepted for :attr:`Preprocessing.interpolation` -> ``cv2.INTER_*`` attribute name
INTERPOLATIONS: dict[str, str] = {
    "area": "INTER_AREA",
    "linear": "INTER_LINEAR",
    "cubic": "INTER_CUBIC",
    "nearest": "INTER_NEAREST",
}

Interpolation = Literal["area", "linear", "cubic", "nearest"]


@dataclass(frozen=True)
class Preprocessing:
    """Parameters of :func:`preprocess`; stored in the model metadata as JSON
    (:meth:`to_dict` / :meth:`from_dict`).

    :param input_size: side of the square network input in pixels (``S`` in ``S×S``).
    :param interpolation: the ``cv2.resize`` filter, one of :data:`INTERPOLATIONS`.
    :param channel_order: ``"rgb"`` (torchvision convention) or ``"bgr"`` (keep OpenCV's).
    :param scale: multiplies the uint8 pixel values first (``1/255`` maps them to [0, 1]).
    :param mean: subtracted per channel after scaling, in ``channel_order``.
    :param std: divides per channel after subtracting the mean, in ``channel_order``.
    """

    input_size: int
    interpolation: Interpolation = "area"
    channel_order: Literal["rgb", "bgr"] = "rgb"
    scale: float = 1.0 / 255.0
    mean: tuple[float, float, float] = field(default=IMAGENET_MEAN)
    std: tuple[float, float, float] = field(default=IMAGENET_STD)

    def __post_init__(self) -> None:
        if not isinstance(self.input_size, int) or self.input_size < 8:
            raise InputError(f"preprocessing: input_size: must be an integer >= 8, got {self.input_size!r}")
        if self.interpolation not in INTERPOLATIONS:
            raise InputError(f"preprocessing: interpolation: must be one of {sorted(INTERPOLATIONS)}, "
                             f"got {self.interpolation!r}")
        if self.channel_order not in ("rgb", "bgr"):
            raise InputError(f"preprocessing: channel_order: must be rgb or bgr, got {self.channel_order!r}")
        if len(self.mean) != 3 or len(self.std) != 3:
            raise InputError("preprocessing: mean and std need 3 values each")
        if any(float(s) <= 0.0 for s in self.std) or not float(self.scale) > 0.0:
            raise InputError("preprocessing: std and scale must be positive")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        data = asdict(self)
        data["mean"] = [float(v) for v in self.mean]
        data["std"] = [float(v) for v in self.std]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "preprocessing") -> Preprocessing:
        """Inverse of :meth:`to_dict`; raises :class:`InputError` naming ``source`` and the key."""
        known = {"input_size", "interpolation", "channel_order", "scale", "mean", "std"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"{source}: unknown key(s) {unknown}")
        if "input_size" not in data:
            raise InputError(f"{source}: input_size: missing")
        try:
            kwargs: dict[str, Any] = {"input_size": int(data["input_size"])}
            for key in ("interpolation", "channel_order"):
                if key in data:
                    kwargs[key] = str(data[key])
            if "scale" in data:
                kwargs["scale"] = float(data["scale"])
            for key in ("mean", "std"):
                if key in data:
                    values = tuple(float(v) for v in data[key])
                    if len(values) != 3:
                        raise InputError(f"{source}: {key}: needs 3 values")
                    kwargs[key] = values
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"{source}: bad value: {exc}") from exc
        try:
            return cls(**kwargs)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None


def _check_image(image_bgr: npt.NDArray[Any]) -> None:
    if not isinstance(image_bgr, np.ndarray) or image_bgr.dtype != np.uint8:
        got = getattr(image_bgr, "dtype", type(image_bgr))
        raise InputError(f"preprocess: expected a uint8 numpy image, got {got}")
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.shape[0] < 1 or image_bgr.shape[1] < 1:
        raise InputError(f"preprocess: expected an HxWx3 BGR image, got shape {image_bgr.shape}")


def resize(image_bgr: npt.NDArray[np.uint8], params: Preprocessing) -> npt.NDArray[np.uint8]:
    """Stage 1: the whole HxWx3 BGR uint8 frame resized to ``S×S×3`` uint8 (still BGR)."""
    import cv2

    _check_image(image_bgr)
    size = params.input_size
    if image_bgr.shape[0] == size and image_bgr.shape[1] == size:
        return np.ascontiguousarray(image_bgr)
    flag = int(getattr(cv2, INTERPOLATIONS[params.interpolation]))
    resized = cv2.resize(image_bgr, (size, size), interpolation=flag)
    return np.asarray(resized, dtype=np.uint8)


def _constants(params: Preprocessing) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """(gain, offset) per channel so that ``x * gain + offset == (x * scale - mean) / std``."""
    std = np.asarray(params.std, dtype=np.float64)
    gain = (params.scale / std).astype(np.float32)
    offset = (-np.asarray(params.mean, dtype=np.float64) / std).astype(np.float32)
    return gain, offset


def normalise(images_bgr: npt.NDArray[np.uint8], params: Preprocessing) -> npt.NDArray[np.float32]:
    """Stage 2: uint8 BGR images already at the input size, ``(S, S, 3)`` or ``(N, S, S, 3)``,
    to the ``(N, 3, S, S)`` float32 network input (channel order, scale, mean/std applied)."""
    batch = images_bgr[np.newaxis] if images_bgr.ndim == 3 else images_bgr
    size = params.input_size
    if batch.dtype != np.uint8 or batch.ndim != 4 or batch.shape[1:] != (size, size, 3):
        raise InputError(f"normalise: expected uint8 (N, {size}, {size}, 3), got {batch.dtype} {batch.shape}")
    if params.channel_order == "rgb":
        batch = batch[..., ::-1]
    gain, offset = _constants(params)
    chw = np.transpose(batch, (0, 3, 1, 2)).astype(np.float32)
    out = chw * gain[None, :, None, None] + offset[None, :, None, None]
    return np.ascontiguousarray(out, dtype=np.float32)


def preprocess(image_bgr: npt.NDArray[np.uint8], params: Preprocessing) -> npt.NDArray[np.float32]:
    """One camera frame (HxWx3 BGR uint8, any size) to the ``(1, 3, S, S)`` float32 model input."""
    return normalise(resize(image_bgr, params), params)


def preprocess_batch(images_bgr: Sequence[npt.NDArray[np.uint8]], params: Preprocessing) -> npt.NDArray[np.float32]:
    """Several frames (any sizes) to one ``(N, 3, S, S)`` float32 batch."""
    if len(images_bgr) == 0:
        size = params.input_size
        return np.zeros((0, 3, size, size), dtype=np.float32)
    return normalise(np.stack([resize(image, params) for image in images_bgr]), params)
