"""Capacitance in CapacitiveSensor-like raw counts (paper Fig. 3, fig:cap).

Per electrode: counts = base + A·exp(−d/d0) + B·(1 − exp(−δ/δ0)) + drift + noise (+ rare spikes),
with d the gap to the skin and δ how far the finger presses into it. Counts rise monotonically as
the electrode nears the skin and level off in tight contact.
"""

from __future__ import annotations

import numpy as np


class CapacitanceModel:
    def __init__(self, n: int, rng: np.random.Generator, *, small: tuple[int, ...] = ()):
        scale = np.ones(n)
        scale[list(small)] = 0.6  # the inner electrodes are smaller (15×25 mm vs 20×65 mm)
        self.base = rng.uniform(180, 260, n) * scale
        self.A = rng.uniform(420, 560, n) * scale  # proximity, up to touching
        self.B = rng.uniform(700, 900, n) * scale  # pressing in, levels off
        self.d0 = 0.006  # m
        self.delta0 = 0.003  # m
        self.noise = 2.0  # counts, 1 σ
        self.spike_p = 0.0002  # per electrode and sample
        self.drift_amp = rng.uniform(2, 6, n)
        self.drift_w = rng.uniform(0.01, 0.03, n)
        self.rng = rng

    def ideal(self, gap, press) -> np.ndarray:
        gap = np.maximum(gap, 0.0)
        return self.base + self.A * np.exp(-gap / self.d0) + self.B * (1.0 - np.exp(-np.maximum(press, 0.0) / self.delta0))

    def read(self, gap, press, t: float) -> np.ndarray:
        c = self.ideal(gap, press) + self.drift_amp * np.sin(self.drift_w * t) + self.rng.normal(0.0, self.noise, len(self.base))
        if self.rng.random() < self.spike_p * len(self.base):
            c[self.rng.integers(len(c))] += self.rng.uniform(300, 800)
        return c
