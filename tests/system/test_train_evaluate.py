"""``huskyloc evaluate`` through ONNX Runtime without torch: a hand-made ONNX graph whose output
is known in closed form, so every predicted pose can be recomputed here with numpy."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from train_data import ROOM_M, write_room_dataset

from helpers.onnx_models import mean_pool_model
from huskyloc.cli import main
from huskyloc.dataset import DatasetWriter, read_dataset
from huskyloc.model_meta import ModelMetadata, PoseBounds
from huskyloc.occupancy import OccupancyMap
from huskyloc.preprocess import Preprocessing, preprocess

SIZE = 32


@pytest.fixture()
def setup(tmp_path: Path) -> tuple[Path, Path, ModelMetadata]:
    dataset = write_room_dataset(tmp_path / "room", 40, seed=3)
    grid = np.zeros((30, 40), dtype=np.int8)                 # 0.1 m cells over the 4 x 3 m room
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
    OccupancyMap(grid=grid, resolution_m=0.1).save(dataset / "map" / "room.yaml")
    with DatasetWriter(dataset, mode="synthetic") as writer:   # a new (empty) session that records the map
        writer.update_manifest(map="map/room.yaml")
    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=SIZE),
                         bounds=PoseBounds(0.0, 0.0, *ROOM_M), dataset_name="room")
    mean_pool_model(tmp_path / "m.onnx", meta)
    return dataset, tmp_path / "m.onnx", meta


def test_evaluate_matches_a_closed_form_model(setup: tuple[Path, Path, ModelMetadata], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    dataset, model, meta = setup
    assert main(["evaluate", str(model), str(dataset), "--json", "-", "--predictions", str(tmp_path / "p.csv"),
                 "--plot", str(tmp_path / "p.png"), "--batch-size", "7", "--log-level", "warning"]) == 0
    result = json.loads(capsys.readouterr().out)
    data = read_dataset(dataset)
    expected = np.array([meta.decode(np.tanh(preprocess(data.load_image(r), meta.preprocessing)
                                             .mean(axis=(2, 3))))[0] for r in data.rows])
    with open(tmp_path / "p.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    got = np.array([[float(r["x_pred"]), float(r["y_pred"]), float(r["yaw_pred"])] for r in rows])
    np.testing.assert_allclose(got, expected, atol=1e-5)
    assert [int(r["index"]) for r in rows] == [r.index for r in data.rows]
    truth = data.poses()
    distance = np.hypot(*(truth[:, :2] - expected[:, :2]).T)
    assert result["position_m"]["mean"] == pytest.approx(distance.mean(), abs=1e-5)
    assert result["position_m"]["max"] == pytest.approx(distance.max(), abs=1e-5)
    yaw_error = np.degrees(np.abs(np.angle(np.exp(1j * (truth[:, 2] - expected[:, 2])))))
    assert result["orientation_deg"]["median"] == pytest.approx(np.median(yaw_error), abs=1e-3)
    assert result["samples"] == 40 and set(result["within_m"]) == {"0.10", "0.25", "0.50"}
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_evaluate_table_and_bad_model(setup: tuple[Path, Path, ModelMetadata], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    dataset, model, _ = setup
    assert main(["evaluate", str(model), str(dataset), "--limit", "5", "--log-level", "warning"]) == 0
    out = capsys.readouterr().out
    assert "5 samples" in out and "position (m)" in out and "within 0.10 m" in out
    (tmp_path / "junk.onnx").write_bytes(b"junk")
    assert main(["evaluate", str(tmp_path / "junk.onnx"), str(dataset)]) == 2
    assert "junk.onnx" in capsys.readouterr().err
