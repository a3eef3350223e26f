"""Benchmark the Husky A200 driver: command-to-wire latency and Horizon decode throughput.

Latency: from ``set_velocity()`` returning control to the driver until the fake MCU on the
pty has read a SET_DIFF_WHEEL_SPEEDS frame carrying that command, p50/p99 over ``--trials``
commands at random phases of the pump cycle. Baseline, same run: the pump alone
(``kick_on_command=False``: a command waits for the next 20 Hz cycle) against the default
(``_on_command`` kicks the pump, so the frame goes out at once). A pty ignores baud rate; on
the real 115200 8N1 line add about 1.9 ms per 22-byte frame (spec §8).

A300 (python-can ``virtual``): the same latency from ``set_velocity()`` to node 101's
VELOCITY_DEMAND on the bus, against the raw bus floor and the pump without the kick (50 Hz),
and the Lynx decode rate against a saturated 1 Mbit/s bus.

Throughput: a synthetic MCU stream (encoders, safety, status, ACKs, 5 % noise) through
:class:`HorizonParser` (framing and CRC) and through framing plus payload decoding, against
the same parser with the reference table-driven pure-Python CRC and against the line rate
(11,520 bytes/s). Run: ``python tools/bench_base.py`` (about 25 s).
"""

from __future__ import annotations

import argparse
import logging
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import structlog

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from drivers.fake.husky_a200 import FakeA200
from drivers.husky import horizon
from drivers.husky.a200 import A200Base, A200Settings
from drivers.husky.crc import crc16_table_driven
from drivers.husky.horizon import HorizonParser
from drivers.husky.horizon_messages import (
    AckResult,
    DiffWheelSpeeds,
    Encoders,
    SafetySystem,
    SystemStatus,
    ack_frame,
    data_frame,
    decode_mcu_frame,
    to_fixed,
)
from huskyloc.metrics import percentile

LINE_BYTES_PER_S = 115200 / 10  # 8N1: 10 bit times per byte


def latency_ms(kick: bool, trials: int, rng: random.Random) -> list[float]:
    with tempfile.TemporaryDirectory() as tmp, FakeA200(link_path=Path(tmp) / "husky") as mcu:
        settings = A200Settings(kick_on_command=kick, command_rate_hz=20.0)
        with A200Base(mcu.path, settings, cmd_timeout_s=10.0) as base:
            out = []
            for i in range(trials):
                speed_mps = round(0.10 + 0.01 * (i % 50), 2)  # differs from the previous command
                time.sleep(rng.uniform(0.0, 0.05))  # a random phase of the 50 ms cycle
                sent_s = time.monotonic()
                base.set_velocity(speed_mps, 0.0)
                on_wire = to_fixed(speed_mps, 100.0) / 100.0  # truncated as the codec does
                hit = mcu.wait_for_command(lambda c, v=on_wire: c.left_mps == v, 1.0, since_s=sent_s)
                if hit is None:
                    raise RuntimeError(f"command {speed_mps} never reached the wire")
                out.append((hit[0] - sent_s) * 1000.0)
            base.stop()
    return out


def synthetic_stream(frames: int, rng: random.Random) -> bytes:
    parts = []
    for i in range(frames):
        kind = i % 4
        if kind == 0:
            frame = data_frame(Encoders((i * 7, -i * 5), (500, -250)), i)
        elif kind == 1:
            frame = data_frame(SafetySystem(i & 0x0B), i)
        elif kind == 2:
            frame = data_frame(SystemStatus(i, (25.6, 25.4, 25.4), (1.2, 0.5, 0.6), (31.0, 32.0, 29.0, 30.0)), i)
        else:
            frame = ack_frame(DiffWheelSpeeds(0.5, 0.5, 5.0, 5.0).frame(), AckResult.OK)
        parts.append(frame.encode())
        if rng.random() < 0.05:
            parts.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 8))) + b"\xaa")
    return b"".join(parts)


def throughput(stream: bytes, decode_payloads: bool, rounds: int = 3) -> tuple[float, int]:
    """Best bytes/s over ``rounds`` and the frames found."""
    best_s, found = float("inf"), 0
    for _ in range(rounds):
        parser = HorizonParser()
        started_s = time.perf_counter()
        found = 0
        for pos in range(0, len(stream), 4096):
            frames = parser.feed(stream[pos:pos + 4096])
            if decode_payloads:
                for frame in frames:
                    decode_mcu_frame(frame)
            found += len(frames)
        best_s = min(best_s, time.perf_counter() - started_s)
    return len(stream) / best_s, found


def with_crc(crc: Callable[..., int], body: Callable[[], tuple[float, int]]) -> tuple[float, int]:
    saved = horizon.crc16
    horizon.crc16 = crc
    try:
        return body()
    finally:
        horizon.crc16 = saved


