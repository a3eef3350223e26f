"""The model must belong to the map (DESIGN.md §8.7; issue 10 §2).

A tiny ONNX model (mean-pool + tanh, no torch) carries the metadata the exporter writes for a
dataset sampled in the simulated *apartment*: its bounds and the fingerprint of the map its
``dataset.yaml`` names. Then:

- ``huskyloc nav`` with it in the *cabin* world exits 2 naming both, before any device opens;
- with ``localiser.allow_foreign_model: true`` it proceeds (devices open, the route runs);
- ``huskyloc evaluate`` of a cabin dataset with it warns and counts the test poses outside
  the model's bounds;
- the fingerprint is one value for a sim world's raster and the map file written from it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path

import pytest
import yaml

import huskyloc.nav.daemon as daemon
from helpers.onnx_models import mean_pool_model
from huskyloc.cli import main
from huskyloc.config import Config, load_config
from huskyloc.model_map import check_model_map, dataset_map_reference, map_fingerprint
from huskyloc.model_meta import MapReference, ModelMetadata, PoseBounds, read_model_metadata
from huskyloc.occupancy import OccupancyMap
from huskyloc.preprocess import Preprocessing
from huskyloc.safety import load_map

# torchvision must load before the first MuJoCo/EGL render in this process (see test_nav_sim.py)
with contextlib.suppress(ImportError):
    import torchvision  # noqa: F401

pytestmark = pytest.mark.timeout(240)

REPO = Path(__file__).resolve().parents[2]
CONFIG = str(REPO / "config" / "sim-apartment.yaml")
SIZE = 32


def _world_map(config: Config) -> OccupancyMap | None:
    """The map nav drives on without ``map.path``: the sim world's own raster."""
    place = load_map(config)
    return place.occupancy if place is not None else None


def _sample(world: str, out: Path, samples: int) -> Path:
    assert main(["sim", "sample", "--config", CONFIG, "--world", world, "--samples", str(samples), "--out", str(out),
                 "--seed", "5", "--size", "64x48", "--log-level", "warning"]) == 0
    return out


@pytest.fixture(scope="module")
def apartment_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What ``huskyloc export`` writes for an apartment dataset, on a closed-form graph."""
    from huskyloc.dataset import read_dataset
    from huskyloc.train.export import training_maps

    root = tmp_path_factory.mktemp("apartment-model")
    dataset = read_dataset(_sample("apartment", root / "ds", 4))
    maps = training_maps([str(dataset.root)])  # the exporter's own reading of dataset.yaml
    assert [m.name for m in maps] == ["apartment"]
    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=SIZE),
                         bounds=PoseBounds(*dataset.bounds()), dataset_name=dataset.name, maps=maps)
    return mean_pool_model(root / "model.onnx", meta)


def _cabin_route(tmp_path: Path) -> str:
    path = tmp_path / "cabin-one.yaml"
    path.write_text(yaml.safe_dump({"frame": "map", "mode": "loop", "loops": 1,
                                    "waypoints": [{"x_m": 3.5, "y_m": 5.0, "name": "living"}]}))
    return str(path)


def _spy_open_devices(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Records each time nav opens its devices (the real function still runs)."""
    calls: list[str] = []
    real = daemon.open_devices

    def spy(*args: object, **kwargs: object) -> object:
        calls.append("opened")
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(daemon, "open_devices", spy)
    return calls


