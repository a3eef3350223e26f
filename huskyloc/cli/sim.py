"""``huskyloc sim ...``: the simulated world.

- ``sim sample --world NAME --samples N --out DIR [--seed S] [--size WxH]``: the paper's
  simulated datasets — poses drawn uniformly over the free space (x, y and yaw; the footprint
  collision-checked), rendered, written in the dataset format (docs/dataset.md) with the world's
  occupancy map beside them (``DIR/map/``).
- ``sim map --world NAME --out DIR``: the world's occupancy map (map_server PGM + YAML).
- ``sim devices --world NAME``: the fake A200 MCU and the fake Marvelmind on pseudo-terminals,
  driven by the simulated robot, until SIGINT/SIGTERM (see docs/simulation.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import structlog

from huskyloc.cli._common import config_from_args, non_negative_int, positive_float, positive_int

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
    from drivers.sim.spec import WorldError, load_world
    from huskyloc.dataset import DatasetWriter, Sample
    from huskyloc.dataset.identity import DatasetIdentity, check_target
    from huskyloc.errors import ConfigError
    from huskyloc.simworld import open_sim_world, world_path

    config = config_from_args(args)
    seed = config.sim.seed if args.seed is None else args.seed
    path = world_path(config, args.world)
    try:
        spec = load_world(path)  # the file alone: the output is checked before the simulation opens
    except WorldError as exc:
        raise ConfigError(exc.source, exc.key_path, exc.message) from exc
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
            "world": {"name": spec.name, "file": str(path), "seed": seed},
            "pose": {"frame": "base"},
        }
        poses = world.sample_free_poses(world.rng("sample"), args.samples)
        progress = _Progress(args.samples, sys.stderr)
        with DatasetWriter(out, mode="sim-sample", name=None, manifest=manifest, fsync=args.fsync,
                           identity=identity) as writer:
            world.write_map(out / "map")
            first = writer.next_index
            for i, (x, y, yaw) in enumerate(poses):
                image = world.render(float(x), float(y), float(yaw), width=width, height=height)
                # sampled poses have no time axis: t_mono_s is the running index
                writer.append(Sample(image_bgr=image, x_m=float(x), y_m=float(y), yaw_rad=float(yaw),
                                     t_mono_s=float(first + i)))
                progress.update(i + 1)
        progress.done()
    print(out)  # noqa: T201 - data on stdout
    return 0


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
