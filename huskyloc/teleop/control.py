"""Teleop state and the velocity it allows (DESIGN.md §8.5: motion only while the dead-man
is held; release, gamepad loss or keyboard silence gives zero).

:class:`GamepadMapper` turns raw joystick/evdev events into a :class:`TeleopState`;
:class:`KeyboardMapper` does the same for key bytes; :class:`TeleopController` turns the state
into a :class:`VelocityCommand` with the Clearpath-style scales (``TeleopConfig``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from drivers.types import ZERO_COMMAND, VelocityCommand
from huskyloc.config import TeleopConfig
from huskyloc.teleop.codec import (
    EV_ABS,
    EV_KEY,
    EV_SYN,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    SYN_DROPPED,
    InputEvent,
    JsEvent,
    Key,
)

__all__ = ["GamepadMapper", "KeyboardMapper", "TeleopController", "TeleopState"]

JS_AXIS_MAX = 32767.0


@dataclass(frozen=True, slots=True)
class TeleopState:
    """What the operator asks for now. ``linear``/``angular`` in [-1, 1] (forward and
    counter-clockwise positive); ``t_input_s`` is the clock time of the last input."""

    linear: float = 0.0
    angular: float = 0.0
    deadman: bool = False
    turbo: bool = False
    release: bool = False
    connected: bool = False
    t_input_s: float = float("-inf")
    #: keyboard: motion lapses ``input_timeout_s`` after the last key (no key-up events)
    needs_keepalive: bool = False


RELEASED = TeleopState()


def _shape(value: float, deadzone: float, invert: bool) -> float:
    value = max(-1.0, min(1.0, value))
    if abs(value) < deadzone:
        return 0.0
    # rescale so the output starts at 0 at the dead-zone edge instead of jumping
    scaled = (abs(value) - deadzone) / (1.0 - deadzone)
    signed = scaled if value > 0 else -scaled
    return -signed if invert else signed


class GamepadMapper:
    """Raw button/axis events -> :class:`TeleopState` for one mapping (joystick numbers or
    evdev codes, both from ``TeleopConfig``)."""

    def __init__(self, config: TeleopConfig, *, evdev: bool = False,
                 axis_ranges: dict[int, tuple[int, int]] | None = None):
        self.config = config
        self.evdev = evdev
        self.axis_ranges = dict(axis_ranges or {})
        self._buttons: dict[int, bool] = {}
        self._axes: dict[int, float] = {}
        self.state = RELEASED

    def _button_ids(self) -> tuple[int, int, int]:
        c = self.config
        if self.evdev:
            return c.evdev_deadman_code, c.evdev_turbo_code, c.evdev_release_code
        return c.deadman_button, c.turbo_button, c.release_button

    def _axis_ids(self) -> tuple[int, int]:
        c = self.config
        return (c.evdev_axis_linear_code, c.evdev_axis_angular_code) if self.evdev else (c.axis_linear, c.axis_angular)

    def connect(self, now_s: float) -> None:
        """A (re)opened device starts released: motion needs a fresh dead-man press."""
        self._buttons.clear()
        self._axes.clear()
        self.state = replace(RELEASED, connected=True, t_input_s=now_s)

    def disconnect(self) -> None:
        self._buttons.clear()
        self._axes.clear()
        self.state = RELEASED

    def on_js(self, event: JsEvent, now_s: float) -> None:
        if event.kind == JS_EVENT_BUTTON:
            self._buttons[event.number] = event.value != 0
        elif event.kind == JS_EVENT_AXIS:
            self._axes[event.number] = event.value / JS_AXIS_MAX
        self._rebuild(now_s)

    def on_evdev(self, event: InputEvent, now_s: float) -> None:
        if event.type == EV_KEY:
            self._buttons[event.code] = event.value != 0  # 1 press, 2 autorepeat, 0 release
        elif event.type == EV_ABS:
            low, high = self.axis_ranges.get(event.code, (-self.config.axis_max, self.config.axis_max))
            middle, half = (low + high) / 2.0, max(1.0, (high - low) / 2.0)
            self._axes[event.code] = (event.value - middle) / half
        elif event.type == EV_SYN and event.code == SYN_DROPPED:
            # the kernel dropped events: our picture is wrong until a fresh press
            self._buttons.clear()
            self._axes.clear()
        self._rebuild(now_s)

    def _rebuild(self, now_s: float) -> None:
        deadman_id, turbo_id, release_id = self._button_ids()
        linear_id, angular_id = self._axis_ids()
        c = self.config
        self.state = TeleopState(
            linear=_shape(self._axes.get(linear_id, 0.0), c.deadzone, c.invert_linear),
            angular=_shape(self._axes.get(angular_id, 0.0), c.deadzone, c.invert_angular),
            deadman=self._buttons.get(deadman_id, False), turbo=self._buttons.get(turbo_id, False),
            release=self._buttons.get(release_id, False), connected=True, t_input_s=now_s)


_KEY_MOTION: dict[Key, tuple[float, float]] = {
    Key.FORWARD: (1.0, 0.0), Key.BACK: (-1.0, 0.0), Key.LEFT: (0.0, 1.0), Key.RIGHT: (0.0, -1.0),
    Key.FORWARD_LEFT: (1.0, 1.0), Key.FORWARD_RIGHT: (1.0, -1.0),
}


class KeyboardMapper:
    """Key presses -> :class:`TeleopState`. A terminal has no key-up: a held key is seen as
    its auto-repeat, so the state carries ``needs_keepalive`` and the controller lets it lapse."""

    def __init__(self) -> None:
        self.state = replace(RELEASED, connected=True, needs_keepalive=True)

    def on_key(self, key: Key, turbo: bool, now_s: float) -> None:
        if key in _KEY_MOTION:
            linear, angular = _KEY_MOTION[key]
            self.state = TeleopState(linear, angular, deadman=True, turbo=turbo, connected=True,
                                     t_input_s=now_s, needs_keepalive=True)
        elif key is Key.STOP:
            self.state = replace(RELEASED, connected=True, t_input_s=now_s, needs_keepalive=True)
        elif key is Key.RELEASE:
            self.state = replace(RELEASED, connected=True, release=True, t_input_s=now_s, needs_keepalive=True)

    def disconnect(self) -> None:
        self.state = RELEASED


class TeleopController:
    """State -> velocity. Zero unless connected and the dead-man is held (and, for the
    keyboard, a key came within ``input_timeout_s``)."""

    def __init__(self, config: TeleopConfig):
        self.config = config

    def held(self, state: TeleopState, now_s: float) -> bool:
        if not (state.connected and state.deadman):
            return False
        return not (state.needs_keepalive and now_s - state.t_input_s > self.config.input_timeout_s)

    def command(self, state: TeleopState, now_s: float) -> VelocityCommand:
        if not self.held(state, now_s):
            return ZERO_COMMAND
        c = self.config
        linear_scale = c.turbo_linear_mps if state.turbo else c.linear_mps
        angular_scale = c.turbo_angular_radps if state.turbo else c.angular_radps
        return VelocityCommand(state.linear * linear_scale, state.angular * angular_scale)
