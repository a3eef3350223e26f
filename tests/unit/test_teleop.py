"""Teleop: js_event / input_event / key decoding, the dead-man rule, device loss, keyboard."""

from __future__ import annotations

import os
import struct
import termios
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.clock import SYSTEM_CLOCK
from drivers.types import VelocityCommand
from helpers import WarpClock, wait_until
from huskyloc.config import TeleopConfig
from huskyloc.teleop.codec import (
    EV_ABS,
    EV_KEY,
    EV_SYN,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
    SYN_DROPPED,
    EvdevCodec,
    InputEvent,
    JoystickCodec,
    JsEvent,
    Key,
    KeyboardCodec,
)
from huskyloc.teleop.control import GamepadMapper, KeyboardMapper, TeleopController, TeleopState
from huskyloc.teleop.inputs import GamepadInput, KeyboardInput

CONFIG = TeleopConfig()
LB, RB, START = 4, 5, 7


def js(kind: int, number: int, value: int, t: int = 0) -> JsEvent:
    return JsEvent(t, value, kind, number)


# -- codecs -----------------------------------------------------------------------------------
def test_js_event_layout_matches_linux_joystick_h() -> None:
    raw = struct.pack("<IhBB", 123456, -32767, JS_EVENT_AXIS, 1)
    assert len(raw) == 8
    (event,) = JoystickCodec().feed(raw)
    assert event == JsEvent(123456, -32767, JS_EVENT_AXIS, 1)
    init = JsEvent(0, 1, JS_EVENT_BUTTON | JS_EVENT_INIT, 4)
    assert init.is_init and init.kind == JS_EVENT_BUTTON


@given(st.lists(st.tuples(st.integers(0, 2**32 - 1), st.integers(-32768, 32767), st.sampled_from([1, 2, 0x81, 0x82]),
                          st.integers(0, 255)), max_size=20),
       st.lists(st.integers(1, 17), min_size=1, max_size=10))
def test_js_codec_survives_any_chunking(events: list[tuple[int, int, int, int]], cuts: list[int]) -> None:
    stream = b"".join(JsEvent(*e).pack() for e in events)
    codec, out, i, k = JoystickCodec(), [], 0, 0
    while i < len(stream):
        size = cuts[k % len(cuts)]
        out += codec.feed(stream[i:i + size])
        i, k = i + size, k + 1
    assert out == [JsEvent(*e) for e in events]


def test_evdev_layout_is_native_timeval_then_type_code_value() -> None:
    codec = EvdevCodec()
    assert codec.STRUCT.size == struct.calcsize("@llHHi")
    raw = struct.pack("@llHHi", 10, 500, EV_KEY, 310, 1)
    assert codec.feed(raw[:5]) == []
    assert codec.feed(raw[5:]) == [InputEvent(10, 500, EV_KEY, 310, 1)]


def test_keyboard_codec_letters_turbo_arrows_and_split_escapes() -> None:
    codec = KeyboardCodec()
    assert codec.feed(b"wW a?") == [(Key.FORWARD, False), (Key.FORWARD, True), (Key.STOP, False), (Key.LEFT, False)]
    assert codec.feed(b"\x1b[") == []
    assert codec.feed(b"Ad\x1bOD") == [(Key.FORWARD, False), (Key.RIGHT, False), (Key.LEFT, False)]
    assert codec.feed(b"\x1bzr") == [(Key.RELEASE, False)]


# -- mapping and the controller ---------------------------------------------------------------
def test_f710_mapping_dead_man_scales_and_turbo() -> None:
    mapper, control = GamepadMapper(CONFIG), TeleopController(CONFIG)
    mapper.connect(0.0)
    mapper.on_js(js(JS_EVENT_AXIS, 1, -32767), 0.0)  # left stick fully up
    mapper.on_js(js(JS_EVENT_AXIS, 0, -32767), 0.0)  # and fully left
    assert control.command(mapper.state, 0.0) == VelocityCommand(0.0, 0.0)  # no dead-man
    mapper.on_js(js(JS_EVENT_BUTTON, LB, 1), 0.1)
    command = control.command(mapper.state, 0.1)
    assert command.linear_mps == pytest.approx(0.4) and command.angular_radps == pytest.approx(0.6)
    mapper.on_js(js(JS_EVENT_BUTTON, RB, 1), 0.2)
    command = control.command(mapper.state, 100.0)  # a held gamepad needs no keep-alive
    assert command.linear_mps == pytest.approx(1.0) and command.angular_radps == pytest.approx(1.2)
    mapper.on_js(js(JS_EVENT_BUTTON, LB, 0), 0.3)
    assert control.command(mapper.state, 0.3) == VelocityCommand(0.0, 0.0)


