"""Husky A200 base over RS-232 (Horizon): the :class:`~drivers.contracts.Base` facade.

Start-up (spec §6.1), on first connect and after every reconnect: SET_MAX_ACCEL, SET_MAX_SPEED,
one-shot encoders (the first reading is the odometry origin), platform and firmware info
(best effort), then subscriptions: encoders at ``encoder_hz``, safety at ``safety_hz``,
system status and power at ``status_hz``. A :class:`~drivers.contracts.CommandPump` sends
SET_DIFF_WHEEL_SPEEDS every cycle (zeros when idle; spec §6.6), each one ACKed; a new command
also kicks the pump so it goes out at once.

Safety: the Base owns the command timeout and the e-stop latch; here an MCU E-STOP or LOCKOUT
bit latches it, and after a latch, a release or a reconnect a zero is on the wire (ACKed)
before any non-zero command (the MCU does not buffer commands during a stop and acts on the
latest one when released; spec §6.6). Closing sends zero, then unsubscribes; an open base
is closed at interpreter exit.

Reconnect: a supervisor (:class:`drivers.link.ReconnectingReader` over the whole start-up-checked
link) reopens the port when it disappears, or when the MCU has been silent for
``silence_timeout_s``: at once, then with ``reconnect_backoff_s`` doubling up to
``reconnect_backoff_max_s`` between tries (:class:`drivers.link.Backoff`). While
disconnected, ``odometry()`` keeps the time of its last reading, so it reads as stale.
"""

from __future__ import annotations

import atexit
import threading
from dataclasses import dataclass
from typing import Literal

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import DEFAULT_CMD_TIMEOUT_S, Base, CommandPump
from drivers.errors import DeviceUnavailableError, DriverError, TransportError
from drivers.husky.horizon import HorizonFrame
from drivers.husky.horizon_link import HorizonLink, HorizonNakError, LinkSettings
from drivers.husky.horizon_messages import (
    FREQ_UNSUBSCRIBE,
    DiffWheelSpeeds,
    Encoders,
    FirmwareInfo,
    MaxAccel,
    MaxSpeed,
    McuMessage,
    MessageType,
    PlatformInfo,
    PowerSystem,
    SafetyFlag,
    SafetySystem,
    SystemStatus,
)
from drivers.husky.kinematics import body_to_wheels, clamp_body, saturate_wheels
from drivers.husky.odometry import EncoderOdometry
from drivers.link import Backoff, LinkLostError, ReconnectingReader
from drivers.types import ZERO_COMMAND, BaseStatus, Odometry, VelocityCommand

__all__ = ["A200Base", "A200Settings"]

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class A200Settings:
    """Everything the A200 driver needs besides the port URL (defaults: spec §6)."""

    baudrate: int = 115200
    track_width_m: float = 0.555
    skid_multiplier: float = 1.875
    #: wheel (side) speed limit, also sent as SET_MAX_SPEED; saturation keeps the side ratio
    max_speed_mps: float = 1.0
    #: ramp rate sent with every command and as SET_MAX_ACCEL
    max_accel_mps2: float = 5.0
    max_linear_mps: float = 1.0
    max_angular_radps: float = 2.0
    #: encoder stream rate, rounded to whole Hz on the wire
    encoder_hz: float = 50
    safety_hz: int = 10
    status_hz: int = 1
    command_rate_hz: float = 20.0
    ack_timeout_s: float = 0.2
    ack_retries: int = 3
    ack_match: Literal["type", "any"] = "type"
    connect_timeout_s: float = 5.0
    reconnect_backoff_s: float = 0.5
    #: the wait between tries doubles up to this while the device stays away
    reconnect_backoff_max_s: float = 5.0
    silence_timeout_s: float = 1.0
    #: an encoder step larger than this (plus what max speed allows since the previous
    #: reading) is a glitch and is not integrated (husky_base: 1 rad of wheel = 0.165 m)
    jump_guard_m: float = 0.165
    #: send a new command at once instead of at the next pump cycle
    kick_on_command: bool = True

    def __post_init__(self) -> None:
        Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_max_s)  # raises ValueError

    @property
    def backoff(self) -> Backoff:
        return Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_max_s)

    def link(self) -> LinkSettings:
        return LinkSettings(baudrate=self.baudrate, ack_timeout_s=self.ack_timeout_s,
                            ack_retries=self.ack_retries, ack_match=self.ack_match)


