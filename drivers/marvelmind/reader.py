"""The Marvelmind beacon as a :class:`drivers.contracts.Beacon`: a reader thread over
``serial.serial_for_url`` (``/dev/marvelmind``, ``/dev/ttyACM0``, ``/dev/serial/by-id/...``,
``hwgrep://``, ``socket://``, ``loop://``) feeding :class:`~drivers.marvelmind.codec.MarvelmindCodec`.

What it does about the failure modes of spec §8:

- decodes both firmware families and every §3 packet; positions flagged unavailable are
  published with ``valid=False`` and never returned by ``latest()`` (§8.1, §8.7);
- delivers a frame as soon as its last byte is read, reading ``max(1, in_waiting)`` bytes per
  call (§8.2, §8.12);
- catches everything in the loop; on EOF/EIO/hang-up it closes the port, backs off
  (doubling up to ``reconnect_backoff_max_s``) and reopens by URL (§8.3, §8.9): the loop is
  :class:`drivers.link.ReconnectingReader`, the policy a :class:`drivers.link.Backoff`;
- keeps one latest fix per hedgehog address (§8.10) and reports a port streaming NMEA text
  instead of the binary protocol (§8.16);
- writes to the port only to acknowledge 0x4A frames, and only when ``ack_user_frames``
  (a write pauses streaming for 5 s, §8.11, §8.13).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial
import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Beacon
from drivers.errors import BadAddressError, DeviceTimeoutError, DeviceUnavailableError
from drivers.link import Backoff, ReconnectingReader
from drivers.marvelmind.codec import MarvelmindCodec, encode_ack
from drivers.marvelmind.packets import (
    FusedImu,
    Packet,
    Position,
    StationaryBeacon,
    StationaryBeacons,
)
from drivers.types import BeaconFix, ImuSample

__all__ = ["MarvelmindBeacon", "MarvelmindStatus", "PacketListener"]

log = structlog.get_logger(__name__)

PacketListener = Callable[[Packet], None]

#: NMEA sentences seen since the last binary frame before the port is called "NMEA mode"
_NMEA_SENTENCES_FOR_MODE = 2
_MAX_READ_BYTES = 4096
_NMEA_HINT = "device streams NMEA 0183 text: set Interfaces > protocol to 'Marvelmind' in the Dashboard"


@dataclass(frozen=True)
class MarvelmindStatus:
    """A snapshot for diagnostics (``huskyloc`` health reports, tests)."""

    url: str
    connected: bool
    nmea_mode: bool
    connects: int
    disconnects: int
    last_byte_age_s: float | None
    last_frame_age_s: float | None
    addresses: tuple[int, ...]
    counters: dict[str, Any]


class MarvelmindBeacon(Beacon):
    """Reader for a hedgehog or modem on a serial URL.

    :param url: anything ``serial.serial_for_url`` opens; reopened by the same URL after an
        unplug (use a stable name: the udev link ``/dev/marvelmind`` or ``/dev/serial/by-id``).
    :param address: the robot's hedgehog; ``latest()`` then ignores the others (a modem
        streams every hedgehog). ``None``: the newest fix of any address.
    :param baudrate: only matters on a real UART (device default 500 000); USB ignores it.
    :param read_timeout_s: how long one read blocks; bounds the reaction to :meth:`close`.
    :param stall_limit_s: quiet time after which an incomplete frame is abandoned (§2.4).
    :param silence_warn_s: no frame for this long while connected -> one warning.
    :param latency_compensation: stamp fixes at receipt minus the device's latency field,
        i.e. at the ultrasound emission (§3.11).
    :param ack_user_frames: acknowledge 0x4A frames (waypoints, zones, user payload).
    :raises ValueError: ``reconnect_backoff_max_s`` below ``reconnect_backoff_s`` (:class:`Backoff`).
    :param start: start the reader thread now (else call :meth:`start`).
    """

    def __init__(
        self,
        url: str,
        *,
        address: int | None = None,
        baudrate: int = 500_000,
        clock: Clock = SYSTEM_CLOCK,
        read_timeout_s: float = 0.05,
        stall_limit_s: float = 0.1,
        silence_warn_s: float = 2.0,
        reconnect_backoff_s: float = 0.5,
        reconnect_backoff_max_s: float = 5.0,
        latency_compensation: bool = True,
        ack_user_frames: bool = False,
        start: bool = True,
    ):
        super().__init__(address=address, clock=clock)
        self.backoff = Backoff.from_fields(reconnect_backoff_s, reconnect_backoff_max_s)
        _check_url(url, baudrate)
        self.url = url
        self.baudrate = baudrate
        self.read_timeout_s = read_timeout_s
        self.stall_limit_s = stall_limit_s
        self.silence_warn_s = silence_warn_s
        self.latency_compensation = latency_compensation
        self.ack_user_frames = ack_user_frames
        self.codec = MarvelmindCodec()
        self.connects = 0
        self.disconnects = 0
        self._packet_listeners: list[PacketListener] = []
        self._latest_packets: dict[int, Packet] = {}
        self._beacons: dict[int, StationaryBeacon] = {}
        self._connected = False
        self._nmea_mode = False
        self._nmea_at_last_frame = 0
        self._silent_logged = False
        self._own_address: int | None = None
        self._last_timestamp: dict[int, int] = {}
        self._last_byte_s: float | None = None
        self._last_frame_s: float | None = None
        self._connected_s = self._line_byte_s = 0.0  # this connection: opened, last byte
        self._reader: ReconnectingReader[Any] = ReconnectingReader(
            open=self._open, read=self._read, close=self._disconnect, backoff=self.backoff,
            name=f"marvelmind:{url}", connection_lost=self._connection_lost, open_failed=self._open_failed,
            interrupt=lambda port: port.cancel_read())
        if start:
            self.start()

    # -- public API ---------------------------------------------------------------------------
    def start(self) -> None:
        self._reader.start()

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def nmea_mode(self) -> bool:
        """True while the port yields NMEA sentences and no binary frames."""
        return self._nmea_mode

    def add_packet_listener(self, listener: PacketListener) -> None:
        """Every decoded packet (all §3 types), called on the reader thread."""
        with self._lock:
            self._packet_listeners.append(listener)

    def remove_packet_listener(self, listener: PacketListener) -> None:
        with self._lock:
            self._packet_listeners.remove(listener)

    def latest_packet(self, code: int) -> Packet | None:
        """The last packet of ``code`` received since start (no age check: diagnostics)."""
        with self._lock:
            return self._latest_packets.get(code)

    def stationary_beacons(self) -> dict[int, StationaryBeacon]:
        """The beacon map, merged by address over all 0x0002/0x0012 frames (§3.6)."""
        with self._lock:
            return dict(self._beacons)

    def wait_for_fix(self, timeout_s: float, max_age_s: float = 0.5) -> BeaconFix:
        """Block until ``latest(max_age_s)`` has a fix; raises :class:`DeviceUnavailableError`
        when the port is in NMEA mode and :class:`DeviceTimeoutError` after ``timeout_s``."""
        deadline_s = self.clock.monotonic() + timeout_s
        while True:
            fix = self.latest(max_age_s)
            if fix is not None:
                return fix
            if self._nmea_mode:
                raise DeviceUnavailableError(f"{self.url}: {_NMEA_HINT}")
            if self._reader.stopping:
                raise DeviceUnavailableError(f"{self.url}: the beacon reader is closed")
            if self.clock.monotonic() >= deadline_s:
                state = "connected" if self._connected else "not connected"
                raise DeviceTimeoutError(f"{self.url}: no valid fix within {timeout_s:.1f} s ({state}; "
                                         f"counters {self.codec.counters.as_dict()})")
            self._reader.wait(0.01)

    def status(self) -> MarvelmindStatus:
        now_s = self.clock.monotonic()
        return MarvelmindStatus(
            url=self.url, connected=self._connected, nmea_mode=self._nmea_mode,
            connects=self.connects, disconnects=self.disconnects,
            last_byte_age_s=None if self._last_byte_s is None else now_s - self._last_byte_s,
            last_frame_age_s=None if self._last_frame_s is None else now_s - self._last_frame_s,
            addresses=tuple(self.addresses()), counters=self.codec.counters.as_dict(),
        )

    def _close(self) -> None:
        if not self._reader.stop(join_timeout_s=max(2.0, 4 * self.read_timeout_s)):
            log.warning("beacon.thread_did_not_stop", url=self.url)
        with self._lock:
            self._latest.clear()  # a closed reader has no current position

    # -- reader thread (drivers.link.ReconnectingReader) ----------------------------------------
    def _open(self) -> Any:
        port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=self.read_timeout_s,
                                     exclusive=True)
        self._connected = True
        self.connects += 1
        self.codec.reset()
        self._last_timestamp.clear()  # 32-bit device clocks restart at wake-up (§3.11)
        self._nmea_at_last_frame = self.codec.counters.nmea_sentences
        self._silent_logged = False
        self._last_frame_s = None
        self._connected_s = self._line_byte_s = self.clock.monotonic()
        log.info("beacon.connected", url=self.url, connects=self.connects)
        return port

    def _open_failed(self, exc: BaseException, attempts: int) -> None:
        # first failure at WARNING, then every 20th, so an absent device does not flood
        level = log.warning if attempts % 20 == 1 else log.debug
        level("beacon.open_failed", url=self.url, error=str(exc), attempt=attempts)

    def _connection_lost(self, exc: BaseException) -> None:
        log.warning("beacon.disconnected", url=self.url, error=str(exc), error_type=type(exc).__name__)

    def _disconnect(self, port: Any) -> None:
        was_connected = self._connected
        self._connected = False
        with contextlib.suppress(Exception):
            port.close()
        if was_connected:
            self.disconnects += 1
        self.codec.reset()

    def _read(self, port: Any) -> None:
        data = port.read(max(1, min(port.in_waiting, _MAX_READ_BYTES)))
        now_s = self.clock.monotonic()
        if data:
            self._line_byte_s = self._last_byte_s = now_s
            for packet in self.codec.feed(data):
                self._handle(packet, now_s, port)
            self._check_nmea()
        elif self.codec.pending_bytes and now_s - self._line_byte_s >= self.stall_limit_s:
            noise_before = self.codec.counters.noise_bytes
            held = self.codec.stall()  # complete frames that sat behind a false header
            log.debug("beacon.stall", url=self.url, frames=len(held),
                      dropped_bytes=self.codec.counters.noise_bytes - noise_before)
            for packet in held:
                self._handle(packet, now_s, port)
        self._check_silence(now_s, self._connected_s)

    def _check_nmea(self) -> None:
        if self._nmea_mode:
            return
        if self.codec.counters.nmea_sentences - self._nmea_at_last_frame >= _NMEA_SENTENCES_FOR_MODE:
            self._nmea_mode = True
            log.error("beacon.nmea_mode", url=self.url, hint=_NMEA_HINT)

    def _check_silence(self, now_s: float, connected_s: float) -> None:
        since_s = self._last_frame_s if self._last_frame_s is not None else connected_s
        if not self._silent_logged and now_s - since_s >= self.silence_warn_s:
            self._silent_logged = True
            log.warning("beacon.silent", url=self.url, silent_s=round(now_s - since_s, 2),
                        nmea_mode=self._nmea_mode, counters=self.codec.counters.as_dict())

    # -- packets ------------------------------------------------------------------------------
    def _handle(self, packet: Packet, now_s: float, port: Any) -> None:
        if self._nmea_mode:
            log.info("beacon.binary_mode", url=self.url)
        self._nmea_mode = False
        self._nmea_at_last_frame = self.codec.counters.nmea_sentences
        if self._silent_logged:
            log.info("beacon.streaming", url=self.url)
            self._silent_logged = False
        self._last_frame_s = now_s
        with self._lock:
            self._latest_packets[packet.code] = packet
            if isinstance(packet, StationaryBeacons):
                self._beacons.update((b.address, b) for b in packet.beacons)
            listeners = list(self._packet_listeners)
        if isinstance(packet, Position):
            self._publish(self._fix(packet, now_s))
        elif isinstance(packet, FusedImu):
            sample = self._imu_sample(packet, now_s)
            if sample is not None:
                self._publish(sample)
        elif 0x0200 <= packet.code <= 0x02FF:
            self._acknowledge(packet.code, port)
        for listener in listeners:
            try:
                listener(packet)
            except Exception:
                log.exception("beacon.packet_listener_failed", listener=repr(listener))

    def _fix(self, position: Position, now_s: float) -> BeaconFix:
        address = position.address
        if address not in self._last_timestamp:
            log.info("beacon.address_seen", url=self.url, address=address, other=position.about_other,
                     selected=self.address is None or self.address == address)
        elif not position.realtime and position.timestamp < self._last_timestamp[address]:
            log.info("beacon.device_clock_restarted", address=address,
                     previous=self._last_timestamp[address], timestamp=position.timestamp)
        self._last_timestamp[address] = position.timestamp
        if not position.about_other:
            self._own_address = address
        latency_s = position.latency_ms / 1000.0 if self.latency_compensation else 0.0
        return BeaconFix(
            x_m=position.x_m, y_m=position.y_m, z_m=position.z_m, heading_rad=position.heading_rad,
            valid=position.valid, address=address, t_device_s=position.t_device_s,
            t_mono_s=now_s - latency_s,
        )

    @staticmethod
    def _imu_sample(imu: FusedImu, now_s: float) -> ImuSample | None:
        if (imu.position_m is None or imu.quaternion_wxyz is None or imu.velocity_mps is None
                or imu.acceleration_mps2 is None):
            return None  # ImuSample has no "not available" parts; never invent zeros
        x_m, y_m, z_m = imu.position_m
        return ImuSample(
            x_m=x_m, y_m=y_m, z_m=z_m, quaternion_wxyz=imu.quaternion_wxyz,
            velocity_mps=imu.velocity_mps, acceleration_mps2=imu.acceleration_mps2,
            address=imu.address, t_device_s=imu.t_device_s, t_mono_s=now_s, yaw_rad=imu.yaw_rad,
        )

    def _acknowledge(self, code: int, port: Any) -> None:
        if not self.ack_user_frames:
            return
        address = self.address if self.address is not None else self._own_address
        if address is None:
            log.warning("beacon.ack_skipped", reason="hedgehog address not known yet", code=f"0x{code:04X}")
            return
        try:
            port.write(encode_ack(address, code))
        except Exception as exc:
            log.warning("beacon.ack_failed", error=str(exc), code=f"0x{code:04X}")
            return
        log.debug("beacon.ack_sent", address=address, code=f"0x{code:04X}")


def _check_url(url: str, baudrate: int) -> None:
    """Reject what can never open (unknown ``scheme://``, bad baud rate) at construction; an
    absent device is not an error here — the reader waits for it."""
    try:
        serial.serial_for_url(url, baudrate=baudrate, do_not_open=True)
    except ValueError as exc:
        raise BadAddressError(f"{url}: {exc}") from exc
    except (serial.SerialException, OSError):
        pass
