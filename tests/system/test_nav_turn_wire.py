"""Turns in place checked against the map (DESIGN.md §8.4, huskyloc/safety/turning.py) on the
path a robot takes: the real ``A200Base`` and ``MarvelmindBeacon`` over ptys, the simulated
cabin behind them in real time, ``huskyloc nav`` opening them from its config.

The robot starts where the paper's mode once stopped beside the living room's plant (centre
0.82 m away, its rear-right corner 0.4 m from it), facing the corridor door. The next waypoint
lies behind it: the turn towards the plan's first vertex swings that corner through the plant.
The navigator must make room first (here: on through the door, where it can turn), plan again
from there and turn; the world reports any contact. (Before the replan, the robot drove from
there straight at the first vertex of the old plan, past the armchair's corner, and a noisy
beacon put the body's front corner into it on one CI run: the step's end was checked by the
corridor's disc, not the body. Both are fixed: ``TurnCheck.move_free`` and the replan.)
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from helpers.serial_cabin import serial_cabin
from huskyloc.cli import main

#: x, y (m), yaw (deg) beside the plant at (6.55, 8.05), r 0.3 m, facing the door to the north
START = "sim.start=[5.774, 8.30, 99.6]"


@pytest.mark.timeout(240)
def test_a_turn_beside_the_plant_makes_room_first_over_the_serial_drivers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    route = tmp_path / "route.yaml"
    route.write_text("waypoints:\n  - {x_m: 5.2, y_m: 6.0, name: living-east}\n")
    with serial_cabin(tmp_path, [START]) as (sets, world, _offset_s, _occupancy):
        hits: list[list[str]] = []
        world.add_collision_listener(hits.append)
        code = main(["nav", *[item for s in sets for item in ("--set", s)], "--set", "nav.pose_source=beacon",
                     "--waypoints", str(route), "--report", str(tmp_path / "report"), "--log-level", "info"])
    err = capsys.readouterr().err
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert code == 0, report["stopped"]
    assert report["reached"] == 1
    assert hits == []
    events = [json.loads(line) for line in err.splitlines() if line.startswith("{")]
    names = [e["event"] for e in events]
    assert "nav.turn_refused" in names
    assert "nav.move_off" in names  # made room, then turned
    # and planned again from there: the leg from where it moved to was never planned
    assert any(e["event"] == "nav.replan" and e["reason"].startswith("moved off") for e in events)