def test_nav_refuses_an_apartment_model_in_the_cabin_before_any_device_opens(
        apartment_model: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    opened = _spy_open_devices(monkeypatch)
    code = main(["nav", "--config", CONFIG, "--waypoints", _cabin_route(tmp_path), "--report", str(tmp_path / "r"),
                 "--set", "sim.world=cabin", "--set", f"localiser.model={apartment_model}",
                 "--set", "localiser.warmup_runs=0", "--set", "nav.pose_source=localiser", "--log-level", "warning"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert opened == [], "a device was opened before the model was refused"
    assert not (tmp_path / "r" / "report.json").exists()
    # the one line names the model, its training map and the map in use
    assert str(apartment_model) in err and "apartment" in err and "sim world cabin" in err, err
    assert "localiser.model" in err and "allow_foreign_model" in err and "not inside the model's bounds" in err


def test_allow_foreign_model_proceeds_with_a_warning(apartment_model: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    opened = _spy_open_devices(monkeypatch)
    code = main(["nav", "--config", CONFIG, "--waypoints", _cabin_route(tmp_path), "--report", str(tmp_path / "r"),
                 "--set", "sim.world=cabin", "--set", f"localiser.model={apartment_model}",
                 "--set", "localiser.warmup_runs=0", "--set", "nav.pose_source=localiser",
                 "--set", "localiser.allow_foreign_model=true", "--set", "camera.width=64",
                 "--set", "camera.height=48", "--set", "nav.max_iterations=1", "--set", "nav.max_rotations=1",
                 "--set", "nav.step_m=0.2", "--set", "nav.waypoint_timeout_s=20", "--log-level", "warning"])
    err = capsys.readouterr().err
    assert code != 2, err
    assert opened == ["opened"]
    assert "nav.foreign_model_allowed" in err and "sim world cabin" in err
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert report["model"] == str(apartment_model) and len(report["waypoints"]) == 1


def test_evaluate_warns_on_a_foreign_dataset_and_counts_poses_outside(
        apartment_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from huskyloc.dataset import read_dataset

    cabin = read_dataset(_sample("cabin", tmp_path / "cabin", 12))
    outside = sum(1 for r in cabin.rows if not (0.0 <= r.x_m <= 8.0 and 0.0 <= r.y_m <= 8.0))
    assert outside > 0  # the cabin is 7 x 15 m: some of its poses lie north of the apartment
    capsys.readouterr()
    assert main(["evaluate", str(apartment_model), str(cabin.root), "--json", "-", "--log-level", "warning"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["poses_outside_model_bounds"] == outside
    assert any("trained on map apartment" in p for p in result["model_map_problems"]), result["model_map_problems"]
    assert "evaluate.foreign_model" in captured.err
    assert f"{outside} of 12 test poses lie outside the model's bounds" in captured.err


def test_evaluate_is_quiet_on_its_own_map(apartment_model: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    own = _sample("apartment", tmp_path / "apartment", 4)
    capsys.readouterr()
    assert main(["evaluate", str(apartment_model), str(own), "--json", "-", "--log-level", "warning"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["model_map_problems"] == [] and result["poses_outside_model_bounds"] == 0
    assert "evaluate.foreign_model" not in captured.err


# -- fingerprints and the check itself (no devices) --------------------------------------------------
def test_fingerprint_is_one_value_for_a_world_and_its_written_map(apartment_model: Path) -> None:
    meta = read_model_metadata(apartment_model)
    raster = _world_map(load_config(CONFIG))
    assert raster is not None and raster.source == "sim world apartment"
    # the dataset's copy (a written PGM + YAML) and the world's own raster agree
    assert [m.fingerprint for m in meta.maps] == [map_fingerprint(raster)]
    cabin = _world_map(load_config(CONFIG, ["sim.world=cabin"]))
    assert cabin is not None and map_fingerprint(cabin) != map_fingerprint(raster)
    assert check_model_map(meta, raster).ok
    # one cell changed is another map
    edited = OccupancyMap(grid=raster.grid.copy(), resolution_m=raster.resolution_m, origin=raster.origin)
    edited.grid[10, 10] = 100 if edited.grid[10, 10] != 100 else 0
    assert map_fingerprint(edited) != map_fingerprint(raster)


def test_a_model_without_fingerprint_is_checked_by_bounds_only(apartment_model: Path) -> None:
    old = read_model_metadata(apartment_model)
    old = ModelMetadata(architecture=old.architecture, preprocessing=old.preprocessing, bounds=old.bounds)
    apartment = _world_map(load_config(CONFIG))
    cabin = _world_map(load_config(CONFIG, ["sim.world=cabin"]))
    assert apartment is not None and cabin is not None
    same = check_model_map(old, apartment)
    assert same.ok and any("no map fingerprint" in n for n in same.notes)
    foreign = check_model_map(old, cabin)
    assert not foreign.ok and all("fingerprint" not in p for p in foreign.problems)
    # waypoints outside the bounds are refused even on the right map
    outside = check_model_map(old, apartment, points=[(4.0, 4.0), (9.0, 4.0)])
    assert not outside.ok and "1 waypoint(s) outside" in outside.problems[0]
    # metadata round trip: no key for an old model, the references for a new one
    assert "huskyloc.maps" not in old.to_props()
    ref = MapReference("sha256:" + "0" * 64, "apartment", "ds")
    assert ModelMetadata.from_props(dataclasses.replace(old, maps=(ref,)).to_props()).maps == (ref,)


def test_dataset_without_a_map_has_no_reference(tmp_path: Path) -> None:
    from huskyloc.dataset import DatasetWriter

    with DatasetWriter(tmp_path / "plain", mode="synthetic", fsync=False):
        pass
    assert dataset_map_reference(tmp_path / "plain") is None
