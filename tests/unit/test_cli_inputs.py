"""Bad command lines and bad output paths: one line naming the sub-command and the input, the
right exit status, before any work or device; ``--help`` that reads as plain text."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from huskyloc.cli import EXIT_BROKEN_PIPE, build_parser, main, walk_parsers
from huskyloc.dataset import DatasetWriter, Sample

REPO = Path(__file__).resolve().parents[2]


def _dataset(root: Path, count: int) -> Path:
    rng = np.random.default_rng(0)
    with DatasetWriter(root, mode="synthetic", fsync=False,
                       manifest={"bounds": {"x_min": 0.0, "y_min": 0.0, "x_max": 4.0, "y_max": 4.0}}) as writer:
        for i in range(count):
            writer.append(Sample(image_bgr=rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
                                 x_m=float(rng.uniform(0, 4)), y_m=float(rng.uniform(0, 4)),
                                 yaw_rad=float(rng.uniform(-3, 3)), t_mono_s=float(i)))
    return root


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return lines[-1]


# --- help -----------------------------------------------------------------------------------

def test_every_subcommand_and_option_has_help() -> None:
    missing: list[str] = []
    for parser, _ in walk_parsers(build_parser()):
        if not parser.description:
            missing.append(f"{parser.prog}: no description")
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction | argparse._VersionAction):
                continue
            if isinstance(action, argparse._SubParsersAction):
                missing += [f"{parser.prog} {c.dest}: no help" for c in action._choices_actions if not c.help]
            elif not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{parser.prog} {'/'.join(action.option_strings) or action.dest}: no help")
    assert not missing, "\n".join(missing)


def test_help_is_plain_text_and_points_at_files_that_exist(capsys: pytest.CaptureFixture[str]) -> None:
    for parser, _ in walk_parsers(build_parser()):
        text = parser.format_help()
        for markup in ("``", ":mod:", ":func:", ":class:", ":data:", ":meth:"):
            assert markup not in text, f"{parser.prog} --help shows {markup}"
        for word in text.replace("(", " ").replace(")", " ").replace(",", " ").split():
            if word.endswith(".md"):
                assert (REPO / word).is_file() or (REPO / "docs" / word).is_file(), f"{parser.prog}: {word}"


# --- argument errors name the sub-command -----------------------------------------------------

@pytest.mark.parametrize(("argv", "prefix", "fragment"), [
    (["dataset", "check"], "huskyloc dataset check: error:", "DIR"),
    (["dataset", "check", "--bogus", "x"], "huskyloc dataset check: error:", "unrecognized arguments: --bogus"),
    (["base", "check", "--timeout-s", "soon"], "huskyloc base check: error:", "--timeout-s"),
    (["sim", "sample", "--samples", "abc", "--out", "x"], "huskyloc sim sample: error:",
     "expected a positive integer, got 'abc'"),
    (["capture", "--mode", "teleop", "--samples", "-3"], "huskyloc capture: error:",
     "expected a positive integer, got '-3'"),
    (["evaluate", "m", "d", "--batch-size", "0"], "huskyloc evaluate: error:", "expected a positive integer, got '0'"),
])
def test_argument_errors(argv: list[str], prefix: str, fragment: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    line = _error_line(capsys)
    assert line.startswith(prefix) and fragment in line
    assert "invalid" not in line or "_" not in line.split("invalid")[1].split()[0]  # no function names


def test_input_errors_name_the_sub_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "check", str(tmp_path / "none")]) == 2
    assert _error_line(capsys).startswith("huskyloc dataset check: error:")
    assert main(["sim", "map", "--out", str(tmp_path), "--set", "sim.seed=-1"]) == 2
    line = _error_line(capsys)
    assert line == "huskyloc sim map: error: --set sim.seed=-1: sim.seed: must be >= 0, got -1"


def test_non_utf8_config_is_exit_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "c.yaml"
    config.write_bytes(b"beacon:\n  url: caf\xe9\n")
    assert main(["base", "check", "--config", str(config)]) == 2
    line = _error_line(capsys)
    assert str(config) in line and "not UTF-8" in line


# --- output paths are checked before any work ------------------------------------------------

def test_nav_report_that_is_a_file_or_under_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "file"
    afile.write_text("x")
    for report in (afile, afile / "sub"):
        assert main(["nav", "--report", str(report), "--set", "nav.pose_source=beacon"]) == 2
        line = _error_line(capsys)
        assert line.startswith("huskyloc nav: error: --report") and "is a file" in line


def test_nav_report_of_a_previous_run_needs_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    previous = tmp_path / "run"
    previous.mkdir()
    (previous / "report.json").write_text("{}")
    (previous / "notes.txt").write_text("mine")
    assert main(["nav", "--report", str(previous), "--set", "nav.pose_source=beacon"]) == 2
    assert "add --overwrite" in _error_line(capsys)
    assert (previous / "report.json").exists()
    # --overwrite gets past the check (here to the next bad input, the missing waypoint file)
    # and removes the previous run's files, nobody else's
    assert main(["nav", "--report", str(previous), "--overwrite", "--set", "nav.pose_source=beacon"]) == 2
    assert "nav.waypoints" in _error_line(capsys)
    assert not (previous / "report.json").exists() and (previous / "notes.txt").exists()


def test_nav_log_dir_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "file"
    afile.write_text("x")
    assert main(["nav", "--set", f"nav.log_dir={afile}"]) == 2
    assert "nav.log_dir" in _error_line(capsys)


def test_evaluate_outputs_are_checked_before_the_evaluation(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "file"
    afile.write_text("x")
    # the model does not exist: the output error first shows that outputs are checked first
    for flag in ("--json", "--predictions", "--plot"):
        assert main(["evaluate", str(tmp_path / "none.onnx"), str(tmp_path), flag, str(afile / "e.out")]) == 2
        line = _error_line(capsys)
        assert line.startswith(f"huskyloc evaluate: error: {flag} ") and "is a file" in line
    assert main(["evaluate", str(tmp_path / "none.onnx"), str(tmp_path), "--json", str(tmp_path)]) == 2
    assert "is a directory" in _error_line(capsys)


def test_dataset_plot_out_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "file"
    afile.write_text("x")
    assert main(["dataset", "plot", str(tmp_path), "--out", str(afile / "p.png")]) == 2
    assert _error_line(capsys).startswith("huskyloc dataset plot: error: --out")


# --- a reader that goes away: quiet, like a POSIX tool ----------------------------------------

@pytest.mark.parametrize("argv", [["dataset", "info"], ["dataset", "check"], ["dataset", "check", "--json"]])
def test_closed_stdout_exits_quietly(tmp_path: Path, argv: list[str]) -> None:
    dataset = _dataset(tmp_path / "ds", 5)
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first byte (`| head -0`), so no race
    try:
        proc = subprocess.run([sys.executable, "-m", "huskyloc", argv[0], argv[1], str(dataset), *argv[2:]],
                              stdout=write_end, stderr=subprocess.PIPE, text=True, cwd=REPO, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
    finally:
        os.close(write_end)
    assert proc.returncode == EXIT_BROKEN_PIPE
    assert proc.stderr == ""  # no traceback, no "Exception ignored"


def test_open_stdout_still_gets_everything(tmp_path: Path) -> None:
    dataset = _dataset(tmp_path / "ds", 5)
    proc = subprocess.run([sys.executable, "-m", "huskyloc", "dataset", "info", str(dataset), "--json"],
                          capture_output=True, text=True, cwd=REPO, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0 and json.loads(proc.stdout)


# --- train: a missing image, a run that never saved ------------------------------------------

def test_train_with_a_missing_image_names_it_and_the_repair(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    pytest.importorskip("torchvision")
    pytest.importorskip("onnx")
    dataset = _dataset(tmp_path / "ds", 6)
    (dataset / "images" / "000003.jpg").unlink()
    run = tmp_path / "run"
    assert main(["train", str(dataset), "--out", str(run), "--log-level", "warning"]) == 2
    line = _error_line(capsys)
    assert "000003.jpg" in line and f"huskyloc dataset check --repair {dataset}" in line
    assert not run.exists()  # a run without a checkpoint is not a run


def test_a_run_that_never_saved_is_not_a_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    pytest.importorskip("torchvision")
    pytest.importorskip("onnx")
    one = _dataset(tmp_path / "one", 1)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")  # what a crash before the first save leaves
    (run / "notes.txt").write_text("mine")
    assert main(["train", str(one), "--out", str(run), "--log-level", "warning"]) == 2
    line = _error_line(capsys)
    assert "need at least 2 samples" in line  # not "already holds a run"
    assert sorted(p.name for p in run.iterdir()) == ["notes.txt"]
    assert main(["train", "--resume", str(run)]) == 2
    line = _error_line(capsys)
    assert "no checkpoint (last.pt)" in line and f"--out {run}" in line


def test_train_out_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    pytest.importorskip("torchvision")
    pytest.importorskip("onnx")
    afile = tmp_path / "file"
    afile.write_text("x")
    assert main(["train", str(tmp_path), "--out", str(afile / "run")]) == 2
    assert "is a file" in _error_line(capsys)


def test_evaluate_makes_the_missing_folders_of_its_outputs(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from helpers.onnx_models import mean_pool_model
    from huskyloc.model_meta import ModelMetadata, PoseBounds
    from huskyloc.preprocess import Preprocessing

    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32),
                         bounds=PoseBounds(0.0, 0.0, 4.0, 4.0), dataset_name="ds")
    mean_pool_model(tmp_path / "m.onnx", meta)  # pose = tanh(channel means): the smallest real model
    dataset = _dataset(tmp_path / "ds", 4)
    out = tmp_path / "results" / "today" / "e.json"
    predictions = tmp_path / "results" / "p.csv"
    assert main(["evaluate", str(tmp_path / "m.onnx"), str(dataset), "--json", str(out),
                 "--predictions", str(predictions), "--log-level", "warning"]) == 0
    assert json.loads(out.read_text())["samples"] == 4 and predictions.is_file()
    capsys.readouterr()
