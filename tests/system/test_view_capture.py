"""``huskyloc capture`` in the simulated cabin writes ``session-N.mcap`` into the dataset, one per
session, read back with the ``mcap`` reader library: every sample of poses.csv appears as a
captured position, with camera frames, the beacon track, the map and the log."""

from __future__ import annotations

from pathlib import Path

import pytest

from huskyloc.cli import main
from huskyloc.dataset import read_dataset
from huskyloc.view.readback import read_recording

SMALL = ["--set", "camera.width=64", "--set", "camera.height=48", "--set", "capture.seed=3"]


@pytest.mark.timeout(180)
def test_each_session_writes_its_recording_with_every_sample(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    assert main(["capture", "--mode", "random-walk", "--samples", "15", "--out", str(out), *SMALL,
                 "--log-level", "info"]) == 0
    assert main(["capture", "--mode", "random-walk", "--samples", "5", "--out", str(out), *SMALL,
                 "--set", "view.record=false", "--log-level", "warning"]) == 0
    assert main(["capture", "--mode", "random-walk", "--samples", "10", "--out", str(out), *SMALL,
                 "--log-level", "warning"]) == 0
    assert sorted(p.name for p in out.glob("*.mcap")) == ["session-0.mcap", "session-2.mcap"]
    assert main(["dataset", "check", str(out)]) == 0  # the recordings do not disturb the dataset
    rows = read_dataset(out).rows
    for session, expected in ((0, 15), (2, 10)):
        rec = read_recording(out / f"session-{session}.mcap")
        assert rec.complete
        assert rec.metadata["huskyloc.run"]["verb"] == "capture"
        mine = [r for r in rows if r.session == session]
        assert len(mine) == expected
        spheres = [s["pose"]["position"] for m in rec.messages["/scene/samples"] for e in m.fields["entities"]
                   for s in e["spheres"]]
        assert len(spheres) == expected
        for row, point in zip(mine, spheres, strict=True):  # in order, where poses.csv has them
            assert point["x"] == pytest.approx(row.x_m, abs=2e-6) and point["y"] == pytest.approx(row.y_m, abs=2e-6)
        assert rec.count("/camera/image") >= 1 and rec.count("/pose/truth") >= expected
        assert rec.count("/map") == rec.count("/map/inflated") == 1
        assert rec.messages["/status"][-1].fields["samples"] == expected
    first = read_recording(out / "session-0.mcap")
    assert any(m.fields["message"].startswith("capture.started") for m in first.messages["/log"])
