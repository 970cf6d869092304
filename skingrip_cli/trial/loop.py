"""One trial's control loop: the trajectory plan driving the paper's controllers tick by tick.

Phases recorded per tick: ``approach``, ``closure`` (SkinGrip), ``cleaning``, ``rotate`` (the
transition between trajectories: the tool keeps its contact law running while β turns to the
next trajectory's value, as the paper's robot "rotated its end effector ... and then translated
back"), and ``retract`` (fingers open, tool backed away) at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skingrip_cli import effectors
from skingrip_cli.control.normalize import Window, normalize
from skingrip_cli.control.trajectory import Leg
from skingrip_cli.interfaces import Pose

ROTATE, RETRACT, DONE = "rotate", "retract", "done"
BETA_TOL = 1e-4
RETRACT_S = 1.0  # the end of a trial: fingers open (θ = 0) and the tool backs away


@dataclass(frozen=True)
class Calibration:
    c_min: np.ndarray
    c_max: np.ndarray
    thresholds: dict
    id: int | None = None
    version: int | None = None


def theta_to_goal(theta: float, side: str, motors) -> int:
    """Motor units from θ (rad from open): open_position + direction × θ × 4096 / 2π."""
    return int(round(motors.open_position + motors.close_direction[side] * theta * motors.units_per_rev / (2 * math.pi)))


class TrialLoop:
    """Call :meth:`tick` once per control period with the newest capacitance sample (or None)."""

    def __init__(self, profile, calibration: Calibration, legs: list[Leg], z0: float, dt: float, backoff_m: float | None = None):
        self.profile = profile
        self.effector = profile.effector
        self.tool = effectors.get(profile.effector)
        self.cal = calibration
        self.legs = legs
        self.dt = dt
        self.n = profile.n_electrodes
        self.window = Window(profile.control.window, self.n)
        self.leg_index = 0
        self.phase = "approach"
        self.y = legs[0].y_from
        self.beta = legs[0].beta
        self.ticks = 0
        self.last_norm = np.full(self.n, np.nan)
        self.th = self.tool.controller_thresholds(calibration.thresholds)
        self.gains = self.tool.gains(profile)
        self.ctl = self.tool.start(z0)
        self.retract_ticks = 0
        self.backoff = profile.safety.backoff_m if backoff_m is None else backoff_m

    @property
    def leg(self) -> Leg:
        return self.legs[self.leg_index]

    @property
    def done(self) -> bool:
        return self.phase == DONE

    def theta(self) -> np.ndarray | None:
        return self.tool.theta(self.ctl)

    def pose(self) -> Pose:
        return self.tool.pose(self.ctl, self.y, self.beta)

    def progress(self) -> float:
        """0..1 over the whole trial's cleaning distance."""
        total = sum(abs(leg.y_to - leg.y_from) for leg in self.legs)
        done = sum(abs(leg.y_to - leg.y_from) for leg in self.legs[: self.leg_index])
        if self.phase in ("cleaning", ROTATE, RETRACT, DONE) and self.leg_index < len(self.legs):
            done += abs(self.y - self.leg.y_from)
        return min(1.0, done / total) if total else 1.0

    def _control(self, c_norm: np.ndarray) -> None:
        self.ctl = self.tool.step(self.ctl, c_norm, self.th, self.gains)

    def tick(self, raw) -> tuple[Pose, float, np.ndarray | None]:
        """Advance one tick. Returns the pose to command, the y velocity and θ (or None)."""
        self.ticks += 1
        if raw is not None:
            self.window.push(raw)
        if not self.window.full:
            # Algorithm 1/2 line 3: collect the first samples before acting.
            return self.pose(), 0.0, self.theta()
        c_norm = normalize(self.window.mean(), self.cal.c_min, self.cal.c_max)
        self.last_norm = c_norm
        if self.phase in (RETRACT, DONE):
            if self.retract_ticks == 0:  # open the fingers, back the tool away from the limb
                self.ctl = self.tool.retract(self.ctl, self.backoff)
            self.retract_ticks += 1
            if self.retract_ticks >= max(1, int(round(RETRACT_S / self.dt))):
                self.phase = DONE
            return self.pose(), 0.0, self.theta()
        prev_phase = self.ctl.phase
        if self.phase in ("approach", "closure"):
            self._control(c_norm)
            self.phase = self.ctl.phase
            return self.pose(), 0.0, self.theta()
        if self.phase == ROTATE:
            self._control(c_norm)
            target = self.leg.beta
            d = target - self.beta
            lim = 0.5 * self.dt
            self.beta = target if abs(d) <= lim else self.beta + math.copysign(lim, d)
            if abs(self.beta - target) < BETA_TOL:
                self.phase = "cleaning"
            return self.pose(), 0.0, self.theta()
        # cleaning: contact law plus translation along the limb at the protocol's speed
        assert prev_phase == "cleaning"
        self._control(c_norm)
        leg = self.leg
        v = leg.speed * leg.direction
        self.y += v * self.dt
        if (self.y - leg.y_to) * leg.direction >= 0:
            self.y = leg.y_to
            self.leg_index += 1
            if self.leg_index >= len(self.legs):
                self.leg_index = len(self.legs) - 1
                self.phase = RETRACT
                return self.pose(), 0.0, self.theta()
            self.phase = ROTATE
        return self.pose(), v, self.theta()

    @property
    def trajectory(self) -> int:
        return self.leg.number
