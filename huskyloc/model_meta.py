"""The self-describing model artifact (DESIGN.md §6): what ``model.onnx`` carries in its
``metadata_props`` and how the network's outputs become a pose.

Keys (all values are strings; JSON where marked)::

    huskyloc.schema_version   "1"
    huskyloc.architecture     "resnet18" | "resnet34" | ... | "vgg19" | "mobilenet_v2" | ... (ARCHITECTURES)
    huskyloc.input_size       "128"  (the square side S; equals preprocessing.input_size)
    huskyloc.preprocessing    JSON, huskyloc.preprocess.Preprocessing.to_dict()
    huskyloc.head             "paper": 3 tanh outputs (x_n, y_n, yaw/π);
                              "sincos": 4 outputs (tanh x_n, tanh y_n, cos ψ, sin ψ)
    huskyloc.bounds           JSON {"x_min", "y_min", "x_max", "y_max"} in metres (map frame)
    huskyloc.dataset_name     "cabin" (several datasets: names joined with "+")
    huskyloc.dataset_hash     "sha256:<hex>" over the training data
    huskyloc.training         JSON: the training configuration (arch, lr, batch, iterations, ...)
    huskyloc.metrics          JSON: final validation metrics (position_m, orientation_deg, ...)
    huskyloc.precision        "fp32" | "int8"
    huskyloc.version          the huskyloc version that wrote it
    huskyloc.maps             JSON list of {"fingerprint", "name", "dataset"}: the occupancy maps
                              of the training datasets (optional: older models have none)

Whether a model belongs to the map it is used on (DESIGN.md §8.7) is
:mod:`huskyloc.model_map`; ``huskyloc.maps`` records what it compares.

Head ``paper`` (Holder & Shafique, Section II): ``x_n = 2 (x - x_min) / (x_max - x_min) - 1``,
likewise ``y_n``, and ``yaw_n = yaw / π`` with yaw in (−π, π]; the network ends in tanh, so all
three lie in (−1, 1). :func:`decode_outputs` inverts this, wrapping yaw back into (−π, π].

Head ``sincos`` (the default for new models): x_n and y_n as above, then the heading as a unit
vector (cos ψ, sin ψ), unconstrained (no tanh); ``yaw = atan2(sin, cos)``, which needs no unit
length. It has no seam: yaw/π jumps from +1 to −1 at ±180°, so two nearly identical frames
facing −x have targets 2 apart, and a network that averages them predicts 0 (facing +x).
Every model exported before this head existed records ``paper`` and decodes as it always did.

Typical robot-side use (no torch, no onnx package needed)::

    session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
    meta = metadata_from_session(session, source=path)
    x = preprocess(frame_bgr, meta.preprocessing)                    # (1, 3, S, S) float32
    out = session.run(None, {session.get_inputs()[0].name: x})[0]    # (1, 3) or (1, 4), by head
    x_m, y_m, yaw_rad = meta.decode(out)[0]
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.geometry import wrap_angles
from huskyloc import __version__
from huskyloc.errors import InputError
from huskyloc.preprocess import Preprocessing

__all__ = [
    "ARCHITECTURES",
    "HEADS",
    "HEAD_OUTPUTS",
    "KEY_PREFIX",
    "SCHEMA_VERSION",
    "MapReference",
    "ModelMetadata",
    "PoseBounds",
    "decode_outputs",
    "encode_poses",
    "head_outputs",
    "metadata_from_session",
    "read_model_metadata",
    "wrap_angle_rad",
]

SCHEMA_VERSION = 1
KEY_PREFIX = "huskyloc."
#: torchvision builder names ``huskyloc train --arch`` offers: the paper's seven (its Table II),
#: then torchvision's models designed for CPUs and phones (the network's details per name:
#: huskyloc.train.models, which needs torch; this list is what the torch-free side reads)
ARCHITECTURES = ("resnet18", "resnet34", "resnet50", "resnet101", "resnet152", "vgg19", "mobilenet_v2",
                 "mobilenet_v3_small", "mobilenet_v3_large", "efficientnet_b0", "regnet_y_400mf",
                 "shufflenet_v2_x1_0")
#: head -> number of network outputs; "paper" first (the artifact's default), "sincos" is what
#: training builds unless told otherwise
HEAD_OUTPUTS = {"paper": 3, "sincos": 4}
HEADS = tuple(HEAD_OUTPUTS)
PRECISIONS = ("fp32", "int8")


#: angles wrapped into (−π, π]: the one array wrap (:func:`drivers.geometry.wrap_angles`)
wrap_angle_rad = wrap_angles


@dataclass(frozen=True)
class PoseBounds:
    """The rectangle (metres, map frame) that x and y are normalised over."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    def __post_init__(self) -> None:
        values = (self.x_min, self.y_min, self.x_max, self.y_max)
        if not all(math.isfinite(float(v)) for v in values):
            raise InputError(f"bounds: not finite: {values}")
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise InputError(f"bounds: need x_max > x_min and y_max > y_min, got {values}")

    def to_dict(self) -> dict[str, float]:
        return {"x_min": float(self.x_min), "y_min": float(self.y_min),
                "x_max": float(self.x_max), "y_max": float(self.y_max)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "bounds") -> PoseBounds:
        try:
            return cls(**{k: float(data[k]) for k in ("x_min", "y_min", "x_max", "y_max")})
        except KeyError as exc:
            raise InputError(f"{source}: missing {exc.args[0]}") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise InputError(f"{source}: {exc}") from None
            raise InputError(f"{source}: bad value: {exc}") from exc

    def union(self, other: PoseBounds) -> PoseBounds:
        return PoseBounds(min(self.x_min, other.x_min), min(self.y_min, other.y_min),
                          max(self.x_max, other.x_max), max(self.y_max, other.y_max))

    def contains(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike, margin_m: float = 0.0) -> npt.NDArray[np.bool_]:
        """Per point: inside the rectangle grown by ``margin_m`` (edges included)."""
        x, y = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
        inside: npt.NDArray[np.bool_] = ((x >= self.x_min - margin_m) & (x <= self.x_max + margin_m)
                                         & (y >= self.y_min - margin_m) & (y <= self.y_max + margin_m))
        return inside

    def describe(self) -> str:
        return f"x {self.x_min:.2f}..{self.x_max:.2f} m, y {self.y_min:.2f}..{self.y_max:.2f} m"


