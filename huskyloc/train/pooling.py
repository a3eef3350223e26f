"""Adaptive average pooling as two constant matrix products, so that it exports to ONNX at any size.

torchvision's VGG pools its features with ``nn.AdaptiveAvgPool2d((7, 7))``. The TorchScript ONNX
exporter (the one :mod:`huskyloc.train.export` uses, opset 17) turns adaptive pooling into a
fixed ``AveragePool`` only when the output size divides the input size, so VGG-19 exported only
at 224² and 448² (a 7 × 7 or 14 × 14 feature map). Adaptive average pooling is linear and
separable, though: pooling an (h, w) map to (oh, ow) is ``A · X · Bᵀ``, A (oh × h) and B (ow × w)
holding in row i the weights 1/n over input indices ``floor(i·h/oh) .. ceil((i+1)·h/oh) − 1``
(torch's ``start_index``/``end_index`` in ``ATen/native/AdaptivePooling.h``; bins overlap when
the size does not divide, and repeat one input when h < oh, i.e. upsampling). Two ``MatMul``
nodes with constant initialisers export everywhere, and the batch axis stays dynamic.

:class:`SeparableAdaptiveAvgPool2d` has no parameters and no buffers (the matrices are rebuilt
from the input's shape and cached), so swapping it in leaves a model's state dict unchanged.
"""

from __future__ import annotations

import functools

import torch
from torch import nn

__all__ = ["SeparableAdaptiveAvgPool2d", "adaptive_avg_matrix"]


@functools.lru_cache(maxsize=64)
def _matrix_rows(in_size: int, out_size: int) -> tuple[tuple[float, ...], ...]:
    rows = []
    for i in range(out_size):
        start = (i * in_size) // out_size                  # floor(i·h/oh)
        end = -((-(i + 1) * in_size) // out_size)           # ceil((i+1)·h/oh)
        weight = 1.0 / (end - start)
        rows.append(tuple(weight if start <= j < end else 0.0 for j in range(in_size)))
    return tuple(rows)


def adaptive_avg_matrix(in_size: int, out_size: int, *, dtype: torch.dtype = torch.float32,
                        device: torch.device | str | None = None) -> torch.Tensor:
    """The (out_size × in_size) matrix M with ``M @ x`` = ``adaptive_avg_pool1d(x, out_size)``
    along x's second-to-last axis (exactly torch's bins: see the module docstring)."""
    if in_size < 1 or out_size < 1:
        raise ValueError(f"adaptive_avg_matrix: sizes must be >= 1, got in {in_size}, out {out_size}")
    return torch.tensor(_matrix_rows(int(in_size), int(out_size)), dtype=dtype, device=device)


@functools.lru_cache(maxsize=64)
def _cached_matrix(in_size: int, out_size: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    # one host-to-device copy per (size, dtype, device), not one per forward pass; never mutated.
    # Built outside inference mode: a matrix first made under torch.inference_mode() (a benchmark)
    # could not be saved for backward by a later training step
    with torch.inference_mode(False):
        return adaptive_avg_matrix(in_size, out_size, dtype=dtype, device=device)


class SeparableAdaptiveAvgPool2d(nn.Module):
    """``nn.AdaptiveAvgPool2d(output_size)`` for (…, h, w) inputs, as ``A @ x @ Bᵀ``."""

    def __init__(self, output_size: int | tuple[int, int]):
        super().__init__()
        size = (output_size, output_size) if isinstance(output_size, int) else tuple(output_size)
        if len(size) != 2 or not all(isinstance(s, int) and s >= 1 for s in size):
            # AdaptiveAvgPool2d's None ("keep this side") is not needed by any model here
            raise ValueError(f"output_size: expected an int or two ints >= 1, got {output_size!r}")
        self.output_size: tuple[int, int] = (size[0], size[1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # int(): the matrices depend on the (static) spatial size only, so under the ONNX tracer
        # they are constants, not a subgraph of Shape ops; only the batch axis stays dynamic
        h, w = int(x.shape[-2]), int(x.shape[-1])
        rows = _cached_matrix(h, self.output_size[0], x.dtype, x.device)
        cols = _cached_matrix(w, self.output_size[1], x.dtype, x.device)
        return torch.matmul(torch.matmul(rows, x), cols.transpose(0, 1))

    def extra_repr(self) -> str:
        return f"output_size={self.output_size}"
