"""The robot's localiser against the training pipeline on the same images (parity), for both
heads; its metadata-driven loading, provider/threads config, int8 models running unchanged, and a
model written by the exporter of git commit 846961e (before ``sincos``) decoding as it always did."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")
pytest.importorskip("onnx")

from drivers.types import Frame  # noqa: E402
from huskyloc.errors import ConfigError, InputError  # noqa: E402
from huskyloc.localiser import Localiser  # noqa: E402
from huskyloc.model_meta import ModelMetadata, PoseBounds  # noqa: E402
from huskyloc.preprocess import Preprocessing  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


@dataclass
class Trained:
    path: Path
    model: torch.nn.Module
    meta: ModelMetadata
    images: object  # huskyloc.train.data.ImageSet
    raw_bgr: list[np.ndarray]
    poses: np.ndarray


@pytest.fixture(scope="module", params=["sincos", "paper"])
def exported(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> Iterator[Trained]:
    """A ResNet-18 @64 with BatchNorm statistics taken from real sim renders (so its outputs
    depend on the image), exported by the training side's exporter."""
    from drivers.sim.world import WorldOptions, open_world
    from huskyloc.dataset import DatasetWriter, Sample, read_dataset
    from huskyloc.train.data import ImageSet
    from huskyloc.train.export import export_onnx
    from huskyloc.train.models import build_model

    root = tmp_path_factory.mktemp("localiser")
    with open_world(REPO / "config/worlds/apartment.yaml", WorldOptions(realtime_factor=0.0)) as world:
        poses = world.sample_free_poses(np.random.default_rng(7), 12)
        with DatasetWriter(root / "ds", mode="sim", name="parity", fsync=False) as writer:
            for i, (x, y, yaw) in enumerate(poses):
                writer.append(Sample(world.render(x, y, yaw), float(x), float(y), float(yaw), float(i)))
    dataset = read_dataset(root / "ds")
    prep = Preprocessing(input_size=64)
    images = ImageSet([(dataset, row) for row in dataset.rows], prep)
    torch.manual_seed(0)
    head = str(request.param)
    model = build_model("resnet18", head=head)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.momentum = None  # cumulative average over the calibration pass
    model.train()
    with torch.no_grad():
        model(torch.from_numpy(images.batch(list(range(len(images))))))
    model.eval()
    meta = ModelMetadata(architecture="resnet18", preprocessing=prep, bounds=PoseBounds(0.0, 0.0, 8.0, 8.0),
                         head=head, dataset_name="parity")
    path = root / "model.onnx"
    export_onnx(model, meta, path)
    raw = [dataset.load_image(row) for row in dataset.rows]
    yield Trained(path, model, meta, images, raw, poses)


def test_parity_with_the_training_pipeline(exported: Trained) -> None:
    localiser = Localiser(exported.path, threads=1, warmup_runs=1)
    assert localiser.metadata.preprocessing == exported.meta.preprocessing
    assert localiser.metadata.head == exported.meta.head
    indices = list(range(len(exported.raw_bgr)))
    with torch.no_grad():
        # the training side: decoded dataset images -> ImageSet.batch -> the torch network
        expected = exported.meta.decode(exported.model(torch.from_numpy(exported.images.batch(indices))).numpy())
    got = np.array([localiser.estimate_image(image) for image in exported.raw_bgr])
    assert np.abs(got[:, :2] - expected[:, :2]).max() < 1e-3
    yaw_diff = np.abs(np.remainder(got[:, 2] - expected[:, 2] + math.pi, 2 * math.pi) - math.pi)
    assert yaw_diff.max() < 1e-3
    # the model really looks at the image (a constant model would make parity meaningless)
    assert got[:, 0].std() > 1e-3 or got[:, 1].std() > 1e-3


def test_estimate_carries_the_frames_time_and_the_compute_time(exported: Trained) -> None:
    localiser = Localiser(exported.path, warmup_runs=0)
    frame = Frame(image_bgr=exported.raw_bgr[0], t_mono_s=123.25, seq=9)
    est = localiser.estimate(frame)
    assert est.t_mono_s == 123.25 and est.inference_s > 0
    assert 0.0 <= est.x_m <= 8.0 and 0.0 <= est.y_m <= 8.0 and -math.pi < est.yaw_rad <= math.pi
    assert (est.x_m, est.y_m, est.yaw_rad) == pytest.approx(localiser.estimate_image(exported.raw_bgr[0]))


def test_threads_and_optimisation_levels_give_the_same_pose(exported: Trained) -> None:
    a = Localiser(exported.path, threads=1, graph_optimization="disable", warmup_runs=0)
    b = Localiser(exported.path, threads=2, graph_optimization="all", warmup_runs=0)
    for image in exported.raw_bgr[:3]:
        assert a.estimate_image(image) == pytest.approx(b.estimate_image(image), abs=1e-4)
    assert a.providers == ("CPUExecutionProvider",)


