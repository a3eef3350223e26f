"""``model.onnx`` from a training run: graph, metadata (DESIGN.md §6), parity check, int8.

* The graph is exported with ``torch.onnx.export(..., dynamo=False, opset_version=17)`` with a
  dynamic batch axis (input ``image`` (N, 3, S, S) float32, output ``pose`` (N, K): K = 4 for
  head ``sincos``, 3 for ``paper``; the head is recorded in the metadata, the localiser reads it).
* Parity: ONNX Runtime and PyTorch run the same *real* dataset images, preprocessed by
  :func:`huskyloc.preprocess.preprocess_batch`; a max abs difference above ``tolerance``
  (1e-4) raises :class:`ExportParityError` and the file is not left behind.
* ``int8``: static QDQ quantisation (uint8 activations, int8 per-channel weights: the combination
  that is fast on x86 CPUs) calibrated on training images; its accuracy against fp32 is measured
  on validation images through the robot's :class:`huskyloc.localiser.Localiser`.
* Map identity: the metadata records the fingerprint of each training dataset's map (the
  ``map`` its ``dataset.yaml`` names), so ``huskyloc nav`` can refuse a model from another
  room (:func:`huskyloc.model_map.check_model_map`).
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog
import torch

from huskyloc.errors import HuskylocError, InputError
from huskyloc.metrics import pose_errors
from huskyloc.model_map import dataset_map_reference
from huskyloc.model_meta import MapReference, ModelMetadata
from huskyloc.preprocess import preprocess_batch
from huskyloc.train.checkpoint import Checkpoint, load_checkpoint
from huskyloc.train.data import SplitData, load_split

__all__ = ["ExportParityError", "ExportReport", "export_onnx", "export_run", "parity_max_abs_diff", "quantise_int8",
           "training_maps"]

log = structlog.get_logger(__name__)

OPSET = 17
INPUT_NAME = "image"
OUTPUT_NAME = "pose"
PARITY_TOLERANCE = 1e-4


class ExportParityError(HuskylocError):
    """ONNX Runtime disagrees with PyTorch on the exported model (exit 1)."""


@dataclass(frozen=True)
class ExportReport:
    path: Path
    parity_max_abs_diff: float
    parity_images: int
    int8_path: Path | None = None
    int8: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"model": str(self.path), "parity_max_abs_diff": self.parity_max_abs_diff,
                "parity_images": self.parity_images, "int8_model": str(self.int8_path) if self.int8_path else None,
                "int8": self.int8}


def _set_metadata(path: Path, meta: ModelMetadata) -> None:
    import onnx

    model = onnx.load(str(path))
    kept = [(p.key, p.value) for p in model.metadata_props if not p.key.startswith("huskyloc.")]
    del model.metadata_props[:]
    for key, value in [*kept, *meta.to_props().items()]:
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.producer_name = "huskyloc"
    onnx.save(model, str(path))


def export_onnx(model: torch.nn.Module, meta: ModelMetadata, out: Path) -> None:
    """Write ``model`` (eval mode, CPU) with ``meta`` to ``out``."""
    model = model.eval().cpu()
    size = meta.input_size
    dummy = torch.zeros(1, 3, size, size)
    with warnings.catch_warnings():
        # the TorchScript exporter announces its own deprecation; it is still the one that
        # honours opset 17 (MEASURED.md), so the notice is expected here and nowhere else
        warnings.simplefilter("ignore")
        torch.onnx.export(model, (dummy,), str(out), dynamo=False, opset_version=OPSET,
                          input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}})
    _set_metadata(out, meta)


def _session(path: Path) -> Any:
    import onnxruntime as ort

    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def parity_max_abs_diff(model: torch.nn.Module, onnx_path: Path, images_bgr: Sequence[npt.NDArray[np.uint8]],
                        meta: ModelMetadata) -> float:
    """Max |ORT - torch| over the raw outputs for ``images_bgr``."""
    batch = preprocess_batch(list(images_bgr), meta.preprocessing)
    with torch.no_grad():
        expected = model.eval()(torch.from_numpy(batch)).numpy()
    got = _session(onnx_path).run(None, {INPUT_NAME: batch})[0]
    return float(np.max(np.abs(np.asarray(got, dtype=np.float64) - expected)))


def _calibration_reader(images_bgr: Sequence[npt.NDArray[np.uint8]], meta: ModelMetadata) -> Any:
    """An onnxruntime ``CalibrationDataReader`` yielding one preprocessed image per call."""
    from onnxruntime.quantization import CalibrationDataReader

    class _Reader(CalibrationDataReader):  # type: ignore[misc]
        def __init__(self) -> None:
            self._items: Iterator[npt.NDArray[np.float32]] = (
                preprocess_batch([image], meta.preprocessing) for image in images_bgr)

        def get_next(self) -> dict[str, npt.NDArray[np.float32]] | None:
            item = next(self._items, None)
            return None if item is None else {INPUT_NAME: item}

    return _Reader()


def quantise_int8(fp32_path: Path, out: Path, calibration_bgr: Sequence[npt.NDArray[np.uint8]],
                  meta: ModelMetadata) -> None:
    """Static QDQ int8 (U8 activations, S8 per-channel weights) calibrated on ``calibration_bgr``."""
    from onnxruntime.quantization import QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not calibration_bgr:
        raise InputError("--int8: no calibration images")
    reader = _calibration_reader(calibration_bgr, meta)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        quant_pre_process(str(fp32_path), str(prepared), skip_symbolic_shape=True)
        quantize_static(str(prepared), str(out), reader, quant_format=QuantFormat.QDQ,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True)
    _set_metadata(out, dataclasses.replace(meta, precision="int8"))


def _compare_int8(fp32_path: Path, int8_path: Path, split: SplitData, count: int) -> dict[str, Any]:
    """Both models through the robot's Localiser on validation images, against ground truth."""
    from huskyloc.localiser import Localiser

    indices = list(range(min(count, len(split.val))))
    batch = preprocess_batch(split.val.images_bgr(indices), split.val.preprocessing)
    truth = split.val.poses[indices]
    result: dict[str, Any] = {"samples": len(indices)}
    predictions = {}
    for name, path in (("fp32", fp32_path), ("int8", int8_path)):
        predictions[name] = Localiser(path, warmup_runs=0).infer(batch)
        result[name] = pose_errors(truth, predictions[name]).to_dict()
    drift = pose_errors(predictions["fp32"], predictions["int8"])
    result["int8_vs_fp32"] = {"position_mean_m": drift.position_stats().mean,
                              "orientation_mean_deg": drift.orientation_stats().mean,
                              "position_mean_loss_m": result["int8"]["position_m"]["mean"]
                              - result["fp32"]["position_m"]["mean"],
                              "orientation_mean_loss_deg": result["int8"]["orientation_deg"]["mean"]
                              - result["fp32"]["orientation_deg"]["mean"]}
    return result


