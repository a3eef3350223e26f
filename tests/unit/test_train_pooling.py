"""Adaptive average pooling as two constant matmuls (huskyloc.train.pooling): torch's exact
semantics at every size (shrinking, overlapping bins, identity, upsampling), an ONNX export at
sizes where ``AdaptiveAvgPool2d`` does not export, and VGG-19 built with it: same state dict,
same output as torchvision's own, buildable and exportable at every multiple of 32."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torchvision = pytest.importorskip("torchvision")

from torch.nn.functional import adaptive_avg_pool2d  # noqa: E402

from huskyloc.train.pooling import SeparableAdaptiveAvgPool2d, adaptive_avg_matrix  # noqa: E402

#: feature-map sides: upsampling (1..4 -> 7: VGG-19 at 32..128² input), identity (7: 224²),
#: overlapping bins (8, 9, 10, 16: 256..512²), exact multiples (14, 21)
SIDES = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 14, 16, 21)


@pytest.mark.parametrize(("h", "w"), [*((s, s) for s in SIDES), (2, 7), (7, 3), (16, 4), (1, 14)])
@pytest.mark.parametrize("out", [(7, 7), (3, 5), (1, 1)])
def test_equals_torch_adaptive_avg_pool2d(h: int, w: int, out: tuple[int, int]) -> None:
    x = torch.rand(2, 3, h, w, generator=torch.Generator().manual_seed(h * 100 + w), dtype=torch.float64)
    got = SeparableAdaptiveAvgPool2d(out)(x)
    assert got.shape == (2, 3, *out)
    # float64: the two computations agree far below any float32 rounding, on any CPU
    assert torch.allclose(got, adaptive_avg_pool2d(x, out), rtol=0.0, atol=1e-12)
    x32 = x.float()
    assert torch.allclose(SeparableAdaptiveAvgPool2d(out)(x32), adaptive_avg_pool2d(x32, out), rtol=0.0, atol=1e-6)


def test_matrix_rows_are_torchs_bins() -> None:
    # floor(i*h/o) .. ceil((i+1)*h/o) - 1, written out for h = 10 -> 7 (overlapping bins) and
    # h = 2 -> 7 (VGG-19 at 64²: outputs repeat one input, but the middle one averages both)
    bins_10 = [(0, 2), (1, 3), (2, 5), (4, 6), (5, 8), (7, 9), (8, 10)]
    expected = torch.zeros(7, 10, dtype=torch.float64)
    for i, (start, end) in enumerate(bins_10):
        expected[i, start:end] = 1.0 / (end - start)
    assert torch.equal(adaptive_avg_matrix(10, 7, dtype=torch.float64), expected)
    two = adaptive_avg_matrix(2, 7)
    assert two.tolist() == [[1.0, 0.0]] * 3 + [[0.5, 0.5]] + [[0.0, 1.0]] * 3
    assert torch.equal(adaptive_avg_matrix(7, 7), torch.eye(7))


def test_gradient_flows_after_a_first_call_in_inference_mode() -> None:
    pool = SeparableAdaptiveAvgPool2d(7)
    with torch.inference_mode():  # e.g. a benchmark before training: the cached matrix must stay usable
        pool(torch.rand(1, 2, 5, 6, dtype=torch.float64))
    x = torch.rand(1, 2, 5, 6, dtype=torch.float64, requires_grad=True)
    pool(x).sum().backward()
    reference = x.detach().clone().requires_grad_(True)
    adaptive_avg_pool2d(reference, 7).sum().backward()
    assert x.grad is not None and torch.allclose(x.grad, reference.grad, rtol=0.0, atol=1e-12)


def test_channels_last_and_bad_sizes() -> None:
    x = torch.rand(2, 8, 5, 3).contiguous(memory_format=torch.channels_last)
    assert torch.allclose(SeparableAdaptiveAvgPool2d(7)(x), adaptive_avg_pool2d(x, 7), rtol=0.0, atol=1e-6)
    for bad in (0, (7, 0), (7, 7, 7)):
        with pytest.raises(ValueError, match="output_size"):
            SeparableAdaptiveAvgPool2d(bad)  # type: ignore[arg-type]


def test_exports_to_onnx_with_a_dynamic_batch_where_adaptive_pooling_does_not(tmp_path: Path) -> None:
    """A conv then the pooling, through the training side's exporter (TorchScript, opset 17), at
    a 3 × 2 map (like VGG-19 at 96 × 64) that ``AdaptiveAvgPool2d((7, 7))`` cannot export."""
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from huskyloc.model_meta import ModelMetadata, PoseBounds
    from huskyloc.preprocess import Preprocessing
    from huskyloc.train.export import export_onnx

    torch.manual_seed(0)
    conv = torch.nn.Conv2d(3, 4, 3, stride=32, padding=1)  # 96² -> 3 x 3, then a (3, 2) crop
    net = torch.nn.Sequential(conv, _Crop(3, 2), SeparableAdaptiveAvgPool2d((7, 7))).eval()
    meta = ModelMetadata(architecture="vgg19", preprocessing=Preprocessing(input_size=96),
                         bounds=PoseBounds(0.0, 0.0, 4.0, 4.0), dataset_name="ds")
    path = tmp_path / "pool.onnx"
    export_onnx(net, meta, path)
    graph = onnx.load(str(path)).graph
    assert [n.op_type for n in graph.node].count("MatMul") == 2
    assert not any("Pool" in n.op_type for n in graph.node)
    assert graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"  # batch stays dynamic
    x = torch.rand(3, 3, 96, 96, generator=torch.Generator().manual_seed(1))
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"image": x.numpy()})[0]
    with torch.no_grad():
        expected = adaptive_avg_pool2d(net[1](conv(x)), (7, 7)).numpy()
    assert got.shape == (3, 4, 7, 7)
    assert np.max(np.abs(got - expected)) < 1e-5


class _Crop(torch.nn.Module):
    def __init__(self, h: int, w: int):
        super().__init__()
        self.h, self.w = h, w

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., : self.h, : self.w]


def test_vgg19_uses_it_keeps_torchvisions_state_dict_and_output() -> None:
    """``build_model("vgg19")`` swaps the pooling only: a state dict of torchvision's own VGG-19
    (a model saved before the swap, or an ImageNet checkpoint's backbone) loads strictly, and at
    64² (a 2 × 2 feature map, upsampled to 7 × 7) the two networks agree."""
    from huskyloc.train.models import PoseNet, build_model

    torch.manual_seed(0)
    original = PoseNet(torchvision.models.vgg19(weights=None, num_classes=4), "sincos").eval()
    assert isinstance(original.backbone.avgpool, torch.nn.AdaptiveAvgPool2d)
    ours = build_model("vgg19", head="sincos").eval()
    assert isinstance(ours.backbone.avgpool, SeparableAdaptiveAvgPool2d)
    assert ours.backbone.avgpool.output_size == (7, 7)
    assert list(ours.state_dict()) == list(original.state_dict())
    ours.load_state_dict(original.state_dict(), strict=True)
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        features = original.backbone.features(x)
        assert features.shape[-2:] == (2, 2)
        # the features agree (same weights): compare what the swap changes, then the pose
        pooled = original.backbone.avgpool(features)
        assert torch.allclose(ours.backbone.avgpool(features), pooled, rtol=0.0, atol=1e-6)
        expected = original(x)
        assert expected.abs().max() > 1e-3  # a pose that depends on the input, not ~0 everywhere
        assert torch.allclose(ours(x), expected, rtol=0.0, atol=1e-6)
