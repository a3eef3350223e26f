"""The capture daemon's loop and safety rules on scripted hardware stand-ins.

One scripted clock drives everything: each camera read advances it to the next 1/30 s frame,
stepping a unicycle at 100 Hz with whatever the base's contract says the wire carries
(``current_command()``), and the beacon publishes a fix of the true pose every 1/16 s. Every
wire command is recorded with its time, so the safety rules are checked on what the motors
would have received.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest

from drivers.contracts import Base, Beacon, Camera
from drivers.errors import DeviceTimeoutError
from drivers.geometry import Pose2D, wrap_angle
from drivers.types import BaseStatus, BeaconFix, Frame, Odometry, VelocityCommand
from helpers import ScriptedClock
from huskyloc.capture.daemon import CaptureDaemon, CaptureLimits, CaptureSafetyStopError
from huskyloc.capture.session import capture_session
from huskyloc.config import Config, load_config
from huskyloc.dataset import read_dataset
from huskyloc.devices import Devices
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.teleop.control import TeleopState
from huskyloc.teleop.inputs import TeleopInput

PHYSICS_S = 0.01
FRAME_S = 1.0 / 30.0
FIX_S = 1.0 / 16.0


@dataclass
class ScriptWorld:
    occupancy: OccupancyMap
    pose: Pose2D = field(default_factory=lambda: Pose2D(1.0, 1.0, 0.0))
    #: the one clock: sleeping on it steps this world's physics
    clock: ScriptedClock = field(default_factory=lambda: ScriptedClock(100.0, step_s=PHYSICS_S))
    beacon_silent: Callable[[float], bool] = lambda t: False
    wire: list[tuple[float, VelocityCommand]] = field(default_factory=list)
    base: ScriptBase | None = None
    beacon: ScriptBeacon | None = None
    on_step: list[Callable[[float], None]] = field(default_factory=list)
    next_fix_s: float = 100.0
    blocked: bool = False
    #: what the wheels turn at (the encoders' speed): zero while blocked
    velocity: VelocityCommand = field(default_factory=VelocityCommand)
    collision_times: list[float] = field(default_factory=list)
    #: physics steps spent pinned against an obstacle
    blocked_times: list[float] = field(default_factory=list)
    #: fixes reach the beacon this late (a loaded machine, a slow serial line)
    fix_delay_s: float = 0.0
    _late_fixes: list[tuple[float, Pose2D]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.clock.on_step.append(self._step)

    @property
    def now_s(self) -> float:
        return self.clock.now_s

    def advance_to(self, t_s: float) -> None:
        self.clock.advance_to(t_s)

    def _step(self, dt_s: float) -> None:
        command = self.base.current_command() if self.base else VelocityCommand()
        self.wire.append((self.now_s, command))
        yaw = wrap_angle(self.pose.yaw_rad + command.angular_radps * dt_s)
        candidate = Pose2D(self.pose.x_m + command.linear_mps * math.cos(yaw) * dt_s,
                           self.pose.y_m + command.linear_mps * math.sin(yaw) * dt_s, yaw)
        if self.occupancy.clearance_m(candidate.x_m, candidate.y_m) < 0.3:  # a 0.3 m round robot
            if not self.blocked and self.base is not None:
                self.collision_times.append(self.now_s)
                self.base.latch("collision")
            self.blocked = True
            self.blocked_times.append(self.now_s)
            self.velocity = VelocityCommand()
        else:
            self.blocked = False
            self.pose = candidate
            self.velocity = command
        while self.next_fix_s <= self.now_s + 1e-9:
            if self.beacon is not None and not self.beacon_silent(self.next_fix_s):
                self._late_fixes.append((self.next_fix_s, self.pose))
            self.next_fix_s += FIX_S
        while self._late_fixes and self._late_fixes[0][0] + self.fix_delay_s <= self.now_s + 1e-9:
            t_fix_s, pose = self._late_fixes.pop(0)
            assert self.beacon is not None
            self.beacon.publish_fix(pose, t_fix_s)
        for hook in self.on_step:
            hook(self.now_s)


class ScriptBase(Base):
    def __init__(self, world: ScriptWorld, clock: ScriptedClock) -> None:
        super().__init__(cmd_timeout_s=0.25, clock=clock)
        self.world = world
        self.hardware_estop = False
        self.stops = 0

    def latch(self, reason: str) -> None:
        self._latch_estop(reason)

    def stop(self) -> None:
        self.stops += 1
        super().stop()

    def odometry(self) -> Odometry:
        p = self.world.pose
        v = self.world.velocity
        return Odometry(p.x_m, p.y_m, p.yaw_rad, self.world.now_s, v.linear_mps, v.angular_radps)

    def status(self) -> BaseStatus:
        return BaseStatus(connected=True, estop=self.hardware_estop, estop_latched=self.estop_latched,
                          collision=self.world.blocked)

    def _close(self) -> None:
        pass


class ScriptBeacon(Beacon):
    noise_m = 0.0
    rng = np.random.default_rng(0)

    def publish_fix(self, pose: Pose2D, t_s: float) -> None:
        dx, dy = self.rng.normal(0.0, self.noise_m, 2) if self.noise_m else (0.0, 0.0)
        self._publish(BeaconFix(pose.x_m + dx, pose.y_m + dy, 0.0, pose.yaw_rad, True, 5, t_s, t_s))

    def _close(self) -> None:
        pass


class ScriptCamera(Camera):
    def __init__(self, world: ScriptWorld, clock: ScriptedClock, fail_after: int | None = None) -> None:
        super().__init__(clock=clock)
        self.world = world
        self.seq = itertools.count()
        self.fail_after = fail_after

    def _grab(self, timeout_s: float) -> Frame | None:
        seq = next(self.seq)
        if self.fail_after is not None and seq >= self.fail_after:
            raise RuntimeError("camera exploded")
        t_frame = (math.floor(self.world.now_s / FRAME_S + 1e-9) + 1) * FRAME_S
        self.world.advance_to(t_frame)
        image = np.full((12, 16, 3), seq % 255, dtype=np.uint8)
        return Frame(image_bgr=image, t_mono_s=t_frame, seq=seq)

    def _close(self) -> None:
        pass


def room() -> OccupancyMap:
    grid = np.full((100, 160), FREE, dtype=np.int8)  # 8 x 5 m at 0.05 m
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    grid[40:60, 70:90] = OCCUPIED  # a 1 x 1 m box in the middle
    return OccupancyMap(grid=grid, resolution_m=0.05)


@dataclass
class Rig:
    world: ScriptWorld
    devices: Devices
    config: Config
    base: ScriptBase


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    occupancy = room()
    map_path = occupancy.save(tmp_path / "map" / "room.yaml")
    config = load_config(None, [f"map.path={map_path}", "capture.seed=3", "capture.fsync=false",
                                "capture.footprint_radius_m=0.3", "map.inflation_margin_m=0.1"])
    world = ScriptWorld(occupancy)
    clock = world.clock
    base, beacon = ScriptBase(world, clock), ScriptBeacon(clock=clock)
    world.base, world.beacon = base, beacon
    devices = Devices(base=base, beacon=beacon, camera=ScriptCamera(world, clock), clock=clock)
    yield Rig(world, devices, config, base)


def run_capture(rig: Rig, out: Path, *, mode: str = "random-walk", limits: CaptureLimits,
                teleop: TeleopInput | None = None, config: Config | None = None) -> CaptureDaemon:
    with capture_session(config or rig.config, rig.devices, mode=mode, out_dir=out, limits=limits,  # type: ignore[arg-type]
                         teleop_input=teleop) as daemon:
        daemon.run()
    return daemon


def test_random_walk_captures_spaced_samples_in_free_space(rig: Rig, tmp_path: Path) -> None:
    daemon = run_capture(rig, tmp_path / "ds", limits=CaptureLimits(samples=60))
    dataset = read_dataset(tmp_path / "ds")
    assert len(dataset.rows) == 60 and daemon.stats.stop_reason == "samples"
    poses = [Pose2D(r.x_m, r.y_m, r.yaw_rad) for r in dataset.rows]
    for a, b in itertools.pairwise(poses):
        assert a.distance_to(b) > 0.10 or a.turn_to(b) > math.radians(10)
    free = room().inflate(0.4)
    assert all(free.is_free(p.x_m, p.y_m) for p in poses)
    assert all(0.0 <= r.pose_gap_s <= rig.config.pose.max_pose_gap_s for r in dataset.rows)
    session = dataset.manifest["sessions"][-1]
    assert session["stop_reason"] == "samples" and session["samples"] == 60
    assert dataset.manifest["map"]["yaml"] == "map/room.yaml" and (tmp_path / "ds" / "map" / "room.yaml").exists()
    rig.devices.clock.sleep(0.05)  # what the wire carries after the daemon returned
    assert rig.world.wire[-1][1] == VelocityCommand()


def test_camera_frame_poses_carry_the_camera_mounting_offset(rig: Rig, tmp_path: Path) -> None:
    truth: dict[float, Pose2D] = {}
    rig.world.on_step.append(lambda t: truth.__setitem__(round(t, 6), rig.world.pose))
    config = load_config(None, [f"map.path={rig.config.map.path}", "capture.seed=3", "capture.fsync=false",
                                "capture.footprint_radius_m=0.3", "map.inflation_margin_m=0.1",
                                "capture.pose_frame=camera", "pose.camera_offset_m=[0.4, -0.1]"])
    run_capture(rig, tmp_path / "ds", limits=CaptureLimits(samples=20), config=config)
    rows = read_dataset(tmp_path / "ds").rows
    assert len(rows) == 20
    for row in rows:
        camera = truth[round(row.t_mono_s, 6)].offset(0.4, -0.1)  # 0.4 m ahead, 0.1 m to the right
        assert math.hypot(row.x_m - camera.x_m, row.y_m - camera.y_m) < 0.03, (row, camera)
        assert abs(wrap_angle(row.yaw_rad - camera.yaw_rad)) < math.radians(2.0)


def test_second_run_adds_a_session(rig: Rig, tmp_path: Path) -> None:
    run_capture(rig, tmp_path / "ds", limits=CaptureLimits(samples=10))
    run_capture(rig, tmp_path / "ds", limits=CaptureLimits(samples=10))
    dataset = read_dataset(tmp_path / "ds")
    assert [r.session for r in dataset.rows] == [0] * 10 + [1] * 10
    assert [r.index for r in dataset.rows] == list(range(20))


def test_stale_pose_stops_motion_until_it_returns(rig: Rig, tmp_path: Path) -> None:
    rig.world.beacon_silent = lambda t: 103.0 <= t < 105.0
    daemon = run_capture(rig, tmp_path / "ds", limits=CaptureLimits(duration_s=7.0))
    assert daemon.stats.stale_pose_stops == 1  # the wait for the very first fix does not count
    limit_s = rig.config.capture.max_pose_age_s + FRAME_S + 1e-6
    for t, command in rig.world.wire:
        if 103.0 + limit_s <= t < 105.0:
            assert command == VelocityCommand(), f"moving at {t:.2f} s without a pose"
    assert any(not c.is_zero for t, c in rig.world.wire if t > 105.5)  # resumes by itself
    rows = read_dataset(tmp_path / "ds").rows
    assert not any(103.0 < r.t_mono_s < 105.0 for r in rows)  # no pose, no sample


def test_hardware_estop_stops_and_ends_random_walk(rig: Rig, tmp_path: Path) -> None:
    rig.world.on_step.append(lambda t: setattr(rig.base, "hardware_estop", t >= 102.0))
    with pytest.raises(CaptureSafetyStopError, match="e-stop") as info:
        run_capture(rig, tmp_path / "ds", limits=CaptureLimits(duration_s=10.0))
    assert info.value.exit_code == 3
    assert all(c.is_zero for t, c in rig.world.wire if t > 102.0 + FRAME_S + 1e-6)
    dataset = read_dataset(tmp_path / "ds")  # consistent and closed
    assert dataset.manifest["sessions"][-1]["stop_reason"] == "error"
    assert len(dataset.rows) == dataset.manifest["sessions"][-1]["samples"] > 0


def test_collisions_back_off_then_latch(rig: Rig, tmp_path: Path) -> None:
    # a map that hides the box: the walker drives into it and the base latches "collision"
    hidden = room()
    hidden.grid[40:60, 70:90] = FREE
    map_path = hidden.save(tmp_path / "map" / "hidden.yaml")
    config = replace(rig.config, map=replace(rig.config.map, path=str(map_path)),
                     capture=replace(rig.config.capture, max_collisions=2, collision_reset_m=1000.0))
    rig.world.pose = Pose2D(2.2, 2.5, 0.0)
    with pytest.raises(CaptureSafetyStopError, match="collisions"):
        run_capture(rig, tmp_path / "ds", limits=CaptureLimits(duration_s=600.0), config=config)
    assert rig.base.estop_latched and rig.base.estop_reason == "repeated collisions"
    first, second = rig.world.collision_times[:2]
    assert any(c.linear_mps < 0 for t, c in rig.world.wire if first < t < second), "it never backed off"
    rig.devices.clock.sleep(0.05)
    assert rig.world.wire[-1][1] == VelocityCommand()


def test_a_camera_failure_zeroes_the_base_and_keeps_the_dataset(rig: Rig, tmp_path: Path) -> None:
    assert isinstance(rig.devices.camera, ScriptCamera)
    rig.devices.camera.fail_after = 150
    with pytest.raises(RuntimeError, match="exploded"):
        run_capture(rig, tmp_path / "ds", limits=CaptureLimits(samples=1000))
    assert rig.base.current_command() == VelocityCommand()
    dataset = read_dataset(tmp_path / "ds")
    assert len(dataset.rows) > 5


def test_camera_timeouts_stop_the_base_then_give_up(rig: Rig, tmp_path: Path) -> None:
    class Silent(Camera):
        def _grab(self, timeout_s: float) -> Frame | None:
            rig.devices.clock.sleep(timeout_s)
            return None

        def _close(self) -> None:
            pass

    rig.devices.camera = Silent(clock=rig.devices.clock)
    with pytest.raises(DeviceTimeoutError):
        run_capture(rig, tmp_path / "ds", limits=CaptureLimits(samples=10))
    assert all(c.is_zero for _, c in rig.world.wire)


def test_request_stop_is_graceful(rig: Rig, tmp_path: Path) -> None:
    holder: list[CaptureDaemon] = []
    rig.world.on_step.append(lambda t: holder[0].request_stop("SIGTERM") if t >= 103.0 and holder else None)
    with capture_session(rig.config, rig.devices, mode="random-walk", out_dir=tmp_path / "ds",
                         limits=CaptureLimits()) as daemon:
        holder.append(daemon)
        stats = daemon.run()
    assert stats.stop_reason == "SIGTERM" and stats.samples > 0
    assert rig.base.current_command() == VelocityCommand()
    assert read_dataset(tmp_path / "ds").manifest["sessions"][-1]["stop_reason"] == "SIGTERM"


class ScriptTeleop(TeleopInput):
    """The operator's gamepad, as a function of time."""

    def __init__(self, script: Callable[[float], TeleopState], clock: ScriptedClock) -> None:
        super().__init__(clock, "script-teleop")
        self.script = script

    def state(self) -> TeleopState:
        return self.script(self.clock.monotonic())

    def _run(self) -> None:
        pass

    def _on_reader_death(self) -> None:
        pass


