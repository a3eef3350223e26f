"""A300 protection states on the wire: the real driver against the fake Lynx nodes on
python-can's ``virtual`` bus. While the system protection state is THROTTLED every wheel
demand is capped at 6.1535 rad/s, while OVERHEATED at 1.2307 rad/s (Clearpath's Lynx
hardware interface); both sides scale together, so a turn keeps its curvature.

The check is by wire order, not by time: the driver broadcasts the system protection state
before the demands it capped by that state, so a sniffer on the bus can tell, frame by frame,
which state every demand was sent under.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Callable, Iterator

import pytest

from drivers.errors import EStopLatchedError
from drivers.fake.lynx import FakeLynx
from drivers.husky import kinematics as kin
from drivers.husky.a300 import A300Base, A300Params, cap_sides, command_sides, wheel_demands
from drivers.husky.lynx import (
    LynxFrame,
    ProtectionState,
    SystemProtection,
    VelocityDemand,
    protection_speed_cap_radps,
)
from drivers.types import VelocityCommand
from helpers import renew_until, wait_until
from helpers.lynx_bus import LynxRecorder

pytestmark = pytest.mark.timeout(60)

_channels = itertools.count()


def _f32(value: float) -> float:
    """``value`` as it travels in a VELOCITY_DEMAND (IEEE-754 float32)."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


THROTTLED_CAP = _f32(6.1535)
OVERHEATED_CAP = _f32(1.2307)


def demands_by_state(frames: list[LynxFrame]) -> dict[ProtectionState, list[float]]:
    """Each demand's |rad/s| under the protection state last broadcast before it."""
    state = ProtectionState.NORMAL
    out: dict[ProtectionState, list[float]] = {s: [] for s in ProtectionState}
    for frame in frames:
        if isinstance(frame, SystemProtection):
            state = frame.state
        elif isinstance(frame, VelocityDemand):
            out[state].append(abs(frame.velocity_radps))
    return out


@pytest.fixture
def rig() -> Iterator[tuple[FakeLynx, A300Base, LynxRecorder]]:
    channel = f"a300-protection-{next(_channels)}"
    lynx = FakeLynx(channel, watchdog_s=0.5).start()
    wire = LynxRecorder("virtual", channel)
    base = A300Base("virtual", channel, params=A300Params(feedback_timeout_s=0.3), cmd_timeout_s=0.25)
    try:
        assert wait_until(lambda: base.status().connected), base.status()
        yield lynx, base, wire
    finally:
        base.close()
        wire.close()
        lynx.close()


def _drive_until(base: A300Base, linear_mps: float, angular_radps: float, done: Callable[[], bool],
                 timeout_s: float = 10.0) -> bool:
    """Command (linear, angular) every 40 ms until ``done()`` holds (False after timeout_s)."""
    return renew_until(lambda: base.set_velocity(linear_mps, angular_radps), done, timeout_s, 0.04)


def test_throttled_caps_every_demand_on_the_wire_and_normal_lifts_it(
        rig: tuple[FakeLynx, A300Base, LynxRecorder]) -> None:
    lynx, base, wire = rig
    # full speed first, so the throttle arrives while the wheels are above the cap
    assert _drive_until(base, 2.0, 0.0, lambda: max(demands_by_state(wire.frames())[ProtectionState.NORMAL],
                                                    default=0.0) > 12.0)
    lynx.set_protection(102, ProtectionState.THROTTLED)
    assert _drive_until(base, 2.0, 0.0, lambda: demands_by_state(wire.frames())[ProtectionState.THROTTLED]
                        .count(THROTTLED_CAP) >= 40), "the demands never reached the throttled cap"
    status = base.status()
    assert base.speed_cap_radps == 6.1535 and status.current_limit and not status.estop_latched
    assert any("capped at 6.1535 rad/s" in f and "THROTTLED" in f for f in status.faults), status.faults
    # a turn while throttled: the faster side at the cap, the ratio of the sides kept
    sides = command_sides(VelocityCommand(1.0, 1.5), base.params)

    def turning_at_cap() -> bool:
        pair = _latest_pair(wire.frames())
        return pair is not None and pair[1] == THROTTLED_CAP and pair[0] < THROTTLED_CAP / 2

    assert _drive_until(base, 1.0, 1.5, turning_at_cap)
    left_radps, right_radps = _latest_pair(wire.frames()) or (0.0, 0.0)
    assert left_radps / right_radps == pytest.approx(sides.left_mps / sides.right_mps, rel=1e-5)
    lynx.set_protection(102, ProtectionState.NORMAL)

    def full_speed_after_throttle() -> bool:
        state, speeds = _last_segment(wire.frames())
        return state == ProtectionState.NORMAL and max(speeds, default=0.0) > 12.0

    assert _drive_until(base, 2.0, 0.0, full_speed_after_throttle), "the cap was not lifted"
    by_state = demands_by_state(wire.frames())
    assert len(by_state[ProtectionState.THROTTLED]) >= 40
    assert max(by_state[ProtectionState.THROTTLED]) <= THROTTLED_CAP
    assert not base.status().current_limit


