"""Rendering: the map and the images agree, images change with the pose and repeat for the
same pose. Small images keep it quick."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.spec import parse_world
from drivers.sim.world import SimWorld, WorldOptions, open_world
from huskyloc.occupancy import OCCUPIED, OccupancyMap

W, H = 96, 72
WORLDS = Path(__file__).resolve().parents[2] / "config" / "worlds"

CRATE_ROOM = {
    "name": "crate_room",
    "outline": [[0, 0], [8, 0], [8, 8], [0, 8]],
    "outline_materials": "grey",
    "materials": {"grey": {"texture": "noise", "rgb1": [0.55, 0.55, 0.55], "rgb2": [0.45, 0.45, 0.5]},
                  "red": {"rgb": [0.95, 0.0, 0.0]}},
    "floor_material": "grey",
    "objects": [{"type": "box", "name": "crate", "center": [5.7, 2.3], "size": [0.5, 0.5, 1.2], "material": "red"}],
    "lights": [{"pos": [4, 4, 2.4]}],
    "robot": {"start": [1.0, 1.0, 0.0]},
}


@pytest.fixture(scope="module")
def crate_world() -> Iterator[SimWorld]:
    world = open_world(parse_world(CRATE_ROOM, "<crate>"), WorldOptions(realtime_factor=0))
    yield world
    world.close()


@pytest.fixture(scope="module")
def apartment() -> Iterator[SimWorld]:
    world = open_world(WORLDS / "apartment.yaml", WorldOptions(realtime_factor=0))
    yield world
    world.close()


def _red_fraction(image: np.ndarray) -> float:
    b, g, r = (image[..., i].astype(int) for i in range(3))
    return float(((r > 60) & (r > 2 * g) & (r > 2 * b)).mean())


def test_a_box_in_the_map_is_in_view_when_facing_it(crate_world: SimWorld, tmp_path: Path) -> None:
    omap = OccupancyMap.load(crate_world.write_map(tmp_path))
    rows, cols = np.nonzero(omap.grid == OCCUPIED)
    xs, ys = omap.cell_to_world(rows, cols)
    inside = (xs > 0.5) & (xs < 7.5) & (ys > 0.5) & (ys < 7.5)  # not the walls
    target = (float(xs[inside].mean()), float(ys[inside].mean()))
    assert target == pytest.approx((5.7, 2.3), abs=0.05)
    for angle in np.radians([0, 100, 200, 300]):  # look at it from four sides
        x = target[0] + 2.5 * math.cos(angle)
        y = target[1] + 2.5 * math.sin(angle)
        if not crate_world.pose_free(x, y, angle + math.pi):
            continue
        facing = crate_world.render(x, y, angle + math.pi, width=W, height=H)
        centre = facing[:, W // 2 - 4: W // 2 + 4]
        assert _red_fraction(centre) > 0.3, f"crate not in the middle of the view from angle {angle:.1f}"
        away = crate_world.render(x, y, angle, width=W, height=H)
        assert _red_fraction(away) == 0.0


def test_same_pose_same_pixels_other_pose_other_pixels(apartment: SimWorld) -> None:
    a = apartment.render(4.0, 4.0, 0.3, width=W, height=H)
    b = apartment.render(4.0, 4.0, 0.3, width=W, height=H)
    assert a.shape == (H, W, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    for other in [(4.0, 4.0, 0.4), (4.2, 4.0, 0.3), (4.0, 3.8, 0.3)]:
        c = apartment.render(*other, width=W, height=H)
        assert np.abs(c.astype(int) - a.astype(int)).mean() > 2.0, other


def test_views_are_rich(apartment: SimWorld) -> None:
    """Every direction shows structure: not a bare wall."""
    for yaw in np.linspace(-math.pi, math.pi, 8, endpoint=False):
        image = apartment.render(4.0, 4.0, float(yaw), width=W, height=H)
        grey = image.mean(axis=2)
        assert grey.std() > 15, f"flat view at yaw {yaw:.2f}"
        colours = {tuple(px // 32) for px in image.reshape(-1, 3)}
        assert len(colours) > 12


def test_image_renders_identically_in_another_process(apartment: SimWorld, tmp_path: Path) -> None:
    here = apartment.render(2.5, 5.0, -1.0, width=48, height=36)
    out = tmp_path / "there.npy"
    code = ("import numpy as np; from drivers.sim.world import open_world, WorldOptions;"
            f"w = open_world({str(WORLDS / 'apartment.yaml')!r}, WorldOptions(realtime_factor=0));"
            f"np.save({str(out)!r}, w.render(2.5, 5.0, -1.0, width=48, height=36)); w.close()")
    subprocess.run([sys.executable, "-c", code], capture_output=True, check=True, timeout=120,
                   cwd=Path(__file__).resolve().parents[2])
    assert np.array_equal(here, np.load(out))


def test_render_from_another_thread(apartment: SimWorld) -> None:
    import threading

    results: list[np.ndarray] = []
    thread = threading.Thread(target=lambda: results.append(apartment.render(4.0, 4.0, 0.3, width=W, height=H)))
    thread.start()
    thread.join(timeout=60)
    assert np.array_equal(results[0], apartment.render(4.0, 4.0, 0.3, width=W, height=H))


@pytest.mark.timeout(120)
def test_torchvision_imports_after_rendering(tmp_path: Path) -> None:
    """Mesa's LLVM and Triton's clash unless Triton loads first (drivers.sim.gl.preload_triton)."""
    import importlib.util

    if importlib.util.find_spec("torchvision") is None:
        pytest.skip("torchvision not installed (the [train] extra)")
    code = ("from drivers.sim.world import open_world, WorldOptions;"
            f"w = open_world({str(WORLDS / 'apartment.yaml')!r}, WorldOptions(realtime_factor=0));"
            "w.render(4.0, 4.0, 0.0, width=32, height=24); import torchvision; w.close(); print('ok')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().endswith("ok")


def _render_in_child(world: SimWorld, queue: object) -> None:
    try:
        image = world.render(4.0, 4.0, 0.3, width=32, height=24)
        queue.put(("ok", image.tobytes()))  # type: ignore[attr-defined]
    except Exception as exc:
        queue.put((type(exc).__name__, str(exc)))  # type: ignore[attr-defined]


@pytest.mark.timeout(120)
def test_fork_before_rendering_works_after_is_refused() -> None:
    code = ("import multiprocessing, sys; sys.path.insert(0, '.');"
            "from huskyloc.logging import configure_logging; configure_logging('warning');"
            "from tests.unit.test_sim_render import _render_in_child;"
            "from drivers.sim.world import open_world, WorldOptions;"
            f"w = open_world({str(WORLDS / 'apartment.yaml')!r}, WorldOptions(realtime_factor=0));"
            "ctx = multiprocessing.get_context('fork'); q = ctx.Queue();"
            "p = ctx.Process(target=_render_in_child, args=(w, q)); p.start(); print(q.get(timeout=60)[0]); p.join();"
            "w.render(1.0, 1.0, 0.0, width=32, height=24);"
            "p = ctx.Process(target=_render_in_child, args=(w, q)); p.start(); print(q.get(timeout=60)[0]); p.join();"
            "w.close()")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["ok", "RenderUnavailableError"]


def test_no_working_gl_backend_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """Neither EGL nor OSMesa works: one error naming both failures and what to install."""
    from drivers.sim import gl

    assert gl.probe_backend("no-such-gl") is not None  # a real probe that fails says why, never raises
    tried: list[str] = []

    def broken(backend: str, timeout_s: float = 60.0) -> str:
        tried.append(backend)
        return f"cannot open {backend} display"

    monkeypatch.setattr(gl, "probe_backend", broken)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)  # as in a fresh process; restored after
    with pytest.raises(gl.RenderUnavailableError) as raised:
        gl.import_mujoco("auto")
    assert tried == ["egl", "osmesa"]
    message = str(raised.value)
    assert "egl: cannot open egl display" in message and "osmesa: cannot open osmesa display" in message
    assert "libosmesa6" in message and "MUJOCO_GL" in message
