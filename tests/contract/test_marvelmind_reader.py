"""The real Marvelmind reader against the fake beacon over a pseudo-terminal (spec §8, §9),
and — with ``--beacon-url`` — the checks that also hold on a real hedgehog or modem.

No assertion rests on a real-time margin: conditions are waited for with generous
``wait_until`` deadlines (the machine is shared and may be loaded), and a pty ignores the baud
rate.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from drivers.errors import DeviceUnavailableError
from drivers.fake.marvelmind import FakeMarvelmind, Firmware, PoseFn
from drivers.fake.marvelmind_faults import Faults
from drivers.marvelmind.packets import Code, Packet, Position, Waypoint
from drivers.marvelmind.reader import MarvelmindBeacon
from drivers.types import BeaconFix, ImuSample
from helpers import wait_until

pytestmark = pytest.mark.timeout(30)

FAST = {"reconnect_backoff_s": 0.05, "reconnect_backoff_max_s": 0.2, "stall_limit_s": 0.1}


def fixed_pose(x_m: float, y_m: float, z_m: float = 0.3, heading_deg: float | None = 90.0) -> PoseFn:
    return lambda: (x_m, y_m, z_m, heading_deg)



class Recorder:
    """A thread-safe listener keeping what the beacon published."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[float, BeaconFix | ImuSample]] = []
        self.packets: list[Packet] = []

    def __call__(self, item: BeaconFix | ImuSample) -> None:
        with self.lock:
            self.items.append((time.monotonic(), item))

    def on_packet(self, packet: Packet) -> None:
        with self.lock:
            self.packets.append(packet)

    def fixes(self) -> list[BeaconFix]:
        with self.lock:
            return [i for _, i in self.items if isinstance(i, BeaconFix)]


@pytest.fixture
def make_fake(tmp_path: Path) -> Iterator[Callable[..., FakeMarvelmind]]:
    fakes: list[FakeMarvelmind] = []

    def make(pose_fn: PoseFn | None = None, **kwargs: object) -> FakeMarvelmind:
        kwargs.setdefault("rate_hz", 40.0)
        fake = FakeMarvelmind(pose_fn or fixed_pose(1.0, 2.0), link_path=tmp_path / f"mm{len(fakes)}",
                              **kwargs)  # type: ignore[arg-type]
        fakes.append(fake)
        return fake

    yield make
    for fake in fakes:
        fake.stop()


@pytest.fixture
def make_beacon() -> Iterator[Callable[..., MarvelmindBeacon]]:
    beacons: list[MarvelmindBeacon] = []

    def make(url: str, **kwargs: object) -> MarvelmindBeacon:
        beacon = MarvelmindBeacon(url, **{**FAST, **kwargs})  # type: ignore[arg-type]
        beacons.append(beacon)
        return beacon

    yield make
    for beacon in beacons:
        beacon.close()


def connected_pair(make_fake: Callable[..., FakeMarvelmind], make_beacon: Callable[..., MarvelmindBeacon],
                   fake_kwargs: dict[str, object] | None = None, **beacon_kwargs: object,
                   ) -> tuple[FakeMarvelmind, MarvelmindBeacon, Recorder]:
    """Open the reader first (pyserial flushes input on open), then start streaming."""
    fake = make_fake(**(fake_kwargs or {}))
    beacon = make_beacon(fake.path, **beacon_kwargs)
    recorder = Recorder()
    beacon.add_listener(recorder)
    beacon.add_packet_listener(recorder.on_packet)
    assert wait_until(lambda: beacon.connected, 10.0)
    fake.start()
    return fake, beacon, recorder


# -- fixes flow --------------------------------------------------------------------------------
@pytest.mark.parametrize(("firmware", "code"), [("realtime", Code.POSITION_RT), ("mm", Code.POSITION_MM),
                                                ("cm", Code.POSITION_CM)])
def test_fixes_flow(make_fake: Callable[..., FakeMarvelmind], make_beacon: Callable[..., MarvelmindBeacon],
                    firmware: Firmware, code: int) -> None:
    _, beacon, rec = connected_pair(make_fake, make_beacon, {"firmware": firmware, "imu_rate_hz": 50.0})
    fix = beacon.wait_for_fix(10.0)
    assert (fix.x_m, fix.y_m, fix.z_m) == pytest.approx((1.0, 2.0, 0.3))
    assert fix.valid and fix.address == 7 and fix.heading_rad == pytest.approx(math.pi / 2)
    assert wait_until(lambda: len(rec.fixes()) >= 10, 10.0)
    assert beacon.latest_packet(code) is not None
    # stamped at the emission: receipt minus the 15 ms latency field, never in the future
    with rec.lock:
        stamps = [(t, i.t_mono_s) for t, i in rec.items if isinstance(i, BeaconFix)]
    # (the upper bound only catches a stamp from another clock, so it leaves room for a loaded machine)
    assert all(0.015 - 1e-6 <= t_rx - t_fix < 5.0 for t_rx, t_fix in stamps)
    assert wait_until(lambda: any(isinstance(i, ImuSample) for _, i in rec.items), 10.0)
    imu = next(i for _, i in rec.items if isinstance(i, ImuSample))
    assert imu.yaw_rad == pytest.approx(math.pi / 2, abs=1e-3)