def _last_segment(frames: list[LynxFrame]) -> tuple[ProtectionState, list[float]]:
    """The state of the newest protection broadcast whose state changed, and |demands| since."""
    state, speeds = ProtectionState.NORMAL, []
    for frame in frames:
        if isinstance(frame, SystemProtection) and frame.state != state:
            state, speeds = frame.state, []
        elif isinstance(frame, VelocityDemand):
            speeds.append(abs(frame.velocity_radps))
    return state, speeds


def _latest_pair(frames: list[LynxFrame]) -> tuple[float, float] | None:
    """(rear-left, front-right in wheel sense) of the newest demand cycle."""
    left = right = None
    for frame in reversed(frames):
        if isinstance(frame, VelocityDemand):
            if frame.node_id == 101 and left is None:
                left = frame.velocity_radps
            elif frame.node_id == 103 and right is None:
                right = -frame.velocity_radps
        if left is not None and right is not None:
            return left, right
    return None


def test_overheated_latches_and_reports_the_harder_cap(rig: tuple[FakeLynx, A300Base, LynxRecorder]) -> None:
    lynx, base, wire = rig
    # full speed first, so the overheat arrives while the wheels are far above its cap
    assert _drive_until(base, 2.0, 0.0, lambda: max(demands_by_state(wire.frames())[ProtectionState.NORMAL],
                                                    default=0.0) > 12.0)
    lynx.set_protection(104, ProtectionState.OVERHEATED)

    def latched_while_driving() -> bool:
        try:
            base.set_velocity(2.0, 0.0)  # the operator keeps asking for full speed
        except EStopLatchedError:
            return True
        return base.estop_latched

    assert wait_until(latched_while_driving)
    assert "OVERHEATED" in (base.estop_reason or "") and base.speed_cap_radps == 1.2307
    # latched: what goes out under OVERHEATED is zero, and never above the overheated cap
    assert wait_until(lambda: len(demands_by_state(wire.frames())[ProtectionState.OVERHEATED]) >= 40)
    assert any("capped at 1.2307 rad/s" in f for f in base.status().faults)
    by_state = demands_by_state(wire.frames())
    assert by_state[ProtectionState.OVERHEATED], "no demands sent while overheated"
    assert max(by_state[ProtectionState.OVERHEATED]) <= OVERHEATED_CAP


# -- the pure cap ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("state", "cap"), [(ProtectionState.THROTTLED, 6.1535),
                                            (ProtectionState.OVERHEATED, 1.2307),
                                            (ProtectionState.ERROR, 1.2307)])
def test_cap_scales_both_sides_and_never_exceeds(state: ProtectionState, cap: float) -> None:
    params = A300Params()
    assert protection_speed_cap_radps(state) == cap
    for left_mps, right_mps in [(2.0, 2.0), (2.0, -2.0), (1.5, 0.3), (-0.2, -1.9), (0.1, 0.1)]:
        sides = kin.WheelSpeeds(left_mps, right_mps)
        capped = cap_sides(sides, cap, params)
        demands = [abs(d.velocity_radps) for d in wheel_demands(capped, params, cap)]
        assert max(demands) <= cap
        if max(abs(left_mps), abs(right_mps)) / params.wheel_radius_m > cap:
            assert max(demands) == pytest.approx(cap)
            assert capped.left_mps * right_mps == pytest.approx(capped.right_mps * left_mps)
        else:
            assert capped == sides
    assert protection_speed_cap_radps(ProtectionState.NORMAL) is None
    assert cap_sides(kin.WheelSpeeds(2.0, 2.0), None, params) == kin.WheelSpeeds(2.0, 2.0)
