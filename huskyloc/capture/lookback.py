"""Triggered samples wait out the contact detector's look-back before they go to the writer.

A contact is found up to ``lookback_s`` after it began (the detector needs that much evidence:
wheels against the command, the beacon's net displacement); a sample taken in between may show
the robot pinned against what it hit. So a sample is held that long; a contact drops the held
samples from its start on, and remembers its window, because a frame from inside it may have
its pose resolved (late fixes) only after the contact was found.

``hold = LookbackHold(expiry_s); hold.add(sample); hold.release(now_s - lookback_s, sink.submit)``
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from huskyloc.dataset import Sample

__all__ = ["LookbackHold"]


class LookbackHold:
    """Held samples (oldest first) and the recent contact windows. ``expiry_s``: how old a
    pending frame can get before it is given up (a window older than that can match none)."""

    def __init__(self, expiry_s: float):
        self.expiry_s = expiry_s
        self.samples: deque[Sample] = deque()
        #: (since_s, until_s) of recent contacts
        self._windows: deque[tuple[float, float]] = deque()

    def __len__(self) -> int:
        return len(self.samples)

    def add(self, sample: Sample) -> None:
        self.samples.append(sample)

    def in_contact_window(self, t_mono_s: float, now_s: float) -> bool:
        """Whether a frame taken at ``t_mono_s`` lies inside a recent contact's window."""
        while self._windows and self._windows[0][1] < now_s - self.expiry_s - 1.0:
            self._windows.popleft()  # no pending frame can be that old any more
        return any(since_s <= t_mono_s <= until_s for since_s, until_s in self._windows)

    def drop(self, since_s: float, until_s: float) -> int:
        """A contact: drop held samples from ``since_s`` on, and refuse frames up to ``until_s``
        whose pose is not resolved yet. Returns how many samples were dropped."""
        self._windows.append((since_s, until_s))
        kept = deque(s for s in self.samples if s.t_mono_s < since_s)
        dropped = len(self.samples) - len(kept)
        self.samples = kept
        return dropped

    def release(self, before_s: float, submit: Callable[[Sample], bool]) -> None:
        """Submit the held samples taken before ``before_s``, oldest first, while ``submit``
        takes them; one it refuses (a full queue) stays held, with those after it, for the next
        call: a sample that has waited out its look-back is never dropped for a slow disk."""
        while self.samples and self.samples[0].t_mono_s < before_s:
            if not submit(self.samples[0]):
                return
            self.samples.popleft()
