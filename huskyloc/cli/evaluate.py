"""``huskyloc evaluate MODEL DATASET [--json FILE] [--predictions FILE.csv] [--plot FILE.png]``:
position and orientation errors of an ONNX model on a dataset, through ONNX Runtime and the
robot's preprocessing. A summary table goes to stdout (``--json -``: the JSON instead), with
the mean-pose predictor's errors under the model's (a model that does not beat it is useless).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from huskyloc.cli._common import check_output_file, non_negative_int, positive_int

__all__ = ["register", "run"]


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("evaluate", parents=[common], help="errors of a model on a dataset",
                            description=__doc__)
    parser.add_argument("model", metavar="MODEL", help="model.onnx")
    parser.add_argument("dataset", metavar="DATASET", help="dataset directory (held out from training)")
    parser.add_argument("--json", metavar="FILE", help="metrics as JSON (- for stdout)")
    parser.add_argument("--predictions", metavar="FILE.csv", help="per-sample truth and prediction")
    parser.add_argument("--plot", metavar="FILE.png", help="map with error lines + error CDFs ([plot] extra)")
    parser.add_argument("--map", metavar="MAP.yaml", help="occupancy map for the plot (default: the dataset's)")
    parser.add_argument("--batch-size", type=positive_int, default=32, metavar="N",
                        help="images per ONNX Runtime call (default 32)")
    parser.add_argument("--threads", type=non_negative_int, default=0, help="ONNX Runtime threads (0 = one per core)")
    parser.add_argument("--limit", type=non_negative_int, default=0, metavar="N",
                        help="only the first N samples (0 = all)")
    parser.set_defaults(func=run)


def _table(result: dict[str, Any]) -> str:
    baseline = result["mean_pose_predictor"]
    pose = baseline["pose"]
    lines = [f"{result['dataset_name']}: {result['samples']} samples, {result['architecture']} "
             f"@{result['input_size']} {result['precision']}, head {result['head']}",
             f"{'':24}{'mean':>9}{'std':>9}{'median':>9}{'max':>9}{'rmse':>9}{'p95':>9}"]
    for key, label in (("position_m", "position (m)"), ("orientation_deg", "orientation (°)")):
        # the mean-pose row under each of the model's: a model that does not beat it learned nothing
        for stats, who in ((result[key], "model"), (baseline[key], "mean pose")):
            lines.append(f"{label + ' ' + who:24}" + "".join(_cell(stats[k]) for k in ("mean", "std", "median",
                                                                                         "max", "rmse", "p95")))
    lines.append("within " + ", ".join(f"{k} m: {100 * v:.1f} %" for k, v in result["within_m"].items())
                 + " (mean pose: " + ", ".join(f"{100 * v:.1f} %" for v in baseline["within_m"].values()) + ")")
    lines.append(f"mean pose: always x {pose['x_m']:.2f} m, y {pose['y_m']:.2f} m, "
                 f"yaw {math.degrees(pose['yaw_rad']):.1f}° (the test set's own mean)")
    return "\n".join(lines)


def _cell(value: float | None) -> str:
    return f"{'n/a':>9}" if value is None else f"{value:9.3f}"


def run(args: argparse.Namespace) -> int:
    from huskyloc.evaluate import evaluate_model, plot_evaluation, write_json, write_predictions

    # outputs are checked before the evaluation, which can take minutes; their missing folders
    # are made once it succeeded (not for a run that fails on a bad model)
    outputs = [check_output_file(value, f"--{flag}", make_parents=False)
               for flag in ("json", "predictions", "plot")
               if (value := getattr(args, flag)) and value != "-"]
    evaluation = evaluate_model(args.model, args.dataset, batch_size=args.batch_size, threads=args.threads,
                                limit=args.limit)
    result = evaluation.to_dict()
    for out in outputs:
        out.parent.mkdir(parents=True, exist_ok=True)
    if args.json and args.json != "-":
        write_json(evaluation, args.json)
    if args.predictions:
        write_predictions(evaluation, args.predictions)
    if args.plot:
        plot_evaluation(evaluation, args.plot, args.map)
    print(json.dumps(result, indent=2) if args.json == "-" else _table(result))  # noqa: T201
    return 0
