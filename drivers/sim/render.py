"""Offscreen rendering of the robot camera's view.

An OpenGL context is current in one thread at a time, so every GL call of a
:class:`SceneRenderer` runs on one worker thread that it owns, created lazily in the process
that first renders. Callers on any thread just call :meth:`SceneRenderer.render`. A renderer
may be created before a ``fork`` and used in the child, as long as nothing rendered before the
fork (see :mod:`drivers.sim.gl`). Same pose, same size, same :class:`Lighting` → identical pixels.

Lighting: ``render(..., lighting=Lighting(...))`` scales every light's diffuse colour (all
together and each on its own), tints it, and scales the ambient headlight, for that one frame:
the values are written into the MuJoCo model before the scene is built and the world file's
own values are restored for a frame without ``lighting``. :meth:`Lighting.draw` takes one from
a seeded generator (``huskyloc sim sample --vary-lighting``: a real room's light over a day).
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.sim.gl import (
    RenderUnavailableError,
    backend_hint,
    check_fork_safe,
    import_mujoco,
    note_context_created,
    preload_triton,
)
from drivers.sim.mjcf import CAMERA_NAME, Scene
from drivers.sim.spec import CameraSpec

__all__ = ["LIGHTING_RANGES", "Lighting", "RenderJob", "RenderPool", "SceneRenderer", "camera_position"]

Image = npt.NDArray[np.uint8]


#: ranges of :meth:`Lighting.draw`: overall diffuse scale, each light's own scale, colour
#: temperature (red up / blue down, or the reverse), green shift, ambient scale. Mostly darker:
#: the worlds' several overlapping lights already saturate most surfaces at scale 1 (the cabin's
#: mean grey level: 34 with the lights off, 74 at 0.5, 90 at 1, 90 at 1.5)
LIGHTING_RANGES = {"scale": (0.25, 1.25), "per_light": (0.6, 1.4), "warmth": (-0.2, 0.2),
                   "green": (-0.06, 0.06), "ambient": (0.4, 1.6)}


@dataclass(frozen=True)
class Lighting:
    """One frame's lighting relative to the world file's: diffuse × ``scale`` × ``light_scales[i]``
    × ``tint_rgb``, ambient × ``ambient_scale`` × ``tint_rgb`` (``light_scales`` empty: all 1)."""

    scale: float = 1.0
    light_scales: tuple[float, ...] = ()
    tint_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient_scale: float = 1.0

    @classmethod
    def draw(cls, rng: np.random.Generator, lights: int) -> Lighting:
        """A random lighting for a scene with ``lights`` lights (always the same number of draws)."""
        r = LIGHTING_RANGES
        scale = float(rng.uniform(*r["scale"]))
        per_light = tuple(float(v) for v in rng.uniform(*r["per_light"], size=8)[:lights])
        warmth, green = float(rng.uniform(*r["warmth"])), float(rng.uniform(*r["green"]))
        return cls(scale=scale, light_scales=per_light, tint_rgb=(1.0 + warmth, 1.0 + green, 1.0 - warmth),
                   ambient_scale=float(rng.uniform(*r["ambient"])))

    def as_dict(self) -> dict[str, Any]:
        return {"scale": round(self.scale, 4), "light_scales": [round(v, 4) for v in self.light_scales],
                "tint_rgb": [round(v, 4) for v in self.tint_rgb], "ambient_scale": round(self.ambient_scale, 4)}


def camera_position(camera: CameraSpec, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float, float]:
    """Where the camera sits for a base pose: ``forward_m`` ahead, ``height_m`` up."""
    return (x_m + camera.forward_m * math.cos(yaw_rad), y_m + camera.forward_m * math.sin(yaw_rad),
            camera.height_m)


def _camera_matrix(yaw_rad: float) -> npt.NDArray[np.float64]:
    """Camera axes (columns: right, up, backward) for a level camera looking along ``yaw``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[s, 0.0, -c], [-c, 0.0, -s], [0.0, 1.0, 0.0]])


