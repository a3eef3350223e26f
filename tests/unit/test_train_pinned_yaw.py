"""A tanh pinned at exactly ±1.0 (yaw = ±π): the localiser returns it in [−π, π), and evaluate's
predictions CSV writes it, after rounding to its 6 decimals, as a value still in [−π, π)
(rounding π first gives 3.141593 > π, the bug of issue 11)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from huskyloc.evaluate import PREDICTION_DECIMALS
from huskyloc.localiser import round_wrap_yaw

PI_6 = 3.141592  # π rounded down to 6 decimals: the largest 6-decimal yaw below π


def test_round_then_wrap_keeps_every_value_in_the_half_open_turn() -> None:
    assert float(round_wrap_yaw(math.pi)) == -math.pi
    assert float(round_wrap_yaw(-math.pi)) == -math.pi
    assert float(round_wrap_yaw(math.pi, 6)) == -PI_6             # 3.141593 would be > π
    assert float(round_wrap_yaw(-math.pi, 6)) == PI_6             # -3.141593 would be < −π
    assert float(round_wrap_yaw(3.1415926, 6)) == -PI_6           # rounds up past π
    assert float(round_wrap_yaw(1.2345674, 6)) == 1.234567
    assert float(round_wrap_yaw(3 * math.pi / 2)) == pytest.approx(-math.pi / 2)
    assert float(round_wrap_yaw(-7 * math.pi)) == -math.pi
    values = np.linspace(-20.0, 20.0, 40_001)
    for decimals in (None, 0, 3, 6):
        wrapped = round_wrap_yaw(values, decimals)
        assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
        # the same heading up to the rounding (twice when the wrap moved it): at most one last digit
        between = np.abs(np.angle(np.exp(1j * (wrapped - values))))
        assert np.all(between <= (1e-9 if decimals is None else 10.0**-decimals + 1e-9))
        if decimals is not None:
            written = [float(f"{v:.{decimals}f}") for v in wrapped[::97]]
            assert all(-math.pi <= v < math.pi for v in written)


pytest.importorskip("torch")
pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")


def _pinned_model(yaw_sign: float) -> Any:
    """The paper head with its pre-activation pinned: tanh(±30) is exactly ±1.0 in float32."""
    import torch

    class Pinned(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("pre", torch.tensor([[0.25, -0.5, 30.0 * yaw_sign]]))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            pre = torch.as_tensor(self.pre)
            return torch.tanh(x.mean(dim=(1, 2, 3)).unsqueeze(1) * 0.0 + pre)

    return Pinned()


@pytest.mark.parametrize("yaw_sign", [1.0, -1.0])
def test_pinned_tanh_yaw_stays_in_range_through_localiser_and_evaluate(yaw_sign: float, tmp_path: Path) -> None:
    from huskyloc.dataset import DatasetWriter, Sample
    from huskyloc.evaluate import evaluate_model, write_predictions
    from huskyloc.localiser import Localiser
    from huskyloc.model_meta import ModelMetadata, PoseBounds
    from huskyloc.preprocess import Preprocessing
    from huskyloc.train.export import export_onnx

    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32),
                         bounds=PoseBounds(0.0, 0.0, 4.0, 3.0), dataset_name="pinned")
    model_path = tmp_path / "pinned.onnx"
    export_onnx(_pinned_model(yaw_sign), meta, model_path)
    localiser = Localiser(model_path, threads=1, warmup_runs=0)
    raw = localiser._session.run(None, {localiser._input_name: np.zeros((1, 3, 32, 32), np.float32)})[0]
    assert abs(float(raw[0, 2])) == 1.0                              # the network really is pinned
    x_m, y_m, yaw_rad = localiser.estimate_image(np.zeros((48, 64, 3), dtype=np.uint8))
    assert -math.pi <= yaw_rad < math.pi and yaw_rad == -math.pi     # ±π, returned as −π
    assert 0.0 < x_m < 4.0 and 0.0 < y_m < 3.0

    rng = np.random.default_rng(3)
    with DatasetWriter(tmp_path / "ds", mode="sim", name="pinned", fsync=False) as writer:
        for i in range(3):
            image = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
            writer.append(Sample(image, 1.0 + i, 1.0, math.pi if i == 0 else 0.5, float(i)))
    evaluation = evaluate_model(model_path, tmp_path / "ds", threads=1)
    assert np.all(evaluation.predicted[:, 2] >= -math.pi) and np.all(evaluation.predicted[:, 2] < math.pi)
    write_predictions(evaluation, tmp_path / "pred.csv")
    with open(tmp_path / "pred.csv", newline="") as handle:
        written = [row["yaw_pred"] for row in csv.DictReader(handle)]
    # −π rounded is -3.141593 < −π, so it goes one turn up: "3.141592", never "3.141593"
    assert written == [f"{PI_6:.{PREDICTION_DECIMALS}f}"] * 3
    assert all(-math.pi <= float(v) < math.pi for v in written)
