"""``huskyloc evaluate`` on a ``sincos`` model (a hand-made 4-output ONNX graph whose output is
known in closed form: yaw = atan2(sin, cos) recomputed here with numpy), the head it reports,
and the mean-pose predictor's figures beside the model's."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from train_data import ROOM_M, write_room_dataset

from helpers.onnx_models import mean_pool_model
from huskyloc.cli import main
from huskyloc.dataset import read_dataset
from huskyloc.metrics import pose_errors
from huskyloc.model_meta import ModelMetadata, PoseBounds
from huskyloc.preprocess import Preprocessing, preprocess

SIZE = 32


def test_evaluate_decodes_a_sincos_model_and_prints_the_mean_pose_beside_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dataset = write_room_dataset(tmp_path / "room", 30, seed=5)
    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=SIZE),
                         bounds=PoseBounds(0.0, 0.0, *ROOM_M), head="sincos", dataset_name="room")
    model = tmp_path / "sincos.onnx"
    mean_pool_model(model, meta)  # (tanh m0, tanh m1, m1, m2): the sincos head
    assert main(["evaluate", str(model), str(dataset), "--json", "-", "--predictions", str(tmp_path / "p.csv"),
                 "--log-level", "warning"]) == 0
    result = json.loads(capsys.readouterr().out)
    data = read_dataset(dataset)
    m = np.array([preprocess(data.load_image(r), meta.preprocessing).mean(axis=(2, 3))[0] for r in data.rows],
                 dtype=np.float64)
    expected_x = (np.tanh(m[:, 0]) + 1.0) * 0.5 * ROOM_M[0]
    expected_yaw = np.arctan2(m[:, 2], m[:, 1])
    with open(tmp_path / "p.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    got_x = np.array([float(r["x_pred"]) for r in rows])
    got_yaw = np.array([float(r["yaw_pred"]) for r in rows])
    np.testing.assert_allclose(got_x, expected_x, atol=1e-5)
    assert np.abs(np.angle(np.exp(1j * (got_yaw - expected_yaw)))).max() < 1e-5
    assert result["head"] == "sincos"

    truth = data.poses()
    centre = [truth[:, 0].mean(), truth[:, 1].mean(), math.atan2(np.sin(truth[:, 2]).mean(),
                                                                  np.cos(truth[:, 2]).mean())]
    trivial = pose_errors(truth, np.tile(centre, (len(truth), 1)))
    baseline = result["mean_pose_predictor"]
    assert baseline["pose"] == pytest.approx({"x_m": centre[0], "y_m": centre[1], "yaw_rad": centre[2]})
    assert baseline["position_m"]["mean"] == pytest.approx(trivial.position_stats().mean, abs=1e-9)
    assert baseline["orientation_deg"]["median"] == pytest.approx(trivial.orientation_stats().median, abs=1e-9)
    assert baseline["count"] == 30

    assert main(["evaluate", str(model), str(dataset), "--log-level", "warning"]) == 0
    table = capsys.readouterr().out
    assert "head sincos" in table
    model_row = next(line for line in table.splitlines() if line.startswith("position (m) model"))
    mean_row = next(line for line in table.splitlines() if line.startswith("position (m) mean pose"))
    assert float(mean_row.split()[4]) == pytest.approx(trivial.position_stats().mean, abs=1e-3)
    assert float(model_row.split()[3]) == pytest.approx(result["position_m"]["mean"], abs=1e-3)
