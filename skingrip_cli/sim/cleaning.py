"""Shaving cream on the limb and the cameras that score it (paper Section IV-V).

A grid over the limb's surface (along y × around the circumference) holds the cream left in
each cell, 0..1. Cream starts on the protocol's sections (the three middle fifths). One pass of
the washcloth (one trajectory) removes PASS_REMOVAL of the cream under full contact, less under
lighter contact; dwelling longer in the same pass removes no more (the cloth is already loaded). Each camera view (top, side, bottom) sees
the cells facing it, weighted by their projected area; its cleaning % is (A_b − A_a) / A_b.
"""

from __future__ import annotations

import math

import numpy as np

VIEW_ANGLE = {"top": 0.0, "side": math.pi / 2, "bottom": math.pi}
PASS_REMOVAL = 0.8  # share of the cream under full contact that one pass wipes off


class CreamGrid:
    def __init__(self, length_m: float, sections: int, cream_sections, *, dy: float = 0.005, n_phi: int = 72, radius=None):
        """``radius``: the limb's radius (m) as a function of y (vectorised), for the views' weights;
        None: a cylinder of unit radius."""
        self.length = length_m
        self.ny = max(1, int(round(length_m / dy)))
        self.dy = length_m / self.ny
        self.n_phi = n_phi
        y = (np.arange(self.ny) + 0.5) * self.dy
        sec = np.minimum((y / length_m * sections).astype(int) + 1, sections)
        on = np.isin(sec, list(cream_sections))
        self.cream = np.where(on[:, None], 1.0, 0.0) * np.ones((1, n_phi))
        self.initial = self.cream.copy()
        self.touched = np.zeros_like(self.cream)  # strongest contact of each cell in this pass
        phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
        r = np.ones(self.ny) if radius is None else np.asarray(radius(y), float)
        # a camera looking from ``a`` sees a cell's skin area r·dy·dphi foreshortened by cos(phi - a):
        # its pixels per cell, so a wider section counts for more, as in the camera's masks
        self._view_w = {v: r[:, None] * np.clip(np.cos(phi - a), 0.0, None)[None, :] for v, a in VIEW_ANGLE.items()}

    def new_pass(self) -> None:
        self.touched[:] = 0.0

    def wipe(self, y: float, half_length: float, angles: np.ndarray, strength: np.ndarray, pickup: float = 1.0) -> float:
        """Wipe the cells around ``y`` at ``angles`` with contact ``strength`` (0..1); a loaded
        cloth picks up only the share ``pickup`` of what a clean one would. Returns the cream
        removed, in cells at full cover."""
        if len(angles) == 0:
            return 0.0
        return self.wipe_columns(y, half_length, self.columns(angles[None, :], strength[None, :])[0], pickup)

    def columns(self, angles: np.ndarray, strength: np.ndarray) -> np.ndarray:
        """Per row of ``angles`` and ``strength`` (one tick's wipe each), the strongest contact
        on each of the grid's columns around the limb (0 where none)."""
        n = len(angles)
        k = np.mod(np.floor(angles / (2 * math.pi) * self.n_phi), self.n_phi).astype(int)
        s = np.zeros((n, self.n_phi))
        np.maximum.at(s.reshape(-1), (k + self.n_phi * np.arange(n)[:, None]).reshape(-1), strength.reshape(-1))
        return s

    def wipe_columns(self, y: float, half_length: float, s: np.ndarray, pickup: float = 1.0) -> float:
        """:meth:`wipe` with the strongest contact per column ``s`` (:meth:`columns`)."""
        lo = max(0, int((y - half_length) / self.dy))
        hi = min(self.ny, int(math.ceil((y + half_length) / self.dy)))
        if hi <= lo:
            return 0.0
        rows = self.touched[lo:hi]
        gain = np.maximum(s[None, :] - rows, 0.0)
        block = self.cream[lo:hi]
        removed = block * (PASS_REMOVAL * pickup) * gain
        block -= removed
        np.maximum(rows, s[None, :], out=rows)
        return float(removed.sum())

    def cell_area_cm2(self, radius: float) -> float:
        """Skin area of one cell on a limb of ``radius`` (m)."""
        return self.dy * radius * 2 * math.pi / self.n_phi * 1e4

    def percent(self, view: str) -> float:
        w = self._view_w[view]
        before = float((self.initial * w).sum())
        after = float((self.cream * w).sum())
        return 100.0 * (before - after) / before if before > 0 else float("nan")

    def areas(self, view: str) -> tuple[float, float]:
        """Projected cream area (cm²) before and after, as a camera would label it (per metre of radius
        when the grid was built without the limb's radius)."""
        w = self._view_w[view]
        cell = self.dy * 2 * math.pi / self.n_phi
        return float((self.initial * w).sum() * cell * 1e4), float((self.cream * w).sum() * cell * 1e4)
