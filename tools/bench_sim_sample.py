#!/usr/bin/env python3
"""Simulated data as fast as the CPU allows (issue 13 §4), two measurements in one run:

1. ``sim sample``'s rendering: renders/s of random free poses in this process (what
   ``--workers 1`` does) and through pools of 1 and N render processes (``--workers N``),
   with the pool's start-up and without, and the ratios.
2. sim capture: the random-walk capture loop with the sim camera at 30 fps in real time, once
   rendering every frame the camera delivers (the behaviour before frames became lazy, forced
   here by touching each frame's image in the camera) and once rendering only the frames capture
   samples. Columns: frames/s, samples, frames rendered, CPU share (process CPU seconds per wall
   second, 1.0 = one core).

    .venv/bin/python tools/bench_sim_sample.py --samples 300 --workers 2 --capture-seconds 15
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime + children.ru_utime + children.ru_stime


def render_rates(world_name: str, count: int, workers: int, size: tuple[int, int]) -> dict[str, float]:
    """Renders/s of ``count`` random free poses: in this process (the ``--workers 1`` path, after
    one warm-up frame) and through a :class:`RenderPool` of ``workers`` (start-up included, and
    steady: from the first image back to the last)."""
    from drivers.sim.mjcf import build_scene
    from drivers.sim.render import RenderPool
    from drivers.sim.world import WorldOptions, open_world

    with open_world(REPO / "config" / "worlds" / f"{world_name}.yaml", WorldOptions(realtime_factor=0)) as world:
        poses = world.sample_free_poses(world.rng("sample"), count)
        jobs = [(float(x), float(y), float(yaw), None) for x, y, yaw in poses]
        world.render(*jobs[0][:3], width=size[0], height=size[1])
        started = time.perf_counter()
        for x, y, yaw, _ in jobs:
            world.render(x, y, yaw, width=size[0], height=size[1])
        one = count / (time.perf_counter() - started)
        scene = build_scene(world.spec)
        rates = {"one": one}
        for size_of_pool in sorted({1, workers}):
            started = time.perf_counter()
            with RenderPool(scene, world.spec.camera, size_of_pool, width=size[0], height=size[1]) as pool:
                first = 0.0
                for n, _ in enumerate(pool.imap(jobs)):
                    if n == 0:
                        first = time.perf_counter()
                done = time.perf_counter()
            rates[f"pool{size_of_pool}"] = count / (done - started)
            rates[f"pool{size_of_pool}_steady"] = (count - 1) / max(done - first, 1e-9)
            rates[f"pool{size_of_pool}_startup_s"] = first - started
    return rates


@contextmanager
def eager_frames() -> Iterator[None]:
    """Every frame rendered inside the camera's read, as before frames were lazy."""
    from drivers.sim.devices import SimCamera

    original = SimCamera._grab

    def grab(self: SimCamera, timeout_s: float) -> Any:
        frame = original(self, timeout_s)
        if frame is not None:
            _ = frame.image_bgr
        return frame

    SimCamera._grab = grab  # type: ignore[method-assign]
    try:
        yield
    finally:
        SimCamera._grab = original  # type: ignore[method-assign]


def capture_run(seconds: float, size: tuple[int, int], out: Path, eager: bool) -> dict[str, Any]:
    from huskyloc.capture.daemon import CaptureLimits
    from huskyloc.capture.session import capture_session
    from huskyloc.config import load_config
    from huskyloc.devices import open_devices

    config = load_config(REPO / "config" / "huskyloc.yaml", [
        "sim.realtime_factor=1", f"camera.width={size[0]}", f"camera.height={size[1]}", "camera.fps=30",
        "capture.fsync=false", "capture.seed=11"])
    with eager_frames() if eager else nullcontext(), open_devices(config) as devices:
        assert devices.camera is not None
        with capture_session(config, devices, mode="random-walk", out_dir=out,
                             limits=CaptureLimits(duration_s=seconds)) as daemon:
            wall0, cpu0 = time.perf_counter(), _cpu_s()
            stats = daemon.run()
            wall_s, cpu_s = time.perf_counter() - wall0, _cpu_s() - cpu0
        world = getattr(devices.camera, "world", None)
        rendered = world.renderer.frames_rendered if world is not None else -1
    return {"run": "render every frame" if eager else "render when sampled", "fps": stats.frames / wall_s,
            "samples": stats.samples, "rendered": rendered, "cpu": cpu_s / wall_s}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=300, help="renders per run (default 300)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the second sample run (default 2)")
    parser.add_argument("--size", default="320x240", help="image size WxH (default 320x240)")
    parser.add_argument("--world", default="cabin")
    parser.add_argument("--capture-seconds", type=float, default=15.0, help="per capture run; 0 = skip capture")
    args = parser.parse_args(argv)
    from huskyloc.logging import configure_logging

    configure_logging("warning")
    width, height = (int(v) for v in args.size.lower().split("x"))
    work = Path(tempfile.mkdtemp(prefix="bench-sim-sample-"))
    try:
        print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; {args.world} {args.size}, "
              f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}", flush=True)
        rates = render_rates(args.world, args.samples, args.workers, (width, height))
        print(f"renders of {args.samples} random poses, renders/s (steady: from the first image back to the last)")
        print(f"  in process (--workers 1): {rates['one']:.1f}")
        for n in sorted({1, args.workers}):
            print(f"  pool of {n}: {rates[f'pool{n}']:.1f} with start-up ({rates[f'pool{n}_startup_s']:.1f} s to "
                  f"the first image), {rates[f'pool{n}_steady']:.1f} steady")
        n = args.workers
        print(f"ratio pool of {n} / in process: {rates[f'pool{n}'] / rates['one']:.2f} with start-up, "
              f"{rates[f'pool{n}_steady'] / rates['one']:.2f} steady; pool of {n} / pool of 1 steady: "
              f"{rates[f'pool{n}_steady'] / rates['pool1_steady']:.2f}", flush=True)
        if args.capture_seconds > 0:
            rows = [capture_run(args.capture_seconds, (width, height), work / f"cap{i}", eager)
                    for i, eager in enumerate((True, False))]
            print(f"sim capture, camera 30 fps, {args.capture_seconds:g} s real time per run")
            print(f"{'run':<22}{'fps':>7}{'samples':>9}{'rendered':>10}{'cpu share':>11}")
            for r in rows:
                print(f"{r['run']:<22}{r['fps']:7.1f}{r['samples']:9d}{r['rendered']:10d}{r['cpu']:11.2f}")
            print(f"CPU share lazy / eager: {rows[1]['cpu'] / rows[0]['cpu']:.2f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
