"""``huskyloc sim ...``: the simulated world.

- ``sim sample --world NAME --samples N --out DIR [--seed S] [--size WxH] [--workers N]
  [--vary-lighting]``: the paper's simulated datasets — poses drawn uniformly over the free
  space (x, y and yaw; the footprint collision-checked), rendered, written in the dataset format
  (docs/dataset.md) with the world's occupancy map beside them (``DIR/map/``). ``--workers N``
  renders in N processes (each its own GL context); the poses, the lighting and so the images
  are the same for a seed whatever N. ``--vary-lighting`` renders each sample under its own
  randomly scaled and tinted lights, drawn from (seed, sample number) and recorded per sample
  in ``DIR/lighting.csv``.
- ``sim map --world NAME --out DIR``: the world's occupancy map (map_server PGM + YAML).
- ``sim devices --world NAME``: the fake A200 MCU and the fake Marvelmind on pseudo-terminals,
  driven by the simulated robot, until SIGINT/SIGTERM (see docs/simulation.md).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import structlog

from huskyloc.cli._common import config_from_args, non_negative_int, positive_float, positive_int
from huskyloc.view.settings import add_view_argument

__all__ = ["parse_size", "register", "run"]

log = structlog.get_logger(__name__)


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` -> (320, 240)."""
    width, sep, height = text.lower().partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        size = (0, 0)
    if not sep or min(size) <= 0 or max(size) > 4096:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (e.g. 320x240), got {text!r}")
    return size


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("sim", help="the simulated world: sample datasets, maps, fake devices",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = parser.add_subparsers(dest="sim_action", metavar="ACTION", required=True)
    world_help = "world name (config/worlds/NAME.yaml) or path (default: sim.world)"

    sample = actions.add_parser("sample", parents=[common], help="render a dataset at random free poses")
    sample.add_argument("--world", help=world_help)
    sample.add_argument("--samples", type=positive_int, required=True, metavar="N", help="number of samples to add")
    sample.add_argument("--out", required=True, metavar="DIR", help="dataset directory (continued if it exists)")
    sample.add_argument("--seed", type=non_negative_int, help="random seed (default: sim.seed)")
    sample.add_argument("--size", type=parse_size, metavar="WxH", help="image size (default: the world's camera)")
    sample.add_argument("--workers", type=positive_int, default=1, metavar="N",
                        help="render processes, each with its own GL context (default 1: in this process)")
    sample.add_argument("--vary-lighting", action="store_true",
                        help="each sample under randomly scaled and tinted lights (recorded in DIR/lighting.csv)")
    sample.add_argument("--fsync", action="store_true",
                        help="fsync every sample (crash-safe, slower; a sampled set can be re-made)")
    sample.set_defaults(func=run)

    map_parser = actions.add_parser("map", parents=[common], help="write the world's occupancy map")
    map_parser.add_argument("--world", help=world_help)
    map_parser.add_argument("--out", required=True, metavar="DIR", help="directory for NAME.pgm and NAME.yaml")
    map_parser.add_argument("--resolution", type=positive_float, default=0.05, metavar="M", help="metres per cell")
    map_parser.set_defaults(func=run)

    devices = actions.add_parser("devices", parents=[common],
                                 help="run the fake A200 and Marvelmind on ptys, driven by the sim")
    devices.add_argument("--world", help=world_help)
    devices.add_argument("--seed", type=non_negative_int, help="random seed (default: sim.seed)")
    devices.add_argument("--link-dir", metavar="DIR", help="also make DIR/husky and DIR/marvelmind symlinks")
    add_view_argument(devices)
    devices.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.sim_action == "sample":
        return _sample(args)
    if args.sim_action == "map":
        return _map(args)
    from huskyloc.cli.sim_devices import run_sim_devices

    return run_sim_devices(config_from_args(args), world=args.world, seed=args.seed, link_dir=args.link_dir)


def _map(args: argparse.Namespace) -> int:
    from huskyloc.simworld import open_sim_world

    config = config_from_args(args)
    with open_sim_world(config, args.world, realtime_factor=0) as world:
        path = world.write_map(Path(args.out), args.resolution)
    print(path)  # noqa: T201 - data on stdout
    return 0


def _sample(args: argparse.Namespace) -> int:
    from huskyloc.dataset import DatasetWriter, Sample
    from huskyloc.dataset.identity import DatasetIdentity, check_target
    from huskyloc.simworld import load_world_spec, open_sim_world

    config = config_from_args(args)
    seed = config.sim.seed if args.seed is None else args.seed
    spec = load_world_spec(config, args.world)  # the file alone: the output is checked before the simulation opens
    width, height = args.size or (spec.camera.width, spec.camera.height)
    out = Path(args.out)
    # sampled poses are base poses (the renderer puts the camera forward_m ahead of them)
    identity = DatasetIdentity(place=spec.name, camera=(width, height), pose_frame="base")
    check_target(out, identity)  # a file, somebody else's folder, another world or size: exit 2
    with open_sim_world(config, args.world, realtime_factor=0, seed=seed) as world:
        x0, y0, x1, y1 = spec.bounds()
        manifest = {
            "bounds": {"x_min": x0, "y_min": y0, "x_max": x1, "y_max": y1},
            "camera": {"width": width, "height": height, "backend": "sim",
                       "fovy_deg": spec.camera.fovy_deg, "height_m": spec.camera.height_m,
                       "forward_m": spec.camera.forward_m},
            "map": f"map/{spec.name}.yaml",
            "world": {"name": spec.name, "file": spec.source, "seed": seed},
            "pose": {"frame": "base"},
        }
        poses = world.sample_free_poses(world.rng("sample"), args.samples)
        jobs = _render_jobs(poses, seed, len(spec.lights), vary_lighting=args.vary_lighting)
        if args.vary_lighting:
            manifest["lighting"] = {"vary": True, "seed": seed, "file": LIGHTING_FILE}
        progress = _Progress(args.samples, sys.stderr)
        with DatasetWriter(out, mode="sim-sample", name=None, manifest=manifest, fsync=args.fsync,
                           identity=identity) as writer, contextlib.ExitStack() as stack:
            world.write_map(out / "map")
            first = writer.next_index
            lighting_log = stack.enter_context(_LightingLog(out / LIGHTING_FILE)) if args.vary_lighting else None
            for i, image in enumerate(_rendered(world, jobs, args.workers, width, height, stack)):
                x, y, yaw, lighting = jobs[i]
                # sampled poses have no time axis: t_mono_s is the running index
                row = writer.append(Sample(image_bgr=image, x_m=x, y_m=y, yaw_rad=yaw, t_mono_s=float(first + i)))
                if lighting_log is not None and lighting is not None:
                    lighting_log.write(row.index, lighting)
                progress.update(i + 1)
        progress.done()
    print(out)  # noqa: T201 - data on stdout
    return 0


#: per-sample lighting of ``--vary-lighting``, beside poses.csv
LIGHTING_FILE = "lighting.csv"
LIGHTING_COLUMNS = ("index", "scale", "light_scales", "tint_r", "tint_g", "tint_b", "ambient_scale")
#: seed-sequence stream of the lighting draws (drivers.sim.world.RNG_STREAMS holds 1-4)
LIGHTING_STREAM = 5


def _render_jobs(poses: Any, seed: int, lights: int, *, vary_lighting: bool) -> list[Any]:
    """(x, y, yaw, lighting) per sample; the lighting of sample i is drawn from (seed, i) alone,
    so it is the same whichever process renders it."""
    from drivers.sim.render import Lighting

    jobs: list[Any] = []
    for i, (x, y, yaw) in enumerate(poses):
        lighting = (Lighting.draw(np.random.default_rng([seed, LIGHTING_STREAM, i]), lights)
                    if vary_lighting else None)
        jobs.append((float(x), float(y), float(yaw), lighting))
    return jobs


def _rendered(world: Any, jobs: list[Any], workers: int, width: int, height: int,
              stack: contextlib.ExitStack) -> Iterator[Any]:
    """The images of ``jobs`` in order: rendered here (1 worker) or by a :class:`RenderPool`."""
    if workers == 1:
        for x, y, yaw, lighting in jobs:
            yield world.render(x, y, yaw, width=width, height=height, lighting=lighting)
        return
    from drivers.sim.mjcf import build_scene
    from drivers.sim.render import RenderPool

    pool = stack.enter_context(RenderPool(build_scene(world.spec), world.spec.camera, workers, width=width,
                                          height=height, gl_backend=world.options.gl_backend))
    log.info("sim.sample_workers", workers=workers)
    yield from pool.imap(jobs)


class _LightingLog:
    """``lighting.csv``: one row per sample, appended (and flushed) after the sample's row."""

    def __init__(self, path: Path):
        new = not path.exists()
        self.handle = open(path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - closed by __exit__
        self.writer = csv.writer(self.handle, lineterminator="\n")
        if new:
            self.writer.writerow(LIGHTING_COLUMNS)

    def write(self, index: int, lighting: Any) -> None:
        self.writer.writerow([index, f"{lighting.scale:.4f}", " ".join(f"{v:.4f}" for v in lighting.light_scales),
                              *(f"{v:.4f}" for v in lighting.tint_rgb), f"{lighting.ambient_scale:.4f}"])
        self.handle.flush()

    def __enter__(self) -> _LightingLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.handle.close()


class _Progress:
    """A progress bar on a TTY; structlog progress events (about every 10 %) otherwise."""

    def __init__(self, total: int, stream: TextIO):
        self.total = total
        self.stream = stream
        self.tty = stream.isatty()
        self.t0_s = time.monotonic()  # wall time: human-facing throughput only
        self._last_tenth = -1

    def update(self, done: int) -> None:
        elapsed_s = max(time.monotonic() - self.t0_s, 1e-9)
        rate = done / elapsed_s
        if self.tty:
            filled = int(30 * done / self.total)
            eta_s = (self.total - done) / rate if rate > 0 else math.inf
            self.stream.write(f"\r[{'#' * filled}{'.' * (30 - filled)}] {done}/{self.total} "
                              f"{rate:6.1f}/s eta {eta_s:5.0f} s")
            self.stream.flush()
            return
        tenth = 10 * done // self.total
        if tenth != self._last_tenth:
            self._last_tenth = tenth
            log.info("sim.sample_progress", done=done, total=self.total, per_s=round(rate, 1))

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
