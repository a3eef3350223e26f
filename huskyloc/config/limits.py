"""Physical limits shared by several config sections (field bounds)."""

from __future__ import annotations

__all__ = [
    "BACKOFF_MAX_S", "BAUD_MAX", "EVDEV_CODE_MAX", "HUSKY_MAX_ANGULAR_RADPS", "HUSKY_MAX_LINEAR_MPS",
    "IMAGE_SIDE_MAX", "JOYSTICK_INDEX_MAX", "MAP_EXTENT_M", "MAX_ACCEL_MPS2", "MAX_ANGULAR_ACCEL_RADPS2",
    "MOUNT_OFFSET_MAX_M", "PLATFORM_MAX_LINEAR_MPS", "SEED_MAX",
]

# Physical ranges shared by several fields. Speeds: the platforms' limits (A200: 1.0 m/s per the
# user manual and husky_base, shared/specs/husky-base.md; A300: 2.0 m/s; both 2.0 rad/s). Field
# bounds take the larger; BaseConfig checks its own backend's limit.
PLATFORM_MAX_LINEAR_MPS = {"sim": 1.0, "a200": 1.0, "a300": 2.0}
HUSKY_MAX_LINEAR_MPS = max(PLATFORM_MAX_LINEAR_MPS.values())
HUSKY_MAX_ANGULAR_RADPS = 2.0
MAX_ACCEL_MPS2 = 10.0  # stopping-distance and ramp settings; the firmware default is 5
MAX_ANGULAR_ACCEL_RADPS2 = 30.0
MAP_EXTENT_M = 1000.0  # an indoor map; any larger coordinate is a unit mistake (mm?)
MOUNT_OFFSET_MAX_M = 2.0  # a sensor on a 1 m robot
SEED_MAX = 2**32 - 1  # numpy's legacy seeding limit
BAUD_MAX = 12_000_000
BACKOFF_MAX_S = 300.0
IMAGE_SIDE_MAX = 8192
JOYSTICK_INDEX_MAX = 255
EVDEV_CODE_MAX = 0x2FF  # KEY_MAX in linux/input-event-codes.h
