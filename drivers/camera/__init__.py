"""Cameras: V4L2 webcams through OpenCV (:mod:`drivers.camera.v4l2`) and dataset replay
(:mod:`drivers.camera.replay`). Backends are loaded by name through :mod:`drivers.registry`;
this package imports neither OpenCV nor numpy-heavy code at import time."""

__all__: list[str] = []
