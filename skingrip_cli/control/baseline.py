"""Baseline rigid tool control: Algorithm 2 with eqs. (3) and (4) of the paper.

Phases Approach → Cleaning. Electrode layout (paper Fig. 2g), as the simulator places it:
two columns of three, one column (1, 2, 3) ahead of the other (4, 5, 6) along the limb; inside a
column 1/4 lie on one side of the limb's axis, 2/5 over it, 3/6 on the other side.

- x_r = C1 − C3 + C4 − C6: lateral offset of the tool from the limb's axis.
- z_r = (C_th^r)_2 − C2 + (C_th^r)_5 − C5: distance along the approach axis (> 0: too far).
- α_r = C4 − C1 + C3 − C6: yaw between the tool's centre line and the limb's axis.
- γ_r = C1 + C2 + C3 − C4 − C5 − C6: tilt between the two columns, keeping the tool's face
  parallel to the skin as the limb tapers.

Paper slip, implemented as intended: Algorithm 2's approach condition indexes C_norm^s (the
SkinGrip's readings); it means the baseline's own C_norm^r.
Signs live in the profile's K_r (z grows away from the limb, so its gain is negative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

APPROACH, CLEANING = "approach", "cleaning"


@dataclass(frozen=True)
class Gains:
    K_r: np.ndarray  # K_p^r, 4×4 diagonal
    step_m: float  # Δ_r


@dataclass(frozen=True)
class State:
    phase: str
    x: float
    z: float
    alpha: float
    gamma: float


def gains_from_profile(profile) -> Gains:
    return Gains(np.asarray(profile.control.gains.K_r, float), profile.control.step_m)


def alignment(c: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Eq. (4): [x_r, z_r, α_r, γ_r] from the six normalized readings (index 0 = electrode 1)."""
    c1, c2, c3, c4, c5, c6 = np.asarray(c)[:6].tolist()  # plain floats: the same sums, faster than numpy scalars
    return np.array(
        [
            c1 - c3 + c4 - c6,
            th[1] - c2 + th[4] - c5,
            c4 - c1 + c3 - c6,
            c1 + c2 + c3 - c4 - c5 - c6,
        ]
    )


def start(z0: float) -> State:
    return State(APPROACH, 0.0, z0, 0.0, 0.0)


def step(state: State, c_norm: np.ndarray, th: np.ndarray, gains: Gains) -> State:
    """One tick of Algorithm 2."""
    if state.phase == APPROACH:
        if np.all(c_norm[:6] < th[:6]):  # the paper's C_norm^s here means C_norm^r
            return State(APPROACH, state.x, state.z - gains.step_m, state.alpha, state.gamma)  # z_t ← z_{t−1} − Δ_r
        return State(CLEANING, state.x, state.z, state.alpha, state.gamma)
    dx, dz, dalpha, dgamma = gains.K_r @ alignment(c_norm, th)  # eq. (3)
    return State(CLEANING, state.x + dx, state.z + dz, state.alpha + dalpha, state.gamma + dgamma)
