"""How the contact detector's thresholds were chosen: detection delays and the free-driving
margin of the position evidence, on the scripted plant of tests/unit/test_contact_detector.py.

    python tools/bench_contact.py

Prints, for blocked and for slipping wheels, the delay from contact to detection over 40
contacts, and for free driving (6 x 300 s) with 2 cm and 4 cm of beacon noise the smallest
ratio of beacon net displacement to odometry net displacement (contact: below
``contact.position_ratio``).
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import numpy as np
import structlog

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit"))

from test_contact_detector import Plant, VelocityCommand, free_drive_script, run

from huskyloc.metrics import percentile
from huskyloc.safety import contact
from huskyloc.safety.contact import ContactDetector


def delays(mode: str) -> list[float]:
    out = []
    for seed in range(40):
        at_s = 3.0 + seed * 0.013  # contacts at every phase of the loop and of the fixes
        events = run(Plant(seed=seed), ContactDetector(), [(0.0, VelocityCommand(0.4, 0.0))], 8.0,
                     contact_at_s=at_s, contact_mode=mode)
        out.append(events[0].t_s - at_s)
    return out


def free_ratios(noise_m: float) -> list[float]:
    ratios: list[float] = []
    original = ContactDetector._position_evidence

    def spy(self: ContactDetector, now_s: float) -> contact.ContactEvent | None:
        p, fixes = self.params, self._positions
        if len(fixes) >= 2 and fixes[0].t_mono_s <= fixes[-1].t_mono_s - p.position_window_s - p.position_average_s / 2:
            t_end, half = fixes[-1].t_mono_s, p.position_average_s / 2
            start = [s for s in fixes if abs(s.t_mono_s - (t_end - p.position_window_s)) <= half]
            end = [s for s in fixes if s.t_mono_s >= t_end - p.position_average_s]
            if start and end:
                net = math.hypot(np.mean([s.x_m for s in end]) - np.mean([s.x_m for s in start]),
                                 np.mean([s.y_m for s in end]) - np.mean([s.y_m for s in start]))
                expected, _ = self._expected_m(float(np.mean([s.t_mono_s for s in start])),
                                               float(np.mean([s.t_mono_s for s in end])))
                if expected is not None and expected >= p.min_expected_m:
                    ratios.append(net / expected)
        return original(self, now_s)

    ContactDetector._position_evidence = spy  # type: ignore[method-assign]
    try:
        for seed in range(6):
            run(Plant(noise_m=noise_m, seed=seed), ContactDetector(), free_drive_script(seed, 300.0), 300.0)
    finally:
        ContactDetector._position_evidence = original  # type: ignore[method-assign]
    return ratios


def main() -> int:
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))
    for mode in ("blocked", "slip"):
        d = delays(mode)
        print(f"{mode:8s} detection delay: min {min(d):.3f} s, max {max(d):.3f} s")
    for noise_m in (0.02, 0.04):
        r = free_ratios(noise_m)
        print(f"free driving, {noise_m * 100:.0f} cm noise: beacon/odometry ratio min {min(r):.3f}, "
              f"p0.1% {percentile(r, 0.1):.3f} over {len(r)} windows")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
