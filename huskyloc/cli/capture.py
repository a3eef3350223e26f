"""``huskyloc capture --mode random-walk|teleop``: drive the robot (autonomously or by gamepad
/ keyboard) and record an image with its ground-truth pose every 10 cm / 10 degrees into a
crash-safe dataset. Hardware or simulation is chosen by the config's backends alone.

SIGINT, SIGTERM and SIGHUP stop it gracefully (base zeroed, queued samples written, summary
printed); a second signal interrupts the drain. Exit status: 0 done, 1 runtime failure,
2 bad input (also: --out is a file, a folder that is not a dataset, or a dataset of another
world/map, camera size or pose frame), 3 stopped for safety (e-stop, repeated collisions),
4 disk full (below capture.min_free_mb at start, or no space left while writing).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

import yaml

from huskyloc.cli._common import config_from_args, positive_float, positive_int
from huskyloc.errors import InputError
from huskyloc.view.settings import add_view_argument

__all__ = ["register", "run"]


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("capture", parents=[common], help="collect a dataset (random walk or teleop)",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", choices=("random-walk", "teleop"), required=True,
                        help="random-walk: drive itself over the free map; teleop: a gamepad or keyboard drives")
    parser.add_argument("--out", metavar="DIR", help="dataset directory (default: capture.out_dir); "
                        "an existing dataset gets a new session")
    parser.add_argument("--samples", type=positive_int, metavar="N", help="stop after N samples")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="stop after S seconds (on the device clock: simulated time in the sim)")
    parser.add_argument("--walk", choices=("random", "coverage"), help="random-walk variant (capture.walk)")
    add_view_argument(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from huskyloc.capture.daemon import CaptureLimits
    from huskyloc.capture.session import capture_session, preflight
    from huskyloc.devices import open_devices
    from huskyloc.safety.signals import StopSignals
    from huskyloc.systemd import Notifier

    config = config_from_args(args)
    if args.walk:
        config = dataclasses.replace(config, capture=dataclasses.replace(config.capture, walk=args.walk))
    if args.out == "":
        raise InputError("--out: empty path; give the dataset directory")
    out_dir = args.out or config.capture.out_dir
    limits = CaptureLimits(samples=args.samples, duration_s=args.duration)
    # bad config, a wrong --out, a full disk: exit 2 (or 4) before touching hardware
    capture_map = preflight(config, args.mode, out_dir)
    with (Notifier.from_environment() as notifier,
          open_devices(config) as devices,
          capture_session(config, devices, mode=args.mode, out_dir=out_dir, limits=limits,
                          status_stream=sys.stderr, notifier=notifier, capture_map=capture_map) as daemon,
          StopSignals(daemon.request_stop).installed()):
        try:
            daemon.run()
        finally:  # also after a safety stop or a failure: what was captured, and why it ended
            sys.stdout.write(yaml.safe_dump(daemon.stats.as_dict(), sort_keys=False))
            sys.stdout.flush()
    return 0
