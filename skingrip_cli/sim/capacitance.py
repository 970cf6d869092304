"""Capacitance in CapacitiveSensor-like raw counts (paper Fig. 3, fig:cap).

Per electrode: counts = base + A·exp(−d/d0) + B·(1 − exp(−δ/δ0)) + drift + noise (+ rare spikes),
with d the gap to the skin and δ how far the finger presses into it. Counts rise monotonically as
the electrode nears the skin and level off in tight contact.
"""

from __future__ import annotations

import math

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
        # the per-electrode constants as plain floats: eight electrodes are too few for arrays to pay
        # off, and math's exp and sin are the C library's, which numpy's float64 loops call too here
        self._consts = tuple(zip(*(v.tolist() for v in (self.base, self.A, self.B, self.drift_amp, self.drift_w))))

    def _ideal(self, gap, press) -> list[float]:
        """:meth:`ideal` in plain floats, operation for operation (max(v, 0.0) as numpy's: NaN kept)."""
        d0, delta0 = self.d0, self.delta0
        return [base + a * math.exp(-(g if not g < 0.0 else 0.0) / d0) + b * (1.0 - math.exp(-(p if not p < 0.0 else 0.0) / delta0))
                for (base, a, b, _, _), g, p in zip(self._consts, _floats(gap), _floats(press))]

    def ideal(self, gap, press) -> np.ndarray:
        return np.array(self._ideal(gap, press))

    def read(self, gap, press, t: float) -> np.ndarray:
        noise = self.rng.normal(0.0, self.noise, len(self.base)).tolist()
        c = np.array([v + amp * math.sin(w * t) + e
                      for v, (_, _, _, amp, w), e in zip(self._ideal(gap, press), self._consts, noise)])
        if self.rng.random() < self.spike_p * len(self.base):
            c[self.rng.integers(len(c))] += self.rng.uniform(300, 800)
        return c


def _floats(v) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]
