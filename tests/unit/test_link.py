"""The one reconnecting reader and its back-off (drivers.link): the policy's checks and waits,
and the loop's open -> read -> close -> back off -> reopen on a scripted device (no real waits:
the back-off is recorded, not slept)."""

from __future__ import annotations

import threading

import pytest

from drivers.link import Backoff, LinkLostError, ReconnectingReader
from helpers.waiting import wait_until


def test_backoff_doubles_up_to_its_cap() -> None:
    backoff = Backoff(0.5, 5.0)
    assert [backoff.delay_s(n) for n in range(1, 8)] == [0.5, 1.0, 2.0, 4.0, 5.0, 5.0, 5.0]
    assert backoff.delay_s(10_000) == 5.0  # no overflow after a robot unplugged for days
    assert Backoff.constant(0.25).delay_s(7) == 0.25


@pytest.mark.parametrize(("args", "field"), [
    ((0.0, 1.0), "initial_s"), ((-1.0, 1.0), "initial_s"), ((float("nan"), 1.0), "initial_s"),
    ((1.0, 0.5), "max_s"), ((1.0, float("inf")), "max_s"), ((1.0, 2.0, 0.5), "factor"),
])
def test_a_backoff_that_cannot_work_is_refused_naming_the_field(args: tuple[float, ...], field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}: "):
        Backoff(*args)


def test_settings_fields_are_named_in_the_error() -> None:
    with pytest.raises(ValueError, match=r"^reconnect_backoff_max_s: must be >= reconnect_backoff_s \(0\.5\)"):
        Backoff.from_fields(0.5, 0.2)


class ScriptedDevice:
    """Opens fail ``fail_opens`` times, then succeed; each connection serves ``reads`` reads,
    then the device vanishes."""

    def __init__(self, fail_opens: int, reads: int):
        self.fail_opens, self.reads = fail_opens, reads
        self.events: list[str] = []
        self.pauses_s: list[float] = []
        self.handles = 0
        self.lock = threading.Lock()

    def open(self) -> int:
        with self.lock:
            if self.fail_opens:
                self.fail_opens -= 1
                self.events.append("open_failed")
                raise OSError("no such device")
            self.handles += 1
            self.events.append(f"open {self.handles}")
            return self.handles

    def read(self, handle: int) -> None:
        with self.lock:
            if self.reads == 0:
                raise LinkLostError("gone")
            self.reads -= 1
            self.events.append(f"read {handle}")

    def close(self, handle: int) -> None:
        self.events.append(f"close {handle}")

    def pause(self, delay_s: float) -> None:
        self.pauses_s.append(delay_s)


def test_the_reader_reopens_with_the_backoff_after_failures_and_losses() -> None:
    device = ScriptedDevice(fail_opens=3, reads=2)
    lost: list[str] = []
    made: list[int] = []
    reader: ReconnectingReader[int] = ReconnectingReader(
        open=device.open, read=device.read, close=device.close, backoff=Backoff(0.5, 1.5), name="test",
        connection_made=made.append, connection_lost=lambda exc: lost.append(str(exc)), pause=device.pause)
    reader.start()
    assert wait_until(lambda: len(lost) >= 2, 10.0)
    assert reader.stop()
    # three failed opens: 0.5, 1.0, 1.5 (capped); then each loss waits the initial period again
    assert device.pauses_s[:4] == [0.5, 1.0, 1.5, 0.5]
    assert device.events[:6] == ["open_failed"] * 3 + ["open 1", "read 1", "read 1"]
    assert device.events[6:8] == ["close 1", "open 2"]
    assert made[:2] == [1, 2] and lost[:2] == ["gone", "gone"]


def test_retry_at_once_skips_the_wait_after_a_loss_only() -> None:
    device = ScriptedDevice(fail_opens=0, reads=0)
    reader: ReconnectingReader[int] = ReconnectingReader(
        open=device.open, read=device.read, close=device.close, backoff=Backoff(0.5, 5.0), name="test",
        retry_at_once=True, pause=device.pause)
    reader.start(handle=0)  # the owner opened the first connection itself
    assert wait_until(lambda: device.handles >= 3, 10.0)
    reader.stop()
    assert device.pauses_s == []
    assert device.events[:2] == ["close 0", "open 1"]


def test_stop_closes_the_handle_and_ends_a_real_backoff_wait() -> None:
    opened = threading.Event()
    closed: list[int] = []

    def read(handle: int) -> None:
        opened.set()
        raise LinkLostError("gone")

    reader: ReconnectingReader[int] = ReconnectingReader(
        open=lambda: 1, read=read, close=closed.append, backoff=Backoff(3600.0, 3600.0), name="test")
    reader.start()
    assert opened.wait(10.0)
    assert reader.stop(join_timeout_s=10.0)  # would sit an hour in the back-off otherwise
    assert closed == [1] and reader.handle is None and reader.stopping