@dataclass(frozen=True)
class MapReference:
    """An occupancy map a model was trained on: its :func:`map_fingerprint`, its name (the map
    file's stem, e.g. the sim world's name) and the dataset that named it."""

    fingerprint: str
    name: str = ""
    dataset: str = ""

    def to_dict(self) -> dict[str, str]:
        return {"fingerprint": self.fingerprint, "name": self.name, "dataset": self.dataset}

    @classmethod
    def from_dict(cls, data: Any, *, source: str) -> MapReference:
        if not isinstance(data, Mapping) or not isinstance(data.get("fingerprint"), str):
            raise InputError(f"{source}: expected an object with a 'fingerprint' string, got {data!r}")
        return cls(str(data["fingerprint"]), str(data.get("name", "")), str(data.get("dataset", "")))

    def describe(self) -> str:
        label = self.name or "unnamed map"
        if self.dataset:
            label += f" (dataset {self.dataset})"
        return f"{label} {self.fingerprint[:19]}"


def head_outputs(head: str) -> int:
    """How many values the network of ``head`` outputs per image."""
    if head not in HEAD_OUTPUTS:
        raise InputError(f"head: unknown {head!r} (known: {', '.join(HEADS)})")
    return HEAD_OUTPUTS[head]


def encode_poses(poses: npt.ArrayLike, bounds: PoseBounds, head: str = "paper") -> npt.NDArray[np.float32]:
    """(N, 3) x_m, y_m, yaw_rad -> (N, K) float32 training targets of ``head`` (K: :func:`head_outputs`)."""
    width = head_outputs(head)
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.empty((p.shape[0], width), dtype=np.float64)
    out[:, 0] = 2.0 * (p[:, 0] - bounds.x_min) / (bounds.x_max - bounds.x_min) - 1.0
    out[:, 1] = 2.0 * (p[:, 1] - bounds.y_min) / (bounds.y_max - bounds.y_min) - 1.0
    if head == "sincos":
        out[:, 2], out[:, 3] = np.cos(p[:, 2]), np.sin(p[:, 2])
    else:
        out[:, 2] = wrap_angle_rad(p[:, 2]) / math.pi
    return out.astype(np.float32)


