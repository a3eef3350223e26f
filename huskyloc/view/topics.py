"""The live view's topics and their channels: the names (:data:`TOPICS`), the pose kinds, the
Foxglove channel each topic is logged on, and the JSON encoding of ``/status``.

The one place to add a topic (docs/architecture.md); its message builder goes in
:mod:`huskyloc.view.messages`, the call that feeds it in :mod:`huskyloc.view.publisher`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from huskyloc.view import messages as fm

__all__ = ["PATHS", "POSE_KINDS", "TOPICS", "json_bytes", "make_channel"]

POSE_KINDS = ("estimate", "belief", "truth", "odometry")
#: the driven paths: entity name per pose kind
PATHS = {"truth": "driven_true", "belief": "driven_estimated"}
TOPICS = ("/camera/image", "/map", "/map/inflated", "/pose/estimate", "/pose/belief", "/pose/truth", "/pose/odometry",
          "/tf",
          "/scene/route", "/scene/plan", "/scene/driven", "/scene/samples", "/status", "/log")


def make_channel(topic: str, context: Any) -> Any:
    """The SDK channel for ``topic`` in ``context`` (made on a topic's first message, so a
    recording and a client's advertise list hold only what a verb publishes)."""
    import foxglove
    import foxglove.channels as ch

    kinds: dict[str, Any] = {"/camera/image": ch.CompressedImageChannel, "/map": ch.GridChannel,
                             "/map/inflated": ch.GridChannel, "/tf": ch.FrameTransformChannel,
                             "/log": ch.LogChannel}
    if topic == "/status":
        schema = foxglove.Schema(name="huskyloc.Status", encoding="jsonschema", data=json_bytes(fm.STATUS_SCHEMA))
        return foxglove.Channel(topic, context=context, message_encoding="json", schema=schema)
    if topic.startswith("/pose/"):
        return ch.PoseInFrameChannel(topic, context=context)
    if topic.startswith("/scene/"):
        return ch.SceneUpdateChannel(topic, context=context)
    return kinds[topic](topic, context=context)


def json_bytes(value: Any) -> bytes:
    """Compact JSON of a status (or schema); non-finite numbers become null, numpy scalars numbers."""
    import json

    return json.dumps(_finite(value), allow_nan=False, default=_json_default, separators=(",", ":")).encode("utf-8")


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: a non-finite number (a stale distance, say) becomes null."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):  # a BaseStatus: its flags
        value = dataclasses.asdict(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