class A200Base(Base):
    """A Husky A200 on ``url`` (anything ``serial.serial_for_url`` opens).

    The constructor connects and runs the start-up sequence; it raises
    :class:`DeviceUnavailableError` if that does not succeed within ``connect_timeout_s``.
    """

    def __init__(self, url: str, settings: A200Settings | None = None, *,
                 cmd_timeout_s: float = DEFAULT_CMD_TIMEOUT_S, clock: Clock = SYSTEM_CLOCK):
        super().__init__(cmd_timeout_s=cmd_timeout_s, clock=clock)
        self.url = url
        self.settings = settings or A200Settings()
        self._state_lock = threading.Lock()
        self._odometry = EncoderOdometry(self.settings.track_width_m, self.settings.skid_multiplier,
                                         jump_guard_m=self.settings.jump_guard_m,
                                         max_speed_mps=self.settings.max_speed_mps)
        self._safety: SafetySystem | None = None
        self._safety_t_s = float("-inf")
        self._system: SystemStatus | None = None
        self._power: PowerSystem | None = None
        self.platform_info: PlatformInfo | None = None
        self.firmware_info: FirmwareInfo | None = None
        self._ready = threading.Event()
        self._zero_owed = True
        self.reconnects = 0
        self.link = HorizonLink(url, self._on_data, settings=self.settings.link(), clock=clock)
        self._pump = CommandPump(self, self._write_command, rate_hz=self.settings.command_rate_hz,
                                 name="a200-command-pump")
        self._supervisor: ReconnectingReader[HorizonLink] = ReconnectingReader(
            open=self._reconnect, read=self._watch, close=lambda link: None,  # _close needs it open
            backoff=self.settings.backoff, name="a200-supervisor", retry_at_once=True,
            connection_made=self._reconnected, connection_lost=self._connection_lost,
            open_failed=self._reconnect_failed)
        self._connect_first()
        self._pump.start()
        self._supervisor.start(self.link)
        # a program that forgets close() still zeroes the base when the interpreter exits
        atexit.register(self.close)

    # -- Base hooks ------------------------------------------------------------------------------
    def odometry(self) -> Odometry:
        return self._odometry.odometry()

    def status(self) -> BaseStatus:
        now_s = self.clock.monotonic()
        with self._state_lock:
            safety, system, safety_t_s = self._safety, self._system, self._safety_t_s
        connected = self._ready.is_set() and now_s - self.link.last_rx_t_s <= self.settings.silence_timeout_s
        faults: list[str] = []
        if not self.link.connected:
            faults.append("disconnected")
        elif not connected:
            faults.append("mcu_silent")
        flags = safety.flags if safety is not None else 0
        faults += [f"mcu_{name}" for name, on in SafetySystem(flags).named.items() if on]
        if self._odometry.jumps:
            faults.append(f"encoder_jumps={self._odometry.jumps}")
        return BaseStatus(
            connected=connected, estop=bool(flags & SafetyFlag.ESTOP), estop_latched=self.estop_latched,
            lockout=bool(flags & SafetyFlag.LOCKOUT), timeout=bool(flags & SafetyFlag.TIMEOUT),
            no_battery=bool(flags & SafetyFlag.NO_BATTERY), current_limit=bool(flags & SafetyFlag.CURRENT_LIMIT),
            battery_v=system.voltages_v[0] if system is not None and system.voltages_v else None,
            temperatures_c=system.temperatures_c if system is not None else (),
            faults=tuple(faults), t_mono_s=safety_t_s)

    def info(self) -> dict[str, object]:
        data: dict[str, object] = {"backend": "a200", "url": self.url}
        if self.platform_info is not None:
            data.update(model=self.platform_info.model, revision=self.platform_info.revision,
                        serial=self.platform_info.serial,
                        hardware_id=f"Husky {self.platform_info.model}-{self.platform_info.serial}")
        if self.firmware_info is not None:
            fw = self.firmware_info
            data.update(firmware=f"{fw.firmware_major}.{fw.firmware_minor}",
                        protocol=f"{fw.protocol_major}.{fw.protocol_minor}")
        return data

    @property
    def system_status(self) -> SystemStatus | None:
        return self._system

    def motor_currents_a(self) -> tuple[float, ...] | None:
        """Left and right drive currents from DATA_SYSTEM_STATUS (``status_hz``), if reported."""
        system = self._system
        if system is None or len(system.currents_a) < 3:
            return None
        return system.currents_a[1:3]

    @property
    def power(self) -> PowerSystem | None:
        return self._power

    def _on_command(self, command: VelocityCommand) -> None:
        if self.settings.kick_on_command:
            self._pump.kick()

    def _latch_estop(self, reason: str) -> None:
        self._zero_owed = True
        super()._latch_estop(reason)

    def release_estop(self) -> None:
        self._zero_owed = True
        super().release_estop()

    def _close(self) -> None:
        atexit.unregister(self.close)
        self._supervisor.stop(join_timeout_s=5.0)
        try:
            self._pump.stop(final=ZERO_COMMAND)
        except DriverError as exc:
            log.warning("a200.final_zero_failed", url=self.url, error=str(exc))
        if self._ready.is_set():
            self._unsubscribe()
        self._ready.clear()
        self.link.close()
        log.info("a200.closed", url=self.url)

    # -- commands --------------------------------------------------------------------------------
    def wheel_frame(self, command: VelocityCommand) -> HorizonFrame:
        """The SET_DIFF_WHEEL_SPEEDS frame for ``command`` with every limit applied."""
        s = self.settings
        linear, angular = clamp_body(command.linear_mps, command.angular_radps, s.max_linear_mps,
                                     s.max_angular_radps)
        wheels = saturate_wheels(body_to_wheels(linear, angular, s.track_width_m, s.skid_multiplier),
                                 s.max_speed_mps)
        return DiffWheelSpeeds(wheels.left_mps, wheels.right_mps, s.max_accel_mps2, s.max_accel_mps2).frame()

    def _write_command(self, command: VelocityCommand) -> None:
        if not self._ready.is_set():
            raise TransportError(f"{self.url}: not connected")
        if self._zero_owed and not command.is_zero:
            self.link.send(self.wheel_frame(ZERO_COMMAND))
            self._zero_owed = False
        self.link.send(self.wheel_frame(command))
        if command.is_zero:
            self._zero_owed = False

    # -- receive (reader thread) -------------------------------------------------------------------
    def _on_data(self, frame: HorizonFrame, message: McuMessage, t_s: float) -> None:
        if isinstance(message, Encoders):
            self._odometry.update(message, t_s)
        elif isinstance(message, SafetySystem):
            with self._state_lock:
                self._safety, self._safety_t_s = message, t_s
            if message.has(SafetyFlag.ESTOP):
                self._latch_estop("mcu e-stop")
            elif message.has(SafetyFlag.LOCKOUT):
                self._latch_estop("mcu lockout")
        elif isinstance(message, SystemStatus):
            with self._state_lock:
                self._system = message
        elif isinstance(message, PowerSystem):
            with self._state_lock:
                self._power = message
        elif isinstance(message, PlatformInfo):
            self.platform_info = message
        elif isinstance(message, FirmwareInfo):
            self.firmware_info = message

    # -- connection --------------------------------------------------------------------------------
    def _connect_first(self) -> None:
        deadline_s = self.clock.monotonic() + self.settings.connect_timeout_s
        while True:
            try:
                self._connect()
                return
            except HorizonNakError as exc:
                self.link.close()
                raise DeviceUnavailableError(f"{self.url}: start-up refused: {exc}") from exc
            except DriverError as exc:
                self.link.close()
                if self.clock.monotonic() + self.settings.reconnect_backoff_s > deadline_s:
                    raise DeviceUnavailableError(
                        f"{self.url}: no Husky A200 answering within {self.settings.connect_timeout_s:.1f} s: "
                        f"{exc}") from exc
                self._supervisor.wait(self.settings.reconnect_backoff_s)

    def _connect(self) -> None:
        """Open and run the start-up sequence (spec §6.1); raises DriverError."""
        s = self.settings
        self._ready.clear()
        # asked again below: after a reconnect, info() must say which MCU answers now
        self.platform_info = self.firmware_info = None
        self.link.open()
        self.link.send(MaxAccel(s.max_accel_mps2, s.max_accel_mps2).frame())
        self.link.send(MaxSpeed(s.max_speed_mps, s.max_speed_mps).frame())
        timeout_s = max(0.5, 2 * s.ack_timeout_s)
        self.link.request_once(MessageType.DATA_ENCODER, timeout_s)
        for info_type in (MessageType.DATA_PLATFORM_INFO, MessageType.DATA_FIRMWARE_INFO):
            try:
                self.link.request_once(info_type, timeout_s)
            except DriverError as exc:  # informational only (spec §6.1: ROS1 only)
                if not self.link.connected:
                    raise
                log.info("a200.info_unavailable", type=f"{int(info_type):#06x}", error=str(exc))
        for data_type, rate_hz in self._subscriptions():
            self.link.request(data_type, rate_hz)
        self._zero_owed = True
        self._ready.set()
        log.info("a200.ready", **self.info())

    def _subscriptions(self) -> list[tuple[int, int]]:
        s = self.settings
        return [(int(MessageType.DATA_ENCODER), round(s.encoder_hz)), (MessageType.DATA_SAFETY_SYSTEM, s.safety_hz),
                (MessageType.DATA_SYSTEM_STATUS, s.status_hz), (MessageType.DATA_POWER_SYSTEM, s.status_hz)]

    def _unsubscribe(self) -> None:
        for data_type, _ in self._subscriptions():
            try:
                self.link.request(data_type, FREQ_UNSUBSCRIBE)
            except DriverError as exc:  # best effort: the port is closing anyway
                log.debug("a200.unsubscribe_failed", type=f"{int(data_type):#06x}", error=str(exc))
                return

    # -- supervisor (drivers.link.ReconnectingReader; its thread) ----------------------------------
    def _watch(self, link: HorizonLink) -> None:
        """One supervision period; raises LinkLostError when the link dropped or went silent."""
        if self._supervisor.wait(min(0.05, self.settings.silence_timeout_s / 4)):
            return
        silent = self.clock.monotonic() - link.last_rx_t_s > self.settings.silence_timeout_s
        if not link.connected or not self._ready.is_set() or silent:
            raise LinkLostError("silent" if link.connected else "disconnected")

    def _connection_lost(self, exc: BaseException) -> None:
        if self._ready.is_set():
            log.warning("a200.connection_lost", url=self.url, reason=str(exc))
            self._ready.clear()
        self.link.close()

    def _reconnect(self) -> HorizonLink:
        self.link.close()
        self._connect()
        return self.link

    def _reconnect_failed(self, exc: BaseException, attempts: int) -> None:
        self.link.close()
        # first failure at WARNING, then quietly: a robot may stay unplugged for hours
        (log.warning if attempts == 1 else log.debug)("a200.reconnect_failed", url=self.url,
                                                      error=str(exc), failures=attempts)

    def _reconnected(self, link: HorizonLink) -> None:
        self.reconnects += 1
        log.info("a200.reconnected", url=self.url, reconnects=self.reconnects)
        self._pump.kick()
