"""Hand-made ONNX graphs whose output is known in closed form, for tests of ``evaluate`` and
the model checks that need a real model file but no torch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from huskyloc.model_meta import ModelMetadata, PoseBounds

__all__ = ["mean_pool_model", "paint_pose", "pose_code_model"]


def mean_pool_model(path: Path, meta: ModelMetadata) -> Path:
    """Write a real ONNX graph of a few bytes for ``meta.preprocessing.input_size`` square
    images, carrying ``meta``, to ``path``: with m the per-channel mean of the input, ``pose =
    tanh(m)`` for the ``paper`` head and ``(tanh m0, tanh m1, m1, m2)`` for ``sincos`` (x, y
    through tanh, cos ψ = m1 and sin ψ = m2 unconstrained, as that head's network emits them).
    Skips the test without the ``onnx`` package."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    def ints(name: str, values: list[int]) -> onnx.TensorProto:
        return helper.make_tensor(name, TensorProto.INT64, [len(values)], values)

    size = meta.preprocessing.input_size
    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, size, size])
    if meta.head == "sincos":
        graph = helper.make_graph(
            [helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
             helper.make_node("Flatten", ["pooled"], ["flat"]),
             helper.make_node("Slice", ["flat", "s0", "e2", "ax"], ["xy"]),
             helper.make_node("Tanh", ["xy"], ["xy_n"]),
             helper.make_node("Slice", ["flat", "s1", "e3", "ax"], ["heading"]),
             helper.make_node("Concat", ["xy_n", "heading"], ["pose"], axis=1)],
            "sincos_pool", [image], [helper.make_tensor_value_info("pose", TensorProto.FLOAT, ["N", 4])],
            initializer=[ints("s0", [0]), ints("e2", [2]), ints("s1", [1]), ints("e3", [3]), ints("ax", [1])])
    else:
        graph = helper.make_graph(
            [helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
             helper.make_node("Flatten", ["pooled"], ["flat"]), helper.make_node("Tanh", ["flat"], ["pose"])],
            "mean_pool", [image], [helper.make_tensor_value_info("pose", TensorProto.FLOAT, ["N", 3])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, meta.to_props())
    onnx.save(model, str(path))
    return path


def pose_code_model(path: Path, meta: ModelMetadata) -> Path:
    """A ``sincos`` ONNX graph that reads a pose painted by :func:`paint_pose`: with p the
    per-channel mean of the input undone back to [0, 1] (``p = m * std + mean``, RGB order),
    ``x_n = 2 p_R - 1``, ``y_n = 2 p_G - 1`` and ``yaw = pi (2 p_B - 1)``; outputs
    ``(x_n, y_n, cos yaw, sin yaw)``. A camera stand-in that paints the true pose then makes the
    real localiser see the truth (to about a centimetre), whatever the world looks like."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    if meta.head != "sincos":
        raise ValueError("pose_code_model writes a sincos head")
    prep = meta.preprocessing
    size = prep.input_size
    std = np.asarray(prep.std, np.float32).reshape(1, 3)
    mean = np.asarray(prep.mean, np.float32).reshape(1, 3)
    # p -> (2 p_R - 1, 2 p_G - 1, pi (2 p_B - 1))
    scale = np.asarray([[2.0, 2.0, 2.0 * math.pi]], np.float32)
    shift = np.asarray([[-1.0, -1.0, -math.pi]], np.float32)

    def const(name: str, value: npt.NDArray[np.float32]) -> onnx.TensorProto:
        return helper.make_tensor(name, TensorProto.FLOAT, list(value.shape), value.ravel().tolist())

    def ints(name: str, values: list[int]) -> onnx.TensorProto:
        return helper.make_tensor(name, TensorProto.INT64, [len(values)], values)

    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, size, size])
    graph = helper.make_graph(
        [helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
         helper.make_node("Flatten", ["pooled"], ["m"]),
         helper.make_node("Mul", ["m", "std"], ["ms"]), helper.make_node("Add", ["ms", "mean"], ["p"]),
         helper.make_node("Mul", ["p", "scale"], ["ps"]), helper.make_node("Add", ["ps", "shift"], ["code"]),
         helper.make_node("Slice", ["code", "s0", "e2", "ax"], ["xy"]),
         helper.make_node("Slice", ["code", "e2", "e3", "ax"], ["yaw"]),
         helper.make_node("Cos", ["yaw"], ["cos"]), helper.make_node("Sin", ["yaw"], ["sin"]),
         helper.make_node("Concat", ["xy", "cos", "sin"], ["pose"], axis=1)],
        "pose_code", [image], [helper.make_tensor_value_info("pose", TensorProto.FLOAT, ["N", 4])],
        initializer=[const("std", std), const("mean", mean), const("scale", scale), const("shift", shift),
                     ints("s0", [0]), ints("e2", [2]), ints("e3", [3]), ints("ax", [1])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, meta.to_props())
    onnx.save(model, str(path))
    return path


def paint_pose(x_m: float, y_m: float, yaw_rad: float, bounds: PoseBounds,
               shape: tuple[int, int] = (48, 64)) -> npt.NDArray[np.uint8]:
    """A BGR frame whose channel means encode the pose for :func:`pose_code_model`. Each
    channel is dithered (a share of its pixels one grey level up) so that its mean carries the
    value to a small fraction of a level: 8 bits alone would quantise a 15 m room to 6 cm."""
    x_n = (x_m - bounds.x_min) / (bounds.x_max - bounds.x_min)
    y_n = (y_m - bounds.y_min) / (bounds.y_max - bounds.y_min)
    yaw_n = (math.remainder(yaw_rad, 2.0 * math.pi) + math.pi) / (2.0 * math.pi)
    height, width = shape
    frame = np.empty((height, width, 3), np.uint8)
    count = height * width
    # a fixed scattered order, so that every region of the frame has its share of the raised pixels
    order = np.argsort((np.arange(count) * 2654435761) % 4294967296)
    for channel, value in ((2, x_n), (1, y_n), (0, yaw_n)):  # BGR: red is x, green y, blue yaw
        level = min(max(value, 0.0), 1.0) * 255.0
        low = min(int(level), 254)
        flat = np.full(count, low, np.uint8)
        flat[order[: round((level - low) * count)]] = low + 1
        frame[:, :, channel] = flat.reshape(height, width)
    return frame
