"""Simulated participants with plausible anthropometry (the paper's cohort, Section IV).

The paper reports (mean ± SD) age 26.9 ± 6.5 years, weight 73.3 ± 9.3 kg, height 176.6 ± 8.2 cm,
arm diameter 7.8 ± 0.3 cm, arm length 49.4 ± 3.9 cm, leg diameter 10.0 ± 0.5 cm,
leg length 38.9 ± 4.4 cm, 2 female / 10 male.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Section diameters relative to the limb's mean, from its start (wrist/ankle) to its end.
TAPER = {"arm": (0.80, 0.90, 1.00, 1.10, 1.20), "leg": (0.78, 0.92, 1.05, 1.12, 1.13)}
COHORT = {
    "age_years": (26.9, 6.5),
    "weight_kg": (73.3, 9.3),
    "height_cm": (176.6, 8.2),
    "arm_diameter_cm": (7.8, 0.3),
    "arm_length_cm": (49.4, 3.9),
    "leg_diameter_cm": (10.0, 0.5),
    "leg_length_cm": (38.9, 4.4),
}


@dataclass(frozen=True)
class SimulatedParticipant:
    id: str
    age_years: float
    sex: str
    weight_kg: float
    height_cm: float
    limbs: dict  # limb -> (length_cm, (d1..d5))


def simulated_participant(pid: str, index: int, seed: int, sections: int = 5) -> SimulatedParticipant:
    """Participant ``index`` (1-based) of a simulated cohort; deterministic for (seed, index)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7, index)))

    def draw(key, lo, hi):
        mean, sd = COHORT[key]
        return float(np.clip(rng.normal(mean, sd), lo, hi))

    limbs = {}
    for limb in ("arm", "leg"):
        mean_d = draw(f"{limb}_diameter_cm", 5.0, 20.0)
        length = draw(f"{limb}_length_cm", 25.0, 70.0)
        taper = np.interp(np.linspace(0, 1, sections), np.linspace(0, 1, 5), TAPER[limb])
        limbs[limb] = (round(length, 1), tuple(round(float(mean_d * t), 1) for t in taper))
    return SimulatedParticipant(
        id=pid,
        age_years=round(draw("age_years", 18, 60)),
        sex="female" if rng.random() < 2 / 12 else "male",
        weight_kg=round(draw("weight_kg", 45, 130), 1),
        height_cm=round(draw("height_cm", 150, 205), 1),
        limbs=limbs,
    )
