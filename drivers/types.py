"""Value types shared by every device contract. All are frozen; times are ``t_mono_s`` on the
process's monotonic clock (or the simulator's clock when the sim drives it)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.geometry import Pose2D

__all__ = [
    "BaseStatus",
    "BeaconFix",
    "Frame",
    "ImuSample",
    "Odometry",
    "VelocityCommand",
]


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """A body-frame velocity: forward speed and counter-clockwise turn rate."""

    linear_mps: float = 0.0
    angular_radps: float = 0.0

    @property
    def is_zero(self) -> bool:
        return self.linear_mps == 0.0 and self.angular_radps == 0.0


ZERO_COMMAND = VelocityCommand()


@dataclass(frozen=True, slots=True)
class Odometry:
    """Pose integrated from wheel encoders since the driver started (odom frame).

    ``t_mono_s`` is the time of the encoder reading it came from: a consumer judges staleness
    by its age, and a disconnected driver keeps the old time so the age keeps growing.
    """

    x_m: float
    y_m: float
    yaw_rad: float
    t_mono_s: float
    linear_mps: float = 0.0
    angular_radps: float = 0.0

    @property
    def pose(self) -> Pose2D:
        """The odom-frame pose, stamped with the encoder reading's time."""
        return Pose2D(self.x_m, self.y_m, self.yaw_rad, self.t_mono_s)


@dataclass(frozen=True, slots=True)
class BaseStatus:
    """Health of the base. ``estop`` is what the hardware reports now; ``estop_latched`` is the
    driver's latch, which stays set until ``release_estop()`` (DESIGN.md §8.3)."""

    connected: bool
    estop: bool = False
    estop_latched: bool = False
    lockout: bool = False
    timeout: bool = False
    no_battery: bool = False
    current_limit: bool = False
    collision: bool = False
    battery_v: float | None = None
    temperatures_c: tuple[float, ...] = ()
    faults: tuple[str, ...] = ()
    t_mono_s: float = 0.0

    @property
    def ok_to_move(self) -> bool:
        return self.connected and not (
            self.estop or self.estop_latched or self.lockout or self.no_battery
        )


@dataclass(frozen=True, slots=True)
class BeaconFix:
    """One position from the beacon system, in the beacon system's frame (metres).

    ``heading_rad`` is ``None`` when the device reports no heading (never 0 by default).
    ``valid`` is False for fixes the device flags as unavailable; they are published for
    diagnostics but ``latest()`` never returns them.
    """

    x_m: float
    y_m: float
    z_m: float
    heading_rad: float | None
    valid: bool
    address: int
    t_device_s: float | None
    t_mono_s: float


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Fused IMU output (Marvelmind 0x0005/0x0085) or a simulated equivalent."""

    x_m: float
    y_m: float
    z_m: float
    quaternion_wxyz: tuple[float, float, float, float]
    velocity_mps: tuple[float, float, float]
    acceleration_mps2: tuple[float, float, float]
    address: int
    t_device_s: float | None
    t_mono_s: float
    yaw_rad: float | None = None


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """One camera image (BGR, HxWx3 uint8) with the monotonic time closest to its exposure."""

    image_bgr: npt.NDArray[np.uint8] = field(repr=False)
    t_mono_s: float
    seq: int
