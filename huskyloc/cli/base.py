"""``huskyloc base check``: connect to the configured base and report, driving nothing.

Prints the platform identity, battery, safety flags, temperatures and odometry. Exits 0 when
the base answers (connected, with fresh odometry) within ``--timeout-s``, 1 when it does not,
2 on a bad config. Closing the base sends zero, as always; nothing else is commanded.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from huskyloc.cli._common import config_from_args, positive_float

__all__ = ["register", "run"]


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    # the common options go on the action (as in `huskyloc dataset`): on both levels argparse
    # would let the action's defaults overwrite what was given before it
    parser = sub.add_parser("base", help="Husky base tools (check)",
                            description="Husky base tools. check: connect and report, driving nothing.")
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    check = actions.add_parser("check", parents=[common], help="connect and report; drives nothing",
                               description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    check.add_argument("--timeout-s", type=positive_float, default=5.0, metavar="S",
                       help="how long to wait for the base to answer (default 5)")
    check.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from huskyloc.devices import open_devices

    config = config_from_args(args)
    with open_devices(config, base=True, beacon=False, camera=False) as devices:
        base = devices.driving().base
        clock = devices.clock
        deadline_s = clock.monotonic() + args.timeout_s
        while not (base.status().connected and base.odometry_fresh(1.0)) and clock.monotonic() < deadline_s:
            clock.sleep(0.05)
        status, odom, now_s = base.status(), base.odometry(), clock.monotonic()
        answered = status.connected and now_s - odom.t_mono_s <= 1.0
        report = {
            "backend": config.base.backend,
            "answered": answered,
            "info": base.info(),
            "status": {
                "connected": status.connected, "battery_v": status.battery_v, "estop": status.estop,
                "estop_latched": status.estop_latched, "lockout": status.lockout, "timeout": status.timeout,
                "no_battery": status.no_battery, "current_limit": status.current_limit,
                "temperatures_c": list(status.temperatures_c), "faults": list(status.faults),
            },
            "odometry": {
                "x_m": odom.x_m, "y_m": odom.y_m, "yaw_rad": odom.yaw_rad, "linear_mps": odom.linear_mps,
                "angular_radps": odom.angular_radps,
                "age_s": now_s - odom.t_mono_s if math.isfinite(odom.t_mono_s) else None,
            },
        }
    if args.json:
        print(json.dumps(report, allow_nan=False))  # noqa: T201
    else:
        print(_text(report))  # noqa: T201
    return 0 if answered else 1


def _yes(value: object) -> str:
    return "yes" if value else "no"


def _text(report: dict[str, Any]) -> str:
    info, status, odom = report["info"], report["status"], report["odometry"]
    identity = ", ".join(f"{k}={v}" for k, v in info.items() if k != "backend")
    battery = "unknown" if status["battery_v"] is None else f"{status['battery_v']:.2f} V"
    flags = " ".join(f"{name}={_yes(status[name])}"
                     for name in ("estop", "lockout", "timeout", "no_battery", "current_limit"))
    age = "never" if odom["age_s"] is None else f"{odom['age_s']:.2f} s ago"
    lines = [
        f"base:         {report['backend']} ({identity})",
        f"answered:     {_yes(report['answered'])} (connected: {_yes(status['connected'])})",
        f"battery:      {battery}",
        f"safety:       {flags} (driver latch: {_yes(status['estop_latched'])})",
        f"temperatures: {' '.join(f'{t:.1f}' for t in status['temperatures_c']) or 'unknown'} degC",
        f"odometry:     x={odom['x_m']:.3f} m y={odom['y_m']:.3f} m yaw={math.degrees(odom['yaw_rad']):.1f} deg "
        f"(reading {age})",
    ]
    if status["faults"]:
        lines.append(f"faults:       {', '.join(status['faults'])}")
    return "\n".join(lines)
