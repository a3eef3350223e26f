"""Safety rules shared by the daemons (DESIGN.md §8): contact and stall detection."""

from huskyloc.safety.contact import ContactDetector, ContactEvent, ContactParams, PositionSample, beacon_position

__all__ = ["ContactDetector", "ContactEvent", "ContactParams", "PositionSample", "beacon_position"]
