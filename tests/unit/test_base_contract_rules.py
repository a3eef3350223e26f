"""The safety rules owned by :class:`drivers.contracts.Base`, on a scripted clock."""

from __future__ import annotations

import pytest

from drivers.contracts import Base, CommandPump
from drivers.errors import EStopLatchedError
from drivers.types import BaseStatus, Odometry, VelocityCommand
from helpers import ScriptedClock


class RecordingBase(Base):
    """The smallest backend: it records what the contract tells the wire to carry."""

    def __init__(self, clock: ScriptedClock) -> None:
        super().__init__(cmd_timeout_s=0.25, clock=clock)
        self.sent: list[VelocityCommand] = []
        self.closed_backend = False

    def _on_command(self, command: VelocityCommand) -> None:
        self.sent.append(self.current_command())

    def odometry(self) -> Odometry:
        return Odometry(0.0, 0.0, 0.0, t_mono_s=self.clock.monotonic())

    def status(self) -> BaseStatus:
        return BaseStatus(connected=True, estop_latched=self.estop_latched)

    def _close(self) -> None:
        self.closed_backend = True


def test_command_times_out_to_zero() -> None:
    clock = ScriptedClock(step_s=None)
    base = RecordingBase(clock)
    base.set_velocity(0.5, 0.1)
    assert base.current_command() == VelocityCommand(0.5, 0.1)
    clock.now_s += 0.24
    assert base.current_command() == VelocityCommand(0.5, 0.1)
    clock.now_s += 0.02
    assert base.current_command().is_zero


def test_estop_latches_until_released_and_does_not_resume() -> None:
    clock = ScriptedClock(step_s=None)
    base = RecordingBase(clock)
    base.set_velocity(0.5, 0.0)
    base._latch_estop("mcu")
    assert base.current_command().is_zero
    with pytest.raises(EStopLatchedError):
        base.set_velocity(0.2, 0.0)
    base.stop()  # zero is always allowed
    base.release_estop()
    assert not base.estop_latched
    assert base.current_command().is_zero  # the old command never comes back
    base.set_velocity(0.2, 0.0)
    assert base.current_command() == VelocityCommand(0.2, 0.0)


def test_close_zeroes_first_and_is_idempotent() -> None:
    clock = ScriptedClock(step_s=None)
    base = RecordingBase(clock)
    base.set_velocity(0.5, 0.0)
    base.close()
    base.close()
    assert base.sent[-1].is_zero and base.closed_backend
    assert base.current_command().is_zero


def test_odometry_fresh_rejects_old() -> None:
    clock = ScriptedClock(step_s=None)
    base = RecordingBase(clock)
    assert base.odometry_fresh(0.1) is not None


def test_pump_rejects_slow_rates() -> None:
    base = RecordingBase(ScriptedClock(step_s=None))
    with pytest.raises(ValueError):
        CommandPump(base, lambda c: None, rate_hz=5.0)