def decode_outputs(outputs: npt.ArrayLike, bounds: PoseBounds, head: str = "paper") -> npt.NDArray[np.float64]:
    """(N, K) network outputs of ``head`` -> (N, 3) float64 x_m, y_m, yaw_rad (yaw in (−π, π])."""
    width = head_outputs(head)
    o = np.asarray(outputs, dtype=np.float64)
    o = o.reshape(1, -1) if o.ndim == 1 else o
    if o.ndim != 2 or o.shape[1] != width:
        # never reshape across rows: 4 paper outputs of 3 images would "fit" 3 sincos rows
        raise ValueError(f"head {head}: expected (N, {width}) outputs, got shape {np.shape(outputs)}")
    out = np.empty((o.shape[0], 3), dtype=np.float64)
    out[:, 0] = bounds.x_min + (o[:, 0] + 1.0) * 0.5 * (bounds.x_max - bounds.x_min)
    out[:, 1] = bounds.y_min + (o[:, 1] + 1.0) * 0.5 * (bounds.y_max - bounds.y_min)
    if head == "sincos":
        out[:, 2] = wrap_angle_rad(np.arctan2(o[:, 3], o[:, 2]))
    else:
        out[:, 2] = wrap_angle_rad(o[:, 2] * math.pi)
    return out


