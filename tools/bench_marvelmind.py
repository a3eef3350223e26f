"""Benchmark the Marvelmind codec and reader against a baseline measured in the same run.

1. Decode throughput (MB/s) of :class:`MarvelmindCodec` on a realistic mixed stream
   (real-time positions, fused + raw IMU, telemetry, 1 % noise), fed in 4 KiB chunks.
2. Latency from the moment the last byte of a position frame has been written to the
   pseudo-terminal to the moment the listener callback runs (p50, p99), for
   :class:`MarvelmindBeacon` over ``serial_for_url`` on the pty slave.

The baseline emulates the official Python reader as spec §5.1 describes it (this is our own
code written from that description, not Marvelmind's): bytes are read one ``read(1)`` at a
time into a ``deque(maxlen=255)``, the deque is joined and searched for the header after every
byte, and a frame is parsed only after the *next* ``read(1)`` returns (spec §8.2), i.e. on the
first byte of the following frame or after its 3 s read timeout.

    /work/venv/bin/python tools/bench_marvelmind.py            # about 15 s
    /work/venv/bin/python tools/bench_marvelmind.py --frames 80 --rate-hz 16
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import serial

from drivers.fake.pty import PtyPair
from drivers.marvelmind.codec import MarvelmindCodec, encode
from drivers.marvelmind.crc import crc16_modbus
from drivers.marvelmind.packets import Code, FusedImu, Packet, Position, RawImu, Telemetry, decode_payload
from drivers.marvelmind.reader import MarvelmindBeacon
from drivers.types import BeaconFix, ImuSample
from huskyloc.metrics import percentile

MB = 1e6


# -- the baseline ------------------------------------------------------------------------------
class PerByteBaseline:
    """Spec §5.1 cost model: per byte, copy the 255-byte deque, join it, search it."""

    def __init__(self, on_packet: Callable[[Packet], None]):
        self.on_packet = on_packet
        self.window: deque[bytes] = deque(maxlen=255)

    def append(self, byte: bytes) -> None:
        self.window.append(byte)

    def parse(self) -> None:
        data = b"".join(list(self.window))
        start = data.find(b"\xff\x47")
        if start < 0:
            start = data.find(b"\xff\x4a")
        if start < 0 or len(data) - start < 5:
            return
        length = data[start + 4]
        end = start + 7 + length
        if len(data) < end:
            return
        frame = data[start:end]
        if crc16_modbus(frame) == 0:
            packet = decode_payload(frame[2] | frame[3] << 8, frame[5:-2])
            if packet is not None:
                self.on_packet(packet)
        for _ in range(end):  # removed whether or not the CRC matched, as in [PY]
            self.window.popleft()

    def feed(self, data: bytes) -> None:
        for i in range(len(data)):
            self.append(data[i:i + 1])
            self.parse()


# -- throughput --------------------------------------------------------------------------------
def mixed_stream(target_bytes: int, seed: int = 0) -> bytes:
    """16 Hz positions, 100 Hz fused and raw IMU, telemetry after each position, 1 % noise."""
    rng = random.Random(seed)
    out = bytearray()
    t_ms = 1_704_067_200_000
    tick = 0
    while len(out) < target_bytes:
        t_ms += 10
        tick += 1
        imu = FusedImu(Code.FUSED_IMU_RT, 7, (1.0, 2.0, 0.3), (1.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0),
                       (0.0, 0.0, 0.0), t_ms, 0)
        raw = RawImu(Code.RAW_IMU_RT, 7, (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), (0.2, 0.0, 0.4), t_ms, 0)
        out += encode(imu) + encode(raw)
        if tick % 6 == 0:
            pos = Position(Code.POSITION_RT, 7, rng.uniform(0, 8), rng.uniform(0, 8), 0.3, 0x02,
                           rng.randrange(3600), t_ms, 15)
            out += encode(pos) + encode(Telemetry(Code.TELEMETRY, 7, 3.9, -60))
        if rng.random() < 0.05:
            out += bytes(rng.randrange(256) for _ in range(rng.randint(1, 12)))
    return bytes(out)


def throughput_mbps(feed: Callable[[bytes], object], data: bytes, chunk: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    for i in range(0, len(data), chunk):
        feed(data[i:i + chunk])
    elapsed_s = time.perf_counter() - t0
    return len(data) / elapsed_s / MB, elapsed_s


# -- latency -----------------------------------------------------------------------------------
def position_frame(index: int) -> bytes:
    return encode(Position(Code.POSITION_MM, 7, 1.0, 2.0, 0.3, 0x02, 0x2000, index, 0))


def write_frames(pty: PtyPair, frames: int, rate_hz: float, written: dict[int, float]) -> None:
    """Write one frame per period; stamp the moment the write of its last byte returned."""
    period_s = 1.0 / rate_hz
    next_s = time.perf_counter() + 0.2
    for index in range(frames + 1):  # one extra so the baseline delivers the last measured frame
        while (delay := next_s - time.perf_counter()) > 0:
            time.sleep(min(delay, 0.01))
        frame = position_frame(index)
        os.write(pty.master_fd, frame)
        written[index] = time.perf_counter()
        next_s += period_s


def latency_ours(frames: int, rate_hz: float) -> list[float]:
    delivered: dict[int, float] = {}
    written: dict[int, float] = {}

    def on_fix(item: BeaconFix | ImuSample) -> None:
        if isinstance(item, BeaconFix) and item.t_device_s is not None:
            delivered[round(item.t_device_s * 1000)] = time.perf_counter()

    with PtyPair() as pty:
        beacon = MarvelmindBeacon(pty.slave_path, latency_compensation=False)
        beacon.add_listener(on_fix)
        try:
            deadline = time.monotonic() + 3.0
            while not beacon.connected and time.monotonic() < deadline:
                time.sleep(0.01)
            write_frames(pty, frames, rate_hz, written)
            time.sleep(0.2)
        finally:
            beacon.close()
    return [(delivered[i] - written[i]) * 1000.0 for i in range(frames) if i in delivered]


def latency_baseline(frames: int, rate_hz: float) -> list[float]:
    delivered: dict[int, float] = {}
    written: dict[int, float] = {}
    stop = threading.Event()

    def on_packet(packet: Packet) -> None:
        if isinstance(packet, Position):
            delivered[packet.timestamp] = time.perf_counter()

    with PtyPair() as pty:
        port = serial.serial_for_url(pty.slave_path, baudrate=9600, timeout=3)
        parser = PerByteBaseline(on_packet)

        def run() -> None:
            byte = port.read(1)
            while not stop.is_set():
                if byte:
                    parser.append(byte)
                byte = port.read(1)  # blocks here between appending a byte and parsing it
                parser.parse()

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        try:
            write_frames(pty, frames, rate_hz, written)
            time.sleep(0.3)
        finally:
            stop.set()
            port.cancel_read()
            thread.join(timeout=5.0)
            port.close()
    return [(delivered[i] - written[i]) * 1000.0 for i in range(frames) if i in delivered]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mb", type=float, default=2.0, help="stream size for our decoder (MB)")
    parser.add_argument("--baseline-kb", type=float, default=100.0, help="stream size for the baseline (kB)")
    parser.add_argument("--frames", type=int, default=40, help="position frames per latency run")
    parser.add_argument("--rate-hz", type=float, default=8.0, help="position rate of the latency runs")
    args = parser.parse_args(argv)

    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))  # errors only

    data = mixed_stream(int(args.mb * MB))
    codec = MarvelmindCodec()
    ours_mbps, _ = throughput_mbps(codec.feed, data, 4096)
    frames_ok = codec.counters.frames_total
    baseline_frames: list[Packet] = []
    base_data = data[: int(args.baseline_kb * 1000)]
    base_mbps, _ = throughput_mbps(PerByteBaseline(baseline_frames.append).feed, base_data, 4096)

    ours_ms = latency_ours(args.frames, args.rate_hz)
    base_ms = latency_baseline(args.frames, args.rate_hz)

    rows = [
        ("decode throughput (MB/s)", ours_mbps, base_mbps, ours_mbps / base_mbps),
        ("latency p50 (ms)", statistics.median(ours_ms), statistics.median(base_ms),
         statistics.median(base_ms) / statistics.median(ours_ms)),
        ("latency p99 (ms)", percentile(ours_ms, 99.0), percentile(base_ms, 99.0),
         percentile(base_ms, 99.0) / percentile(ours_ms, 99.0)),
    ]
    print(f"stream: {len(data) / MB:.1f} MB, {frames_ok} frames; baseline on the first "
          f"{len(base_data) / 1000:.0f} kB; latency: {args.frames} position frames at {args.rate_hz:g} Hz "
          f"over a pty (delivered: ours {len(ours_ms)}, baseline {len(base_ms)})")
    print(f"{'metric':<28}{'huskyloc':>12}{'baseline':>12}{'speed-up':>10}")
    for name, ours, base, ratio in rows:
        print(f"{name:<28}{ours:>12.3f}{base:>12.3f}{ratio:>9.1f}x")
    print("baseline = per-byte read(1) + deque join/search, parse after the next byte (spec §5.1, §8.2)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
