"""Husky A300 geometry, limits and timing (:class:`A300Params`), its four wheels
(:data:`A300_JOINTS`, spec §9.4), and the pure arithmetic from a body command to the four
VELOCITY_DEMAND frames: clamp, the protection cap, the deadband and each joint's direction.
No I/O: the CAN side is :mod:`drivers.husky.lynx_link`, the Base facade :mod:`drivers.husky.a300`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from drivers.husky import kinematics as kin
from drivers.husky.lynx import VelocityDemand
from drivers.link import Backoff
from drivers.types import VelocityCommand

__all__ = ["A300_JOINTS", "A300Params", "LynxJoint", "cap_sides", "command_sides", "limit_rise", "wheel_demands"]


@dataclass(frozen=True, slots=True)
class LynxJoint:
    """One wheel: its CAN node and the sign applied to its demand (spec §9.4)."""

    name: str
    node_id: int
    direction: Literal[1, -1]
    side: Literal["left", "right"]

    @property
    def label(self) -> str:
        return f"lynx {self.node_id} ({self.name})"


A300_JOINTS: tuple[LynxJoint, ...] = (
    LynxJoint("rear_left_wheel_joint", 101, 1, "left"),
    LynxJoint("front_left_wheel_joint", 102, 1, "left"),
    LynxJoint("front_right_wheel_joint", 103, -1, "right"),
    LynxJoint("rear_right_wheel_joint", 104, -1, "right"),
)


@dataclass(frozen=True, slots=True)
class A300Params:
    """Geometry, limits and timing. Defaults are spec §9.4 (A300-CTL)."""

    wheel_radius_m: float = 0.1625
    track_width_m: float = 0.562
    skid_multiplier: float = 1.75
    max_linear_mps: float = 2.0
    max_angular_radps: float = 2.0
    max_accel_mps2: float = 4.0
    command_rate_hz: float = 50.0
    feedback_timeout_s: float = 0.5
    protection_period_s: float = 1.0
    deadband_radps: float = 0.01
    estop_flag_bit: int = 5
    feedback_sign: Literal["motor", "wheel"] = "motor"
    reconnect_backoff_s: float = 0.5
    #: the constructor waits this long for feedback and status flags from every node (0: do not wait)
    connect_timeout_s: float = 2.0
    #: send a new command at once instead of at the next pump cycle
    kick_on_command: bool = True
    joints: tuple[LynxJoint, ...] = A300_JOINTS

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "track_width_m", "skid_multiplier", "max_linear_mps",
                     "max_angular_radps", "max_accel_mps2", "feedback_timeout_s",
                     "protection_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_s, 1.0)  # ValueError naming it
        if self.connect_timeout_s < 0:
            raise ValueError(f"connect_timeout_s must be >= 0, got {self.connect_timeout_s}")
        if not 0 <= self.estop_flag_bit <= 31:
            raise ValueError(f"estop_flag_bit must be 0..31, got {self.estop_flag_bit}")
        if len({j.node_id for j in self.joints}) != len(self.joints) or not self.joints:
            raise ValueError("joints must have distinct node ids")
        if {j.side for j in self.joints} != {"left", "right"}:
            raise ValueError("joints must include both sides")

    @property
    def backoff(self) -> Backoff:
        """Between reopen attempts of a lost bus: a constant ``reconnect_backoff_s``."""
        return Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_s, 1.0)


def limit_rise(current: float, target: float, max_step: float) -> float:
    """Acceleration-limit speeding up only: slowing down and stopping take effect at once."""
    if target == 0.0 or (current * target > 0.0 and abs(target) <= abs(current)):
        return target
    start = current if current * target > 0.0 else 0.0
    return kin.slew_toward(start, target, max_step)


def command_sides(command: VelocityCommand, params: A300Params) -> kin.WheelSpeeds:
    """Side ground speeds for a body command: clamped per component, then both sides scaled
    together so neither exceeds ``max_linear_mps`` (the turn keeps its curvature)."""
    linear, angular = kin.clamp_body(command.linear_mps, command.angular_radps,
                                     params.max_linear_mps, params.max_angular_radps)
    sides = kin.body_to_wheels(linear, angular, params.track_width_m, params.skid_multiplier)
    return kin.saturate_wheels(sides, params.max_linear_mps)


def cap_sides(sides: kin.WheelSpeeds, max_wheel_radps: float | None, params: A300Params) -> kin.WheelSpeeds:
    """``sides`` scaled together so that no wheel turns faster than ``max_wheel_radps`` (the
    protection cap; None: unchanged). One factor for both sides keeps the turn's curvature,
    as Clearpath's hardware interface scales all joints by ``max / highest``."""
    if max_wheel_radps is None:
        return sides
    highest_radps = max(abs(sides.left_mps), abs(sides.right_mps)) / params.wheel_radius_m
    if highest_radps <= max_wheel_radps:
        return sides
    scale = max_wheel_radps / highest_radps
    return kin.WheelSpeeds(sides.left_mps * scale, sides.right_mps * scale)


def wheel_demands(sides: kin.WheelSpeeds, params: A300Params,
                  max_wheel_radps: float | None = None) -> tuple[VelocityDemand, ...]:
    """One VELOCITY_DEMAND per joint: side speed / radius (0 below the deadband, as the
    Clearpath hardware interface does), times the joint's direction (spec §9.4).
    ``max_wheel_radps`` clamps each demand (after :func:`cap_sides` this only removes the last
    bit of float rounding, so the value on the wire never exceeds the cap)."""
    demands = []
    for joint in params.joints:
        wheel_radps = (sides.left_mps if joint.side == "left" else sides.right_mps) / params.wheel_radius_m
        if abs(wheel_radps) < params.deadband_radps:
            wheel_radps = 0.0
        if max_wheel_radps is not None:
            wheel_radps = max(-max_wheel_radps, min(max_wheel_radps, wheel_radps))
        # +0.0, never -0.0, on the wire for a stopped right wheel
        demands.append(VelocityDemand(joint.node_id, wheel_radps * joint.direction if wheel_radps else 0.0))
    return tuple(demands)


