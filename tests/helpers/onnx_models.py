"""Hand-made ONNX graphs whose output is known in closed form, for tests of ``evaluate`` and
the model checks that need a real model file but no torch."""

from __future__ import annotations

from pathlib import Path

import pytest

from huskyloc.model_meta import ModelMetadata

__all__ = ["mean_pool_model"]


def mean_pool_model(path: Path, meta: ModelMetadata) -> Path:
    """Write ``pose = tanh(per-channel mean of the input)`` to ``path``, a real ONNX graph of a
    few bytes for ``meta.preprocessing.input_size`` square images, carrying ``meta``; skips the
    test without the ``onnx`` package."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    size = meta.preprocessing.input_size
    graph = helper.make_graph(
        [helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
         helper.make_node("Flatten", ["pooled"], ["flat"]), helper.make_node("Tanh", ["flat"], ["pose"])],
        "mean_pool", [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, size, size])],
        [helper.make_tensor_value_info("pose", TensorProto.FLOAT, ["N", 3])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, meta.to_props())
    onnx.save(model, str(path))
    return path
