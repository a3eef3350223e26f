"""The paper's network: a torchvision classifier whose last layer is replaced by the head's
regression outputs (:data:`huskyloc.model_meta.HEAD_OUTPUTS`):

* ``sincos`` (default): 4 outputs, tanh on x_n, y_n, the heading (cos ψ, sin ψ) left linear: a
  unit vector needs values up to ±1 exactly, which a tanh reaches only at infinite logits;
* ``paper``: 3 outputs followed by tanh (x_n, y_n, yaw/π, each in (−1, 1)).

The architectures are the paper's seven (ResNet-18/34/50/101/152, VGG-19, MobileNetV2) and
five torchvision models designed for CPUs and phones (MobileNetV3 small/large, EfficientNet-B0,
RegNetY-400MF, ShuffleNetV2 x1.0); :data:`_ARCHS` is their one table. Each is torchvision's own
builder with ``num_classes`` set to the head's width, so its classifier's last ``Linear`` *is*
the pose head and everything before it is torchvision's, unchanged but for one layer: VGG-19's
``AdaptiveAvgPool2d((7, 7))`` becomes :class:`huskyloc.train.pooling.SeparableAdaptiveAvgPool2d`,
the same pooling as two constant matmuls, which exports to ONNX at every input size (the state
dict is the same: neither has parameters).

Weights are random (``weights=None``) unless ``weights_path`` names a local torchvision
ImageNet checkpoint (a state dict as saved by ``torch.save(model.state_dict())``, e.g. the
``resnet50-0676ba61.pth`` file torchvision itself caches); its classifier is dropped. Nothing is
downloaded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog
import torch
import torchvision
from torch import nn

from huskyloc.errors import InputError
from huskyloc.model_meta import ARCHITECTURES, head_outputs
from huskyloc.train.pooling import SeparableAdaptiveAvgPool2d

__all__ = ["PoseNet", "build_model", "head_prefix"]

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class _Arch:
    """What differs between torchvision builders, as far as the pose network is concerned."""

    #: state-dict prefix of the classifier's last Linear: the layer ``num_classes`` sizes, which
    #: becomes the pose head (and which a local ImageNet checkpoint's 1000-class one is not)
    head_prefix: str
    #: the builder takes ``width_mult`` (``--width-mult``)
    takes_width_mult: bool = False
    #: run on the built model (in place) before any weights load; must not change its state dict
    post_build: Callable[[nn.Module], None] | None = None


def _exportable_vgg_pool(model: nn.Module) -> None:
    """VGG's ``AdaptiveAvgPool2d((7, 7))`` exports to ONNX only when 7 divides the feature map
    (224², 448² inputs); the same pooling as two constant matmuls exports at every size."""
    pool = model.avgpool
    size = pool.output_size if isinstance(pool, nn.AdaptiveAvgPool2d) else None
    size = (size, size) if isinstance(size, int) else size
    if size is None or not (isinstance(size[0], int) and isinstance(size[1], int)):
        # torchvision changed its VGG: fail loudly rather than export something else
        raise TypeError(f"vgg avgpool: expected AdaptiveAvgPool2d to a fixed size, got {pool!r}")
    model.avgpool = SeparableAdaptiveAvgPool2d((size[0], size[1]))


#: torchvision builder name -> its details; the names are :data:`huskyloc.model_meta.ARCHITECTURES`
#: (the robot side reads those without torch), checked against this table in the unit tests
_ARCHS: dict[str, _Arch] = {
    "resnet18": _Arch("fc."), "resnet34": _Arch("fc."), "resnet50": _Arch("fc."), "resnet101": _Arch("fc."),
    "resnet152": _Arch("fc."),
    "vgg19": _Arch("classifier.6.", post_build=_exportable_vgg_pool),
    "mobilenet_v2": _Arch("classifier.1.", takes_width_mult=True),
    # classifier = Linear 576/960 -> 1024/1280, Hardswish, Dropout, Linear: only the last is the head
    "mobilenet_v3_small": _Arch("classifier.3."), "mobilenet_v3_large": _Arch("classifier.3."),
    "efficientnet_b0": _Arch("classifier.1."),
    "regnet_y_400mf": _Arch("fc."),
    "shufflenet_v2_x1_0": _Arch("fc."),
}


def head_prefix(arch: str) -> str:
    """The state-dict prefix of ``arch``'s pose head (its classifier's last Linear)."""
    return _ARCHS[arch].head_prefix


class PoseNet(nn.Module):
    """``paper``: ``tanh(backbone(x))``, 3 outputs; ``sincos``: tanh on the first two of 4."""

    def __init__(self, backbone: nn.Module, head: str = "paper"):
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.backbone(x)
        if self.head == "sincos":
            return torch.cat([torch.tanh(out[:, :2]), out[:, 2:]], dim=1)
        return torch.tanh(out)


def _backbone(arch: str, width_mult: float, outputs: int) -> nn.Module:
    if arch not in ARCHITECTURES or arch not in _ARCHS:
        raise InputError(f"--arch: unknown {arch!r} (one of {', '.join(ARCHITECTURES)})")
    kwargs: dict[str, Any] = {"weights": None, "num_classes": outputs}
    if _ARCHS[arch].takes_width_mult:
        kwargs["width_mult"] = width_mult
    model: nn.Module = getattr(torchvision.models, arch)(**kwargs)
    hook = _ARCHS[arch].post_build
    if hook is not None:
        hook(model)
    return model


def _load_weights(backbone: nn.Module, arch: str, path: Path) -> None:
    if not path.is_file():
        raise InputError(f"{path}: --weights: no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises assorted errors for a file that is not a checkpoint
        raise InputError(f"{path}: --weights: not a torch checkpoint: {exc}") from exc
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise InputError(f"{path}: --weights: expected a state dict")
    prefix = head_prefix(arch)
    own = backbone.state_dict()
    kept = {k: v for k, v in state.items() if not k.startswith(prefix)}
    wrong_shape = [k for k, v in kept.items() if k in own and tuple(own[k].shape) != tuple(v.shape)]
    if wrong_shape:
        raise InputError(f"{path}: --weights: shapes do not match {arch} at {wrong_shape[:3]}")
    result = backbone.load_state_dict(kept, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith(prefix)]
    if missing or result.unexpected_keys:
        raise InputError(f"{path}: --weights: not a {arch} checkpoint (missing {missing[:3]}, "
                         f"unexpected {list(result.unexpected_keys)[:3]})")
    log.info("train.weights_loaded", path=str(path), arch=arch, tensors=len(kept))


def build_model(arch: str, *, head: str = "paper", width_mult: float = 1.0,
                weights_path: str | None = None) -> PoseNet:
    """The network for ``arch`` (see :data:`huskyloc.model_meta.ARCHITECTURES`) and ``head``.

    ``head`` defaults to ``paper`` like :class:`huskyloc.model_meta.ModelMetadata`, so a caller
    that builds both without naming a head gets a matching pair; training passes its
    configured head (``sincos`` unless ``--head paper``)."""
    try:
        outputs = head_outputs(head)
    except InputError as exc:
        raise InputError(f"--head: {exc}") from None
    backbone = _backbone(arch, width_mult, outputs)
    if weights_path:
        _load_weights(backbone, arch, Path(weights_path))
    return PoseNet(backbone, head)
