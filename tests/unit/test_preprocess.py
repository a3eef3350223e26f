from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from huskyloc.errors import InputError
from huskyloc.model_meta import (
    KEY_PREFIX,
    ModelMetadata,
    PoseBounds,
    decode_outputs,
    encode_poses,
    read_model_metadata,
    wrap_angle_rad,
)
from huskyloc.preprocess import IMAGENET_MEAN, IMAGENET_STD, Preprocessing, normalise, preprocess, preprocess_batch

BOUNDS = PoseBounds(-1.0, 2.0, 6.0, 17.0)


def test_constant_image_gives_hand_computed_values() -> None:
    image = np.empty((48, 64, 3), dtype=np.uint8)
    image[...] = (10, 20, 30)                                   # B, G, R
    out = preprocess(image, Preprocessing(input_size=32))
    assert out.shape == (1, 3, 32, 32) and out.dtype == np.float32 and out.flags.c_contiguous
    for channel, value in enumerate((30, 20, 10)):               # RGB order out
        expected = (value / 255.0 - IMAGENET_MEAN[channel]) / IMAGENET_STD[channel]
        np.testing.assert_allclose(out[0, channel], expected, rtol=1e-6, atol=1e-6)


def test_resize_is_cv2_area_of_the_whole_frame_then_rgb() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    params = Preprocessing(input_size=64, mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0), scale=1.0)
    resized = cv2.resize(image, (64, 64), interpolation=cv2.INTER_AREA)
    out = preprocess(image, params)[0]
    np.testing.assert_array_equal(out, np.transpose(resized[..., ::-1], (2, 0, 1)).astype(np.float32))
    linear = Preprocessing(input_size=64, interpolation="linear", mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0),
                           scale=1.0)
    expected = cv2.resize(image, (64, 64), interpolation=cv2.INTER_LINEAR)[..., ::-1]
    np.testing.assert_array_equal(preprocess(image, linear)[0], np.transpose(expected, (2, 0, 1)))


def test_bgr_order_keeps_channels() -> None:
    image = np.zeros((32, 32, 3), dtype=np.uint8)
    image[..., 0] = 255                                          # pure blue in BGR
    params = Preprocessing(input_size=32, channel_order="bgr", mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0))
    out = preprocess(image, params)[0]
    assert out[0].min() == pytest.approx(1.0) and out[2].max() == 0.0


def test_batch_equals_single_frames() -> None:
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    params = Preprocessing(input_size=32)
    batch = preprocess_batch(frames, params)
    assert batch.shape == (3, 3, 32, 32)
    for i, frame in enumerate(frames):
        np.testing.assert_array_equal(batch[i], preprocess(frame, params)[0])
    assert preprocess_batch([], params).shape == (0, 3, 32, 32)


@pytest.mark.parametrize("bad", [np.zeros((32, 32), np.uint8), np.zeros((32, 32, 3), np.float32),
                                 np.zeros((32, 32, 4), np.uint8)])
def test_bad_images_are_rejected(bad: np.ndarray) -> None:
    with pytest.raises(InputError):
        preprocess(bad, Preprocessing(input_size=32))


def test_normalise_rejects_wrong_size() -> None:
    with pytest.raises(InputError, match="32, 32, 3"):
        normalise(np.zeros((1, 16, 16, 3), np.uint8), Preprocessing(input_size=32))


def test_preprocessing_round_trip_and_validation() -> None:
    params = Preprocessing(input_size=128, interpolation="linear", mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25))
    assert Preprocessing.from_dict(params.to_dict()) == params
    with pytest.raises(InputError, match="unknown key"):
        Preprocessing.from_dict({"input_size": 64, "gamma": 2})
    with pytest.raises(InputError, match="interpolation"):
        Preprocessing(input_size=64, interpolation="lanczos")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="input_size"):
        Preprocessing.from_dict({"interpolation": "area"})


def test_head_encode_decode_round_trip() -> None:
    poses = np.array([[-1.0, 2.0, 0.0], [6.0, 17.0, math.pi], [2.5, 9.5, -math.pi / 2], [0.0, 3.0, 3.0]])
    targets = encode_poses(poses, BOUNDS)
    np.testing.assert_allclose(targets[0], [-1.0, -1.0, 0.0])
    np.testing.assert_allclose(targets[1], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(targets[2], [0.0, 0.0, -0.5])
    np.testing.assert_allclose(decode_outputs(targets, BOUNDS), poses, atol=1e-5)


def test_decoded_yaw_is_wrapped() -> None:
    assert wrap_angle_rad(math.pi) == pytest.approx(math.pi)
    assert wrap_angle_rad(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert encode_poses([[0.0, 3.0, 2 * math.pi + 0.5]], BOUNDS)[0, 2] == pytest.approx(0.5 / math.pi)


def test_bounds_must_be_a_rectangle() -> None:
    with pytest.raises(InputError, match="x_max > x_min"):
        PoseBounds(0.0, 0.0, 0.0, 1.0)
    with pytest.raises(InputError, match="missing y_max"):
        PoseBounds.from_dict({"x_min": 0, "y_min": 0, "x_max": 1})


def _metadata() -> ModelMetadata:
    return ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32), bounds=BOUNDS,
                         dataset_name="cabin", dataset_hash="sha256:00", training={"lr": 1e-4},
                         metrics={"position_mean_m": 0.5})


def test_metadata_props_round_trip_and_errors() -> None:
    meta = _metadata()
    props = meta.to_props()
    assert all(key.startswith(KEY_PREFIX) and isinstance(value, str) for key, value in props.items())
    assert ModelMetadata.from_props(props) == meta
    missing = {k: v for k, v in props.items() if k != KEY_PREFIX + "bounds"}
    with pytest.raises(InputError, match=r"huskyloc\.bounds: missing"):
        ModelMetadata.from_props(missing, source="m.onnx")
    with pytest.raises(InputError, match="disagrees"):
        ModelMetadata.from_props({**props, KEY_PREFIX + "input_size": "64"})
    with pytest.raises(InputError, match="head"):
        ModelMetadata.from_props({**props, KEY_PREFIX + "head": "quaternion"})


def _tiny_onnx(path: Path, meta: ModelMetadata) -> None:
    """A real ONNX graph: tanh of the per-channel mean of the image (no torch needed)."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
         helper.make_node("Flatten", ["pooled"], ["flat"]),
         helper.make_node("Tanh", ["flat"], ["pose"])],
        "tiny", [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, 32, 32])],
        [helper.make_tensor_value_info("pose", TensorProto.FLOAT, ["N", 3])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, meta.to_props())
    onnx.save(model, str(path))


def test_read_model_metadata_through_onnxruntime(tmp_path: Path) -> None:
    meta = _metadata()
    _tiny_onnx(tmp_path / "m.onnx", meta)
    assert read_model_metadata(tmp_path / "m.onnx") == meta
    with pytest.raises(InputError, match="no such model"):
        read_model_metadata(tmp_path / "missing.onnx")
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    with pytest.raises(InputError, match="cannot load"):
        read_model_metadata(tmp_path / "bad.onnx")
