"""Safety rules shared by the daemons (DESIGN.md §8), each once:

- :mod:`~huskyloc.safety.corridor`: the map rule for translation — :class:`StepCorridor`
  (may a straight step go from A to B on the footprint-inflated map) and capture's
  :class:`MapGuard` over it (§8.4);
- :mod:`~huskyloc.safety.turning`: the map rule for rotation in place — :class:`TurnCheck`
  sweeps the base's rectangle through the turn (§8.4);
- :mod:`~huskyloc.safety.maps`: the occupancy map a verb drives on, :func:`load_map`;
- :mod:`~huskyloc.safety.contact`: contact and stall detection (§8.6);
- :mod:`~huskyloc.safety.signals`: SIGINT/SIGTERM/SIGHUP as an orderly stop (§8.1);
- the safety-stop exit status is :data:`huskyloc.errors.EXIT_SAFETY_STOP` (3), carried by
  every :class:`~huskyloc.errors.SafetyStopError`.
"""

from huskyloc.safety.contact import ContactDetector, ContactEvent, ContactParams, PositionSample, beacon_position
from huskyloc.safety.corridor import MapGuard, StepCorridor
from huskyloc.safety.maps import DEVICE_KINDS, PlaceMap, load_map, uses_sim_world
from huskyloc.safety.signals import STOP_SIGNALS, StopSignals
from huskyloc.safety.turning import TurnCheck

__all__ = ["DEVICE_KINDS", "STOP_SIGNALS", "ContactDetector", "ContactEvent", "ContactParams", "MapGuard", "PlaceMap",
           "PositionSample", "StepCorridor", "StopSignals", "TurnCheck", "beacon_position", "load_map",
           "uses_sim_world"]