def test_teleop_moves_only_with_dead_man_and_stops_at_the_inflated_wall(rig: Rig, tmp_path: Path) -> None:
    # full forward towards the east wall; the dead-man is let go between 102 and 103 s
    def script(t: float) -> TeleopState:
        return TeleopState(linear=1.0, deadman=not 102.0 <= t < 103.0, connected=True, t_input_s=t)

    rig.world.pose = Pose2D(5.0, 1.0, 0.0)
    clock = rig.devices.clock
    assert isinstance(clock, ScriptedClock)
    run_capture(rig, tmp_path / "ds", mode="teleop", limits=CaptureLimits(duration_s=12.0),
                teleop=ScriptTeleop(script, clock))
    released = [c for t, c in rig.world.wire if 102.0 + FRAME_S + 1e-6 <= t < 103.0]
    assert released and all(c.is_zero for c in released)
    assert any(c.linear_mps > 0 for t, c in rig.world.wire if t > 103.1)
    free = room().inflate(0.4)
    assert free.is_free(rig.world.pose.x_m, rig.world.pose.y_m)  # stopped short of the wall
    assert rig.world.pose.x_m > 6.5
    assert not rig.world.blocked and not rig.base.estop_latched
    assert len(read_dataset(tmp_path / "ds").rows) > 10