class _GlState:
    """Everything that lives on the render thread of one process."""

    def __init__(self, scene: Scene, gl_backend: str):
        check_fork_safe()
        preload_triton()
        self.mujoco = import_mujoco(gl_backend)
        self.model = self.mujoco.MjModel.from_xml_string(scene.xml, dict(scene.assets))
        self.data = self.mujoco.MjData(self.model)
        self.mujoco.mj_forward(self.model, self.data)
        self.camera_id = self.mujoco.mj_name2id(self.model, self.mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        self.renderers: dict[tuple[int, int], Any] = {}
        self.base_diffuse = np.array(self.model.light_diffuse, dtype=np.float64)
        self.base_ambient = np.array(self.model.vis.headlight.ambient, dtype=np.float64)
        self.lighting: Lighting | None = None

    def set_lighting(self, lighting: Lighting | None) -> None:
        """Write ``lighting`` (None: the world file's) into the model; the next scene update reads it."""
        if lighting == self.lighting:
            return
        diffuse, ambient = self.base_diffuse.copy(), self.base_ambient.copy()
        if lighting is not None:
            tint = np.asarray(lighting.tint_rgb, dtype=np.float64)
            scales = np.ones(len(diffuse))
            scales[:len(lighting.light_scales)] = lighting.light_scales[:len(diffuse)]
            diffuse = diffuse * lighting.scale * scales[:, None] * tint
            ambient = ambient * lighting.ambient_scale * tint
        self.model.light_diffuse[:] = np.clip(diffuse, 0.0, 1.0)
        self.model.vis.headlight.ambient[:] = np.clip(ambient, 0.0, 1.0)
        self.lighting = lighting

    def renderer(self, width: int, height: int) -> Any:
        key = (width, height)
        if key not in self.renderers:
            try:
                self.renderers[key] = self.mujoco.Renderer(self.model, height=height, width=width)
                note_context_created()
            except Exception as exc:  # EGL/OSMesa failures surface as assorted exception types
                raise RenderUnavailableError(
                    f"cannot create a {width}x{height} offscreen context with "
                    f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}; {backend_hint()}") from exc
        return self.renderers[key]

    def close(self) -> None:
        for renderer in self.renderers.values():
            renderer.close()
        self.renderers.clear()


class SceneRenderer:
    """Renders ``scene`` from the camera at a base pose: ``render(x, y, yaw) -> BGR image``."""

    def __init__(self, scene: Scene, camera: CameraSpec, *, gl_backend: str = "auto"):
        self.scene = scene
        self.camera = camera
        self.gl_backend = gl_backend
        self._lock = threading.Lock()
        self._pid: int | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._state: _GlState | None = None
        self.frames_rendered = 0

    def _submit(self, fn: Any, *args: Any) -> Any:
        with self._lock:
            if self._pid != os.getpid():  # first use, or we are a forked child: start afresh
                self._pid = os.getpid()
                self._state = None
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim-render")
            if self._executor is None:
                raise RuntimeError("renderer is closed")
            future = self._executor.submit(fn, *args)
        return future.result()

    def _gl(self) -> _GlState:
        if self._state is None:
            self._state = _GlState(self.scene, self.gl_backend)
        return self._state

    def _render_on_thread(self, x_m: float, y_m: float, yaw_rad: float, width: int, height: int,
                          lighting: Lighting | None = None) -> Image:
        state = self._gl()
        renderer = state.renderer(width, height)
        state.set_lighting(lighting)
        state.data.cam_xpos[state.camera_id] = camera_position(self.camera, x_m, y_m, yaw_rad)
        state.data.cam_xmat[state.camera_id] = _camera_matrix(yaw_rad).reshape(-1)
        renderer.update_scene(state.data, camera=state.camera_id)
        rgb = renderer.render()
        return np.ascontiguousarray(rgb[:, :, ::-1])

    def render(self, x_m: float, y_m: float, yaw_rad: float, *, width: int | None = None,
               height: int | None = None, lighting: Lighting | None = None) -> Image:
        """The camera image (H×W×3 BGR uint8) with the base at (x, y, yaw), under ``lighting``
        (None: the world file's lights)."""
        w = width or self.camera.width
        h = height or self.camera.height
        image: Image = self._submit(self._render_on_thread, float(x_m), float(y_m), float(yaw_rad), w, h,
                                    lighting)
        self.frames_rendered += 1
        return image

    def warm_up(self, width: int | None = None, height: int | None = None) -> None:
        """Compile the model and create the context now (a few hundred ms) instead of on the
        first frame."""
        self.render(0.0, 0.0, 0.0, width=width, height=height)

    def close(self) -> None:
        with self._lock:
            executor, self._executor = self._executor, None
            owned = self._pid == os.getpid()
        if executor is not None and owned:
            state = self._state
            if state is not None:
                executor.submit(state.close).result()
            executor.shutdown(wait=True)
        self._state = None


#: one job of a :class:`RenderPool`: base pose and the frame's lighting
RenderJob = tuple[float, float, float, "Lighting | None"]
_pool_renderer: SceneRenderer | None = None  # the renderer of a pool worker process
_pool_size: tuple[int, int] = (0, 0)


def _pool_init(scene: Scene, camera: CameraSpec, gl_backend: str, width: int, height: int,
               gl_threads: int) -> None:
    global _pool_renderer, _pool_size  # one renderer per worker process
    # Mesa's software rasteriser (llvmpipe) starts one thread per core in every process: N
    # workers would run N x cores threads; give each its share (before GL loads; a GPU ignores it)
    os.environ.setdefault("LP_NUM_THREADS", str(gl_threads))
    _pool_renderer = SceneRenderer(scene, camera, gl_backend=gl_backend)
    _pool_size = (width, height)


def _pool_render(job: RenderJob) -> Image:
    assert _pool_renderer is not None  # _pool_init ran in this process
    x_m, y_m, yaw_rad, lighting = job
    return _pool_renderer.render(x_m, y_m, yaw_rad, width=_pool_size[0], height=_pool_size[1], lighting=lighting)


class RenderPool:
    """``workers`` processes, each with its own :class:`SceneRenderer` (its own GL context), that
    render jobs in order: ``pool.imap(jobs)`` yields the images of ``jobs`` one by one, the
    pixels the same as one renderer's. The workers are spawned (a fresh interpreter: a forked
    child cannot create a Mesa context after its parent did, see :mod:`drivers.sim.gl`)."""

    def __init__(self, scene: Scene, camera: CameraSpec, workers: int, *, width: int, height: int,
                 gl_backend: str = "auto", chunk: int = 4):
        import multiprocessing

        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.chunk = chunk
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        self._pool = multiprocessing.get_context("spawn").Pool(
            workers, initializer=_pool_init,
            initargs=(scene, camera, gl_backend, width, height, max(1, cores // workers)))

    def imap(self, jobs: list[RenderJob]) -> Iterator[Image]:
        yield from self._pool.imap(_pool_render, jobs, chunksize=self.chunk)

    def close(self) -> None:
        """Stop the workers (at once: a pool closed early, e.g. on Ctrl-C, renders no more)."""
        self._pool.terminate()
        self._pool.join()

    def __enter__(self) -> RenderPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