def test_deadzone_and_partial_deflection() -> None:
    mapper, control = GamepadMapper(CONFIG), TeleopController(CONFIG)
    mapper.connect(0.0)
    mapper.on_js(js(JS_EVENT_BUTTON, LB, 1), 0.0)
    mapper.on_js(js(JS_EVENT_AXIS, 1, 2000), 0.0)  # stick noise inside the dead zone
    assert control.command(mapper.state, 0.0).linear_mps == 0.0
    mapper.on_js(js(JS_EVENT_AXIS, 1, 32767), 0.0)  # full back
    assert control.command(mapper.state, 0.0).linear_mps == pytest.approx(-0.4)
    mapper.on_js(js(JS_EVENT_AXIS, 1, -16384), 0.0)
    assert 0.15 < control.command(mapper.state, 0.0).linear_mps < 0.2


def test_evdev_codes_ranges_and_syn_dropped() -> None:
    # a PS4 pad on evdev reports sticks as 0..255 (centre 128)
    mapper = GamepadMapper(CONFIG, evdev=True, axis_ranges={1: (0, 255), 0: (0, 255)})
    control = TeleopController(CONFIG)
    mapper.connect(0.0)
    mapper.on_evdev(InputEvent(0, 0, EV_KEY, 310, 1), 0.0)  # BTN_TL
    mapper.on_evdev(InputEvent(0, 0, EV_ABS, 1, 0), 0.0)  # ABS_Y fully up
    assert control.command(mapper.state, 0.0).linear_mps == pytest.approx(0.4, rel=0.02)
    mapper.on_evdev(InputEvent(0, 0, EV_KEY, 310, 2), 0.1)  # autorepeat keeps it held
    assert mapper.state.deadman
    mapper.on_evdev(InputEvent(0, 0, EV_SYN, SYN_DROPPED, 0), 0.2)
    assert control.command(mapper.state, 0.2) == VelocityCommand(0.0, 0.0)


def test_reconnect_starts_released() -> None:
    mapper = GamepadMapper(CONFIG)
    mapper.connect(0.0)
    mapper.on_js(js(JS_EVENT_BUTTON, LB, 1), 0.0)
    mapper.disconnect()
    assert not mapper.state.connected and not mapper.state.deadman
    mapper.connect(1.0)
    assert mapper.state.connected and not mapper.state.deadman


def test_keyboard_motion_lapses_without_repeats() -> None:
    mapper, control = KeyboardMapper(), TeleopController(CONFIG)
    mapper.on_key(Key.FORWARD_LEFT, False, 10.0)
    assert control.command(mapper.state, 10.4) == VelocityCommand(0.4, 0.6)
    assert control.command(mapper.state, 10.6) == VelocityCommand(0.0, 0.0)  # silence > 0.5 s
    mapper.on_key(Key.BACK, True, 11.0)
    assert control.command(mapper.state, 11.0) == VelocityCommand(-1.0, 0.0)
    mapper.on_key(Key.STOP, False, 11.1)
    assert control.command(mapper.state, 11.1) == VelocityCommand(0.0, 0.0)
    mapper.on_key(Key.RELEASE, False, 11.2)
    assert mapper.state.release and not mapper.state.deadman


def test_disconnected_state_never_moves() -> None:
    held = TeleopState(linear=1.0, deadman=True, connected=False)
    assert TeleopController(CONFIG).command(held, 0.0) == VelocityCommand(0.0, 0.0)


# -- real device nodes: a FIFO speaking js_event, a pty for the keyboard ------------------------
@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "js0"
    os.mkfifo(path)
    return path


def open_writer(path: Path) -> int:
    """Open the FIFO's write end once the reader has it open."""
    deadline = time.monotonic() + 5.0
    while True:
        try:
            return os.open(path, os.O_WRONLY | os.O_NONBLOCK)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)


