"""``huskyloc nav`` in the simulated apartment, seen from outside: its ``run.mcap`` read back with
the ``mcap`` reader library (every waypoint of report.json and every estimate of estimates.csv
appears, stamped on the run's own clock), and a running ``nav --view 127.0.0.1:0`` watched live
by the ``websockets`` client (huskyloc.view.readback.collect_live), which receives the advertised
channels and decodes at least one message of each."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from helpers import reap
from helpers.onnx_models import mean_pool_model
from helpers.processes import view_url_from
from huskyloc.cli import main
from huskyloc.view.readback import collect_live, read_recording

# torchvision must load before the first MuJoCo/EGL render in this process (see test_nav_sim.py)
with contextlib.suppress(ImportError):
    import torchvision  # noqa: F401

REPO = Path(__file__).resolve().parents[2]
CONFIG = str(REPO / "config" / "sim-apartment.yaml")
LOOP = str(REPO / "config" / "waypoints" / "apartment-loop.yaml")
#: what nav publishes with the default grid planner (no capture samples)
NAV_TOPICS = {"/camera/image", "/map", "/map/inflated", "/pose/estimate", "/pose/belief", "/pose/truth",
              "/pose/odometry", "/tf", "/scene/route", "/scene/plan", "/scene/driven", "/status", "/log"}


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.timeout(180)
def test_run_mcap_holds_every_waypoint_and_estimate_of_the_report(tmp_path: Path) -> None:
    report_dir = tmp_path / "report"
    code = main(["nav", "--config", CONFIG, "--waypoints", LOOP, "--report", str(report_dir),
                 "--set", "nav.pose_source=beacon", "--log-level", "info"])
    assert code == 0
    report = json.loads((report_dir / "report.json").read_text())
    rec = read_recording(report_dir / "run.mcap")
    assert rec.complete
    assert set(rec.channels) >= NAV_TOPICS - {"/camera/image"}  # a beacon run reads no camera frames
    assert rec.channels["/pose/estimate"].schema_name == "foxglove.PoseInFrame"
    offset_ns = int(rec.metadata["huskyloc.clock"]["wall_minus_mono_ns"])

    # every waypoint of the report, in order, with its name, on the route layer
    route = {e["id"]: e for e in rec.messages["/scene/route"][-1].fields["entities"]}
    spots = [(s["pose"]["position"]["x"], s["pose"]["position"]["y"]) for s in route["waypoints"]["spheres"]]
    assert spots == [(w["x_m"], w["y_m"]) for w in report["waypoints"]]
    assert [t["text"] for t in route["waypoints"]["texts"]] == [w["name"] for w in report["waypoints"]]
    reached = [m.fields.get("waypoint") for m in rec.messages["/status"] if m.fields["state"] == "waypoint_reached"]
    assert reached == [i for i, w in enumerate(report["waypoints"]) if w["reached"]]

    # every estimate: as many as the report counts, each where and when estimates.csv has it
    estimates = _rows(report_dir / "estimates.csv")
    recorded = rec.messages["/pose/estimate"]
    assert len(recorded) == len(estimates) == report["estimate_count"]
    for row, message in zip(estimates, recorded, strict=True):
        position = message.fields["pose"]["position"]
        assert position["x"] == pytest.approx(float(row["x_m"]), abs=2e-6)  # the CSV keeps 6 decimals
        assert position["y"] == pytest.approx(float(row["y_m"]), abs=2e-6)
        assert message.log_time_ns - offset_ns == pytest.approx(float(row["t_mono_s"]) * 1e9, abs=2e3)

    # the belief per tick and the true track, on the same clock as route.csv
    ticks = [r for r in _rows(report_dir / "route.csv") if r["est_x_m"]]
    belief = rec.messages["/pose/belief"]
    assert len(belief) == len(ticks)
    assert belief[-1].log_time_ns - offset_ns == pytest.approx(float(ticks[-1]["t_mono_s"]) * 1e9, abs=2e3)
    # the true track: each fix the recorder saw at a tick, once (it also polls at each estimate)
    true_s = [float(line.split()[0]) for line in (report_dir / "true.tum").read_text().splitlines()]
    truth_s = [(m.log_time_ns - offset_ns) / 1e9 for m in rec.messages["/pose/truth"]]
    assert len(true_s) - report["estimate_count"] <= len(truth_s) <= len(true_s)
    assert all(min(abs(t - u) for u in true_s) < 2e-6 for t in truth_s[:: max(1, len(truth_s) // 50)])
    assert rec.count("/map") == rec.count("/map/inflated") == 1
    tf = [(m.fields["parent_frame_id"], m.fields["child_frame_id"]) for m in rec.messages["/tf"]]
    assert tf[0] == ("base_link", "camera") and tf.count(("map", "base_link")) == len(belief)
    driven = {e["id"].split("/")[0] for m in rec.messages["/scene/driven"] for e in m.fields["entities"]}
    assert driven == {"driven_true", "driven_estimated"}
    logs = [m.fields["message"] for m in rec.messages["/log"]]
    assert any(line.startswith("nav.ready ") for line in logs)
    stamps = [m.log_time_ns for m in rec.messages["/pose/belief"]]
    assert stamps == sorted(stamps)


def test_record_off_writes_no_recording(tmp_path: Path) -> None:
    route = tmp_path / "one.yaml"
    route.write_text(yaml.safe_dump({"frame": "map", "mode": "loop", "loops": 1,
                                     "waypoints": [{"x_m": 6.2, "y_m": 3.4, "name": "living"}]}))
    assert main(["nav", "--config", CONFIG, "--waypoints", str(route), "--report", str(tmp_path / "r"),
                 "--set", "nav.pose_source=beacon", "--set", "view.record=false", "--log-level", "warning"]) == 0
    assert (tmp_path / "r" / "report.json").is_file()
    assert not (tmp_path / "r" / "run.mcap").exists()


@pytest.fixture(scope="module")
def apartment_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A closed-form ONNX model for the apartment: the localiser runs (frames are read and
    shown), its estimates are not the point."""
    from huskyloc.dataset import read_dataset
    from huskyloc.model_meta import ModelMetadata, PoseBounds
    from huskyloc.preprocess import Preprocessing
    from huskyloc.train.export import training_maps

    root = tmp_path_factory.mktemp("view-model")
    assert main(["sim", "sample", "--config", CONFIG, "--samples", "4", "--out", str(root / "ds"), "--seed", "5",
                 "--size", "64x48", "--log-level", "warning"]) == 0
    dataset = read_dataset(root / "ds")
    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32),
                         bounds=PoseBounds(*dataset.bounds()), dataset_name=dataset.name,
                         maps=training_maps([str(dataset.root)]))
    return mean_pool_model(root / "model.onnx", meta)


