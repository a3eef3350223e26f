"""The ``huskyloc`` entry point: one argparse parser, one sub-command module per verb.

A verb module exposes ``register(subparsers, common) -> None``; its parser sets
``func=run`` where ``run(args) -> int``. Data goes to stdout, diagnostics to stderr.
Exit codes (DESIGN.md §7): 0 success, 2 bad input (config, arguments, files), 1 runtime failure.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

import structlog

from huskyloc import __version__
from huskyloc.errors import HuskylocError
from huskyloc.logging import LEVELS, configure_logging

__all__ = ["VERBS", "build_parser", "main"]

#: verb modules, in the order ``--help`` lists them
VERBS: tuple[str, ...] = (
    "huskyloc.cli.decode",
    "huskyloc.cli.capture",
    "huskyloc.cli.train",
    "huskyloc.cli.export",
    "huskyloc.cli.evaluate",
    "huskyloc.cli.nav",
    "huskyloc.cli.install_service",
    "huskyloc.cli.dataset",
    "huskyloc.cli.base",
    "huskyloc.cli.sim",
)


def common_parser() -> argparse.ArgumentParser:
    """Options every verb takes."""
    common = argparse.ArgumentParser(add_help=False)
    group = common.add_argument_group("common options")
    group.add_argument("--config", metavar="FILE",
                       help="config file (default: ./config/huskyloc.yaml, else /etc/huskyloc/huskyloc.yaml)")
    group.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override one config key, e.g. --set beacon.url=/dev/ttyACM0 (repeatable)")
    group.add_argument("--log-level", choices=LEVELS, default="info")
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="huskyloc",
        description="Learned visual localisation and waypoint navigation for a Clearpath Husky.",
    )
    parser.add_argument("--version", action="version", version=f"huskyloc {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    common = common_parser()
    for module_name in VERBS:
        importlib.import_module(module_name).register(sub, common)
    return parser




def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad arguments and 0 on --help
        return int(exc.code or 0)
    configure_logging(args.log_level)
    log = structlog.get_logger("huskyloc.cli")
    try:
        return int(args.func(args))
    except HuskylocError as exc:
        print(f"huskyloc {args.verb}: error: {exc}", file=sys.stderr)  # noqa: T201
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        from drivers.errors import DriverError

        if isinstance(exc, DriverError):
            log.error("cli.device_error", verb=args.verb, error=str(exc))
            print(f"huskyloc {args.verb}: device error: {exc}", file=sys.stderr)  # noqa: T201
            return 1
        raise
