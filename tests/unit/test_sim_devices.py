"""Sim base kinematics, collision stop, command timeout in sim time, beacon noise statistics,
camera timestamps, and seeds that reproduce a run. All in stepped time (realtime_factor 0)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from drivers.errors import EStopLatchedError
from drivers.sim.devices import SimBase, SimBeacon, SimCamera
from drivers.sim.robot import Kinematics
from drivers.sim.spec import parse_world
from drivers.sim.world import SimWorld, WorldOptions, open_world
from drivers.types import BeaconFix
from helpers.worlds import CRATE_ROOM

ROOM = CRATE_ROOM


def _world(*, seed: int = 0, noise: float = 0.0, **kin: float) -> SimWorld:
    kinematics = Kinematics(odometry_noise=noise, **kin)
    return open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=0, seed=seed,
                                                                  kinematics=kinematics))


@pytest.fixture
def world() -> Iterator[SimWorld]:
    w = _world()
    yield w
    w.close()


def _drive(base: SimBase, linear: float, angular: float, duration_s: float, period_s: float = 0.05) -> None:
    for _ in range(round(duration_s / period_s)):
        base.set_velocity(linear, angular)
        base.clock.sleep(period_s)


def test_straight_line_with_acceleration_limit(world: SimWorld) -> None:
    with SimBase(world) as base:
        _drive(base, 0.5, 0.0, 0.2)
        # 1 m/s² limit: after 0.2 s the speed is 0.2 m/s, not 0.5
        assert base.odometry().linear_mps == pytest.approx(0.2, abs=0.011)
        _drive(base, 0.5, 0.0, 2.8)
        truth = world.ground_truth()
        # 0.125 m while accelerating to 0.5 m/s over 0.5 s, then 2.5 s at 0.5 m/s
        assert truth.x_m - 2.0 == pytest.approx(0.125 + 1.25, abs=0.02)
        assert truth.y_m == pytest.approx(3.0, abs=1e-9) and truth.yaw_rad == pytest.approx(0.0, abs=1e-9)
        odom = base.odometry()
        assert odom.x_m == pytest.approx(truth.x_m - 2.0, abs=1e-9)  # noise-free odometry is exact
        assert odom.t_mono_s == pytest.approx(base.clock.monotonic(), abs=0.011)


def test_turning_on_the_spot(world: SimWorld) -> None:
    with SimBase(world) as base:
        _drive(base, 0.0, 1.0, math.pi / 2 + 1.0 / 3.0)  # 1/3 s of spin-up at 3 rad/s²
        truth = world.ground_truth()
        assert truth.yaw_rad == pytest.approx(math.pi / 2 + 1.0 / 6.0, abs=0.03)
        assert (truth.x_m, truth.y_m) == pytest.approx((2.0, 3.0), abs=1e-9)


def test_command_timeout_stops_the_robot_in_sim_time(world: SimWorld) -> None:
    with SimBase(world, cmd_timeout_s=0.25) as base:
        _drive(base, 0.5, 0.0, 1.0)
        x_at_silence = world.ground_truth().x_m
        base.clock.sleep(5.0)  # nobody renews the command
        travelled = world.ground_truth().x_m - x_at_silence
        # at most the timeout at full speed, plus braking from 0.5 m/s at 1 m/s²
        assert travelled <= 0.5 * 0.26 + 0.5 * 0.5 ** 2 / 1.0 + 0.01
        assert base.odometry().linear_mps == 0.0
        assert world.ground_truth().x_m == pytest.approx(x_at_silence + travelled)


def test_collision_stops_latches_and_reports(world: SimWorld) -> None:
    with SimBase(world) as base:
        with pytest.raises(EStopLatchedError):
            _drive(base, 1.0, 0.0, 12.0)  # straight at the crate (x 7.7..8.3)
        base.clock.sleep(1.0)
        truth = world.ground_truth()
        front_m = truth.x_m + world.spec.robot.length_m / 2
        assert 7.6 < front_m <= 7.7  # stopped short of the crate, never inside it
        assert not world.checker.collides(truth.x_m, truth.y_m, truth.yaw_rad)
        status = base.status()
        assert status.collision and status.estop_latched and not status.ok_to_move
        assert base.estop_reason == "collision"
        with pytest.raises(EStopLatchedError):
            base.set_velocity(0.3, 0.0)
        base.release_estop()
        _drive(base, -0.3, 0.0, 1.0)  # backing away works
        assert world.ground_truth().x_m < truth.x_m - 0.1
        assert not base.status().collision and not base.estop_latched


def test_odometry_noise_drifts_but_stays_close() -> None:
    with _world(noise=0.02) as world, SimBase(world) as base:
        _drive(base, 0.5, 0.5, 8.0)
        truth, odom = world.ground_truth(), base.odometry()
        start = (2.0, 3.0)
        # odometry is in the odom frame (starts at 0, 0, 0 at the start pose, yaw 0)
        err = math.hypot(odom.x_m - (truth.x_m - start[0]), odom.y_m - (truth.y_m - start[1]))
        assert 0.0 < err < 0.3
        left, right = base.wheel_travel_m()
        assert right > left > 0  # turning left: the right wheel travels further


def test_beacon_noise_rate_and_latency(world: SimWorld) -> None:
    fixes: list[BeaconFix] = []
    with SimBeacon(world, noise_m=0.02, rate_hz=16.0, latency_s=0.05, heading_noise_deg=2.0) as beacon:
        beacon.add_listener(lambda p: fixes.append(p) if isinstance(p, BeaconFix) else None)
        world.clock.sleep(40.0)
        assert beacon.latest(0.2) is not None
    assert len(fixes) == pytest.approx(40 * 16, abs=2)
    xy = np.array([[f.x_m, f.y_m] for f in fixes])
    assert xy.mean(axis=0) == pytest.approx([2.0, 3.0], abs=0.004)
    assert xy.std(axis=0) == pytest.approx([0.02, 0.02], rel=0.12)
    headings = np.array([f.heading_rad for f in fixes])
    assert np.degrees(headings.std()) == pytest.approx(2.0, rel=0.15)
    assert all(f.t_mono_s - f.t_device_s == pytest.approx(0.05) for f in fixes if f.t_device_s is not None)
    gaps = np.diff([f.t_device_s for f in fixes if f.t_device_s is not None])
    assert gaps == pytest.approx(np.full(len(gaps), 1 / 16))


def test_beacon_reports_the_moving_pose_with_mount_offset(world: SimWorld) -> None:
    with SimBase(world) as base, SimBeacon(world, noise_m=0.0, heading_noise_deg=0.0, latency_s=0.1,
                                           mount_offset_m=(-0.2, 0.0)) as beacon:
        _drive(base, 0.0, 0.8, 1.0)
        _drive(base, 0.5, 0.0, 1.0)
        fix = beacon.latest(0.5)
        assert fix is not None and fix.t_device_s is not None
        truth = world.pose_at(fix.t_device_s)
        assert fix.x_m == pytest.approx(truth.x_m - 0.2 * math.cos(truth.yaw_rad), abs=1e-6)
        assert fix.y_m == pytest.approx(truth.y_m - 0.2 * math.sin(truth.yaw_rad), abs=1e-6)
        assert fix.heading_rad == pytest.approx(truth.yaw_rad, abs=1e-6)
        # the fix describes where the robot was latency_s ago, not where it is now
        assert world.ground_truth().x_m - truth.x_m > 0.01


def test_latest_is_none_when_stale(world: SimWorld) -> None:
    with SimBeacon(world, rate_hz=2.0, latency_s=0.0) as beacon:
        world.clock.sleep(0.01)
        assert beacon.latest(0.1) is not None
        world.clock.sleep(0.3)
        assert beacon.latest(0.1) is None  # the next fix is not due until t = 0.5


def test_same_seed_same_run_other_seed_other_run() -> None:
    def run(seed: int) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        with _world(seed=seed, noise=0.01) as world, SimBase(world) as base, SimBeacon(world) as beacon:
            beacon.add_listener(lambda p: out.append((p.x_m, p.y_m)))
            _drive(base, 0.4, 0.2, 3.0)
            odom = base.odometry()
            out.append((odom.x_m, odom.y_m))
        return out

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_camera_frames_on_the_sim_clock(world: SimWorld) -> None:
    with SimCamera(world, width=32, height=24, fps=10.0) as camera:
        world.clock.sleep(0.35)
        first = camera.read()
        assert first.t_mono_s == pytest.approx(0.3) and first.seq == 0
        second = camera.read()  # waits for the next frame on the sim clock
        assert second.t_mono_s == pytest.approx(0.4) and second.seq == 1
        assert world.clock.monotonic() == pytest.approx(0.4)
        world.clock.sleep(1.0)
        third = camera.read()
        assert third.t_mono_s == pytest.approx(1.4) and camera.frames_dropped == 9
        assert third.image_bgr.shape == (24, 32, 3) and third.image_bgr.dtype == np.uint8


@pytest.mark.timeout(30)
def test_realtime_factor_runs_the_physics_on_its_own() -> None:
    kinematics = Kinematics(odometry_noise=0.0)
    # a long command timeout: on a loaded host the renewals may come late in real time
    with open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=5.0, kinematics=kinematics)) as world, \
            SimBase(world, cmd_timeout_s=2.0) as base, SimBeacon(world, latency_s=0.0) as beacon:
        t0 = world.clock.monotonic()
        _drive(base, 0.5, 0.0, 3.0)  # 3 sim seconds, about 0.6 s of real time
        moved = world.ground_truth().x_m - 2.0
        elapsed_s = world.clock.monotonic() - t0
        assert elapsed_s >= 3.0 - 1e-6  # sleeps are never short; they may be long on a busy host
        assert 0.5 < moved <= 0.5 * elapsed_s + 1e-6
        fix = beacon.latest(0.5)  # published by the physics ticker, nobody stepped it
        assert fix is not None and fix.x_m == pytest.approx(world.ground_truth().x_m, abs=0.15)