@pytest.mark.timeout(240)
def test_a_running_nav_is_watched_live_by_an_independent_client(apartment_model: Path, tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    report_dir = tmp_path / "report"
    proc = subprocess.Popen(
        [sys.executable, "-m", "huskyloc", "nav", "--config", CONFIG, "--waypoints", LOOP, "--report", str(report_dir),
         "--set", "nav.pose_source=localiser", "--set", f"localiser.model={apartment_model}",
         "--set", "localiser.warmup_runs=0", "--set", "camera.width=64", "--set", "camera.height=48",
         "--set", "nav.step_m=0.2", "--set", "nav.max_iterations=50", "--set", "nav.waypoint_timeout_s=600",
         "--set", "sim.realtime_factor=1", "--view", "127.0.0.1:0", "--log-level", "info"],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    try:
        url = view_url_from(proc, lines)
        drain = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)  # type: ignore[arg-type]
        drain.start()
        session = collect_live(url, timeout_s=150.0, want_topics=NAV_TOPICS)
        assert session.subprotocol == "foxglove.sdk.v1"
        assert session.server_info["name"] == "huskyloc nav"
        assert set(session.channels) >= NAV_TOPICS
        missing = NAV_TOPICS - {t for t, ms in session.messages.items() if ms}
        assert not missing, f"no message on {sorted(missing)}"
        assert session.messages["/camera/image"][0].fields["format"] == "jpeg"
        assert session.messages["/map"][0].fields["frame_id"] == "map"
        assert session.messages["/status"][0].fields["verb"] == "nav"
        belief = session.messages["/pose/belief"][0].fields["pose"]["position"]
        assert math.isfinite(belief["x"]) and math.isfinite(belief["y"])
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    finally:
        reap(proc)
    assert proc.returncode == 0, "".join(lines[-30:])
    rec = read_recording(report_dir / "run.mcap")
    assert rec.complete and rec.count("/camera/image") >= 1
