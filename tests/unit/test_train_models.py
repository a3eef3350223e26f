"""The network: torchvision backbones with the ``paper`` (3 tanh outputs) or ``sincos`` head
(tanh x, y and a linear cos, sin), the head's targets and decoding, optional local weights; the
CPU architectures (MobileNetV3, EfficientNet-B0, RegNetY-400MF, ShuffleNetV2) through ONNX and
the robot's localiser."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torchvision = pytest.importorskip("torchvision")

from huskyloc.errors import InputError  # noqa: E402
from huskyloc.model_meta import ARCHITECTURES, HEADS, PoseBounds, decode_outputs, encode_poses  # noqa: E402
from huskyloc.train.models import build_model, head_prefix  # noqa: E402

WIDTH = {"paper": 3, "sincos": 4}
BOUNDS = PoseBounds(-1.0, 2.0, 7.0, 17.0)
#: torchvision's models designed for CPUs (issue 13 §5), beside the paper's seven
CPU_ARCHS = ("mobilenet_v3_small", "mobilenet_v3_large", "efficientnet_b0", "regnet_y_400mf", "shufflenet_v2_x1_0")


def test_every_name_the_artifact_and_the_cli_know_is_one_the_network_builds() -> None:
    from typing import get_args

    from huskyloc.cli.train import OPTIONS
    from huskyloc.study.spec import ARCHITECTURES as STUDY_ARCHITECTURES
    from huskyloc.train.config import Arch
    from huskyloc.train.models import _ARCHS

    assert set(CPU_ARCHS) <= set(ARCHITECTURES)
    assert tuple(_ARCHS) == ARCHITECTURES == get_args(Arch) == STUDY_ARCHITECTURES
    assert next(kwargs["choices"] for flag, _, kwargs in OPTIONS if flag == "--arch") == ARCHITECTURES


@pytest.mark.parametrize("head", HEADS)
@pytest.mark.parametrize(("arch", "kwargs"), [("resnet18", {}), ("mobilenet_v2", {"width_mult": 0.35})])
def test_head_bounds_the_position_in_the_open_unit_interval(arch: str, kwargs: dict[str, float], head: str) -> None:
    model = build_model(arch, head=head, **kwargs).eval()
    with torch.no_grad():
        out = model(torch.randn(2, 3, 64, 64) * 50)              # large inputs: tanh must still bound them
    assert out.shape == (2, WIDTH[head]) and bool((out[:, :2].abs() <= 1).all())
    if head == "paper":
        assert bool((out.abs() <= 1).all())
    else:  # cos and sin are the backbone's own values, no tanh: exactly its last layer's output
        with torch.no_grad():
            raw = model.backbone(torch.ones(1, 3, 64, 64))
            torch.testing.assert_close(model(torch.ones(1, 3, 64, 64))[:, 2:], raw[:, 2:])


@pytest.mark.parametrize("head", HEADS)
@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_every_architecture_ends_in_a_linear_layer_of_the_heads_width(arch: str, head: str) -> None:
    width = WIDTH[head]
    # shapes only: no memory or time for the weights of the big ones; the CPU ones are small, and
    # RegNet computes its stage widths with tensors that a meta device cannot read back
    with torch.device("cpu" if arch in CPU_ARCHS else "meta"):
        model = build_model(arch, head=head).eval()
        out = model(torch.empty(2, 3, 64, 64))
    assert out.shape == (2, width)
    weights = model.backbone.state_dict()
    assert weights[head_prefix(arch) + "weight"].shape[0] == width
    assert weights[head_prefix(arch) + "bias"].shape == (width,)


def test_the_default_network_is_the_papers_like_the_metadatas_default() -> None:
    from huskyloc.model_meta import ModelMetadata
    from huskyloc.preprocess import Preprocessing

    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32), bounds=BOUNDS)
    with torch.device("meta"):
        assert build_model("resnet18").head == meta.head == "paper"


def test_unknown_head_is_bad_input() -> None:
    with pytest.raises(InputError, match=r"--head: .*'polar'"):
        build_model("resnet18", head="polar")


POSES = np.array([[0.0, 2.0, math.pi], [7.0, 17.0, -math.pi + 1e-9], [3.0, 9.5, 0.0], [1.0, 5.0, -math.pi / 2],
                  [6.0, 3.0, 3.0], [2.0, 12.0, -3.0], [4.0, 4.0, 2 * math.pi + 0.25]])


def test_sincos_targets_are_the_unit_heading_vector_and_decode_back() -> None:
    targets = encode_poses(POSES, BOUNDS, "sincos")
    assert targets.shape == (len(POSES), 4) and targets.dtype == np.float32
    np.testing.assert_allclose(targets[:, :2], encode_poses(POSES, BOUNDS, "paper")[:, :2])
    np.testing.assert_allclose(np.hypot(targets[:, 2], targets[:, 3]), 1.0, atol=1e-6)
    decoded = decode_outputs(targets, BOUNDS, "sincos")
    np.testing.assert_allclose(decoded[:, :2], POSES[:, :2], atol=1e-5)
    yaw_error = np.abs(np.angle(np.exp(1j * (decoded[:, 2] - POSES[:, 2]))))
    assert yaw_error.max() < 1e-6
    assert bool(np.all((decoded[:, 2] > -math.pi) & (decoded[:, 2] <= math.pi)))


def test_sincos_has_no_seam_where_paper_has_one() -> None:
    """Two headings 2° apart across ±180°: sincos targets differ by ~0.035, paper's by ~2."""
    across = [[3.0, 9.5, math.radians(179.0)], [3.0, 9.5, math.radians(-179.0)]]
    sincos, paper = encode_poses(across, BOUNDS, "sincos"), encode_poses(across, BOUNDS, "paper")
    assert np.abs(sincos[0] - sincos[1]).sum() < 0.05 and np.abs(paper[0] - paper[1]).sum() > 1.9
    # the average of the two sincos targets still decodes to 180°; the paper's to 0° (facing +x)
    assert abs(decode_outputs(sincos.mean(axis=0, keepdims=True), BOUNDS, "sincos")[0, 2]) == pytest.approx(math.pi)
    assert decode_outputs(paper.mean(axis=0, keepdims=True), BOUNDS, "paper")[0, 2] == pytest.approx(0.0, abs=1e-6)


