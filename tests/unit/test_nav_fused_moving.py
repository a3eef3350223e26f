"""Issue 14 §2/§3 on a scripted clock: the fused filter estimating while the robot drives
(frames aligned with the odometry at their time, steering during a step), telling when it is
lost, and the navigator's recovery (a turn in place, a consensus of views, or a safety stop).

The base is a kinematic unicycle behind the real :class:`drivers.contracts.Base` whose wheels
pull to one side while its odometry does not see it (the odometric frame drifts from the
true one, as a real Husky's does on a carpet seam); the localiser stand-in reports the *true*
pose of the frame's time, plus what a test scripts.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from drivers.geometry import Pose2D, wrap_angle
from drivers.types import Odometry
from helpers import ScriptedClock
from helpers.bases import UnicycleBase
from huskyloc.config import FusedConfig
from huskyloc.errors import SafetyStopError
from huskyloc.nav.algorithm import Navigator, NavParams, SourceHooks
from huskyloc.nav.pose_sources import FusedPoseSource
from huskyloc.nav.recovery import RecoveryParams, consensus
from huskyloc.nav.types import PoseEstimate, Waypoint


class PullingBase(UnicycleBase):
    """True yaw turns ``pull_rad_per_m`` per metre driven beyond the command; odometry
    integrates the command only (it cannot see the pull)."""

    def __init__(self, clock: ScriptedClock, pull_rad_per_m: float, yaw_rad: float = 0.0):
        super().__init__(clock, 0.0, 0.0, yaw_rad)
        self.pull_rad_per_m = pull_rad_per_m
        self.truth: list[Pose2D] = [Pose2D(0.0, 0.0, yaw_rad, clock.now_s)]
        self._odom_pose = Pose2D(0.0, 0.0, yaw_rad, clock.now_s)

    def _step(self, dt: float) -> None:
        cmd = self.current_command()
        d_m = cmd.linear_mps * dt
        self.yaw_rad = wrap_angle(self.yaw_rad + cmd.angular_radps * dt + self.pull_rad_per_m * abs(d_m))
        self.x_m += d_m * math.cos(self.yaw_rad)
        self.y_m += d_m * math.sin(self.yaw_rad)
        self.track.append((self.x_m, self.y_m))
        self.truth.append(Pose2D(self.x_m, self.y_m, self.yaw_rad, self.clock.now_s))
        o = self._odom_pose
        yaw = wrap_angle(o.yaw_rad + cmd.angular_radps * dt)
        self._odom_pose = Pose2D(o.x_m + d_m * math.cos(yaw), o.y_m + d_m * math.sin(yaw), yaw, self.clock.now_s)
        if not self.odom_frozen:
            self._odom = Odometry(self._odom_pose.x_m, self._odom_pose.y_m, yaw, self.clock.monotonic())

    def true_at(self, t_s: float) -> Pose2D:
        return min(self.truth, key=lambda p: abs(p.t_mono_s - t_s))


class TrueFrames:
    """The localiser pose source's two calls, answering with the base's true pose: at rest the
    newest; polled, a frame ``latency_s`` old (at most one per ``period_s``). ``rest`` and
    ``offset`` script what the network gets wrong."""

    name = "localiser"

    def __init__(self, base: PullingBase, clock: ScriptedClock, *, latency_s: float = 0.0, period_s: float = 0.05):
        self.base, self.clock = base, clock
        self.latency_s, self.period_s = latency_s, period_s
        self.rest: Callable[[int], Pose2D | None] | None = None
        self.rest_calls = 0
        self.polls = 0
        self._last_frame_s = -math.inf

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        self.rest_calls += 1
        scripted = self.rest(self.rest_calls) if self.rest is not None else None
        pose = scripted or self.base.true_at(self.clock.now_s)
        return PoseEstimate(Pose2D(pose.x_m, pose.y_m, pose.yaw_rad, self.clock.now_s), self.name, 0.01)

    def poll(self) -> PoseEstimate | None:
        t_frame_s = self.clock.now_s - self.latency_s
        if t_frame_s - self._last_frame_s < self.period_s - 1e-9:
            return None
        self._last_frame_s = t_frame_s
        self.polls += 1
        true = self.base.true_at(t_frame_s)
        return PoseEstimate(Pose2D(true.x_m, true.y_m, true.yaw_rad, t_frame_s), self.name, 0.01)


def _fused(base: PullingBase, clock: ScriptedClock, frames: TrueFrames, config: FusedConfig,
           is_free: Callable[[float, float], bool] | None = None) -> FusedPoseSource:
    return FusedPoseSource(frames, base, config, clock, sigma_m=0.2, sigma_deg=5.0,  # type: ignore[arg-type]
                           max_odometry_age_s=0.5, is_free=is_free)


def _off_line_m(track: list[tuple[float, float]]) -> float:
    return max(abs(y) for _, y in track)


def _drive_straight(track_while_moving: bool) -> tuple[PullingBase, FusedPoseSource]:
    clock = ScriptedClock(100.0)
    base = PullingBase(clock, pull_rad_per_m=0.08)
    frames = TrueFrames(base, clock, latency_s=0.1)
    # the filter's noise model says what this base does: its heading wanders ~5 degrees a metre
    config = FusedConfig(track_while_moving=track_while_moving, odometry_sigma_deg_per_m=5.0)
    fused = _fused(base, clock, frames, config)
    hooks = SourceHooks(tracker=fused, steer_gain=1.5)
    nav = Navigator(base, fused, clock, NavParams(step_m=4.0, distance_tolerance_m=0.3), hooks=hooks)
    result = nav.run([Waypoint(8.0, 0.0)])
    assert result.waypoints[0].reached and base.current_command().is_zero
    return base, fused


def test_estimates_while_driving_keep_a_pulling_robot_on_its_line() -> None:
    paper_base, paper = _drive_straight(track_while_moving=False)
    moving_base, moving = _drive_straight(track_while_moving=True)
    assert paper.tracked == 0 and moving.tracked > 100
    # the paper's loop corrects only between 4 m steps: 0.08 rad/m bends each step off the line
    assert _off_line_m(paper_base.track) > 0.3
    assert _off_line_m(moving_base.track) < 0.5 * _off_line_m(paper_base.track)


def test_a_frame_is_aligned_with_the_odometry_at_its_own_time() -> None:
    clock = ScriptedClock(100.0, step_s=None)
    base = PullingBase(clock, pull_rad_per_m=0.0)
    frames = TrueFrames(base, clock, latency_s=0.4, period_s=0.0)
    fused = _fused(base, clock, frames, FusedConfig(track_hz=100.0))
    assert fused.estimate(0.0) is not None  # at rest, at the origin
    base.set_velocity(1.0, 0.0)
    tracked = []
    for _ in range(20):
        clock.sleep(0.05)
        base.set_velocity(1.0, 0.0)
        odom = base.odometry()
        est = fused.track(odom)
        if est is not None:
            tracked.append((est, odom))
    assert len(tracked) >= 10
    for est, odom in tracked:
        # each frame shows where the robot was 0.4 s earlier; moved on by the odometry since,
        # it agrees with where the robot is: a frame taken as "now" would lag 0.4 m behind
        assert est.measurement_accepted and est.x_m == pytest.approx(odom.x_m, abs=0.06)
        assert est.t_mono_s == odom.t_mono_s


def test_a_frame_older_than_the_odometry_history_is_not_fused() -> None:
    clock = ScriptedClock(100.0, step_s=None)
    base = PullingBase(clock, pull_rad_per_m=0.0)
    frames = TrueFrames(base, clock, latency_s=5.0, period_s=0.0)
    fused = _fused(base, clock, frames, FusedConfig())
    fused.estimate(0.0)
    clock.sleep(0.05)
    assert fused.track(base.odometry()) is None and fused.tracked == 0


def test_rejections_at_rest_that_disagree_mean_lost_but_moving_ones_do_not() -> None:
    clock = ScriptedClock(100.0, step_s=None)
    base = PullingBase(clock, pull_rad_per_m=0.0)
    frames = TrueFrames(base, clock, period_s=0.0)
    fused = _fused(base, clock, frames, FusedConfig(lost_after_rejections=4, max_rejections=3))
    fused.estimate(0.0)
    far = [Pose2D(5.0, 5.0, 0.0, 0.0), Pose2D(-5.0, 4.0, 0.0, 0.0), Pose2D(4.0, -5.0, 0.0, 0.0),
           Pose2D(-4.0, -4.0, 0.0, 0.0)]
    frames.rest = lambda n: far[(n - 2) % 4]
    for i in range(3):
        fused.estimate(0.0)
        assert fused.lost_reason() is None, i
    fused.estimate(0.0)
    reason = fused.lost_reason()
    assert reason is not None and "4 localiser positions in a row" in reason
    # a good measurement ends it
    frames.rest = None
    fused.estimate(0.0)
    assert fused.lost_reason() is None


def test_an_estimate_inside_an_obstacle_means_lost() -> None:
    clock = ScriptedClock(100.0, step_s=None)
    base = PullingBase(clock, pull_rad_per_m=0.0)
    frames = TrueFrames(base, clock)
    fused = _fused(base, clock, frames, FusedConfig(), is_free=lambda x, y: x < 1.0)
    fused.estimate(0.0)
    assert fused.lost_reason() is None
    frames.rest = lambda n: Pose2D(1.5, 0.0, 0.0, 0.0)
    fused.reinitialise(fused.observe(0.0), base.odometry())  # type: ignore[arg-type]
    reason = fused.lost_reason()
    assert reason is not None and "not in free space" in reason


# -- consensus --------------------------------------------------------------------------------
def _views(rng: np.random.Generator, agree: int, scattered: int) -> list[Pose2D]:
    good = [Pose2D(2.0 + rng.normal(0, 0.1), 3.0 + rng.normal(0, 0.1), wrap_angle(3.1 + rng.normal(0, 0.05)), 1.0)
            for _ in range(agree)]
    bad = [Pose2D(float(rng.uniform(-8, 8)), float(rng.uniform(-8, 8)), float(rng.uniform(-3, 3)), 1.0)
           for _ in range(scattered)]
    return good + bad


def test_consensus_is_the_mean_of_the_largest_agreeing_group() -> None:
    rng = np.random.default_rng(1)
    agreed = consensus(_views(rng, 5, 3), RecoveryParams(views=8, min_votes=4))
    assert agreed.pose is not None and agreed.votes == 5 and agreed.views == 8
    assert (agreed.pose.x_m, agreed.pose.y_m) == pytest.approx((2.0, 3.0), abs=0.15)
    # the heading is averaged across the ±pi seam, not through zero
    assert abs(wrap_angle(agreed.pose.yaw_rad - 3.1)) < 0.1


def test_too_few_agreeing_views_give_no_consensus() -> None:
    rng = np.random.default_rng(2)
    agreed = consensus(_views(rng, 3, 5), RecoveryParams(views=8, min_votes=4))
    assert agreed.pose is None and agreed.votes == 3


def test_views_where_the_robot_cannot_be_do_not_vote() -> None:
    rng = np.random.default_rng(3)
    views = _views(rng, 5, 0)
    assert consensus(views, RecoveryParams(min_votes=4), is_free=lambda x, y: x < 2.0).pose is None
    assert consensus(views, RecoveryParams(min_votes=4), is_free=lambda x, y: True).pose is not None


# -- recovery in the navigator ------------------------------------------------------------------
class ScriptedLost:
    """A recovering source whose raw views come from ``views(view number, true pose)``."""

    name = "fused"

    def __init__(self, base: UnicycleBase, clock: ScriptedClock, views: Callable[[int, Pose2D], Pose2D],
                 lost_until: int):
        self.base, self.clock, self.views = base, clock, views
        self.lost_until = lost_until
        self.estimates = 0
        self.observed: list[float] = []   # the base's true yaw at each view
        self.restarts: list[PoseEstimate] = []

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        self.estimates += 1
        return PoseEstimate(Pose2D(self.base.x_m, self.base.y_m, self.base.yaw_rad, self.clock.now_s), self.name)

    def lost_reason(self) -> str | None:
        return "scripted" if self.estimates <= self.lost_until and not self.restarts else None

    def observe(self, not_before_s: float) -> PoseEstimate | None:
        self.observed.append(self.base.yaw_rad)
        pose = self.views(len(self.observed) - 1, Pose2D(self.base.x_m, self.base.y_m, self.base.yaw_rad, 0.0))
        return PoseEstimate(Pose2D(pose.x_m, pose.y_m, pose.yaw_rad, self.clock.now_s), "localiser")

    def reinitialise(self, estimate: PoseEstimate, odometry: Odometry | None) -> PoseEstimate:
        self.restarts.append(estimate)
        return PoseEstimate(estimate.pose, self.name)


def _recovering_nav(views: Callable[[int, Pose2D], Pose2D],
                    attempts: int = 2) -> tuple[UnicycleBase, ScriptedLost, Navigator]:
    clock = ScriptedClock(100.0)
    base = UnicycleBase(clock)
    source = ScriptedLost(base, clock, views, lost_until=1)
    hooks = SourceHooks(recoverer=source, recovery=RecoveryParams(views=8, min_votes=4, max_attempts=attempts))
    return base, source, Navigator(base, source, clock, NavParams(), hooks=hooks)


def test_a_lost_source_turns_in_place_and_restarts_from_the_views_consensus() -> None:
    # every view sees the truth, one of them badly
    base, source, nav = _recovering_nav(lambda i, true: Pose2D(4.0, 4.0, 0.0, 0.0) if i == 3 else true)
    result = nav.run([Waypoint(2.0, 0.0)])
    assert result.waypoints[0].reached and base.current_command().is_zero
    assert len(source.observed) == 8
    turned = np.diff(np.unwrap(source.observed))  # 45 degrees a stop, each within T_a (5 degrees)
    assert np.all(turned > math.radians(39.9)) and np.all(turned < math.radians(45.1))
    assert len(source.restarts) == 1 and source.restarts[0].x_m == pytest.approx(0.0, abs=1e-6)
    assert result.recoveries == [{"visit": 0, "reason": "scripted", "attempts": 1, "recovered": True, "votes": 7,
                                  "views": 8, "spread_m": pytest.approx(0.0, abs=1e-6)}]


def test_no_consensus_after_the_bounded_turns_is_a_safety_stop_with_the_base_stopped() -> None:
    rng = np.random.default_rng(5)
    scattered = [Pose2D(float(rng.uniform(-8, 8)), float(rng.uniform(-8, 8)), 0.0, 0.0) for _ in range(16)]
    base, source, nav = _recovering_nav(lambda i, true: scattered[i], attempts=2)
    with pytest.raises(SafetyStopError, match=r"lost \(scripted\); no consensus after 2 turns"):
        nav.run([Waypoint(2.0, 0.0)])
    assert base.current_command().is_zero and len(source.observed) == 16
    assert nav.result.recoveries[0]["recovered"] is False and nav.result.recoveries[0]["attempts"] == 2
    assert nav.result.stopped.startswith("safety stop: lost")