def test_teleop_collision_latches_until_the_operator_releases(rig: Rig, tmp_path: Path) -> None:
    # no map at all: nothing but the base's collision latch stops it at the wall
    config = replace(rig.config, map=replace(rig.config.map, path=None))
    rig.world.pose = Pose2D(6.5, 1.0, 0.0)

    def script(t: float) -> TeleopState:
        return TeleopState(linear=1.0, deadman=True, connected=True, t_input_s=t, release=t >= 106.0)

    clock = rig.devices.clock
    assert isinstance(clock, ScriptedClock)
    run_capture(rig, tmp_path / "ds", mode="teleop", limits=CaptureLimits(duration_s=5.0),
                teleop=ScriptTeleop(script, clock), config=config)
    assert rig.base.estop_latched and rig.base.estop_reason == "collision"
    hit = rig.world.collision_times[0]
    assert all(c.is_zero for t, c in rig.world.wire if t > hit + 0.05)
    # a later run with the release button: the latch is released, motion needs a new command
    rig.base.hardware_estop = False
    run_capture(rig, tmp_path / "ds", mode="teleop", limits=CaptureLimits(duration_s=2.0),
                teleop=ScriptTeleop(lambda t: TeleopState(linear=-1.0, deadman=True, connected=True,
                                                          t_input_s=t, release=True), clock), config=config)
    assert not rig.base.estop_latched
    assert any(c.linear_mps < 0 for _, c in rig.world.wire[-150:])


