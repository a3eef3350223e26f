"""Random and coverage-seeking walks on a real occupancy map, driven through a unicycle
integrator: never into inflated obstacles, explores, backs off and latches on collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.geometry import Pose2D, wrap_angle
from drivers.types import VelocityCommand
from huskyloc.capture.coverage import CoverageGrid
from huskyloc.capture.walker import RandomWalker, WalkParams, WalkState
from huskyloc.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from huskyloc.safety import MapGuard

RES_M = 0.05
INFLATION_M = 0.5


def room() -> OccupancyMap:
    """A 10 x 6 m room (walls on the map edge), a 1 x 1 m box and an unknown patch."""
    grid = np.full((120, 200), FREE, dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    grid[70:90, 50:70] = OCCUPIED  # the box: x 2.5..3.5, y 1.5..2.5
    grid[5:25, 150:180] = UNKNOWN  # x 7.5..9.0, y 4.75..5.75
    return OccupancyMap(grid=grid, resolution_m=RES_M)


def make(coverage_seeking: bool = False, seed: int = 1) -> tuple[MapGuard, RandomWalker, CoverageGrid]:
    guard = MapGuard(room(), INFLATION_M, accel_mps2=1.0, reaction_s=0.25)
    grid = CoverageGrid(guard.free_map, 0.5, 8)
    params = WalkParams(coverage_seeking=coverage_seeking)
    return guard, RandomWalker(guard, params, np.random.default_rng(seed), grid), grid


def integrate(pose: Pose2D, command: VelocityCommand, dt_s: float) -> Pose2D:
    yaw = pose.yaw_rad + command.angular_radps * dt_s
    return Pose2D(pose.x_m + command.linear_mps * math.cos(yaw) * dt_s,
                  pose.y_m + command.linear_mps * math.sin(yaw) * dt_s, wrap_angle(yaw))


def drive(walker: RandomWalker, guard: MapGuard, grid: CoverageGrid, seconds: float,
          start: Pose2D | None = None) -> list[Pose2D]:
    pose, dt_s, path = start or Pose2D(1.0, 1.0, 0.0), 1.0 / 30.0, []
    last_sample = pose
    for i in range(int(seconds / dt_s)):
        command = guard.limit(pose, walker.step(pose, i * dt_s))
        pose = integrate(pose, command, dt_s)
        path.append(pose)
        if pose.distance_to(last_sample) > 0.1 or pose.turn_to(last_sample) > math.radians(10):
            grid.add(pose)
            last_sample = pose
    return path


@pytest.mark.parametrize("coverage_seeking", [False, True])
def test_walk_stays_in_free_space_and_explores(coverage_seeking: bool) -> None:
    guard, walker, grid = make(coverage_seeking)
    path = drive(walker, guard, grid, 240.0)
    free = guard.free_map
    assert all(free.is_free(p.x_m, p.y_m) for p in path)
    xs, ys = np.array([p.x_m for p in path]), np.array([p.y_m for p in path])
    assert xs.max() - xs.min() > 2.0 and ys.max() - ys.min() > 1.0  # it went places
    assert grid.coverage() > 0.08
    assert walker.collisions == 0 and walker.state is not WalkState.STUCK


def test_coverage_walk_covers_more_than_random() -> None:
    results = {}
    for seeking in (False, True):
        values = []
        for seed in (1, 2, 3):
            guard, walker, grid = make(seeking, seed)
            drive(walker, guard, grid, 400.0)
            values.append(grid.coverage())
        results[seeking] = float(np.mean(values))
    assert results[True] > results[False]


def test_guard_blocks_translation_towards_obstacles_but_not_rotation() -> None:
    guard = MapGuard(room(), INFLATION_M, accel_mps2=1.0, reaction_s=0.25)
    facing_box = Pose2D(1.85, 2.0, 0.0)  # inflated box edge at x = 2.0
    limited = guard.limit(facing_box, VelocityCommand(0.4, 0.3))
    assert limited == VelocityCommand(0.0, 0.3)
    away = Pose2D(1.85, 2.0, math.pi)
    assert guard.limit(away, VelocityCommand(0.4, 0.0)) == VelocityCommand(0.4, 0.0)
    assert guard.limit(facing_box, VelocityCommand(-0.4, 0.0)) == VelocityCommand(-0.4, 0.0)
    # faster needs more room: stopping distance grows with speed
    assert guard.stopping_m(1.0) > guard.stopping_m(0.4)
    assert not guard.allows(Pose2D(1.2, 2.0, 0.0), 1.0) and guard.allows(Pose2D(1.2, 2.0, 0.0), 0.2)


def test_guard_lets_a_robot_inside_the_band_escape_only_outwards() -> None:
    guard = MapGuard(room(), INFLATION_M, accel_mps2=1.0, reaction_s=0.25)
    inside = Pose2D(2.2, 2.0, 0.0)  # 0.3 m from the box, inside the 0.5 m band
    assert not guard.is_free(inside.x_m, inside.y_m)
    assert not guard.allows(inside, 0.2)  # towards the box
    assert guard.allows(Pose2D(2.2, 2.0, math.pi), 0.2)  # away from it


def test_walker_escapes_from_the_band() -> None:
    guard, walker, grid = make()
    path = drive(walker, guard, grid, 20.0, start=Pose2D(2.2, 2.0, 0.0))
    assert guard.is_free(path[-1].x_m, path[-1].y_m)
    assert all(room().is_free(p.x_m, p.y_m) for p in path)


def test_collision_backs_off_then_turns_away() -> None:
    guard, walker, _ = make()
    pose = Pose2D(1.0, 2.0, 0.0)
    for i in range(30):  # settle into a straight leg
        pose = integrate(pose, guard.limit(pose, walker.step(pose, i / 30)), 1 / 30)
    yaw_before = pose.yaw_rad
    command = walker.step(pose, 1.0, collision=True)
    assert walker.state is WalkState.BACKOFF and command.linear_mps < 0
    start = pose
    for i in range(300):
        command = guard.limit(pose, walker.step(pose, 1.0 + i / 30))
        pose = integrate(pose, command, 1 / 30)
        if walker.state is WalkState.STRAIGHT:
            break
    assert walker.state is WalkState.STRAIGHT
    assert 0.25 <= start.distance_to(pose) <= 0.45
    assert abs(wrap_angle(pose.yaw_rad - yaw_before)) >= math.radians(85)


def test_repeated_collisions_latch() -> None:
    _guard, walker, _ = make()
    pose = Pose2D(1.0, 2.0, 0.0)
    for _ in range(3):
        walker.step(pose, 0.0, collision=True)
    assert walker.collision_latched
    assert walker.step(pose, 1.0) == VelocityCommand(0.0, 0.0)


def test_collisions_far_apart_do_not_latch_but_pinned_ones_do_under_pose_noise() -> None:
    """The latch window is net displacement from each collision (not a path length that 2 cm
    of pose noise inflates by about a metre every 2 s)."""
    _guard, walker, _ = make()
    rng = np.random.default_rng(5)

    def noisy(x_m: float, y_m: float) -> Pose2D:
        return Pose2D(x_m + float(rng.normal(0, 0.02)), y_m + float(rng.normal(0, 0.02)), 0.0)

    for i, x_m in enumerate((1.0, 3.5, 6.0)):  # 2.5 m apart: each is forgotten before the next
        for k in range(60):
            walker.step(noisy(x_m, 2.0), i * 10 + k / 30)
        walker.step(noisy(x_m, 2.0), i * 10 + 2.0, collision=True)
    assert walker.collisions == 3 and not walker.collision_latched
    _guard, walker, _ = make()
    for i in range(3):  # the same spot, two seconds of noise between the collisions
        for k in range(60):
            walker.step(noisy(2.0, 2.0), i * 10 + k / 30)
        walker.step(noisy(2.0, 2.0), i * 10 + 2.0, collision=True)
    assert walker.collision_latched


def test_walker_with_nowhere_to_go_is_stuck_and_still() -> None:
    grid = np.full((20, 20), OCCUPIED, dtype=np.int8)
    grid[9:11, 9:11] = FREE
    guard = MapGuard(OccupancyMap(grid=grid, resolution_m=RES_M), 0.0, accel_mps2=1.0, reaction_s=0.25)
    walker = RandomWalker(guard, WalkParams(), np.random.default_rng(0))
    assert walker.step(Pose2D(0.5, 0.5, 0.0), 0.0) == VelocityCommand(0.0, 0.0)
    assert walker.state is WalkState.STUCK


def test_coverage_grid_counts_and_fraction() -> None:
    free = room().inflate(INFLATION_M)
    grid = CoverageGrid(free, 0.5, 4)
    assert grid.coverage() == 0.0
    grid.add(Pose2D(1.0, 1.0, 0.1))
    grid.add(Pose2D(1.1, 1.1, 0.2))
    grid.add(Pose2D(1.1, 1.1, math.pi))
    assert grid.samples == 3
    assert grid.coverage() == pytest.approx(2 / grid.total_cells)
    assert grid.yaw_bin(-math.pi + 1e-9) == 0 and grid.yaw_bin(math.pi - 1e-9) == 3