def test_sincos_decoding_needs_no_unit_length_and_refuses_the_wrong_width() -> None:
    raw = np.array([[0.0, 0.0, -0.3, 0.3], [0.5, -0.5, 2.0, 0.0], [0.0, 0.0, 0.0, -0.01]])
    yaw = decode_outputs(raw, BOUNDS, "sincos")[:, 2]
    np.testing.assert_allclose(yaw, [3 * math.pi / 4, 0.0, -math.pi / 2], atol=1e-12)
    with pytest.raises(ValueError, match=r"head paper: expected \(N, 3\)"):
        decode_outputs(raw, BOUNDS, "paper")              # 12 values would "fit" 4 rows of 3
    with pytest.raises(ValueError, match=r"head sincos: expected \(N, 4\)"):
        decode_outputs(np.zeros((4, 3)), BOUNDS, "sincos")
    with pytest.raises(InputError, match="unknown 'polar'"):
        encode_poses(POSES, BOUNDS, "polar")


@pytest.mark.parametrize("arch", ["resnet18", *CPU_ARCHS])
def test_local_imagenet_checkpoint_loads_all_but_the_classifier(tmp_path: Path, arch: str) -> None:
    torch.manual_seed(1)
    imagenet = getattr(torchvision.models, arch)(weights=None)    # 1000 classes, like the real file
    torch.save(imagenet.state_dict(), tmp_path / f"{arch}.pth")
    model = build_model(arch, head="sincos", weights_path=str(tmp_path / f"{arch}.pth"))
    own = model.backbone.state_dict()
    prefix = head_prefix(arch)
    kept = [key for key in imagenet.state_dict() if not key.startswith(prefix)]
    assert len(kept) == len(own) - 2                              # all but the head's weight and bias
    for key in kept:
        assert torch.equal(own[key], imagenet.state_dict()[key]), key
    assert own[prefix + "weight"].shape[0] == 4 and imagenet.state_dict()[prefix + "weight"].shape[0] == 1000


