"""``huskyloc export RUN --out model.onnx [--int8]``: the ONNX model of a training run.

Writes the best checkpoint with the metadata the localiser needs, after checking ONNX Runtime
against PyTorch on real dataset images (max abs difference <= 1e-4, else exit 1). ``--int8``
also writes ``<out stem>.int8.onnx`` (static QDQ, calibrated on training images) and reports
its accuracy against fp32 on validation images. The report is JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from huskyloc.cli._common import check_output_file, positive_float, positive_int
from huskyloc.cli.train import require_train_extra

__all__ = ["register", "run"]


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("export", parents=[common], help="export a training run to ONNX ([train] extra)",
                            description=__doc__)
    parser.add_argument("run_dir", metavar="RUN", help="training run directory")
    parser.add_argument("--out", metavar="FILE", help="model file (default: RUN/model.onnx)")
    parser.add_argument("--int8", action="store_true", help="also write a static int8 (QDQ) model")
    parser.add_argument("--dataset", action="append", default=[], metavar="DATASET",
                        help="images for the parity check and int8 calibration (default: the run's datasets)")
    parser.add_argument("--calibration-samples", type=positive_int, default=200, metavar="N",
                        help="training images that calibrate the int8 ranges (default 200)")
    parser.add_argument("--int8-eval-samples", type=positive_int, default=500, metavar="N",
                        help="validation images for the int8-vs-fp32 accuracy report (default 500)")
    parser.add_argument("--tolerance", type=positive_float, default=1e-4,
                        help="parity bound on the outputs (default 1e-4)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require_train_extra("huskyloc export")
    from huskyloc.train.export import export_run

    run_dir = Path(args.run_dir)
    out = Path(args.out) if args.out else run_dir / "model.onnx"
    if args.out:
        check_output_file(out, "--out")
    report = export_run(run_dir, out, datasets=[str(Path(d).resolve()) for d in args.dataset], int8=args.int8,
                        calibration_samples=args.calibration_samples, int8_eval_samples=args.int8_eval_samples,
                        tolerance=args.tolerance)
    print(json.dumps(report.to_dict(), indent=2))  # noqa: T201
    return 0
