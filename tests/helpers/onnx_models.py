"""Hand-made ONNX graphs whose output is known in closed form, for tests of ``evaluate`` and
the model checks that need a real model file but no torch."""

from __future__ import annotations

from pathlib import Path

import pytest

from huskyloc.model_meta import ModelMetadata

__all__ = ["mean_pool_model"]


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
