#!/usr/bin/env python3
"""Capture throughput with a 30 fps camera: the simulated camera in real time
(``sim.realtime_factor`` 1), random walk in the cabin. Three runs in one process, same seed:

- ``camera only``: the baseline; the same camera read in a tight loop, nothing else. What the
  camera (here: the renderer on this machine) can deliver.
- ``capture, fsync off``: the full capture loop, rows not fsynced.
- ``capture, fsync on``: the real setting.

Columns: ``fps`` frames processed per wall second; ``cam drop`` frames the camera produced that
the reader never got (``camera.frames_dropped``: a reader late for a frame); ``missed`` triggers
lost by capture itself: refused by a full writer queue + frames dropped unevaluated from the
queue of frames waiting for a pose (must be 0; a refused trigger is retried on the next frame,
so it is late, never lost); ``no pose`` frames whose fixes never came (a pose outage: no
sample by design, DESIGN.md §4); ``pose wait
p99`` exposure -> trigger (waiting for the fix after the frame); ``durable p50/p99`` trigger ->
row fsynced.

``python tools/bench_capture.py [--seconds 20] [--size 320x240]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")


def bench_config(size: tuple[int, int], fsync: bool) -> Any:
    from huskyloc.config import load_config

    return load_config(REPO / "config" / "huskyloc.yaml", [
        "sim.realtime_factor=1", f"camera.width={size[0]}", f"camera.height={size[1]}", "camera.fps=30",
        f"capture.fsync={'true' if fsync else 'false'}", "capture.seed=11"])


def camera_only(seconds: float, size: tuple[int, int]) -> dict[str, Any]:
    from huskyloc.devices import open_devices

    with open_devices(bench_config(size, False), base=False, beacon=False) as devices:
        assert devices.camera is not None
        frames, wall0 = 0, time.perf_counter()
        while time.perf_counter() - wall0 < seconds:
            devices.camera.read(1.0)
            frames += 1
        wall_s = time.perf_counter() - wall0
        return {"run": "camera only", "fps": frames / wall_s, "cam_drop": devices.camera.frames_dropped}


def capture_run(seconds: float, size: tuple[int, int], fsync: bool, out: Path) -> dict[str, Any]:
    from huskyloc.capture.daemon import CaptureLimits
    from huskyloc.capture.session import capture_session
    from huskyloc.devices import open_devices
    from huskyloc.metrics import percentile

    config = bench_config(size, fsync)
    with open_devices(config) as devices:
        assert devices.camera is not None
        with capture_session(config, devices, mode="random-walk", out_dir=out,
                             limits=CaptureLimits(duration_s=seconds)) as daemon:
            wall0 = time.perf_counter()
            stats = daemon.run()
            wall_s = time.perf_counter() - wall0
        dropped = devices.camera.frames_dropped
    return {
        "run": f"capture, fsync {'on' if fsync else 'off'}", "samples": stats.samples,
        "fps": stats.frames / wall_s, "cam_drop": dropped,
        "missed": stats.triggers_refused + stats.frames_overflowed, "no_pose": stats.frames_expired,
        "pose_wait_p99_ms": 1000.0 * percentile(stats.trigger_delays_s, 99.0),
        "durable_p50_ms": 1000.0 * percentile(stats.latencies_s, 50.0),
        "durable_p99_ms": 1000.0 * percentile(stats.latencies_s, 99.0),
    }


def cell(row: dict[str, Any], key: str, fmt: str, width: int) -> str:
    return format(row[key], fmt).rjust(width) if key in row else "-".rjust(width)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="capture time per run (real time)")
    parser.add_argument("--size", default="320x240", help="camera image size WxH")
    args = parser.parse_args(argv)
    import structlog

    from huskyloc.logging import configure_logging

    configure_logging("warning")
    width, height = (int(v) for v in args.size.lower().split("x"))
    work = Path(tempfile.mkdtemp(prefix="bench-capture-"))
    try:
        results = [camera_only(args.seconds, (width, height)),
                   capture_run(args.seconds, (width, height), False, work / "fsync-off"),
                   capture_run(args.seconds, (width, height), True, work / "fsync-on")]
    finally:
        shutil.rmtree(work, ignore_errors=True)
        structlog.reset_defaults()
    print(f"capture, sim camera 30 fps {width}x{height}, {args.seconds:g} s real time per run, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    header = (f"{'run':<20}{'samples':>8}{'fps':>7}{'cam drop':>9}{'missed':>8}{'no pose':>8}{'pose wait p99':>15}"
              f"{'durable p50':>13}{'durable p99':>13}")
    print(header)
    print("-" * len(header))
    for r in results:
        print(f"{r['run']:<20}{cell(r, 'samples', 'd', 8)}{cell(r, 'fps', '.1f', 7)}{cell(r, 'cam_drop', 'd', 9)}"
              f"{cell(r, 'missed', 'd', 8)}{cell(r, 'no_pose', 'd', 8)}{cell(r, 'pose_wait_p99_ms', '.0f', 12)} ms"
              f"{cell(r, 'durable_p50_ms', '.1f', 10)} ms{cell(r, 'durable_p99_ms', '.1f', 10)} ms")
    camera, off, on = results
    print(f"fps capture (fsync on) / camera only: {on['fps'] / camera['fps']:.2f}; "
          f"durable p99 fsync on / off: {on['durable_p99_ms'] / max(off['durable_p99_ms'], 1e-9):.1f}x")
    return 0 if on["missed"] == 0 and off["missed"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
