"""The simulated participant's questionnaire answers, seeded, so every command can run unattended.

Shaped on the paper's results (Section V-B): medians SkinGrip safety 7, comfort 7, cleaning area
6, reasonable time 5.5-6; baseline 6, 6, 3, 6. The cleaning-area answer follows the cleaning the
participant saw; the others scatter around the effector's median (SD 0.8 points), clipped to the scale.
"""

from __future__ import annotations

import numpy as np

MEDIANS = {
    "skingrip": {"safety": 7, "comfort": 7, "reasonable_time": 5.5},
    "baseline": {"safety": 6, "comfort": 6, "reasonable_time": 6},
}
REASON_P = {"larger_area": 1.0, "more_comfortable": 7 / 12, "safer": 5 / 12}


def likert_answers(items: list[str], effector: str, cleaning_all_views: float | None, points: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    out = {}
    for item in items:
        if item == "cleaning_area" and cleaning_all_views is not None:
            centre = 1 + (points - 1) * cleaning_all_views / 100.0 - 0.3
        else:
            centre = MEDIANS.get(effector, {}).get(item, (points + 1) / 2)
        value = int(round(centre + rng.normal(0.0, 0.8)))
        out[item] = int(min(points, max(1, value)))
    return out


def preference(reason_keys: list[str], likert_means: dict[str, float], seed: int) -> tuple[str, list[str], str | None]:
    """(preferred effector, reasons, free text): the effector with the higher mean answer."""
    rng = np.random.default_rng(seed)
    preferred = max(likert_means, key=likert_means.get)
    reasons = [k for k in reason_keys if rng.random() < REASON_P.get(k, 0.05)]
    return preferred, reasons, None
