"""Waypoint navigation: the paper's Algorithm 1 and everything around it.

- planar geometry (angles, headings, odometry composition) is :mod:`drivers.geometry`.
- :mod:`huskyloc.nav.waypoints`: the waypoint file and its check against the occupancy map.
- :mod:`huskyloc.nav.algorithm`: :class:`~huskyloc.nav.algorithm.Navigator`, Algorithm 1 as a
  clock-injected controller over :class:`drivers.contracts.Base`.
- :mod:`huskyloc.nav.pose_sources`: ``localiser``, ``beacon`` and ``fused`` pose sources.
- :mod:`huskyloc.nav.route`: the route log (CSV + TUM) and the report (``report.json``, plot).
- :mod:`huskyloc.nav.daemon`: composition for ``huskyloc nav`` (devices, model, systemd).

Importing this package is cheap (no OpenCV, ONNX Runtime or matplotlib).
"""

__all__: list[str] = []
