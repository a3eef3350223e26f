"""Pose sources: the localiser's frame handling, the beacon source, and the fused filter
(prediction, gate, re-initialisation, and that it beats the raw localiser on noisy data)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.contracts import Base, Beacon, Camera
from drivers.geometry import Pose2D, angle_diff
from drivers.types import BaseStatus, BeaconFix, Frame, Odometry
from helpers import ScriptedClock
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.config import FusedConfig, PoseConfig
from huskyloc.nav.pose_sources import BeaconPoseSource, FusedPoseSource, LocaliserPoseSource, localiser_sigmas
from huskyloc.nav.types import PoseEstimate


class ScriptedCamera(Camera):
    """Frames with scripted timestamps; None = no frame in time."""

    def __init__(self, clock: ScriptedClock, times: list[float | None]):
        super().__init__(clock=clock)
        self.times = list(times)

    def _grab(self, timeout_s: float) -> Frame | None:
        t = self.times.pop(0)
        return None if t is None else Frame(np.zeros((4, 4, 3), np.uint8), t_mono_s=t, seq=0)

    def _close(self) -> None:
        pass


class ReadsTime:
    """A localiser stand-in that reports where it was asked and when."""

    def __init__(self) -> None:
        self.frames: list[Frame] = []

    def estimate(self, frame: Frame) -> PoseEstimate:
        self.frames.append(frame)
        return PoseEstimate(Pose2D(1.0, 2.0, 0.5, frame.t_mono_s), "localiser", 0.01)


def test_localiser_source_skips_frames_exposed_before_rest() -> None:
    clock = ScriptedClock(10.0, step_s=None)
    localiser = ReadsTime()
    source = LocaliserPoseSource(ScriptedCamera(clock, [9.0, 9.5, 10.2]), localiser)
    est = source.estimate(not_before_s=10.0)
    assert est is not None and est.t_mono_s == 10.2 and est.inference_s == 0.01
    assert source.frames_skipped == 2 and len(localiser.frames) == 1


def test_localiser_source_without_a_frame_gives_none() -> None:
    source = LocaliserPoseSource(ScriptedCamera(ScriptedClock(10.0, step_s=None), [None]), ReadsTime())
    assert source.estimate(0.0) is None


class FakeBeacon(Beacon):
    def _close(self) -> None:
        pass


def test_beacon_source_gives_the_newest_map_pose() -> None:
    clock = ScriptedClock(10.0, step_s=None)
    beacon = FakeBeacon(clock=clock)
    poses = BeaconPoses(PoseConfig(map_from_beacon=(1.0, 0.0, 0.0)), beacon=beacon)
    source = BeaconPoseSource(poses)
    assert source.estimate(0.0) is None
    beacon._publish(BeaconFix(2.0, 3.0, 0.5, 0.25, True, 5, None, 9.9))
    assert source.estimate(0.0) is None  # read only: nothing until the cycle's one update
    poses.update()
    est = source.estimate(0.0)
    assert est is not None and (est.x_m, est.y_m, est.yaw_rad, est.t_mono_s) == pytest.approx((3.0, 3.0, 0.25, 9.9))
    poses.close()


class OdomBase(Base):
    def __init__(self, clock: ScriptedClock):
        super().__init__(clock=clock)
        self.odom = Odometry(0.0, 0.0, 0.0, clock.now_s)

    def odometry(self) -> Odometry:
        return self.odom

    def status(self) -> BaseStatus:
        return BaseStatus(connected=True)

    def _close(self) -> None:
        pass


class Measurements:
    """A localiser pose source replaying scripted measurements."""

    name = "localiser"

    def __init__(self, clock: ScriptedClock):
        self.clock = clock
        self.next: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        x, y, yaw = self.next
        return PoseEstimate(Pose2D(x, y, yaw, self.clock.now_s), self.name, 0.01)


def _fused(config: FusedConfig | None = None) -> tuple[ScriptedClock, OdomBase, Measurements, FusedPoseSource]:
    clock = ScriptedClock(10.0, step_s=None)
    base = OdomBase(clock)
    z = Measurements(clock)
    fused = FusedPoseSource(z, base, config or FusedConfig(), clock, sigma_m=0.3, sigma_deg=8.0)  # type: ignore[arg-type]
    return clock, base, z, fused


def _move(clock: ScriptedClock, base: OdomBase, dx: float, dyaw: float = 0.0) -> None:
    o = base.odom
    clock.now_s += 1.0
    base.odom = Odometry(o.x_m + dx * math.cos(o.yaw_rad), o.y_m + dx * math.sin(o.yaw_rad), o.yaw_rad + dyaw,
                         clock.now_s)


def test_fused_starts_from_the_localiser_and_moves_with_odometry() -> None:
    clock, base, z, fused = _fused()
    z.next = (2.0, 1.0, 0.0)
    first = fused.estimate(0.0)
    assert first is not None and (first.x_m, first.y_m) == (2.0, 1.0)
    _move(clock, base, 1.0)
    z.next = (3.2, 1.0, 0.0)  # 0.2 m off the odometric prediction (3.0, 1.0): accepted, blended
    est = fused.estimate(0.0)
    assert est is not None and est.measurement_accepted
    assert 3.0 < est.x_m < 3.2


def test_fused_rejects_an_outlier_and_keeps_the_prediction() -> None:
    clock, base, z, fused = _fused()
    z.next = (2.0, 1.0, 0.0)
    fused.estimate(0.0)
    _move(clock, base, 1.0)
    z.next = (6.0, 5.0, 0.0)  # 5.7 m away: far outside 3 sigma
    est = fused.estimate(0.0)
    assert est is not None and not est.measurement_accepted
    assert (est.x_m, est.y_m) == pytest.approx((3.0, 1.0))
    assert fused.rejected == 1


def test_fused_reinitialises_when_rejected_measurements_agree() -> None:
    clock, base, z, fused = _fused(FusedConfig(max_rejections=3))
    z.next = (2.0, 1.0, 0.0)
    fused.estimate(0.0)
    results = []
    for i in range(3):  # the robot was kidnapped: the localiser keeps saying (6, 5) as it drives
        _move(clock, base, 0.5)
        z.next = (6.0 + 0.5 * (i + 1), 5.0, 0.0)
        results.append(fused.estimate(0.0))
    assert [r.measurement_accepted for r in results if r] == [False, False, True]
    assert (results[-1].x_m, results[-1].y_m) == pytest.approx((7.5, 5.0))  # type: ignore[union-attr]


def test_fused_never_reinitialises_on_scattered_outliers() -> None:
    clock, base, z, fused = _fused(FusedConfig(max_rejections=3))
    z.next = (2.0, 1.0, 0.0)
    fused.estimate(0.0)
    for far in [(6.0, 5.0, 0.0), (-3.0, 4.0, 0.0), (5.0, -4.0, 0.0), (2.0, 1.0, 2.5)]:
        _move(clock, base, 0.0)
        z.next = far
        est = fused.estimate(0.0)
        assert est is not None and not est.measurement_accepted
        assert math.hypot(est.x_m - 2.0, est.y_m - 1.0) < 1e-9
    assert fused.rejected == 4


def test_fused_gates_position_and_heading_apart() -> None:
    clock, base, z, fused = _fused()
    z.next = (2.0, 1.0, 0.0)
    fused.estimate(0.0)
    _move(clock, base, 1.0)
    z.next = (3.1, 1.0, 2.0)  # position fine, heading 115 degrees off: keep the heading, use the position
    est = fused.estimate(0.0)
    assert est is not None and not est.measurement_accepted
    assert 3.0 < est.x_m < 3.1 and est.yaw_rad == pytest.approx(0.0)


def test_fused_beats_the_raw_localiser_on_noisy_measurements() -> None:
    rng = np.random.default_rng(4)
    clock, base, z, fused = _fused()
    true = np.array([1.0, 1.0, 0.0])
    raw_err, fused_err = [], []
    for step in range(60):
        if step:
            dyaw = 0.3 if step % 5 == 0 else 0.0
            _move(clock, base, 0.5, dyaw)  # the base moves exactly as the odometry says
            true = np.array([true[0] + 0.5 * math.cos(true[2]), true[1] + 0.5 * math.sin(true[2]), true[2] + dyaw])
        noise = rng.normal(0.0, 0.3, 2)
        outlier = step % 13 == 7
        z.next = (true[0] + noise[0] + (4.0 if outlier else 0.0), true[1] + noise[1],
                  true[2] + rng.normal(0.0, math.radians(8.0)))
        est = fused.estimate(0.0)
        assert est is not None
        raw_err.append(math.hypot(z.next[0] - true[0], z.next[1] - true[1]))
        fused_err.append(math.hypot(est.x_m - true[0], est.y_m - true[1]))
        assert abs(angle_diff(est.yaw_rad, true[2])) < math.radians(30)
    assert np.mean(fused_err[5:]) < 0.6 * np.mean(raw_err[5:])
    assert fused.rejected >= 4


def test_sigmas_come_from_the_config_or_the_model_metrics() -> None:
    assert localiser_sigmas(FusedConfig(localiser_sigma_m=0.2, localiser_sigma_deg=3.0), {}) == (0.2, 3.0)
    sigma_m, sigma_deg = localiser_sigmas(FusedConfig(), {"position_mean_m": 1.2533, "orientation_mean_deg": 7.979})
    assert sigma_m == pytest.approx(1.0, abs=1e-3) and sigma_deg == pytest.approx(10.0, abs=1e-2)
    assert localiser_sigmas(FusedConfig(), {}) == (0.3, 8.0)


def test_a_heading_the_network_keeps_getting_wrong_does_not_reinitialise() -> None:
    clock, base, z, fused = _fused(FusedConfig(max_rejections=3))
    z.next = (2.0, 1.0, 0.0)
    fused.estimate(0.0)
    for _ in range(5):  # the same view, the same wrong heading every time
        _move(clock, base, 0.0)
        z.next = (2.0, 1.0, 2.4)
        est = fused.estimate(0.0)
        assert est is not None and est.yaw_rad == pytest.approx(0.0)