@pytest.mark.timeout(30)
def test_gamepad_over_a_fifo_moves_only_while_held_and_stops_on_loss(fifo: Path) -> None:
    config = TeleopConfig(device=str(fifo), reopen_interval_s=0.05)
    control = TeleopController(config)
    with GamepadInput(config, SYSTEM_CLOCK) as pad:
        fd = open_writer(fifo)
        # what the kernel sends on open, then the operator's input
        os.write(fd, b"".join(e.pack() for e in (
            JsEvent(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, LB), JsEvent(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 1))))
        os.write(fd, JsEvent(1, -32767, JS_EVENT_AXIS, 1).pack())
        assert wait_until(lambda: pad.state().linear > 0.9, 5.0)
        assert control.command(pad.state(), 0.0) == VelocityCommand(0.0, 0.0)
        os.write(fd, JsEvent(2, 1, JS_EVENT_BUTTON, LB).pack())
        assert wait_until(lambda: control.command(pad.state(), 0.0).linear_mps > 0.39, 5.0)
        os.write(fd, JsEvent(3, 0, JS_EVENT_BUTTON, LB).pack())  # dead-man released
        assert wait_until(lambda: control.command(pad.state(), 0.0) == VelocityCommand(0.0, 0.0), 5.0)
        os.write(fd, JsEvent(4, 1, JS_EVENT_BUTTON, LB).pack())
        assert wait_until(lambda: control.command(pad.state(), 0.0).linear_mps > 0.39, 5.0)
        os.close(fd)  # the gamepad is lost while held
        assert wait_until(lambda: not pad.state().connected, 5.0)
        assert control.command(pad.state(), 0.0) == VelocityCommand(0.0, 0.0)
        assert wait_until(lambda: pad.losses == 1, 5.0)
        fd = open_writer(fifo)  # back again: it needs a fresh dead-man press
        os.write(fd, JsEvent(5, -32767, JS_EVENT_AXIS, 1).pack())
        assert wait_until(lambda: pad.state().linear > 0.9, 5.0)
        assert control.command(pad.state(), 0.0) == VelocityCommand(0.0, 0.0)
        os.close(fd)


@pytest.mark.timeout(30)
def test_gamepad_missing_device_reads_released(tmp_path: Path) -> None:
    config = TeleopConfig(device=str(tmp_path / "nothing"), reopen_interval_s=0.05)
    with GamepadInput(config, SYSTEM_CLOCK) as pad:
        time.sleep(0.1)
        assert not pad.state().connected


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, int]]:
    master, slave = os.openpty()
    yield master, slave
    os.close(master)
    os.close(slave)


@pytest.mark.timeout(30)
def test_keyboard_over_a_pty_restores_the_terminal(pty_pair: tuple[int, int]) -> None:
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    control = TeleopController(TeleopConfig())
    clock = WarpClock()  # key stamps and the input timeout on a clock the test steps

    def key_seen_since(t_s: float) -> bool:
        return bool(wait_until(lambda: keys.state().t_input_s >= t_s, 10.0))

    with KeyboardInput(TeleopConfig(), clock, fd=slave) as keys:
        assert not termios.tcgetattr(slave)[3] & termios.ICANON  # cbreak while running
        assert termios.tcgetattr(slave)[3] & termios.ISIG  # Ctrl-C still stops capture
        os.write(master, b"w")
        assert wait_until(lambda: control.command(keys.state(), clock.monotonic()).linear_mps > 0.39, 5.0)
        clock.set_rate(0.01)  # real time (a slow, loaded machine) now barely moves the clock
        for _ in range(7):  # a held key: the terminal's auto-repeat, 0.7 s > input_timeout_s in all
            clock.advance(0.1)
            sent_s = clock.monotonic()
            os.write(master, b"\x1b[D")
            assert key_seen_since(sent_s)
            assert control.command(keys.state(), clock.monotonic()).angular_radps > 0.59  # still held
        clock.advance(TeleopConfig().input_timeout_s + 0.05)  # the repeat stops: the key lapses
        assert control.command(keys.state(), clock.monotonic()) == VelocityCommand(0.0, 0.0)
    assert termios.tcgetattr(slave) == before


def test_keyboard_needs_a_terminal(tmp_path: Path) -> None:
    from huskyloc.errors import InputError

    with open(tmp_path / "f", "w") as handle, pytest.raises(InputError, match="terminal"):
        KeyboardInput(TeleopConfig(), SYSTEM_CLOCK, fd=handle.fileno())