def test_invalid_fixes_are_published_but_never_latest(make_fake: Callable[..., FakeMarvelmind],
                                                      make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    _, beacon, rec = connected_pair(make_fake, make_beacon, {"pose_fn": lambda: None})
    assert wait_until(lambda: len(rec.fixes()) >= 5, 10.0)
    assert not any(f.valid for f in rec.fixes())
    assert beacon.latest(1.0) is None


def test_heading_not_applicable_is_none(make_fake: Callable[..., FakeMarvelmind],
                                        make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    _, beacon, _ = connected_pair(make_fake, make_beacon, {"pose_fn": fixed_pose(1.0, 1.0, heading_deg=None)})
    assert beacon.wait_for_fix(10.0).heading_rad is None


def test_per_address_state_and_selection(make_fake: Callable[..., FakeMarvelmind],
                                         make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    others = {5: fixed_pose(5.0, 0.5), 6: fixed_pose(6.0, 0.6)}
    fake = make_fake(others=others)
    chosen = make_beacon(fake.path, address=6)
    assert wait_until(lambda: chosen.connected, 10.0)
    fake.start()
    fix = chosen.wait_for_fix(10.0)
    assert (fix.address, fix.x_m) == (6, 6.0)
    assert wait_until(lambda: chosen.addresses() == [5, 6, 7], 10.0)
    assert [chosen.latest(5.0, address=a).x_m for a in (5, 6, 7)] == [5.0, 6.0, 1.0]  # type: ignore[union-attr]
    latest = chosen.latest_packet(Code.POSITION_RT)
    assert isinstance(latest, Position)


def test_a_failing_listener_does_not_stop_the_reader(make_fake: Callable[..., FakeMarvelmind],
                                                    make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    """Spec §8.3: the official reader's thread died silently and froze the position."""
    def explode(_: object) -> None:
        raise RuntimeError("listener bug")

    fake = make_fake()
    beacon = make_beacon(fake.path)
    beacon.add_listener(explode)
    beacon.add_packet_listener(explode)
    rec = Recorder()
    beacon.add_listener(rec)  # registered after the failing ones: still called
    assert wait_until(lambda: beacon.connected, 10.0)
    fake.start()
    assert wait_until(lambda: len(rec.fixes()) >= 10, 10.0)
    assert beacon.latest(0.5) is not None and beacon.connected


def test_reads_a_socket_url() -> None:
    """Any ``serial_for_url`` URL works, not only device paths: here a TCP serial bridge."""
    import socket

    from drivers.marvelmind.codec import encode

    frame = encode(Position(Code.POSITION_MM, 7, 1.5, -2.25, 0.3, 0x02, 900, 1000, 0))
    with socket.create_server(("127.0.0.1", 0)) as server:
        server.settimeout(5.0)
        beacon = MarvelmindBeacon(f"socket://127.0.0.1:{server.getsockname()[1]}", **FAST)  # type: ignore[arg-type]
        try:
            conn, _ = server.accept()
            with conn:
                conn.sendall(frame[:7])
                time.sleep(0.05)
                conn.sendall(frame[7:] + frame)
                fix = beacon.wait_for_fix(10.0)
                assert (fix.address, fix.x_m, fix.y_m, fix.heading_rad) == (7, 1.5, -2.25, pytest.approx(math.pi / 2))
        finally:
            beacon.close()


# -- faults ------------------------------------------------------------------------------------
def test_faulty_line_loses_no_intact_frame(make_fake: Callable[..., FakeMarvelmind],
                                           make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    faults = Faults(noise_prob=0.3, fake_header_prob=0.15, crc_error_prob=0.1, truncate_prob=0.1)
    fake, beacon, rec = connected_pair(make_fake, make_beacon, {"faults": faults, "telemetry": True, "seed": 3})
    assert wait_until(lambda: len(rec.fixes()) >= 40, 20.0)
    fake.stall(600.0)  # stop streaming, keep the port open

    def received() -> tuple[int, int]:
        with rec.lock:
            return (sum(1 for p in rec.packets if p.code == Code.POSITION_RT),
                    sum(1 for p in rec.packets if p.code == Code.TELEMETRY))

    def sent() -> tuple[int, int]:
        return fake.frames_sent[Code.POSITION_RT], fake.frames_sent[Code.TELEMETRY]

    # the last frames may sit behind a fake header until the reader's stall limit: wait for
    # them, then check that the counts stay equal (nothing late, nothing extra)
    assert wait_until(lambda: received() == sent(), 10.0), (received(), sent(), fake.bytes_dropped)
    assert not wait_until(lambda: received() != sent(), 0.5)
    assert fake.corrupted_sent > 0 and fake.bytes_dropped == 0
    counters = beacon.codec.counters
    assert counters.crc_failures > 0 and counters.noise_bytes > 0


def test_frames_behind_a_false_header_arrive_at_the_stall(make_fake: Callable[..., FakeMarvelmind],
                                                        make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    """A fake big-N header holds the frames in its span back; the reader's stall (a quiet
    line) releases them instead of dropping them."""
    from drivers.marvelmind.codec import encode

    fake = make_fake()  # never started: only what the test writes is on the line
    beacon = make_beacon(fake.path)
    rec = Recorder()
    beacon.add_packet_listener(rec.on_packet)
    assert wait_until(lambda: beacon.connected, 10.0)
    position = Position(Code.POSITION_MM, 7, 1.5, -2.25, 0.3, 0x02, 900, 1000, 0)
    fake.write_raw(bytes.fromhex("FF 47 81 00 FA") + encode(position))
    assert wait_until(lambda: rec.packets == [position], 10.0)
    assert beacon.codec.counters.stalls == 1 and beacon.codec.pending_bytes == 0


def test_user_payload_carrying_a_frame_is_not_a_fix(make_fake: Callable[..., FakeMarvelmind],
                                                    make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    """Issue 11: a 0x0280 payload holding a whole position frame, split between two reads
    after the inner frame's end, is one user payload and no fix (hedgehog 9 at 4.321 m)."""
    nested = bytes.fromhex("ff4a80022bfaf451c28c0100004142ff471100162a000000e1100000e803000000000000"
                           "020900200000eb017461696c5bcc")
    fake = make_fake()
    beacon = make_beacon(fake.path, stall_limit_s=60.0)  # the pause below is not a stall
    rec = Recorder()
    beacon.add_listener(rec)
    beacon.add_packet_listener(rec.on_packet)
    assert wait_until(lambda: beacon.connected, 10.0)
    fake.write_raw(nested[:46])
    assert wait_until(lambda: beacon.codec.pending_bytes == 46, 10.0)  # the reader holds the first part
    fake.write_raw(nested[46:])
    assert wait_until(lambda: rec.packets, 10.0)
    assert [p.code for p in rec.packets] == [Code.USER_PAYLOAD] and rec.fixes() == []


def test_unplug_replug_recovers_without_busy_loop(make_fake: Callable[..., FakeMarvelmind],
                                                  make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    fake, beacon, _ = connected_pair(make_fake, make_beacon)
    beacon.wait_for_fix(10.0)
    fake.unplug()
    assert wait_until(lambda: not beacon.connected, 10.0)
    cpu_s = time.process_time()
    time.sleep(1.0)
    assert time.process_time() - cpu_s < 0.5  # the reader backs off, it does not spin
    assert beacon.latest(0.3) is None  # the old fix is stale, never returned
    fake.replug()
    assert beacon.wait_for_fix(10.0).valid
    status = beacon.status()
    assert status.connected and status.connects >= 2 and status.disconnects >= 1


def test_stall_reports_stale_then_resumes(make_fake: Callable[..., FakeMarvelmind],
                                          make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    fake, beacon, rec = connected_pair(make_fake, make_beacon)
    beacon.wait_for_fix(10.0)
    fake.stall(600.0, mid_frame=True)  # until resumed below, however slow this machine is
    assert wait_until(lambda: beacon.codec.counters.stalls >= 1, 10.0)  # the half frame was abandoned
    assert wait_until(lambda: beacon.latest(0.4) is None, 10.0) and beacon.connected
    before = len(rec.fixes())
    fake.stall(0.0)  # resume
    assert beacon.wait_for_fix(10.0, max_age_s=0.4).valid
    assert wait_until(lambda: len(rec.fixes()) >= before + 10, 10.0)


def test_nmea_mode_is_reported(make_fake: Callable[..., FakeMarvelmind],
                               make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    fake = make_fake()
    fake.nmea = True
    beacon = make_beacon(fake.path)
    assert wait_until(lambda: beacon.connected, 10.0)
    fake.start()
    assert wait_until(lambda: beacon.nmea_mode, 10.0)
    with pytest.raises(DeviceUnavailableError, match="NMEA"):
        beacon.wait_for_fix(1.0)
    assert beacon.codec.counters.crc_failures == 0
    fake.nmea = False  # the first binary frame clears the state
    assert wait_until(lambda: not beacon.nmea_mode, 10.0)
    assert beacon.wait_for_fix(10.0).valid


def test_acks_only_when_enabled(make_fake: Callable[..., FakeMarvelmind],
                                make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    waypoint = Waypoint(Code.WAYPOINT, 6, 0, 3, 250, -120, 0)
    fake, beacon, _ = connected_pair(make_fake, make_beacon)
    beacon.wait_for_fix(10.0)
    fake.send(waypoint)
    assert fake.read_host(0.3) == b""  # default: never write to the port
    beacon.close()
    fake2, beacon2, rec2 = connected_pair(make_fake, make_beacon, ack_user_frames=True)
    beacon2.wait_for_fix(10.0)
    fake2.send(waypoint)
    assert fake2.read_host(2.0) == bytes.fromhex("07 4A 01 02 A0 D7")
    assert wait_until(lambda: waypoint in rec2.packets, 5.0)


def test_close_is_prompt_and_idempotent(make_fake: Callable[..., FakeMarvelmind],
                                        make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    _, beacon, _ = connected_pair(make_fake, make_beacon)
    beacon.wait_for_fix(10.0)
    t0 = time.monotonic()
    beacon.close()
    beacon.close()
    # reads block for 0.05 s, so close() takes a few of those; the bound only catches a close
    # that waits for the line or a backoff, with room for a loaded machine
    assert time.monotonic() - t0 < 5.0 and beacon.closed and not beacon.connected
    assert beacon.latest(10.0) is None
    with pytest.raises(DeviceUnavailableError, match="closed"):
        beacon.wait_for_fix(10.0)


def test_absent_device_is_waited_for(tmp_path: Path, make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    beacon = make_beacon(str(tmp_path / "not-yet"))
    time.sleep(0.3)
    assert not beacon.connected and beacon.latest(10.0) is None
    with pytest.raises(DeviceUnavailableError, match="not known"):
        MarvelmindBeacon("nosuch://x")


def test_built_from_config(make_fake: Callable[..., FakeMarvelmind]) -> None:
    from huskyloc.config import load_config
    from huskyloc.devices import open_devices

    fake = make_fake(address=9)
    config = load_config(None, ["beacon.backend=marvelmind", f"beacon.url={fake.path}", "beacon.address=9",
                                "beacon.reconnect_backoff_s=0.05"])
    with open_devices(config, base=False, camera=False) as devices:
        beacon = devices.beacon
        assert isinstance(beacon, MarvelmindBeacon) and beacon.address == 9
        assert wait_until(lambda: beacon.connected, 10.0)
        fake.start()
        assert beacon.wait_for_fix(10.0).address == 9
    assert beacon.closed


# -- real hardware (pytest -m hardware --beacon-url=/dev/ttyACM0) ------------------------------
@pytest.fixture
def hardware_url(request: pytest.FixtureRequest) -> str:
    url = request.config.getoption("--beacon-url")
    if not url:
        pytest.skip("give --beacon-url to run against a real hedgehog or modem")
    return str(url)


@pytest.mark.hardware
def test_hardware_fixes_flow(hardware_url: str, make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    beacon = make_beacon(hardware_url)
    rec = Recorder()
    beacon.add_listener(rec)
    fix = beacon.wait_for_fix(10.0, max_age_s=1.0)
    assert fix.valid and all(math.isfinite(v) for v in (fix.x_m, fix.y_m, fix.z_m))
    assert fix.heading_rad is None or -math.pi <= fix.heading_rad <= math.pi
    assert beacon.codec.counters.frames_total > 0 and not beacon.nmea_mode
    assert beacon.latest(1e-6) is None  # nothing is ever returned older than asked


@pytest.mark.hardware
def test_hardware_unplug_replug(hardware_url: str, make_beacon: Callable[..., MarvelmindBeacon]) -> None:
    """Manual: unplug the USB cable within 10 s of the start, plug it back within 20 s."""
    beacon = make_beacon(hardware_url)
    beacon.wait_for_fix(10.0, max_age_s=1.0)
    if not wait_until(lambda: not beacon.connected, 10.0):
        pytest.skip("the device was not unplugged")
    assert beacon.latest(1.0) is None or wait_until(lambda: beacon.latest(1.0) is None, 2.0)
    assert beacon.wait_for_fix(20.0, max_age_s=1.0).valid