def training_maps(datasets: Sequence[str]) -> tuple[MapReference, ...]:
    """The map of each training dataset that names one (deduplicated, in order)."""
    maps: list[MapReference] = []
    for dataset in datasets:
        try:
            reference = dataset_map_reference(dataset)
        except InputError as exc:  # the dataset moved since training: the model still exports
            log.warning("export.map_unknown", dataset=str(dataset), error=str(exc))
            continue
        if reference is None:
            log.warning("export.map_unknown", dataset=str(dataset), error="dataset.yaml names no map")
        elif reference.fingerprint not in {m.fingerprint for m in maps}:
            maps.append(reference)
    return tuple(maps)


def _load(run_dir: Path) -> Checkpoint:
    for name in ("best.pt", "last.pt"):
        if (run_dir / name).is_file():
            return load_checkpoint(run_dir / name)
    raise InputError(f"{run_dir}: no best.pt or last.pt (not a training run?)")


def _atomic_target(out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    return out.with_name(f".{out.name}.{os.getpid()}.tmp")


def export_run(run_dir: Path, out: Path, *, parity_images: Sequence[npt.NDArray[np.uint8]] | None = None,
               datasets: Sequence[str] = (), int8: bool = False, calibration_samples: int = 200,
               int8_eval_samples: int = 500, tolerance: float = PARITY_TOLERANCE) -> ExportReport:
    """Export ``run_dir``'s best checkpoint to ``out`` (and ``out``'s ``.int8.onnx`` sibling)."""
    checkpoint = _load(run_dir)
    cfg = checkpoint.config
    meta = dataclasses.replace(checkpoint.meta, metrics=checkpoint.metrics,
                               maps=checkpoint.meta.maps or training_maps(cfg.datasets))
    model = checkpoint.build_model()
    split: SplitData | None = None
    if parity_images is None or int8:
        split = load_split(list(datasets) or cfg.datasets, [] if datasets else cfg.val_datasets,
                           cfg.val_fraction, cfg.seed, meta.preprocessing, with_hash=False)
    if parity_images is None:
        assert split is not None
        parity_images = split.val.images_bgr(range(min(16, len(split.val))))
    tmp = _atomic_target(out)
    try:
        export_onnx(model, meta, tmp)
        diff = parity_max_abs_diff(model, tmp, parity_images, meta)
        if not diff <= tolerance:
            raise ExportParityError(f"{out}: ONNX Runtime differs from PyTorch by {diff:.3g} (> {tolerance:g}) "
                                    f"on {len(parity_images)} dataset images; model not written")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    log.info("export.written", path=str(out), parity_max_abs_diff=diff, images=len(parity_images))
    report = ExportReport(path=out, parity_max_abs_diff=diff, parity_images=len(parity_images))
    if int8:
        assert split is not None
        report = _export_int8(out, meta, split, report, calibration_samples, int8_eval_samples, cfg.seed)
    return report


def _export_int8(fp32_path: Path, meta: ModelMetadata, split: SplitData, report: ExportReport,
                 calibration_samples: int, eval_samples: int, seed: int) -> ExportReport:
    int8_path = fp32_path.with_name(fp32_path.stem + ".int8.onnx")
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(split.train), min(calibration_samples, len(split.train)), replace=False)
    tmp = _atomic_target(int8_path)
    try:
        quantise_int8(fp32_path, tmp, split.train.images_bgr([int(i) for i in chosen]), meta)
        comparison = _compare_int8(fp32_path, tmp, split, eval_samples)
        _set_metadata(tmp, dataclasses.replace(meta, precision="int8",
                                               metrics={**meta.metrics, "int8_check": comparison}))
        os.replace(tmp, int8_path)
    finally:
        tmp.unlink(missing_ok=True)
    log.info("export.int8_written", path=str(int8_path), **comparison["int8_vs_fp32"])
    return dataclasses.replace(report, int8_path=int8_path, int8=comparison)
