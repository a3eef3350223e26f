"""``huskyloc nav``: the navigation daemon (Algorithm 1 over the configured devices).

Runs the waypoint route to its end (or until SIGTERM/SIGINT), then prints the report summary
as JSON on stdout (its ``result`` names any waypoint given up). Exit 0 done/stopped, 2 bad
input, 1 runtime failure, 3 safety stop, 5 route done with waypoints missed
(``docs/navigation.md``). A ``--report`` directory that holds a previous run is refused unless
``--overwrite`` is given; without ``--report`` every run gets a new ``nav.log_dir/<UTC time>``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from huskyloc.cli._common import check_output_dir, config_from_args
from huskyloc.view.settings import add_view_argument

__all__ = ["RUN_FILES", "register", "run"]

#: what a nav run writes into its directory (nav/route.py, nav/daemon.py); --overwrite removes
#: these first, so that no file of the previous run is left beside the new ones
RUN_FILES = ("route.csv", "estimates.csv", "estimated.tum", "true.tum", "estimates.tum", "report.json",
             "route.png")


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("nav", parents=[common], help="navigate a waypoint route (the systemd daemon)",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--waypoints", metavar="FILE", help="waypoint YAML (default: nav.waypoints)")
    parser.add_argument("--report", metavar="DIR",
                        help="write the route log, report.json and route.png here (default: nav.log_dir/<time>)")
    add_view_argument(parser)
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the previous run's files in an existing --report directory")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from huskyloc.nav.daemon import run_nav

    config = config_from_args(args)
    # before any device opens: a report that cannot be written would be found only at the end
    if args.report is not None:
        report_dir = check_output_dir(args.report, "--report", overwrite=args.overwrite)
        if args.overwrite:
            for name in RUN_FILES:
                (report_dir / name).unlink(missing_ok=True)
    else:
        check_output_dir(config.nav.log_dir, "nav.log_dir", overwrite=True)  # many runs live there
    outcome = run_nav(config, waypoints=args.waypoints, report_dir=args.report)
    summary = {key: outcome.report.get(key) for key in (
        "pose_source", "reached", "visits", "mean_closest_true_m", "mean_closest_estimated_m",
        "duration_s", "stopped")}
    summary["run_dir"] = str(outcome.run_dir)
    missed = [f"{w['visit']} {w['name']}".strip() for w in outcome.report.get("waypoints", []) if not w["reached"]]
    visits = outcome.report.get("visits")
    if visits:  # the last line says whether the route reached everywhere it went
        summary["result"] = (f"reached all {visits} waypoints" if not missed else
                             f"reached {visits - len(missed)} of {visits} waypoints; missed: {', '.join(missed)}")
    print(json.dumps(summary), file=sys.stdout)  # noqa: T201 - CLI data output
    return outcome.exit_code
