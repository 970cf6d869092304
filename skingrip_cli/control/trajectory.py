"""The trajectory plan of a trial (paper Section IV).

#1 from the limb's start to its end (wrist → shoulder, ankle → knee) at β = 0; rotate to
β = +60°; #2 back to the start. The baseline then rotates to β = −60° and runs #3 to the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Leg:
    number: int  # trajectory #
    beta: float  # β during this trajectory, rad
    y_from: float  # m along the limb from its start
    y_to: float
    speed: float  # m/s along the limb

    @property
    def direction(self) -> int:
        return 1 if self.y_to >= self.y_from else -1

    @property
    def duration_s(self) -> float:
        return abs(self.y_to - self.y_from) / self.speed


def plan(protocol, effector: str, limb_length_m: float, margin_m: float) -> list[Leg]:
    """The legs of one trial for ``effector`` on a limb of the measured length.

    ``margin_m`` keeps the tool's centre this far inside each end of the limb (half the tool's
    width along the limb), so the tool covers the limb from end to end without leaving it."""
    start, end = margin_m, limb_length_m - margin_m
    if end <= start:
        raise ValueError("the limb is shorter than the tool")
    legs = []
    for n in protocol.effectors[effector].trajectories:
        t = protocol.trajectories[n]
        a, b = (start, end) if t.direction == "start_to_end" else (end, start)
        legs.append(Leg(n, math.radians(t.beta_deg), a, b, protocol.motion.translation_speed_m_s))
    return legs