@dataclass(frozen=True)
class ModelMetadata:
    """Everything the localiser needs besides the graph itself."""

    architecture: str
    preprocessing: Preprocessing
    bounds: PoseBounds
    head: str = "paper"
    dataset_name: str = ""
    dataset_hash: str = ""
    training: Mapping[str, Any] = field(default_factory=dict)
    metrics: Mapping[str, Any] = field(default_factory=dict)
    precision: str = "fp32"
    version: str = __version__
    #: the training datasets' maps; empty for a model exported before fingerprints existed
    maps: tuple[MapReference, ...] = ()

    @property
    def input_size(self) -> int:
        return self.preprocessing.input_size

    def decode(self, outputs: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(N, K) network outputs of this head -> (N, 3) x_m, y_m, yaw_rad."""
        return decode_outputs(outputs, self.bounds, self.head)

    def encode(self, poses: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """(N, 3) x_m, y_m, yaw_rad -> (N, K) targets of this head."""
        return encode_poses(poses, self.bounds, self.head)

    def to_props(self) -> dict[str, str]:
        """The ``metadata_props`` of the ONNX file."""
        props = {
            "schema_version": str(SCHEMA_VERSION),
            "architecture": self.architecture,
            "input_size": str(self.input_size),
            "preprocessing": json.dumps(self.preprocessing.to_dict(), sort_keys=True),
            "head": self.head,
            "bounds": json.dumps(self.bounds.to_dict(), sort_keys=True),
            "dataset_name": self.dataset_name,
            "dataset_hash": self.dataset_hash,
            "training": json.dumps(dict(self.training), sort_keys=True, allow_nan=False),
            "metrics": json.dumps(dict(self.metrics), sort_keys=True, allow_nan=False),
            "precision": self.precision,
            "version": self.version,
        }
        if self.maps:
            props["maps"] = json.dumps([m.to_dict() for m in self.maps], sort_keys=True)
        return {KEY_PREFIX + key: value for key, value in props.items()}

    @classmethod
    def from_props(cls, props: Mapping[str, str], *, source: str = "model") -> ModelMetadata:
        """Parse ``metadata_props``; raises :class:`InputError` naming ``source`` and the key."""
        def get(key: str) -> str:
            full = KEY_PREFIX + key
            if full not in props:
                raise InputError(f"{source}: metadata {full}: missing (not a huskyloc model?)")
            return str(props[full])

        def get_json(key: str) -> Any:
            try:
                return json.loads(get(key))
            except json.JSONDecodeError as exc:
                raise InputError(f"{source}: metadata {KEY_PREFIX}{key}: invalid JSON: {exc}") from exc

        version = get("schema_version")
        if version != str(SCHEMA_VERSION):
            raise InputError(f"{source}: metadata {KEY_PREFIX}schema_version: expected {SCHEMA_VERSION}, "
                             f"got {version!r}")
        head = get("head")
        if head not in HEADS:
            raise InputError(f"{source}: metadata {KEY_PREFIX}head: unknown {head!r} (known: {', '.join(HEADS)}; "
                             "a newer huskyloc wrote it?)")
        precision = props.get(KEY_PREFIX + "precision", "fp32")
        if precision not in PRECISIONS:
            raise InputError(f"{source}: metadata {KEY_PREFIX}precision: unknown {precision!r}")
        prep_data = get_json("preprocessing")
        bounds_data = get_json("bounds")
        if not isinstance(prep_data, dict) or not isinstance(bounds_data, dict):
            raise InputError(f"{source}: metadata preprocessing/bounds must be JSON objects")
        preprocessing = Preprocessing.from_dict(prep_data, source=f"{source}: metadata {KEY_PREFIX}preprocessing")
        if get("input_size") != str(preprocessing.input_size):
            raise InputError(f"{source}: metadata {KEY_PREFIX}input_size: {get('input_size')} disagrees with "
                             f"preprocessing.input_size {preprocessing.input_size}")
        training = get_json("training") if KEY_PREFIX + "training" in props else {}
        metrics = get_json("metrics") if KEY_PREFIX + "metrics" in props else {}
        maps_data = get_json("maps") if KEY_PREFIX + "maps" in props else []
        if not isinstance(maps_data, list):
            raise InputError(f"{source}: metadata {KEY_PREFIX}maps: expected a JSON list")
        maps = tuple(MapReference.from_dict(m, source=f"{source}: metadata {KEY_PREFIX}maps") for m in maps_data)
        return cls(architecture=get("architecture"), preprocessing=preprocessing,
                   bounds=PoseBounds.from_dict(bounds_data, source=f"{source}: metadata {KEY_PREFIX}bounds"),
                   head=head, dataset_name=props.get(KEY_PREFIX + "dataset_name", ""),
                   dataset_hash=props.get(KEY_PREFIX + "dataset_hash", ""),
                   training=training if isinstance(training, dict) else {},
                   metrics=metrics if isinstance(metrics, dict) else {},
                   precision=precision, version=props.get(KEY_PREFIX + "version", ""), maps=maps)


def metadata_from_session(session: Any, *, source: str = "model") -> ModelMetadata:
    """The metadata of an open ``onnxruntime.InferenceSession`` (reuse the robot's session)."""
    props = dict(session.get_modelmeta().custom_metadata_map)
    return ModelMetadata.from_props(props, source=source)


def read_model_metadata(path: str | Path) -> ModelMetadata:
    """Read the metadata of ``model.onnx`` through ONNX Runtime (the onnx package is not needed).
    Raises :class:`InputError` naming the file when it is missing, not ONNX, or not ours."""
    import onnxruntime as ort

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such model file")
    try:
        session = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
    except Exception as exc:  # ORT raises its own untyped errors for a bad file
        raise InputError(f"{p}: cannot load ONNX model: {exc}") from exc
    return metadata_from_session(session, source=str(p))
