"""Windowed mean and per-electrode min/max normalization (paper Section III-B).

C_norm = (Σ C_{t-4:t} / 5 − C_min) / (C_max − C_min)
"""

from __future__ import annotations

from collections import deque

import numpy as np


def normalize(mean: np.ndarray, c_min: np.ndarray, c_max: np.ndarray) -> np.ndarray:
    """C_norm per electrode from the window mean and the calibrated C_min, C_max."""
    return (mean - c_min) / (c_max - c_min)


class Window:
    """The last ``size`` raw samples (C_{t-4:t} for size 5); its mean ignores invalid (NaN) readings."""

    def __init__(self, size: int, n: int):
        self.size = size
        self.n = n
        self._rows: deque = deque(maxlen=size)

    def push(self, raw) -> None:
        self._rows.append(np.asarray(raw, dtype=float))

    @property
    def full(self) -> bool:
        return len(self._rows) == self.size

    def mean(self) -> np.ndarray:
        stack = np.vstack(self._rows)
        if np.isnan(stack).any():
            return np.nanmean(stack, axis=0)
        return stack.mean(axis=0)
