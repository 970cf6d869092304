"""Windowed mean and per-electrode min/max normalization (paper Section III-B).

C_norm = (Σ C_{t-4:t} / 5 − C_min) / (C_max − C_min)
"""

from __future__ import annotations

import numpy as np


def normalize(mean: np.ndarray, c_min: np.ndarray, c_max: np.ndarray) -> np.ndarray:
    """C_norm per electrode from the window mean and the calibrated C_min, C_max."""
    return (mean - c_min) / (c_max - c_min)


class Window:
    """The last ``size`` raw samples (C_{t-4:t} for size 5); its mean ignores invalid (NaN) readings."""

    def __init__(self, size: int, n: int):
        self.size = size
        self.n = n
        self._buf = np.zeros((size, n))
        self._count = 0

    def push(self, raw) -> None:
        self._buf[self._count % self.size] = raw
        self._count += 1

    @property
    def full(self) -> bool:
        return self._count >= self.size

    def mean(self) -> np.ndarray:
        rows = self._buf if self.full else self._buf[: self._count]
        m = np.add.reduce(rows, axis=0) / len(rows)  # what rows.mean(axis=0) computes, without its overhead
        if np.isnan(m).any():
            return np.nanmean(rows, axis=0)
        return m
