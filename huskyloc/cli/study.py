"""``huskyloc study run|plan|report``: the paper's evaluation (Tables II–IV, VI) as a command.

``study run STUDY.yaml --out DIR [--jobs N]`` renders what is missing, trains and evaluates each
cell of the grid as its own run folder; killed, it continues where it stopped and never redoes
a finished cell. ``study plan STUDY.yaml --out DIR`` prints one self-contained command per
pending cell for a batch scheduler (a Slurm array, ...). ``study report DIR`` writes the tables
from whatever has finished. See docs/study.md.
"""

from __future__ import annotations

import argparse
import shlex
from typing import Any

import structlog

from huskyloc.cli._common import non_negative_int, positive_int
from huskyloc.errors import ConfigError, HuskylocError, InputError

__all__ = ["register", "run", "validate_train_options"]

log = structlog.get_logger(__name__)


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("study", help="reproduce the paper's tables: train and evaluate a grid of models",
                            description=__doc__)
    verbs = parser.add_subparsers(dest="study_verb", metavar="STEP", required=True)
    run_parser = verbs.add_parser("run", parents=[common], help="run the pending cells of a study")
    run_parser.add_argument("study", metavar="STUDY.yaml", help="study file (config/studies/*.yaml)")
    run_parser.add_argument("--out", required=True, metavar="DIR", help="study folder (continued if it exists)")
    run_parser.add_argument("--jobs", type=positive_int, default=1, metavar="N",
                            help="cells at once, each its own process (default 1)")
    run_parser.add_argument("--cell", metavar="ID", help="run this one cell only (what `study plan` prints)")
    run_parser.add_argument("--threads", type=positive_int, metavar="N",
                            help="torch/ONNX Runtime threads per cell (default: cores / jobs)")
    run_parser.set_defaults(func=run)
    plan_parser = verbs.add_parser("plan", parents=[common], help="print one command per pending cell")
    plan_parser.add_argument("study", metavar="STUDY.yaml", help="study file")
    plan_parser.add_argument("--out", required=True, metavar="DIR", help="study folder the commands write")
    plan_parser.add_argument("--threads", type=positive_int, metavar="N", help="threads per cell in each command")
    plan_parser.set_defaults(func=run)
    report_parser = verbs.add_parser("report", parents=[common], help="write the tables of the finished cells")
    report_parser.add_argument("out", metavar="DIR", help="study folder")
    report_parser.add_argument("--fps-frames", type=non_negative_int, default=50, metavar="N",
                               help="frames per speed measurement for Table VI (0 = skip; default 50)")
    report_parser.set_defaults(func=run)


def validate_train_options(options: dict[str, Any], source: str) -> None:
    """Each ``train:`` key of a study must be a ``huskyloc train`` option with a valid value,
    checked with that parser's own types and choices before anything renders."""
    from huskyloc.cli import train as train_cli

    probe = argparse.ArgumentParser(add_help=False)
    train_cli.register(probe.add_subparsers(), argparse.ArgumentParser(add_help=False))
    train_parser = next(a for a in probe._actions if isinstance(a, argparse._SubParsersAction)).choices["train"]
    actions = {opt: action for action in train_parser._actions for opt in action.option_strings}
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        action = actions.get(flag)
        if action is None:
            raise ConfigError(source, f"train.{key}", f"not a `huskyloc train` option ({flag})")
        if action.nargs == 0:  # a switch such as --channels-last
            if not isinstance(value, bool):
                raise ConfigError(source, f"train.{key}", f"expected true or false, got {value!r}")
            continue
        try:
            converted = action.type(str(value)) if callable(action.type) else str(value)
        except (argparse.ArgumentTypeError, ValueError, TypeError) as exc:
            raise ConfigError(source, f"train.{key}", f"invalid value {value!r}: {exc}") from None
        if action.choices is not None and converted not in action.choices:
            raise ConfigError(source, f"train.{key}",
                              f"{value!r} is not one of {', '.join(map(str, action.choices))}")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from huskyloc.study.report import write_report
    from huskyloc.study.run import CellBusyError, StudyRunner, cell_command
    from huskyloc.study.spec import load_study

    if args.study_verb == "report":
        out = Path(args.out)
        if not (out / "study.yaml").exists():
            raise InputError(f"{out}: not a study folder (no study.yaml; run `huskyloc study run` first)")
        written = write_report(out, fps_frames=args.fps_frames)
        print(f"{written['markdown']}: {written['cells']} cells, {written['rows']} rows")  # noqa: T201
        return 0
    spec = load_study(args.study)
    validate_train_options(dict(spec.train_options), args.study)
    runner = StudyRunner(spec, args.study, Path(args.out), config=args.config, threads=args.threads)
    if args.study_verb == "plan":
        for cell in runner.pending():
            print(shlex.join(cell_command(args.study, args.out, cell, config=args.config,  # noqa: T201
                                          threads=args.threads)))
        return 0
    runner.prepare()
    if args.cell:
        try:
            runner.run_cell(runner.find(args.cell))
        except CellBusyError as exc:
            log.error("study.cell_busy", cell=args.cell, error=str(exc))
            raise
        return 0
    failed = runner.run_all(args.jobs)
    total = len(spec.cells())
    print(f"{args.out}: {total - len(runner.pending())} of {total} cells finished"  # noqa: T201
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    if failed:
        raise HuskylocError(f"{len(failed)} cells failed (their logs are above); run the study again to retry them")
    return 0
