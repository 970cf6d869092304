"""The participant's limb: a tapered cylinder along y from the measured length and section
diameters, with an optional slow drift and tremor of its axis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Drift:
    """Slow sway of the limb's axis in the cross-section plane (m), plus a small tremor."""

    amplitude_m: float = 0.004
    period_s: float = 17.0
    tremor_m: float = 0.0005
    tremor_hz: float = 4.0
    phase: float = 0.0

    def offset(self, t: float) -> tuple[float, float]:
        w = 2 * math.pi / self.period_s
        tr = self.tremor_m * math.sin(2 * math.pi * self.tremor_hz * t + 1.3 * self.phase)
        dx = self.amplitude_m * math.sin(w * t + self.phase) + tr
        dz = 0.6 * self.amplitude_m * math.sin(0.7 * w * t + 2 * self.phase)
        return dx, dz


class Limb:
    def __init__(self, length_m: float, diameters_m, drift: Drift | None = None):
        self.length = float(length_m)
        d = np.asarray(diameters_m, float)
        n = len(d)
        self._y = (np.arange(n) + 0.5) * self.length / n  # section centres
        self._r = d / 2
        self.drift = drift
        # the last scalar answers: a tick asks for the same y and t more than once
        self._last_radius: tuple[float, float] | None = None
        self._last_offset: tuple[float, tuple[float, float]] | None = None

    def radius(self, y):
        """Radius at ``y`` (m from the limb's start), linear between section centres."""
        if not isinstance(y, float):
            return np.interp(y, self._y, self._r)
        last = self._last_radius
        if last is None or last[0] != y:
            last = self._last_radius = (y, np.interp(y, self._y, self._r))
        return last[1]

    def axis_offset(self, t: float) -> tuple[float, float]:
        if not self.drift:
            return (0.0, 0.0)
        last = self._last_offset
        if last is None or last[0] != t:
            last = self._last_offset = (t, self.drift.offset(t))
        return last[1]

    @property
    def max_radius(self) -> float:
        return float(self._r.max())
