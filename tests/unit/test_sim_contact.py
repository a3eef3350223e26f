"""The simulated robot against an obstacle: blocked wheels, slipping wheels (``sim.wheel_slip``)
and the ``sim.contact`` episodes the simulator logs (issue 10 §1)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from structlog.testing import capture_logs

from drivers.sim.robot import Kinematics
from drivers.sim.world import SimWorld, WorldOptions, open_world
from drivers.types import ZERO_COMMAND, VelocityCommand

CABIN = Path(__file__).resolve().parents[2] / "config" / "worlds" / "cabin.yaml"
FACING_STOOLS = (3.0, 4.2, -math.pi / 2)  # 0.5 m in front of the kitchen stools


@contextmanager
def world(slip: bool) -> Iterator[tuple[SimWorld, list[VelocityCommand]]]:
    options = WorldOptions(realtime_factor=0.0, kinematics=Kinematics(odometry_noise=0.0, wheel_slip=slip),
                           start=FACING_STOOLS)
    sim = open_world(CABIN, options)
    command = [ZERO_COMMAND]
    sim.attach_command_source(lambda: command[0])
    try:
        yield sim, command
    finally:
        sim.close()


def drive(sim: SimWorld, command: list[VelocityCommand], value: VelocityCommand, seconds: float) -> None:
    command[0] = value
    sim.clock.sleep(seconds)


@pytest.mark.parametrize("slip", [False, True])
def test_pushing_into_an_obstacle(slip: bool) -> None:
    with world(slip) as (sim, command), capture_logs() as logs:
        robot = sim.robot
        drive(sim, command, VelocityCommand(0.4, 0.0), 2.5)  # 0.57 m to the stools
        assert robot.blocked and robot.linear_mps == 0.0
        pinned_y = robot.pose.y_m
        odom_before = robot.odom
        drive(sim, command, VelocityCommand(0.4, 0.0), 0.5)
        assert robot.pose.y_m == pytest.approx(pinned_y, abs=1e-3)  # the body stays put
        odom_moved_m = math.hypot(robot.odom.x_m - odom_before.x_m, robot.odom.y_m - odom_before.y_m)
        if slip:  # the wheels turn at the command and the encoders count it
            assert robot.wheel_linear_mps == pytest.approx(0.4)
            assert odom_moved_m == pytest.approx(0.2, abs=0.01)
        else:  # blocked wheels: nothing turns, nothing is counted
            assert robot.wheel_linear_mps == 0.0 and odom_moved_m == 0.0
        assert not robot.contact_episodes and robot.open_episode_s is not None
        t_stop = sim.clock.monotonic()
        drive(sim, command, ZERO_COMMAND, 0.5)
    [episode] = robot.contact_episodes
    assert episode.hits and all(h.startswith("stool") for h in episode.hits)
    assert episode.t_start_s + episode.duration_s == pytest.approx(t_stop, abs=0.011)
    assert 0.5 < episode.duration_s < 1.5 and episode.commanded_mps == pytest.approx(0.4)
    [event] = [e for e in logs if e["event"] == "sim.contact"]
    assert event["duration_s"] == pytest.approx(episode.duration_s, abs=1e-3)
    assert event["t_s"] == pytest.approx(episode.t_start_s, abs=1e-3)
    assert event["commanded_mps"] == pytest.approx(0.4) and event["wheel_slip"] is slip


def test_backing_away_ends_the_episode_and_frees_the_wheels() -> None:
    with world(True) as (sim, command):
        robot = sim.robot
        drive(sim, command, VelocityCommand(0.4, 0.0), 2.5)
        assert robot.blocked
        drive(sim, command, VelocityCommand(-0.2, 0.0), 1.0)
        assert not robot.blocked and robot.open_episode_s is None and len(robot.contact_episodes) == 1
        assert robot.wheel_linear_mps == pytest.approx(robot.linear_mps)  # free again: wheels = body
        assert robot.linear_mps == pytest.approx(-0.2)
