"""The simulated participant's questionnaire answers, from what they experienced (issue 16).

Each post-trial Likert answer is a centre computed from the trial as the participant lived it
(:class:`Experience`), plus seeded noise (SD :data:`NOISE_SD` points), rounded and clipped to the
scale. Nothing depends on which tool it was, only on what it did:

* safety = ``SAFETY_TOP - SAFETY_PER_PEAK × peak`` and comfort = ``COMFORT_TOP - COMFORT_PER_PEAK × peak
  - COMFORT_PER_S × max(duration - COMFORT_FREE_S, 0)``, with ``peak`` the pressure peak: over the
  cleaning ticks, the mean of (highest − average) normalised reading of the contact electrodes
  (1-6). A rigid face presses the skin along a line (about 0.3), fingers wrapped around the limb
  spread it evenly (about 0.06).
* cleaning area ("The robot cleaned off my entire limb") = ``1 + (points - 1) × worst``, ``worst`` the
  share of the cream cleaned in the least-cleaned view: the part of the limb still creamy decides.
* reasonable time = ``TIME_TOP - TIME_PER_WAIT_S × wait - TIME_PER_S × duration``, ``wait`` the seconds
  the tool was on or at the limb without travelling along it (approach, closure, rotation, retreat):
  standing still reads as slow; minus ``TIME_PER_UNFINISHED × max(TIME_UNFINISHED_BELOW - worst, 0)``: a
  trial that ends with less than half of a side of the limb cleaned reads as stopped before the job
  was done, so its time reads as unreasonable whatever its length (0.8 point per 10 % short). The
  paper's pattern follows: the rigid tool, which leaves the bottom of the leg mostly creamy (about
  35 % cleaned, the arm's about 42 %), loses about 1.2 points on the leg and 0.6 on the arm, where
  its shorter waiting keeps it ahead (paper Fig. 6: arm 5.5 vs 6; leg and all trials in favour of the
  SkinGrip).

The final preference is the tool with the higher mean answer; a reason is ticked when the preferred
tool's mean on its item (:data:`REASON_ITEM`) is at least :data:`REASON_MARGIN` points higher.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOISE_SD = 0.6
SAFETY_TOP, SAFETY_PER_PEAK = 7.4, 6.0
COMFORT_TOP, COMFORT_PER_PEAK, COMFORT_PER_S, COMFORT_FREE_S = 7.4, 6.0, 0.03, 30.0
TIME_TOP, TIME_PER_WAIT_S, TIME_PER_S = 15.05, 0.77, 0.01
TIME_UNFINISHED_BELOW, TIME_PER_UNFINISHED = 0.5, 8.0  # worst view's cleaned share (0..1); points per unit share short
REASON_ITEM = {"safer": "safety", "more_comfortable": "comfort", "larger_area": "cleaning_area", "less_time": "reasonable_time"}
REASON_MARGIN = 1.1


@dataclass(frozen=True)
class Experience:
    """What the participant lived through in one trial."""

    duration_s: float
    wait_s: float  # on or at the limb without travelling along it
    pressure_peak: float  # mean (highest − average) normalised contact reading while cleaning
    worst_cleaned: float | None  # share (0..1) cleaned in the least-cleaned view; None: not scored


def centres(exp: Experience, points: int) -> dict[str, float]:
    """The answer each item centres on for ``exp`` (before noise)."""
    out = {
        "safety": SAFETY_TOP - SAFETY_PER_PEAK * exp.pressure_peak,
        "comfort": COMFORT_TOP - COMFORT_PER_PEAK * exp.pressure_peak - COMFORT_PER_S * max(exp.duration_s - COMFORT_FREE_S, 0.0),
        "reasonable_time": TIME_TOP - TIME_PER_WAIT_S * exp.wait_s - TIME_PER_S * exp.duration_s,
    }
    if exp.worst_cleaned is not None:
        out["cleaning_area"] = 1 + (points - 1) * exp.worst_cleaned
        out["reasonable_time"] -= TIME_PER_UNFINISHED * max(TIME_UNFINISHED_BELOW - exp.worst_cleaned, 0.0)
    return out


def likert_answers(items: list[str], exp: Experience, points: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    centre = centres(exp, points)
    out = {}
    for item in items:
        value = round(centre.get(item, (points + 1) / 2) + rng.normal(0.0, NOISE_SD))
        out[item] = int(min(points, max(1, value)))
    return out


def preference(reason_keys: list[str], item_means: dict[str, dict[str, float]], seed: int) -> tuple[str, list[str], str | None]:
    """(preferred effector, reasons, free text) from each effector's mean answer per item."""
    del seed  # the answers already carry the participant's scatter
    overall = {e: float(np.mean(list(m.values()))) if m else 0.0 for e, m in item_means.items()}
    preferred = max(overall, key=lambda e: overall[e])
    others = [e for e in item_means if e != preferred]
    reasons = []
    for key in reason_keys:
        item = REASON_ITEM.get(key)
        if item is None:
            continue
        mine = item_means[preferred].get(item)
        if mine is not None and others and all(mine - item_means[o].get(item, mine) >= REASON_MARGIN for o in others):
            reasons.append(key)
    return preferred, reasons, None