def test_beacon_noise_on_a_robot_standing_still_takes_no_samples(rig: Rig, tmp_path: Path) -> None:
    assert isinstance(rig.devices.beacon, ScriptBeacon)
    rig.devices.beacon.noise_m = 0.05  # 5 cm: the pose jitters past the 10 cm trigger often
    clock = rig.devices.clock
    assert isinstance(clock, ScriptedClock)
    idle = ScriptTeleop(lambda t: TeleopState(connected=True, t_input_s=t), clock)  # dead-man not held
    daemon = run_capture(rig, tmp_path / "ds", mode="teleop", limits=CaptureLimits(duration_s=30.0), teleop=idle)
    assert daemon.stats.triggers_stationary > 10
    assert len(read_dataset(tmp_path / "ds").rows) == 1  # the first view only


def test_frames_resolved_after_a_contact_are_not_taken_while_pinned(rig: Rig, tmp_path: Path) -> None:
    # fixes arrive 0.15 s late, so frames from the moment of contact are still waiting for their
    # pose when the contact is found; they must not become samples once their pose arrives
    hidden = room()
    hidden.grid[40:60, 70:90] = FREE
    map_path = hidden.save(tmp_path / "map" / "hidden.yaml")
    config = replace(rig.config, map=replace(rig.config.map, path=str(map_path)),
                     capture=replace(rig.config.capture, max_collisions=100, collision_reset_m=1000.0,
                                     trigger_distance_m=0.005))
    rig.world.pose = Pose2D(2.2, 2.5, 0.0)
    rig.world.fix_delay_s = 0.15
    # max_collisions is out of reach: the run cannot latch, and must have dropped late frames
    daemon = run_capture(rig, tmp_path / "ds", limits=CaptureLimits(duration_s=60.0), config=config)
    assert daemon.stats.samples_dropped_contact > 0
    assert rig.world.blocked_times, "it never touched the hidden box"
    pinned = set(round(t, 6) for t in rig.world.blocked_times)
    rows = read_dataset(tmp_path / "ds").rows
    assert rows, "nothing was captured before the box"
    taken_pinned = [r.t_mono_s for r in rows
                    if any(abs(r.t_mono_s - t) <= PHYSICS_S for t in pinned)]
    assert not taken_pinned
