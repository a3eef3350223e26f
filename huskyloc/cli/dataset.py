"""``huskyloc dataset info | check | plot | export-mcap DIR``: inspect, verify and repair, draw a dataset,
or turn it into an MCAP recording.

``check`` exits 0 when the dataset is consistent, 1 when problems were found and not repaired
(or remain after ``--repair``), 2 when DIR is not a dataset.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from huskyloc.cli._common import check_output_file, positive_int

__all__ = ["register", "run"]


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    # the common options go on each action (after it on the command line): on both levels,
    # argparse would let the action's defaults overwrite what was given before it
    parser = sub.add_parser("dataset", help="inspect, check/repair and plot a dataset",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    info = actions.add_parser("info", parents=[common], help="counts, sessions, bounds, coverage",
                              description="Print a dataset's sample count, sessions, camera, pose bounds and "
                              "map coverage (text, or one JSON object with --json).")
    info.add_argument("dir", metavar="DIR", help="dataset directory")
    info.add_argument("--map", metavar="MAP_YAML", help="occupancy map for coverage (default: the dataset's)")
    info.add_argument("--json", action="store_true", help="one JSON object on stdout")

    check = actions.add_parser("check", parents=[common], help="find torn rows, missing/orphan images, ...",
                               description="Verify a dataset: torn rows, missing images, images no row "
                               "refers to (docs/dataset.md). Exit 0 consistent, 1 problems found, 2 not a "
                               "dataset; --repair fixes what can be fixed without losing good samples.")
    check.add_argument("dir", metavar="DIR", help="dataset directory")
    check.add_argument("--repair", action="store_true",
                       help="make it consistent; keeps every good sample, moves orphans to orphans/")
    check.add_argument("--json", action="store_true", help="one JSON object on stdout")

    plot = actions.add_parser("plot", parents=[common], help="samples with headings on the map + yaw histogram",
                              description="Draw the samples as arrows on the occupancy map, with a histogram "
                              "of their headings, into a PNG ([plot] extra).")
    plot.add_argument("dir", metavar="DIR", help="dataset directory")
    plot.add_argument("--out", required=True, metavar="FILE.png", help="image to write (parent folders are made)")
    plot.add_argument("--map", metavar="MAP_YAML", help="occupancy map to draw (default: the dataset's)")
    plot.add_argument("--max-arrows", type=positive_int, default=3000, metavar="N",
                      help="thin out to N arrows (default 3000)")

    export = actions.add_parser("export-mcap", parents=[common], help="the dataset as an MCAP recording",
                                description="Write images, poses and the map of a dataset into an MCAP file "
                                "for Foxglove / Lichtblick (docs/view.md).")
    export.add_argument("dir", metavar="DIR", help="dataset directory")
    export.add_argument("--out", required=True, metavar="FILE.mcap", help="recording to write (never overwritten)")
    export.add_argument("--map", metavar="MAP_YAML", help="occupancy map to include (default: the dataset's)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.action == "info":
        return _info(args)
    if args.action == "check":
        return _check(args)
    if args.action == "export-mcap":
        return _export_mcap(args)
    return _plot(args)


def _info(args: argparse.Namespace) -> int:
    from huskyloc.dataset.info import dataset_info

    info = dataset_info(args.dir, map_path=args.map)
    if args.json:
        print(json.dumps(info.to_dict(), allow_nan=False))  # noqa: T201
    else:
        print(info.format_text())  # noqa: T201
    return 0


def _check(args: argparse.Namespace) -> int:
    from huskyloc.dataset.check import check_dataset
    from huskyloc.dataset.repairing import repair

    if not args.repair:
        report = check_dataset(args.dir)
        if args.json:
            print(json.dumps(report.to_dict(), allow_nan=False))  # noqa: T201
        else:
            print(report.format_text())  # noqa: T201
        return 0 if report.consistent else 1
    result = repair(args.dir)
    if args.json:
        print(json.dumps({"before": result.before.to_dict(), "repair": result.to_dict(),  # noqa: T201
                          "after": result.after.to_dict()}, allow_nan=False))
    else:
        print(result.before.format_text())  # noqa: T201
        print(result.format_text())  # noqa: T201
        if not result.after.consistent:
            print(result.after.format_text())  # noqa: T201
    if not result.after.consistent:
        print(f"huskyloc dataset check: {args.dir}: still inconsistent after repair", file=sys.stderr)  # noqa: T201
        return 1
    return 0


def _plot(args: argparse.Namespace) -> int:
    from huskyloc.dataset.plot import plot_dataset

    check_output_file(args.out, "--out")  # before the plot; makes its missing folders
    out = plot_dataset(args.dir, args.out, map_path=args.map, max_arrows=args.max_arrows)
    print(out)  # noqa: T201
    return 0


def _export_mcap(args: argparse.Namespace) -> int:
    from huskyloc.errors import InputError
    from huskyloc.view.export import export_dataset_mcap

    if Path(args.out).exists():  # first: a recording is never overwritten
        raise InputError(f"--out {args.out}: already exists (an export never overwrites a recording)")
    check_output_file(args.out, "--out")
    result = export_dataset_mcap(args.dir, args.out, map_path=args.map)
    print(json.dumps({"out": str(result.path), "samples": result.samples,  # noqa: T201
                      "map": str(result.map_path) if result.map_path else None}))
    return 0