def a300_latency_ms(mode: str, trials: int, rng: random.Random) -> list[float]:
    """A300: from ``set_velocity()`` to a second connection on the python-can ``virtual`` bus
    receiving node 101's VELOCITY_DEMAND for it (``mode``: "floor" = a raw frame sent by the
    caller itself, "pump" = no kick, "kick" = the default). The acceleration ramp is disabled so
    each command's first frame carries its exact value."""
    import can

    from drivers.husky.a300 import A300Base, A300Params
    from drivers.husky.lynx import VelocityDemand, decode, encode

    channel = f"bench-a300-{mode}"
    params = A300Params(command_rate_hz=50.0, max_accel_mps2=1e6, connect_timeout_s=0.0,
                        kick_on_command=mode != "pump")
    out = []
    with can.Bus(interface="virtual", channel=channel) as sniffer, \
            can.Bus(interface="virtual", channel=channel) as raw, \
            A300Base("virtual", channel, params=params, cmd_timeout_s=10.0) as base:
        for i in range(trials):
            speed_mps = round(0.10 + 0.01 * (i % 50), 2)
            time.sleep(rng.uniform(0.0, 0.02))  # a random phase of the 20 ms cycle
            wanted = VelocityDemand(101, speed_mps / params.wheel_radius_m)
            sent_s = time.monotonic()
            if mode == "floor":
                raw.send(encode(wanted))
            else:
                base.set_velocity(speed_mps, 0.0)
            while True:
                message = sniffer.recv(timeout=1.0)
                if message is None:
                    raise RuntimeError(f"command {speed_mps} never reached the bus")
                frame = decode(message)
                if isinstance(frame, VelocityDemand) and frame.node_id == 101 and \
                        abs(frame.velocity_radps - wanted.velocity_radps) < 1e-4:
                    break
            out.append((time.monotonic() - sent_s) * 1000.0)
        base.stop()
    return out


def lynx_decode_rate(frames: int = 20000) -> float:
    """Lynx frames decoded per second (a feedback/status mix), best of 3."""
    import can

    from drivers.husky.lynx import Feedback, StatusFlags, StatusIndex, decode, encode

    messages: list[can.Message] = []
    for i in range(frames):
        node_id = 101 + i % 4
        frame = StatusFlags(node_id, StatusIndex.STATUS_FLAGS, 3) if i % 5 == 4 else Feedback(node_id, i % 3, 1.5)
        messages.append(encode(frame))
    best_s = float("inf")
    for _ in range(3):
        started_s = time.perf_counter()
        for message in messages:
            decode(message)
        best_s = min(best_s, time.perf_counter() - started_s)
    return frames / best_s


def print_a300(trials: int, rng: random.Random) -> None:
    rows = [(name, a300_latency_ms(mode, trials, rng)) for name, mode in (
        ("virtual bus floor (raw send)", "floor"), ("pump only (baseline)", "pump"), ("pump + kick (default)", "kick"))]
    print(f"command-to-bus latency, real A300 driver -> python-can virtual, {trials} commands each")
    print(f"{'mode':<30}{'p50 ms':>9}{'p99 ms':>9}{'mean ms':>9}{'max ms':>9}")
    for name, values in rows:
        print(f"{name:<30}{percentile(values, 50):9.2f}{percentile(values, 99):9.2f}"
              f"{statistics.fmean(values):9.2f}{max(values):9.2f}")
    pump, kick = rows[1][1], rows[2][1]
    print(f"ratio p50 baseline/kick: {percentile(pump, 50) / percentile(kick, 50):.1f}x, "
          f"p99: {percentile(pump, 99) / percentile(kick, 99):.1f}x")
    rate = lynx_decode_rate()
    # 1 Mbit/s, a 29-bit frame with 5 data bytes is about 110 bits with stuffing (spec §9.2)
    bus_frames_per_s = 1_000_000 / 110
    print(f"Lynx decode: {rate:,.0f} frames/s = {rate / bus_frames_per_s:.0f}x a saturated 1 Mbit/s bus "
          f"({bus_frames_per_s:,.0f} frames/s; the A300 sends about 1,200/s)")
    print()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=150, help="commands per latency mode")
    parser.add_argument("--frames", type=int, default=20000, help="frames in the throughput stream")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING),
                        logger_factory=structlog.PrintLoggerFactory(file=sys.stderr))

    print_a300(args.trials, rng)
    pump = latency_ms(False, args.trials, rng)
    kick = latency_ms(True, args.trials, rng)
    print(f"command-to-wire latency, real A200 driver -> fake MCU on a pty, {args.trials} commands each")
    print(f"{'mode':<28}{'p50 ms':>9}{'p99 ms':>9}{'mean ms':>9}{'max ms':>9}")
    for name, values in (("pump only (baseline)", pump), ("pump + kick (default)", kick)):
        print(f"{name:<28}{percentile(values, 50):9.2f}{percentile(values, 99):9.2f}"
              f"{statistics.fmean(values):9.2f}{max(values):9.2f}")
    print(f"ratio p50 baseline/kick: {percentile(pump, 50) / percentile(kick, 50):.1f}x, "
          f"p99: {percentile(pump, 99) / percentile(kick, 99):.1f}x")
    print()

    stream = synthetic_stream(args.frames, rng)
    framing, found = throughput(stream, decode_payloads=False)
    full, _ = throughput(stream, decode_payloads=True)
    table_crc, _ = with_crc(crc16_table_driven, lambda: throughput(stream, decode_payloads=False, rounds=1))
    print(f"decode throughput, {found} frames / {len(stream)} bytes (5 % noise), best of 3")
    print(f"{'path':<40}{'MB/s':>9}{'frames/s':>11}{'x line':>9}")
    frame_bytes = len(stream) / found
    for name, rate in (("line rate 115200 8N1 (baseline)", LINE_BYTES_PER_S),
                       ("parser, table-driven Python CRC", table_crc),
                       ("parser, binascii CRC (used)", framing),
                       ("parser + payload decode (used)", full)):
        print(f"{name:<40}{rate / 1e6:9.2f}{rate / frame_bytes:11.0f}{rate / LINE_BYTES_PER_S:9.0f}")
    print(f"ratio binascii/table CRC: {framing / table_crc:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
