"""The reconnect grace on a scripted clock: :class:`LinkMonitor` alone, and the navigator
waiting out a lost base link with :class:`BaseLinkWait` (resume the waypoint, or a safety
stop after the grace / on another device / on an e-stop)."""

from __future__ import annotations

import math

import pytest

from drivers.contracts import Base
from drivers.geometry import Pose2D
from drivers.types import BaseStatus, Odometry
from helpers import ScriptedClock
from huskyloc.config import load_config
from huskyloc.errors import ConfigError, SafetyStopError
from huskyloc.nav.algorithm import Navigator, NavParams
from huskyloc.nav.types import PoseEstimate, Waypoint
from huskyloc.nav.watchdog import BaseLinkWait
from huskyloc.reconnect import BaseLinkLostError, LinkMonitor, device_identity


# -- LinkMonitor --------------------------------------------------------------------------------
def test_a_link_back_within_the_grace_is_up_again_and_the_outage_counted() -> None:
    clock = ScriptedClock()
    link = LinkMonitor("base", 10.0, clock)  # type: ignore[arg-type]
    assert link.observe(True, {"serial": 7, "url": "/dev/husky"})
    assert link.identity == {"serial": 7}  # the port may change name across a replug
    clock.now_s += 1.0
    assert not link.observe(False) and link.lost
    clock.now_s += 9.5
    assert not link.observe(False)
    assert link.observe(True, {"serial": 7, "url": "/dev/ttyUSB1"})
    assert link.outages_s == [pytest.approx(9.5)] and not link.lost


def test_a_link_down_longer_than_the_grace_is_a_safety_stop() -> None:
    clock = ScriptedClock()
    link = LinkMonitor("beacon", 2.0, clock)  # type: ignore[arg-type]
    assert not link.observe(False, reason="port gone")
    clock.now_s += 2.5
    with pytest.raises(SafetyStopError, match=r"beacon link lost for 2\.5 s.*grace \(2 s\): port gone"):
        link.observe(False)


def test_another_device_on_the_same_port_is_a_safety_stop() -> None:
    clock = ScriptedClock()
    link = LinkMonitor("base", 10.0, clock)  # type: ignore[arg-type]
    link.observe(True, {"serial": 7, "firmware": "1.2"})
    link.observe(False)
    with pytest.raises(SafetyStopError, match=r"different device.*serial 7 -> 8"):
        link.observe(True, {"serial": 8, "firmware": "1.2"})


def test_an_identity_not_confirmed_yet_counts_as_still_down() -> None:
    clock = ScriptedClock()
    link = LinkMonitor("beacon", 1.0, clock)  # type: ignore[arg-type]
    link.observe(True, {"address": 5})
    link.observe(False)
    assert not link.observe(True, None)  # the port is back, no fix yet: which hedgehog?
    assert link.observe(True, {"address": 5})


def test_grace_zero_stops_as_before() -> None:
    clock = ScriptedClock()
    link = LinkMonitor("base", 0.0, clock)  # type: ignore[arg-type]
    assert not link.observe(False)
    clock.now_s += 0.05
    with pytest.raises(SafetyStopError):
        link.observe(False)


def test_identity_keys() -> None:
    assert device_identity({"backend": "a200", "url": "/dev/husky", "serial": 1, "model": "A200"}) == \
        {"serial": 1, "model": "A200"}


def test_grace_defaults_to_ten_seconds_and_is_bounded() -> None:
    config = load_config(None, [])
    assert config.base.reconnect_grace_s == 10.0 and config.beacon.reconnect_grace_s == 10.0
    for key in ("base.reconnect_grace_s", "beacon.reconnect_grace_s"):
        for bad in ("-1", "61", ".inf", ".nan"):
            with pytest.raises(ConfigError, match=key):
                load_config(None, [f"{key}={bad}"])


# -- the navigator waits out a lost base link -----------------------------------------------------
class GlitchyBase(Base):
    """A unicycle on the contract's command; ``unplug()`` makes it silent (disconnected, odometry
    frozen, wheels stopped as the MCU's own watchdog does) until ``replug()``."""

    def __init__(self, clock: ScriptedClock):
        super().__init__(cmd_timeout_s=0.25, clock=clock)  # type: ignore[arg-type]
        self.x_m = self.y_m = self.yaw_rad = 0.0
        self.connected = True
        self.serial = 4242
        self._odom = Odometry(0.0, 0.0, 0.0, clock.now_s)
        #: (t, linear) of every non-zero command the contract carried while unplugged
        self.moving_while_out: list[tuple[float, float]] = []
        self.unplugged_s: float | None = None
        clock.on_step.append(self._step)

    def _step(self, dt: float) -> None:
        cmd = self.current_command()
        if not self.connected:
            if not cmd.is_zero:
                self.moving_while_out.append((self.clock.monotonic(), cmd.linear_mps))
            return
        self.yaw_rad += cmd.angular_radps * dt
        self.x_m += cmd.linear_mps * dt * math.cos(self.yaw_rad)
        self.y_m += cmd.linear_mps * dt * math.sin(self.yaw_rad)
        self._odom = Odometry(self.x_m, self.y_m, self.yaw_rad, self.clock.monotonic())

    def unplug(self) -> None:
        self.connected, self.unplugged_s = False, self.clock.monotonic()

    def odometry(self) -> Odometry:
        return self._odom

    def status(self) -> BaseStatus:
        return BaseStatus(connected=self.connected, estop_latched=self.estop_latched)

    def info(self) -> dict[str, object]:
        return {"backend": "glitchy", "serial": self.serial}

    def _close(self) -> None:
        pass


