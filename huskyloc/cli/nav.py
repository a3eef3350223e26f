"""``huskyloc nav``: the navigation daemon (Algorithm 1 over the configured devices).

Runs the waypoint route to its end (or until SIGTERM/SIGINT), then prints the report summary
as JSON on stdout. Exit 0 done/stopped, 2 bad input, 1 runtime failure, 3 safety stop
(``docs/navigation.md``).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from huskyloc.cli._common import config_from_args

__all__ = ["register", "run"]


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("nav", parents=[common], help="navigate a waypoint route (the systemd daemon)",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--waypoints", metavar="FILE", help="waypoint YAML (default: nav.waypoints)")
    parser.add_argument("--report", metavar="DIR",
                        help="write the route log, report.json and route.png here (default: nav.log_dir/<time>)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from huskyloc.nav.daemon import run_nav

    config = config_from_args(args)
    outcome = run_nav(config, waypoints=args.waypoints, report_dir=args.report)
    summary = {key: outcome.report.get(key) for key in (
        "pose_source", "reached", "visits", "mean_closest_true_m", "mean_closest_estimated_m",
        "duration_s", "stopped")}
    summary["run_dir"] = str(outcome.run_dir)
    print(json.dumps(summary), file=sys.stdout)  # noqa: T201 - CLI data output
    return outcome.exit_code
