"""The robot-side localiser: one camera frame to a map-frame pose with ONNX Runtime.

Everything but the graph comes from the model's own metadata (:mod:`huskyloc.model_meta`):
input size, preprocessing (applied by :func:`huskyloc.preprocess.preprocess`, the very function
training uses), pose bounds and output head (``paper``: 3 outputs, yaw/π; ``sincos``: 4, yaw =
atan2(sin, cos)); a model exported before ``sincos`` existed says ``paper`` and runs unchanged.
The CPU provider is the default; any provider ONNX Runtime offers (CUDA, TensorRT on a Jetson,
...) is chosen by ``localiser.providers``.
int8 (QDQ) models exported by the training side load and run through the same path.

Yaw comes back in [−π, π): the metadata's decode wraps it once into (−π, π] (DESIGN.md §4), and
a tanh pinned at +1, which decodes to exactly +π, is then spelled −π, so a consumer's
``yaw < π`` holds. Evaluate's CSV applies :func:`round_wrap_yaw` after rounding to its 6
decimals (3.141593 would be > π).

:meth:`Localiser.estimate` returns the one stamped estimate type,
:class:`huskyloc.nav.types.PoseEstimate` (``source="localiser"``), that Algorithm 1 uses as is.

``onnxruntime`` and OpenCV are imported when a :class:`Localiser` is built, not at import.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog

from drivers.geometry import Pose2D
from drivers.types import Frame
from huskyloc.config import Config, LocaliserConfig
from huskyloc.errors import ConfigError, InputError
from huskyloc.model_meta import ModelMetadata, head_outputs, metadata_from_session
from huskyloc.nav.types import PoseEstimate
from huskyloc.preprocess import preprocess

__all__ = ["SOURCE", "Localiser", "round_wrap_yaw"]

log = structlog.get_logger(__name__)

#: ``PoseEstimate.source`` of every localiser estimate
SOURCE = "localiser"

_OPTIMIZATION_LEVELS = {"all": "ORT_ENABLE_ALL", "extended": "ORT_ENABLE_EXTENDED",
                        "basic": "ORT_ENABLE_BASIC", "disable": "ORT_DISABLE_ALL"}


def round_wrap_yaw(yaw_rad: npt.ArrayLike, decimals: int | None = None) -> npt.NDArray[np.float64]:
    """Yaw rounded to ``decimals`` (``None``: not rounded), then wrapped into [−π, π).

    The wrap comes *after* the rounding, and a value the rounding carries past ±π is moved by
    one turn and rounded again, so the result, and its text with ``decimals`` digits, is in
    [−π, π): ``round_wrap_yaw(math.pi, 6)`` is −3.141592, never 3.141593.
    """
    a = np.asarray(yaw_rad, dtype=np.float64)
    if decimals is not None:
        a = np.round(a, decimals)
    # floor division: one formula for any number of turns; the two fix-ups catch values that
    # land on the open end (or one ulp past it) through the floating-point turn arithmetic
    a = a - 2.0 * math.pi * np.floor((a + math.pi) / (2.0 * math.pi))
    a = np.where(a >= math.pi, a - 2.0 * math.pi, a)
    a = np.where(a < -math.pi, a + 2.0 * math.pi, a)
    if decimals is not None:
        a = np.round(a, decimals)
        # rounding may carry a value up to +π (3.1415926 -> 3.141593) or just below −π
        a = np.where(a >= math.pi, np.round(a - 2.0 * math.pi, decimals), a)
        a = np.where(a < -math.pi, np.round(a + 2.0 * math.pi, decimals), a)
    return np.asarray(a, dtype=np.float64)


class Localiser:
    """``Localiser(path).estimate(frame) -> PoseEstimate``: one ONNX Runtime session, built once."""

    def __init__(self, model_path: str | Path, *, threads: int = 0,
                 providers: tuple[str, ...] = ("CPUExecutionProvider",),
                 graph_optimization: str = "all", warmup_runs: int = 3,
                 config_source: str = "<arguments>"):
        import onnxruntime as ort

        self.path = Path(model_path)
        if not self.path.is_file():
            raise ConfigError(config_source, "localiser.model", f"{self.path}: no such model file")
        available = ort.get_available_providers()
        missing = [p for p in providers if p not in available]
        if missing or not providers:
            raise ConfigError(config_source, "localiser.providers",
                              f"not available in this onnxruntime: {missing or '(empty)'}; available: {available}")
        options = ort.SessionOptions()
        options.graph_optimization_level = getattr(ort.GraphOptimizationLevel,
                                                   _OPTIMIZATION_LEVELS[graph_optimization])
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        if threads > 0:
            options.intra_op_num_threads = threads
        # one frame at a time: no parallel branches to schedule
        options.inter_op_num_threads = 1
        try:
            self._session = ort.InferenceSession(str(self.path), sess_options=options, providers=list(providers))
        except Exception as exc:  # ORT's errors are untyped; a bad file is bad input
            raise InputError(f"{self.path}: cannot load ONNX model: {exc}") from exc
        self.metadata: ModelMetadata = metadata_from_session(self._session, source=str(self.path))
        self._input_name = self._check_input()
        self._check_output()
        self.providers = tuple(self._session.get_providers())
        for _ in range(warmup_runs):
            self.infer(np.zeros((1, 3, self.input_size, self.input_size), dtype=np.float32))
        log.info("localiser.loaded", model=str(self.path), architecture=self.metadata.architecture,
                 head=self.metadata.head, input_size=self.input_size, precision=self.metadata.precision,
                 providers=list(self.providers), threads=threads or "auto")

    @classmethod
    def from_config(cls, config: Config) -> Localiser:
        loc: LocaliserConfig = config.localiser
        return cls(loc.model, threads=loc.threads, providers=loc.providers,
                   graph_optimization=loc.graph_optimization, warmup_runs=loc.warmup_runs,
                   config_source=config.source or "<defaults>")

    @property
    def input_size(self) -> int:
        return self.metadata.input_size

    def _check_input(self) -> str:
        inputs = self._session.get_inputs()
        if len(inputs) != 1:
            raise InputError(f"{self.path}: expected one input, the model has {len(inputs)}")
        shape = list(inputs[0].shape)
        size = self.input_size
        fixed = [d for d in shape[1:] if isinstance(d, int)]
        if len(shape) != 4 or (fixed and fixed != [3, size, size][-len(fixed):]):
            raise InputError(f"{self.path}: input shape {shape} does not match (N, 3, {size}, {size}) "
                             "from the metadata")
        return str(inputs[0].name)

    def _check_output(self) -> None:
        """The graph's first output must have as many values as the metadata's head decodes."""
        shape = list(self._session.get_outputs()[0].shape)
        width = head_outputs(self.metadata.head)
        if len(shape) != 2 or (isinstance(shape[1], int) and shape[1] != width):
            raise InputError(f"{self.path}: output shape {shape} does not match (N, {width}) of head "
                             f"{self.metadata.head!r} from the metadata")

    def infer(self, batch: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
        """(N, 3, S, S) preprocessed float32 -> (N, 3) x_m, y_m, yaw_rad (yaw in [−π, π))."""
        outputs: Any = self._session.run(None, {self._input_name: batch})
        poses = self.metadata.decode(outputs[0])  # the one wrap: yaw in (−π, π]
        # the localiser's range is [−π, π) (module doc): only the closed end +π is respelled
        poses[:, 2] = np.where(poses[:, 2] == math.pi, -math.pi, poses[:, 2])
        return poses

    def estimate_image(self, image_bgr: npt.NDArray[np.uint8]) -> tuple[float, float, float]:
        """One BGR uint8 image (any size) -> (x_m, y_m, yaw_rad)."""
        x_m, y_m, yaw_rad = self.infer(preprocess(image_bgr, self.metadata.preprocessing))[0]
        return float(x_m), float(y_m), float(yaw_rad)

    def estimate(self, frame: Frame) -> PoseEstimate:
        """The pose of the robot when ``frame`` was exposed, in the map frame (stamped with the
        frame's time; ``inference_s`` is preprocessing + network)."""
        t0 = time.perf_counter()
        x_m, y_m, yaw_rad = self.estimate_image(frame.image_bgr)
        return PoseEstimate(Pose2D(x_m, y_m, yaw_rad, frame.t_mono_s), SOURCE, time.perf_counter() - t0)
