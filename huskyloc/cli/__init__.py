"""The ``huskyloc`` entry point: one argparse parser, one sub-command module per verb.

A verb module exposes ``register(subparsers, common) -> None``; its parser sets
``func=run`` where ``run(args) -> int``. Data goes to stdout, diagnostics to stderr.
Exit codes (DESIGN.md §7): 0 success, 2 bad input (config, arguments, files), 1 runtime failure.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import sys
from collections.abc import Iterator, Sequence

import structlog

from huskyloc import __version__
from huskyloc.cli._common import plain_text
from huskyloc.errors import HuskylocError
from huskyloc.logging import LEVELS, configure_logging

__all__ = ["EXIT_BROKEN_PIPE", "VERBS", "build_parser", "main", "walk_parsers"]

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
    "huskyloc.cli.study",
)


def common_parser() -> argparse.ArgumentParser:
    """Options every verb takes."""
    common = argparse.ArgumentParser(add_help=False)
    group = common.add_argument_group("common options")
    group.add_argument("--config", metavar="FILE",
                       help="config file (default: ./config/huskyloc.yaml, else /etc/huskyloc/huskyloc.yaml)")
    group.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override one config key, e.g. --set beacon.url=/dev/ttyACM0 (repeatable)")
    group.add_argument("--log-level", choices=LEVELS, default="info",
                       help="least severe log event written to stderr (default: info)")
    return common


def walk_parsers(parser: argparse.ArgumentParser) -> Iterator[tuple[argparse.ArgumentParser, str | None]]:
    """Every parser of the tree with the help line its parent lists it by (None for the root)."""
    stack: list[tuple[argparse.ArgumentParser, str | None]] = [(parser, None)]
    while stack:
        node, help_line = stack.pop()
        yield node, help_line
        for action in node._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help for a in action._choices_actions}
                stack.extend((child, helps.get(name)) for name, child in action.choices.items())


def _finish_tree(parser: argparse.ArgumentParser) -> None:
    """Plain-text descriptions (docstrings are reStructuredText), a description for every
    parser (its help line when it has none), and each parser's own prog in its namespace, so
    that errors name the sub-command the user typed (``huskyloc dataset check: error``)."""
    for node, help_line in walk_parsers(parser):
        description = plain_text(node.description)
        if not description and help_line:
            description = help_line[0].upper() + help_line[1:] + "."
        node.description = description
        # a sub-parser's defaults overwrite its parent's, so the deepest parser's prog wins
        node.set_defaults(_parser=node)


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
    _finish_tree(parser)
    return parser


#: exit status after the reader of stdout went away (`huskyloc dataset info D | head`): what a
#: shell reports for a POSIX tool that SIGPIPE ended (128 + 13)
EXIT_BROKEN_PIPE = 141


def _stdout_reader_gone() -> bool:
    """True when stdout is a pipe or socket whose reader has closed it (POLLERR on the write
    end), so that a BrokenPipeError from elsewhere (a device, a child) is not mistaken for it."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by a test's capture object
        return False
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(events & select.POLLERR for _, events in poller.poll(0))


def _quiet_broken_pipe() -> int:
    # what is still buffered for stdout would raise again when Python flushes at exit
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return EXIT_BROKEN_PIPE


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args, extras = parser.parse_known_args(argv)
        if extras:  # argparse reports these with the top-level prog; name the sub-command instead
            args._parser.error(f"unrecognized arguments: {' '.join(extras)}")
    except SystemExit as exc:  # argparse exits 2 on bad arguments and 0 on --help
        return int(exc.code or 0)
    configure_logging(args.log_level)
    log = structlog.get_logger("huskyloc.cli")
    prog = args._parser.prog
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # inside the try: a closed pipe shows here, not at interpreter exit
        return code
    except HuskylocError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)  # noqa: T201
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        if _stdout_reader_gone():
            return _quiet_broken_pipe()
        raise
    except Exception as exc:
        from drivers.errors import DriverError

        if isinstance(exc, DriverError):
            log.error("cli.device_error", verb=args.verb, error=str(exc))
            print(f"{prog}: device error: {exc}", file=sys.stderr)  # noqa: T201
            return 1
        raise
