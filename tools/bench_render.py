"""Rendering speed of the simulated worlds: frames per second at 128², 256² and the world's
camera size, a new random free pose every frame (as ``huskyloc sim sample`` renders).

Rows: the furnished world and the same room bare (walls only, one light), on EGL and, when it
works, OSMesa. Each backend runs in its own child process (MuJoCo fixes the GL backend at
import). The ratio column is against the bare room on EGL at the same size, measured in the
same run.

    MUJOCO_GL=egl .venv/bin/python tools/bench_render.py [--world cabin] [--frames 300]
    .venv/bin/python tools/bench_render.py --world warehouse --against cabin   # a world against another

``--against`` adds, in the same run, the other world's furnished scene on EGL and the ratio of
the two (how much slower the bigger world renders).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def _bare(spec):  # type: ignore[no-untyped-def]
    """The same outline with no furniture, posters or interior walls and one light."""
    from drivers.sim.spec import MaterialSpec

    grey = MaterialSpec(name="default", texture="flat", rgb1=(0.7, 0.7, 0.7))
    return dataclasses.replace(spec, walls=(), objects=(), posters=(), lights=spec.lights[:1],
                               materials={"default": grey}, outline_materials=("default",) * len(spec.outline),
                               floor_material="default", ceiling_material="default")


def worker(world: str, frames: int, sizes: list[tuple[int, int]]) -> dict[str, dict[str, float]]:
    import numpy as np

    from drivers.sim.spec import load_world
    from drivers.sim.world import WorldOptions, open_world

    spec = load_world(REPO / "config" / "worlds" / f"{world}.yaml")
    results: dict[str, dict[str, float]] = {}
    for label, variant in (("bare", _bare(spec)), ("furnished", spec)):
        with open_world(variant, WorldOptions(realtime_factor=0)) as sim:
            poses = sim.sample_free_poses(np.random.default_rng(0), frames)
            results[label] = {}
            for width, height in sizes:
                sim.render(*poses[0], width=width, height=height)  # context + model compile
                best = 0.0
                for _ in range(3):  # best of three rounds: the machine is shared
                    t0 = time.perf_counter()
                    for x, y, yaw in poses:
                        sim.render(float(x), float(y), float(yaw), width=width, height=height)
                    best = max(best, len(poses) / (time.perf_counter() - t0))
                results[label][f"{width}x{height}"] = best
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", default="cabin")
    parser.add_argument("--frames", type=int, default=200, help="frames per round (3 rounds, best kept)")
    parser.add_argument("--against", metavar="WORLD", help="also render this world and print the ratio")
    parser.add_argument("--sizes", metavar="WxH", nargs="+", help=argparse.SUPPRESS)
    parser.add_argument("--worker", metavar="BACKEND", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    from drivers.sim.spec import load_world

    camera = load_world(REPO / "config" / "worlds" / f"{args.world}.yaml").camera
    sizes = [(128, 128), (256, 256), (camera.width, camera.height)]
    if args.sizes:
        sizes = [(int(w), int(h)) for w, h in (size.split("x") for size in args.sizes)]
    if args.worker:
        print(json.dumps(worker(args.world, args.frames, sizes)))
        return 0
    table: dict[str, dict[str, dict[str, float]]] = {}
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend}
        env.pop("PYOPENGL_PLATFORM", None)
        done = subprocess.run([sys.executable, __file__, "--world", args.world, "--frames", str(args.frames),
                               "--worker", backend], capture_output=True, text=True, env=env, check=False)
        lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
        if done.returncode != 0 or not lines:
            print(f"{backend}: not available ({(done.stderr.strip().splitlines() or ['?'])[-1]})", file=sys.stderr)
            continue
        table[backend] = json.loads(lines[-1])
    if "egl" not in table:
        print("EGL rendering failed; nothing to compare against", file=sys.stderr)
        return 1
    keys = [f"{w}x{h}" for w, h in sizes]
    print(f"world {args.world}, {args.frames} random free poses per round, best of 3")
    print(f"{'backend':8} {'scene':10} " + " ".join(f"{k:>16}" for k in keys))
    for backend, rows in table.items():
        for label, fps in rows.items():
            cells = []
            for key in keys:
                ratio = fps[key] / table["egl"]["bare"][key]
                cells.append(f"{fps[key]:7.0f} ({ratio:4.2f}x)")
            print(f"{backend:8} {label:10} " + " ".join(f"{c:>16}" for c in cells))
    print("fps (ratio to the bare room on EGL at the same size)")
    if args.against:
        env = {**os.environ, "MUJOCO_GL": "egl"}
        done = subprocess.run([sys.executable, __file__, "--world", args.against, "--frames", str(args.frames),
                               "--sizes", *keys, "--worker", "egl"], capture_output=True, text=True, env=env,
                              check=False)
        lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
        if done.returncode != 0 or not lines:
            print(f"{args.against}: failed ({(done.stderr.strip().splitlines() or ['?'])[-1]})", file=sys.stderr)
            return 1
        other = json.loads(lines[-1])["furnished"]
        ours = table["egl"]["furnished"]
        print(f"egl furnished, {args.world} against {args.against}: "
              + "  ".join(f"{k} {ours[k]:.0f} vs {other[k]:.0f} fps ({ours[k] / other[k]:.2f}x)" for k in keys))
    return 0 if all(math.isfinite(v) for r in table.values() for f in r.values() for v in f.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