class Truth:
    name = "truth"

    def __init__(self, base: GlitchyBase, clock: ScriptedClock):
        self.base, self.clock = base, clock

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        return PoseEstimate(Pose2D(self.base.x_m, self.base.y_m, self.base.yaw_rad, self.clock.now_s), self.name)


def _navigator(grace_s: float, unplug_at_m: float, out_s: float | None, *, serial_after: int = 4242,
               estop_while_out: bool = False) -> tuple[Navigator, GlitchyBase, LinkMonitor, ScriptedClock]:
    clock = ScriptedClock()
    base = GlitchyBase(clock)
    nav = Navigator(base, Truth(base, clock), clock, NavParams(step_m=1.0, settle_s=0.1))  # type: ignore[arg-type]
    monitor = LinkMonitor("base", grace_s, clock)  # type: ignore[arg-type]
    wait = BaseLinkWait(base, monitor, clock=clock, max_odometry_age_s=0.2,  # type: ignore[arg-type]
                        stop_requested=lambda: nav.stop_requested)
    wait.remember()
    nav.on_link_lost = wait

    def glitch(dt: float) -> None:
        if base.connected and base.unplugged_s is None and base.x_m >= unplug_at_m:
            base.unplug()  # mid-step: driving at full speed
        elif not base.connected and base.unplugged_s is not None:
            if estop_while_out and clock.now_s - base.unplugged_s > 0.5 and not base.estop_latched:
                base.request_estop("operator")  # pressed while the navigator waits
            if out_s is not None and clock.now_s - base.unplugged_s >= out_s:
                base.serial, base.connected = serial_after, True

    clock.on_step.append(glitch)
    return nav, base, monitor, clock


def test_a_base_back_within_the_grace_resumes_the_waypoint() -> None:
    nav, base, monitor, _ = _navigator(10.0, unplug_at_m=0.5, out_s=3.0)
    result = nav.run([Waypoint(2.0, 0.0)])
    assert result.stopped == "" and result.waypoints[0].reached
    assert math.hypot(base.x_m - 2.0, base.y_m) <= 0.5
    assert monitor.outages_s == [pytest.approx(3.0, abs=0.1)]
    # the immediate stop: non-zero on the contract only until the first tick saw the loss
    assert all(t - base.unplugged_s <= nav.period_s + 0.01 for t, _ in base.moving_while_out)  # type: ignore[operator]


def test_a_base_away_longer_than_the_grace_is_a_safety_stop() -> None:
    nav, base, monitor, _ = _navigator(2.0, unplug_at_m=0.5, out_s=None)
    with pytest.raises(SafetyStopError, match=r"base link lost for 2\.0 s") as info:
        nav.run([Waypoint(2.0, 0.0)])
    assert not isinstance(info.value, BaseLinkLostError)  # the grace ran out: not "lost", gone
    assert base.current_command().is_zero and monitor.outages_s == []
    assert all(t - base.unplugged_s <= nav.period_s + 0.01 for t, _ in base.moving_while_out)  # type: ignore[operator]


def test_without_a_grace_handler_a_lost_link_stops_at_once() -> None:
    nav, _, _, _ = _navigator(10.0, unplug_at_m=0.5, out_s=1.0)
    nav.on_link_lost = None
    with pytest.raises(BaseLinkLostError, match="disconnected"):
        nav.run([Waypoint(2.0, 0.0)])


def test_another_base_answering_is_a_safety_stop() -> None:
    nav, _, _, _ = _navigator(10.0, unplug_at_m=0.5, out_s=1.0, serial_after=9999)
    with pytest.raises(SafetyStopError, match=r"different device.*serial 4242 -> 9999"):
        nav.run([Waypoint(2.0, 0.0)])


def test_an_estop_while_waiting_is_a_safety_stop() -> None:
    nav, _, _, _ = _navigator(10.0, unplug_at_m=0.5, out_s=None, estop_while_out=True)
    with pytest.raises(SafetyStopError, match="e-stop while the base link was lost"):
        nav.run([Waypoint(2.0, 0.0)])


def test_a_stop_request_while_waiting_ends_cleanly() -> None:
    nav, base, _, clock = _navigator(10.0, unplug_at_m=0.5, out_s=None)

    def sigterm(dt: float) -> None:
        if base.unplugged_s is not None and clock.now_s - base.unplugged_s > 1.0:
            nav.request_stop()

    clock.on_step.append(sigterm)
    result = nav.run([Waypoint(2.0, 0.0)])
    assert result.stopped == "stop requested" and base.current_command().is_zero
