"""SkinGrip control: Algorithm 1 with eqs. (1) and (2) of the paper.

Phases Approach → Closure → Cleaning, one call of :func:`step` per control tick.

Paper slips, implemented as intended:
- Algorithm 1 line 14 reads "while ‖e_s‖ < η_s"; it means *until* ‖e_s‖ < η_s: Closure actuates
  the fingers with eq. (1) and ends once the error norm drops below η_s.
- z_s is printed as −(C_norm)_7 − C_th^{s2}; the intended law moves the tool away from the limb when
  electrode 7 reads above its threshold and closer when below. We use z_s = (C_norm)_7 − C_th^{s2}
  with z growing away from the limb, so a positive K_p^s[0][0] backs off when pressing too hard.
  The sign lives in the profile (K_s), and a sim test shows the flipped sign diverges.
- The inner "while" loops of Algorithm 1 are single steps per tick here: every tick reads fresh
  capacitance (a loop that does not re-read its sensor cannot terminate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

APPROACH, CLOSURE, CLEANING = "approach", "closure", "cleaning"


@dataclass(frozen=True)
class Thresholds:
    s1: tuple[float, ...]  # C_th^{s1}: electrodes 1-6 (full contact of the fingers)
    s2: float  # C_th^{s2}: electrode 7, left inner (contact along the approach axis)
    s3: float  # C_th^{s3}: electrode 8, right inner


@dataclass(frozen=True)
class Gains:
    K_theta: np.ndarray  # K_p^θ, 2×6
    K_s: np.ndarray  # K_p^s, 2×2 diagonal
    step_m: float  # Δ_s
    eta_s: float  # η_s
    theta_step_max: float = math.inf  # largest |Δθ| per tick (profile control.theta_step_max_rad)


@dataclass(frozen=True)
class State:
    phase: str
    theta: np.ndarray  # θ (2,): left, right motor state, rad from open
    z: float  # tool approach coordinate, m (grows away from the limb)
    gamma: float  # roll γ, rad
    e_norm: float = float("nan")  # ‖e_s‖ of the last tick


def gains_from_profile(profile) -> Gains:
    g = profile.control.gains
    c = profile.control
    cap = math.inf if c.theta_step_max_rad is None else c.theta_step_max_rad
    return Gains(np.asarray(g.K_theta, float), np.asarray(g.K_s, float), c.step_m, c.eta_s, cap)


def errors(c_norm: np.ndarray, th: Thresholds) -> tuple[np.ndarray, float, float]:
    """e_s = C_th^{s1} − (C_norm)_{1..6}; z_s = (C_norm)_7 − C_th^{s2};
    γ_s = [(C_norm)_7 − C_th^{s2}] − [(C_norm)_8 − C_th^{s3}]."""
    e_s = np.asarray(th.s1) - c_norm[:6]
    z_s = c_norm[6] - th.s2
    gamma_s = (c_norm[6] - th.s2) - (c_norm[7] - th.s3)
    return e_s, z_s, gamma_s


def motor_step(theta: np.ndarray, e_s: np.ndarray, K_theta: np.ndarray, step_max: float = math.inf) -> np.ndarray:
    """Eq. (1): θ_t = θ_{t−1} + K_p^θ e_s, each motor's step limited to ±``step_max``."""
    return theta + np.minimum(np.maximum(K_theta @ e_s, -step_max), step_max)  # np.clip's result, without its overhead


def pose_step(z: float, gamma: float, z_s: float, gamma_s: float, K_s: np.ndarray) -> tuple[float, float]:
    """Eq. (2): [z, γ]_t = [z, γ]_{t−1} + K_p^s [z_s, γ_s]."""
    dz, dgamma = K_s @ np.array([z_s, gamma_s])
    return z + float(dz), gamma + float(dgamma)


def start(z0: float, gamma0: float = 0.0) -> State:
    return State(APPROACH, np.zeros(2), z0, gamma0)


def step(state: State, c_norm: np.ndarray, th: Thresholds, gains: Gains) -> State:
    """One tick of Algorithm 1. Returns the new state; the runner sends θ, z, γ to the rig and
    translates along the limb while the phase is Cleaning."""
    e_s, z_s, gamma_s = errors(c_norm, th)
    e_norm = math.sqrt(float(e_s.dot(e_s)))  # what np.linalg.norm computes for a vector, without its overhead
    if state.phase == APPROACH:
        if c_norm[6] < th.s2:
            return State(APPROACH, state.theta, state.z - gains.step_m, state.gamma, e_norm)  # z_t ← z_{t−1} − Δ_s
        return State(CLOSURE, state.theta, state.z, state.gamma, e_norm)
    if state.phase == CLOSURE:
        if e_norm < gains.eta_s:  # "until ‖e_s‖ < η_s" (the paper prints "while")
            return State(CLEANING, state.theta, state.z, state.gamma, e_norm)
        return State(CLOSURE, motor_step(state.theta, e_s, gains.K_theta, gains.theta_step_max), state.z, state.gamma,
                     e_norm)
    z, gamma = pose_step(state.z, state.gamma, z_s, gamma_s, gains.K_s)
    return State(CLEANING, motor_step(state.theta, e_s, gains.K_theta, gains.theta_step_max), z, gamma, e_norm)