def test_int8_model_runs_unchanged(exported: Trained, tmp_path: Path) -> None:
    from huskyloc.train.export import quantise_int8

    int8_path = tmp_path / "model-int8.onnx"
    quantise_int8(exported.path, int8_path, exported.raw_bgr, exported.meta)
    fp32 = Localiser(exported.path, warmup_runs=0)
    int8 = Localiser(int8_path, warmup_runs=1)
    assert int8.metadata.precision == "int8" and int8.metadata.bounds == fp32.metadata.bounds
    assert int8.metadata.head == fp32.metadata.head == exported.meta.head
    diffs = []
    for image in exported.raw_bgr:
        x8, y8, _ = int8.estimate_image(image)
        x32, y32, _ = fp32.estimate_image(image)
        diffs.append(math.hypot(x8 - x32, y8 - y32))
    # quantisation drift on this tiny calibration set stays well under the room size
    assert max(diffs) < 1.0


def test_missing_model_names_the_config_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"localiser\.model: .*no such model file"):
        Localiser(tmp_path / "none.onnx", config_source="robot.yaml")


def test_unavailable_provider_names_the_config_key(exported: Trained) -> None:
    with pytest.raises(ConfigError, match=r"localiser\.providers: .*TensorrtExecutionProvider"):
        Localiser(exported.path, providers=("TensorrtExecutionProvider",))


def test_a_model_without_our_metadata_is_rejected(exported: Trained, tmp_path: Path) -> None:
    import onnx

    model = onnx.load(str(exported.path))
    del model.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save(model, str(bare))
    with pytest.raises(InputError, match="not a huskyloc model"):
        Localiser(bare)


def test_from_config_uses_the_localiser_section(exported: Trained) -> None:
    from huskyloc.config import load_config

    config = load_config(REPO / "config/sim-apartment.yaml",
                         [f"localiser.model={exported.path}", "localiser.threads=1"])
    localiser = Localiser.from_config(config)
    assert localiser.path == exported.path and localiser.input_size == 64


#: written by the exporter of git commit 846961e, before the sincos head existed:
#: ``git archive 846961e huskyloc drivers | tar -x -C OLD`` and, with ``PYTHONPATH=OLD``,
#: ``export_onnx(net, ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32),
#: bounds=PoseBounds(-1.5, 0.5, 6.5, 4.5), dataset_name="old-cabin", ...), path)`` with
#: ``torch.manual_seed(846961)``, ``net`` = Conv2d(3, 3, 3, padding=1), AdaptiveAvgPool2d(1),
#: Flatten, Linear(3, 3) (weights × 4), Tanh (1.7 kB)
OLD_PAPER_MODEL = Path(__file__).parent / "data" / "paper_head_846961e.onnx"


def _paper_decode_as_at_846961e(raw: np.ndarray) -> np.ndarray:
    """The old decoding, written out: x, y over the bounds, yaw = π · output, into [−π, π)."""
    x = -1.5 + (raw[:, 0] + 1.0) * 0.5 * 8.0
    y = 0.5 + (raw[:, 1] + 1.0) * 0.5 * 4.0
    yaw = np.remainder(raw[:, 2] * math.pi + math.pi, 2 * math.pi) - math.pi
    return np.stack([x, y, yaw], axis=1)


def test_a_model_exported_before_the_sincos_head_runs_unchanged() -> None:
    import onnxruntime as ort

    from huskyloc.preprocess import preprocess_batch

    localiser = Localiser(OLD_PAPER_MODEL, threads=1, warmup_runs=0)
    meta = localiser.metadata
    assert meta.head == "paper" and meta.dataset_name == "old-cabin" and meta.maps == ()
    rng = np.random.default_rng(13)
    images = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(24)]
    # a few near-uniform images push the outputs towards the tanh's ends (yaw near ±π)
    images += [np.full((48, 64, 3), value, dtype=np.uint8) for value in (0, 60, 128, 200, 255)]
    batch = preprocess_batch(images, meta.preprocessing)
    session = ort.InferenceSession(str(OLD_PAPER_MODEL), providers=["CPUExecutionProvider"])
    raw = np.asarray(session.run(None, {"image": batch})[0], dtype=np.float64)
    assert raw.shape == (len(images), 3) and np.ptp(raw[:, 2]) > 0.5   # the yaw output really varies
    got = localiser.infer(batch)
    expected = _paper_decode_as_at_846961e(raw)
    np.testing.assert_allclose(got[:, :2], expected[:, :2], atol=1e-9)
    yaw_diff = np.abs(np.remainder(got[:, 2] - expected[:, 2] + math.pi, 2 * math.pi) - math.pi)
    assert yaw_diff.max() < 1e-9


def test_a_head_that_does_not_match_the_graph_is_bad_input(tmp_path: Path) -> None:
    import onnx

    model = onnx.load(str(OLD_PAPER_MODEL))
    for prop in model.metadata_props:
        if prop.key == "huskyloc.head":
            prop.value = "sincos"                        # a 3-output graph claiming 4
    wrong = tmp_path / "wrong-head.onnx"
    onnx.save(model, str(wrong))
    with pytest.raises(InputError, match=r"wrong-head\.onnx: output shape .* \(N, 4\) of head 'sincos'"):
        Localiser(wrong, warmup_runs=0)
    for prop in model.metadata_props:
        if prop.key == "huskyloc.head":
            prop.value = "polar"
    onnx.save(model, str(wrong))
    with pytest.raises(InputError, match=r"huskyloc\.head: unknown 'polar'"):
        Localiser(wrong, warmup_runs=0)
