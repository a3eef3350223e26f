"""Choosing MuJoCo's offscreen OpenGL backend on a machine without a display.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and PyOpenGL fixes its
platform on first import too, so the choice must be made *before* ``import mujoco`` and cannot
change later in the process. :func:`import_mujoco` makes that choice:

- ``egl`` or ``osmesa`` asked for (config ``sim.gl_backend``): used as is;
- ``auto``: ``MUJOCO_GL`` from the environment if set, else EGL if a probe in a child process
  can create a context, else OSMesa, else :class:`RenderUnavailableError` with what to install.

GL contexts do not survive ``fork``, and Mesa cannot even make a new one in a child forked
after the parent created one (the child hangs): fork data-loader workers *before* rendering in
the parent, or use the ``spawn`` start method. :func:`check_fork_safe` turns the hang into
:class:`RenderUnavailableError`.

Mesa's software rasteriser (llvmpipe) loads its LLVM; Triton (pulled in by ``torchvision``
where the ``[train]`` extra is installed) bundles another one, and loading Triton *after* a
Mesa context exists crashes the process (segmentation fault in ``import torchvision``). If
Triton is installed, :func:`preload_triton` loads it first; it costs about 0.3 s, once.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import subprocess
import sys
from types import ModuleType

import structlog

from drivers.errors import DeviceUnavailableError

__all__ = ["GL_BACKENDS", "RenderUnavailableError", "backend_hint", "check_fork_safe", "import_mujoco",
           "note_context_created", "preload_triton", "probe_backend"]

log = structlog.get_logger(__name__)

GL_BACKENDS = ("egl", "osmesa")
_HINT = ("install Mesa (apt: libegl1 libegl-mesa0 libgl1-mesa-dri for EGL, libosmesa6 for OSMesa) "
         "and set MUJOCO_GL=egl or MUJOCO_GL=osmesa")
_PROBE = """
import os, sys
os.environ["MUJOCO_GL"] = sys.argv[1]
import mujoco
from mujoco.rendering.classic import gl_context
ctx = gl_context.GLContext(16, 16)
ctx.make_current()
ctx.free()
"""


class RenderUnavailableError(DeviceUnavailableError):
    """No offscreen OpenGL backend works in this process."""


#: the process that created the first GL context (None: none yet)
_context_pid: int | None = None


def note_context_created() -> None:
    global _context_pid
    if _context_pid is None:
        _context_pid = os.getpid()


def check_fork_safe() -> None:
    """Raise if this process was forked from one that had already created a GL context."""
    if _context_pid is not None and _context_pid != os.getpid():
        raise RenderUnavailableError(
            f"process {os.getpid()} was forked after process {_context_pid} created an OpenGL context; "
            "Mesa cannot render in it. Fork workers before rendering, or use multiprocessing 'spawn'")


def probe_backend(backend: str, timeout_s: float = 60.0) -> str | None:
    """Try to create a ``backend`` context in a child process: None if it works, else why not."""
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE, backend], capture_output=True, text=True,
                              timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return str(exc)
    if done.returncode == 0:
        return None
    lines = done.stderr.strip().splitlines()
    return lines[-1] if lines else f"exit status {done.returncode}"


def import_mujoco(preference: str = "auto") -> ModuleType:
    """Import ``mujoco`` with a working offscreen backend (see the module docstring)."""
    if preference not in ("auto", *GL_BACKENDS):
        raise ValueError(f"gl backend must be auto, egl or osmesa, got {preference!r}")
    current = os.environ.get("MUJOCO_GL", "").strip().lower()
    if "mujoco" in sys.modules:
        # what MuJoCo read at its import, which the environment may no longer show
        gl_module = sys.modules.get("mujoco.rendering.classic.gl_context")
        current = str(getattr(gl_module, "_MUJOCO_GL", current))
        if current not in GL_BACKENDS:
            raise RenderUnavailableError(
                f"mujoco was imported before MUJOCO_GL was set (MUJOCO_GL={current or '(unset)'}); "
                "set MUJOCO_GL=egl or osmesa before starting, or import drivers.sim.gl first")
        if preference != "auto" and current != preference:
            raise RenderUnavailableError(
                f"mujoco was already imported with MUJOCO_GL={current or '(unset)'}; "
                f"cannot switch to {preference} in this process (set MUJOCO_GL before starting)")
        return sys.modules["mujoco"]
    if preference != "auto":
        os.environ["MUJOCO_GL"] = preference
    elif not current:
        failures = []
        for backend in GL_BACKENDS:
            why = probe_backend(backend)
            if why is None:
                os.environ["MUJOCO_GL"] = backend
                break
            failures.append(f"{backend}: {why}")
        else:
            raise RenderUnavailableError(f"no offscreen OpenGL backend works ({'; '.join(failures)}); {_HINT}")
    log.debug("sim.gl_backend", backend=os.environ["MUJOCO_GL"])
    import mujoco

    module: ModuleType = mujoco
    return module


def backend_hint() -> str:
    return _HINT


def preload_triton() -> bool:
    """Load Triton's LLVM before Mesa's, if Triton is installed (see the module docstring)."""
    if "triton._C.libtriton" in sys.modules:
        return True
    try:
        if importlib.util.find_spec("triton") is None:
            return False
        importlib.import_module("triton._C.libtriton")
    except (ImportError, OSError) as exc:
        log.debug("sim.triton_preload_failed", error=str(exc))
        return False
    return True
