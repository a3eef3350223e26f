"""Offscreen rendering of the robot camera's view.

An OpenGL context is current in one thread at a time, so every GL call of a
:class:`SceneRenderer` runs on one worker thread that it owns, created lazily in the process
that first renders. Callers on any thread just call :meth:`SceneRenderer.render`. A renderer
may be created before a ``fork`` and used in the child, as long as nothing rendered before the
fork (see :mod:`drivers.sim.gl`). Same pose, same size → identical pixels.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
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

__all__ = ["SceneRenderer", "camera_position"]

Image = npt.NDArray[np.uint8]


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

    def _render_on_thread(self, x_m: float, y_m: float, yaw_rad: float, width: int, height: int) -> Image:
        state = self._gl()
        renderer = state.renderer(width, height)
        state.data.cam_xpos[state.camera_id] = camera_position(self.camera, x_m, y_m, yaw_rad)
        state.data.cam_xmat[state.camera_id] = _camera_matrix(yaw_rad).reshape(-1)
        renderer.update_scene(state.data, camera=state.camera_id)
        rgb = renderer.render()
        return np.ascontiguousarray(rgb[:, :, ::-1])

    def render(self, x_m: float, y_m: float, yaw_rad: float, *, width: int | None = None,
               height: int | None = None) -> Image:
        """The camera image (H×W×3 BGR uint8) with the base at (x, y, yaw)."""
        w = width or self.camera.width
        h = height or self.camera.height
        image: Image = self._submit(self._render_on_thread, float(x_m), float(y_m), float(yaw_rad), w, h)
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
