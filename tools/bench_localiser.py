#!/usr/bin/env python3
"""Localiser speed: frames per second per architecture × input size for PyTorch eager,
ONNX Runtime fp32 and ONNX Runtime int8 (static QDQ, the training side's quantiser) on the
same weights, in one run, with ratios; ONNX Runtime session variants (threads, graph
optimisation); and the end-to-end time from a 640×480 camera frame to a pose.

    python tools/bench_localiser.py                       # the table in docs/navigation.md
    python tools/bench_localiser.py --quick               # resnet18 @128 only

Weights are random (speed does not depend on them). Batch 1, best of ``--rounds`` rounds of
``--iters`` inferences after a warm-up. Needs the [train] extra (torch, torchvision, onnx).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT_ARCHS = ("resnet18", "resnet50", "mobilenet_v2")
DEFAULT_SIZES = (128, 256)


def best_fps(run: Callable[[], object], iters: int, rounds: int) -> float:
    for _ in range(3):
        run()
    best_s = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(iters):
            run()
        best_s = min(best_s, (time.perf_counter() - t0) / iters)
    return 1.0 / best_s


def build(arch: str, size: int, out_dir: Path, int8: bool) -> tuple[object, Path, Path | None]:
    import torch

    from huskyloc.model_meta import ModelMetadata, PoseBounds
    from huskyloc.preprocess import Preprocessing
    from huskyloc.train.export import export_onnx, quantise_int8
    from huskyloc.train.models import build_model

    torch.manual_seed(0)
    model = build_model(arch).eval()
    meta = ModelMetadata(architecture=arch, preprocessing=Preprocessing(input_size=size),
                         bounds=PoseBounds(0.0, 0.0, 8.0, 8.0), dataset_name="bench")
    fp32 = out_dir / f"{arch}-{size}.onnx"
    export_onnx(model, meta, fp32)
    int8_path = None
    if int8:
        rng = np.random.default_rng(0)
        calibration = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(8)]
        int8_path = out_dir / f"{arch}-{size}-int8.onnx"
        quantise_int8(fp32, int8_path, calibration, meta)
    return model, fp32, int8_path


def bench_models(archs: list[str], sizes: list[int], threads: int, iters: int, rounds: int, int8: bool,
                 out_dir: Path) -> list[dict[str, object]]:
    import torch

    from huskyloc.localiser import Localiser

    rows: list[dict[str, object]] = []
    # PyTorch's OpenMP pool collapses when a core is busy elsewhere: give eager its best count
    eager_threads = sorted({1, threads or os.cpu_count() or 1})
    for arch in archs:
        for size in sizes:
            model, fp32, int8_path = build(arch, size, out_dir, int8)
            x = np.random.default_rng(1).standard_normal((1, 3, size, size)).astype(np.float32)
            xt = torch.from_numpy(x)
            eager = 0.0
            with torch.inference_mode():
                for n in eager_threads:
                    torch.set_num_threads(n)
                    eager = max(eager, best_fps(lambda: model(xt), iters, rounds))  # type: ignore[operator]  # noqa: B023
            ort32 = Localiser(fp32, threads=threads, warmup_runs=0)
            fps32 = best_fps(lambda: ort32.infer(x), iters, rounds)  # noqa: B023
            fps8 = None
            if int8_path is not None:
                ort8 = Localiser(int8_path, threads=threads, warmup_runs=0)
                fps8 = best_fps(lambda: ort8.infer(x), iters, rounds)  # noqa: B023
            rows.append({"arch": arch, "size": size, "eager": eager, "ort": fps32, "int8": fps8})
            print(f"# {arch}@{size}: eager {eager:.1f}, ort {fps32:.1f}, int8 {fps8 or 0:.1f} fps", file=sys.stderr)
    return rows


def bench_session_variants(fp32: Path, size: int, iters: int, rounds: int) -> list[tuple[str, float]]:
    from huskyloc.localiser import Localiser

    x = np.random.default_rng(1).standard_normal((1, 3, size, size)).astype(np.float32)
    cores = os.cpu_count() or 1
    variants = [("threads auto, optimisation all (default)", {"threads": 0}),
                ("threads 1", {"threads": 1}),
                (f"threads {cores}", {"threads": cores}),
                ("optimisation basic", {"graph_optimization": "basic"}),
                ("optimisation disable", {"graph_optimization": "disable"})]
    out = []
    for label, kwargs in variants:
        loc = Localiser(fp32, warmup_runs=0, **kwargs)  # type: ignore[arg-type]
        out.append((label, best_fps(lambda: loc.infer(x), iters, rounds)))  # noqa: B023
    return out


def bench_end_to_end(paths: list[tuple[str, Path]], frames: int) -> list[tuple[str, float, float, float]]:
    """(label, preprocess ms, inference ms, frame-to-pose ms) medians over ``frames`` frames."""
    from drivers.types import Frame
    from huskyloc.localiser import Localiser
    from huskyloc.preprocess import preprocess

    rng = np.random.default_rng(2)
    images = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(8)]
    out = []
    for label, path in paths:
        loc = Localiser(path, warmup_runs=3)
        prep = loc.metadata.preprocessing
        pre_ms, total_ms = [], []
        for i in range(frames):
            image = images[i % len(images)]
            t0 = time.perf_counter()
            preprocess(image, prep)
            pre_ms.append((time.perf_counter() - t0) * 1e3)
            est = loc.estimate(Frame(image_bgr=image, t_mono_s=0.0, seq=i))
            total_ms.append(est.inference_s * 1e3)
        p, t = statistics.median(pre_ms), statistics.median(total_ms)
        out.append((label, p, t - p, t))
    return out


def blob_check(size: int, frames: int) -> tuple[float, float, float]:
    """huskyloc.preprocess vs an OpenCV blobFromImage path on the same resize: (max abs diff,
    preprocess ms, blob ms). Reported only: the localiser always calls huskyloc.preprocess."""
    import cv2

    from huskyloc.preprocess import Preprocessing, normalise, resize

    prep = Preprocessing(input_size=size)
    image = np.random.default_rng(3).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    std = np.asarray(prep.std, dtype=np.float32)[None, :, None, None]

    def blob() -> np.ndarray:
        small = resize(image, prep)
        out = cv2.dnn.blobFromImage(small, scalefactor=prep.scale, mean=tuple(m / prep.scale for m in prep.mean),
                                    swapRB=True)
        return np.asarray(out / std, dtype=np.float32)

    diff = float(np.abs(blob() - normalise(resize(image, prep), prep)).max())
    t_pre = 1e3 / best_fps(lambda: normalise(resize(image, prep), prep), frames, 3)
    t_blob = 1e3 / best_fps(blob, frames, 3)
    return diff, t_pre, t_blob


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--archs", default=",".join(DEFAULT_ARCHS))
    parser.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)))
    parser.add_argument("--threads", type=int, default=0, help="0 = ONNX Runtime's default (one per core)")
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=60, help="frames for the end-to-end timing")
    parser.add_argument("--no-int8", action="store_true")
    parser.add_argument("--quick", action="store_true", help="resnet18 @128 only, fewer rounds")
    args = parser.parse_args(argv)
    archs, sizes = args.archs.split(","), [int(s) for s in args.sizes.split(",")]
    if args.quick:
        archs, sizes, args.rounds, args.iters, args.frames = ["resnet18"], [128], 3, 10, 20
    import onnxruntime
    import torch

    from huskyloc.logging import configure_logging

    configure_logging("warning")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        rows = bench_models(archs, sizes, args.threads, args.iters, args.rounds, not args.no_int8, out)
        print(f"CPU: {os.cpu_count()} cores; torch {torch.__version__}, onnxruntime {onnxruntime.__version__}; "
              f"batch 1, best of {args.rounds} x {args.iters}; ORT threads {args.threads or 'auto'}; eager: the "
              f"best of {sorted({1, args.threads or os.cpu_count() or 1})} threads\n")
        print("| model @ input | PyTorch eager fps | ORT fp32 fps | ORT int8 fps | fp32 / eager | int8 / eager |"
              " int8 / fp32 |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            eager, ort, int8 = float(r["eager"]), float(r["ort"]), r["int8"]  # type: ignore[arg-type]
            i8 = f"{float(int8):.0f}" if int8 else "-"  # type: ignore[arg-type]
            r8 = f"{float(int8) / eager:.2f}×" if int8 else "-"  # type: ignore[arg-type]
            r88 = f"{float(int8) / ort:.2f}×" if int8 else "-"  # type: ignore[arg-type]
            print(f"| {r['arch']} @{r['size']} | {eager:.0f} | {ort:.0f} | {i8} | {ort / eager:.2f}× | {r8} | {r88} |")
        ref = out / f"{archs[0]}-{sizes[0]}.onnx"
        print(f"\nONNX Runtime session variants, {archs[0]} @{sizes[0]} fp32:\n")
        print("| variant | fps |\n|---|---|")
        for label, fps in bench_session_variants(ref, sizes[0], args.iters, args.rounds):
            print(f"| {label} | {fps:.0f} |")
        e2e = [(f"{archs[0]} @{sizes[0]} fp32", ref)]
        int8_ref = out / f"{archs[0]}-{sizes[0]}-int8.onnx"
        if int8_ref.is_file():
            e2e.append((f"{archs[0]} @{sizes[0]} int8", int8_ref))
        print(f"\nEnd to end, 640×480 BGR frame -> pose (Localiser.estimate), median of {args.frames}:\n")
        print("| model | preprocess ms | network ms | frame -> pose ms | poses/s |\n|---|---|---|---|---|")
        for label, pre, net, total in bench_end_to_end(e2e, args.frames):
            print(f"| {label} | {pre:.2f} | {net:.2f} | {total:.2f} | {1e3 / total:.0f} |")
        diff, t_pre, t_blob = blob_check(sizes[0], max(args.iters, 20))
        print(f"\nPreprocessing at {sizes[0]}²: huskyloc.preprocess {t_pre:.3f} ms; OpenCV blobFromImage on the same "
              f"resize {t_blob:.3f} ms, max abs difference {diff:.2e} (the localiser keeps huskyloc.preprocess).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
