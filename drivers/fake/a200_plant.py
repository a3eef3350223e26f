"""The fake A200's drive train: what the MCU drives toward, a pluggable motion model, and the
encoder counters it reports (used by :class:`drivers.fake.husky_a200.FakeA200`).

Motion model (pluggable, e.g. for the simulated world in ``drivers/sim``): pass
``motion=callable`` where ``callable(target: WheelTarget, dt_s: float) -> WheelMotion``. It is
called on the fake's thread about ``tick_hz`` times a second with what the MCU is driving
toward *now* (already zero under e-stop, lockout or watchdog; speeds limited by
SET_MAX_SPEED, ``accel_mps2`` by SET_MAX_ACCEL) and the time elapsed on the fake's clock since
the previous call; it returns how far each side travelled in that interval and each side's
current speed. The fake accumulates travel as i32 millimetres (so wrap-around happens as on
the wire) and reports it in ``0x8800``. The default, :class:`SlewMotion`, slews each side
toward the target at ``accel_mps2``. The simulated world's plant (:class:`drivers.sim.ptys.SimWheelMotion`)
reports the simulated robot's wheels: stopped when it is blocked by an obstacle, turning at
the commanded speed with ``sim.wheel_slip`` while the body stays put.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.husky.kinematics import slew_toward

__all__ = ["MotionModel", "SlewMotion", "WheelMotion", "WheelPlant", "WheelTarget", "signed_i32", "wrap_i32"]

_I32 = 1 << 32


@dataclass(frozen=True, slots=True)
class WheelTarget:
    """What the MCU drives each side toward now (m/s) and the ramp rate (m/s²)."""

    left_mps: float
    right_mps: float
    accel_mps2: float


@dataclass(frozen=True, slots=True)
class WheelMotion:
    """One plant step: travel of each side during the step (m) and speeds at its end (m/s)."""

    left_delta_m: float
    right_delta_m: float
    left_mps: float
    right_mps: float


MotionModel = Callable[[WheelTarget, float], WheelMotion]


class SlewMotion:
    """Each side's speed ramps toward the target at ``accel_mps2``; travel is integrated with
    the trapezoid rule."""

    def __init__(self) -> None:
        self.left_mps = 0.0
        self.right_mps = 0.0

    def __call__(self, target: WheelTarget, dt_s: float) -> WheelMotion:
        step = target.accel_mps2 * dt_s
        left = slew_toward(self.left_mps, target.left_mps, step)
        right = slew_toward(self.right_mps, target.right_mps, step)
        motion = WheelMotion((self.left_mps + left) / 2 * dt_s, (self.right_mps + right) / 2 * dt_s, left, right)
        self.left_mps, self.right_mps = left, right
        return motion


@dataclass
class WheelPlant:
    """Each side's encoder travel (the u32 bit pattern of the MCU's i32 millimetres, so it wraps
    as on the wire), the sub-millimetre remainder not yet counted, and the speeds (m/s)."""

    travel_mm: list[int] = field(default_factory=lambda: [0, 0])
    residual_mm: list[float] = field(default_factory=lambda: [0.0, 0.0])
    speed_mps: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def advance(self, motion: WheelMotion) -> None:
        """Count one motion model step's travel (whole millimetres; the rest carries over)."""
        for side, delta_m in enumerate((motion.left_delta_m, motion.right_delta_m)):
            total_mm = self.residual_mm[side] + delta_m * 1000.0
            whole_mm = int(total_mm)
            self.residual_mm[side] = total_mm - whole_mm
            self.travel_mm[side] = wrap_i32(self.travel_mm[side] + whole_mm)
        self.speed_mps = [motion.left_mps, motion.right_mps]


def wrap_i32(value: int) -> int:
    """``value`` as the u32 bit pattern of an i32 (so additions wrap like the MCU's)."""
    return value % _I32


def signed_i32(value: int) -> int:
    value %= _I32
    return value - _I32 if value >= 1 << 31 else value
