"""Teleop input for capture (``huskyloc capture --mode teleop``): gamepad (joystick/evdev) or
terminal keyboard -> :class:`TeleopState` -> a velocity allowed only while the dead-man is held."""

from huskyloc.teleop.control import GamepadMapper, KeyboardMapper, TeleopController, TeleopState
from huskyloc.teleop.inputs import GamepadInput, KeyboardInput, TeleopInput, open_teleop_input

__all__ = [
    "GamepadInput",
    "GamepadMapper",
    "KeyboardInput",
    "KeyboardMapper",
    "TeleopController",
    "TeleopInput",
    "TeleopState",
    "open_teleop_input",
]