def test_wrong_or_missing_checkpoint_is_bad_input(tmp_path: Path) -> None:
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), tmp_path / "r18.pth")
    with pytest.raises(InputError, match=r"shapes do not match resnet50|not a resnet50"):
        build_model("resnet50", weights_path=str(tmp_path / "r18.pth"))
    with pytest.raises(InputError, match="no such file"):
        build_model("resnet18", weights_path=str(tmp_path / "none.pth"))
    (tmp_path / "junk.pth").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a torch checkpoint"):
        build_model("resnet18", weights_path=str(tmp_path / "junk.pth"))


def test_vgg19_trains_and_exports_at_every_multiple_of_32() -> None:
    # its 7 x 7 pooling exports at any size now (tests/unit/test_train_pooling.py): no refusal left
    from huskyloc.train.config import TrainConfig

    for size in (64, 128, 224, 256, 512):
        assert TrainConfig(datasets=("d",), arch="vgg19", input_size=size).export
    with pytest.raises(ValueError, match="multiple of 32"):
        TrainConfig(datasets=("d",), arch="vgg19", input_size=100)


def _with_image_statistics(model: torch.nn.Module, images: torch.Tensor) -> torch.nn.Module:
    """BatchNorm statistics from ``images``: at initialisation (running mean 0, variance 1) the
    deep CPU networks output ~1e-10 whatever the image, which would make parity vacuous."""
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.momentum = None  # cumulative average over the pass
    model.train()
    with torch.no_grad():
        model(images)
    return model.eval()


@pytest.mark.parametrize("arch", CPU_ARCHS)
def test_cpu_architecture_exports_to_onnx_and_runs_in_the_localiser(tmp_path: Path, arch: str) -> None:
    """Squeeze-excitation, hardswish, SiLU, channel shuffle and the global pooling all export at
    the training side's opset with a dynamic batch; ONNX Runtime agrees with PyTorch, and the
    robot's Localiser reads the file and decodes its poses."""
    import onnxruntime as ort

    from huskyloc.localiser import Localiser
    from huskyloc.model_meta import ModelMetadata
    from huskyloc.preprocess import Preprocessing
    from huskyloc.train.export import INPUT_NAME, export_onnx

    size = 64
    generator = torch.Generator().manual_seed(3)
    torch.manual_seed(0)
    model = _with_image_statistics(build_model(arch, head="sincos"),
                                   torch.rand(16, 3, size, size, generator=generator) * 4 - 2)
    meta = ModelMetadata(architecture=arch, preprocessing=Preprocessing(input_size=size), bounds=BOUNDS,
                         head="sincos", dataset_name="parity")
    path = tmp_path / f"{arch}.onnx"
    export_onnx(model, meta, path)

    batch = (torch.rand(5, 3, size, size, generator=generator) * 4 - 2).numpy()  # not the exported batch of 1
    with torch.no_grad():
        expected = model(torch.from_numpy(batch)).numpy().astype(np.float64)
    localiser = Localiser(path, threads=1, warmup_runs=1)
    assert localiser.metadata.architecture == arch and localiser.metadata.head == "sincos"
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {INPUT_NAME: batch})[0]
    assert got.shape == (5, 4)
    # relative to the output's scale: raw cos/sin of an untrained network are not bounded by 1
    scale = max(1.0, float(np.abs(expected).max()))
    assert np.abs(got - expected).max() <= 1e-4 * scale
    # the outputs depend on the image (a constant network would make the comparison meaningless)
    assert float(expected.std(axis=0).max()) > 1e-3 * scale
    poses = localiser.infer(batch)
    np.testing.assert_allclose(poses[:, :2], decode_outputs(expected, BOUNDS, "sincos")[:, :2], atol=1e-3 * scale)
    assert bool(np.all((poses[:, 2] >= -math.pi) & (poses[:, 2] < math.pi)))
