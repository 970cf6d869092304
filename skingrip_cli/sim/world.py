"""The simulated rig's world: a participant's limb, the tool on the robot, the motors, the
capacitance it produces and the cream it wipes. Deterministic for a seed; advanced tick by tick."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skingrip_cli import effectors
from skingrip_cli.interfaces import MotorState, Pose
from skingrip_cli.sim import washcloth
from skingrip_cli.sim.capacitance import CapacitanceModel
from skingrip_cli.sim.cleaning import CreamGrid
from skingrip_cli.sim.limb import Drift, Limb

TWO_PI = 2 * math.pi


@dataclass
class SimSettings:
    drift: bool = True
    drift_amplitude_m: float = 0.003
    lift_speed_m_s: float = 0.05
    beta_speed_rad_s: float = 0.5
    xy_speed_m_s: float = 0.05
    electrode_faults: dict = field(default_factory=dict)
    """Fault drills and test hooks: electrode number (1-based) -> ``dead`` (reads a flat 0),
    ``invalid`` (NaN: the board's -2 timeout), ``noisy`` (+30 counts SD), ``drifting``
    (+4 counts/s) or ``unresponsive`` (open-air counts whatever touches it)."""


def _toward(a: float, b: float, lim: float) -> float:
    """From ``a`` toward ``b`` by at most ``lim``."""
    d = b - a
    return b if abs(d) <= lim else a + math.copysign(lim, d)


WIPE_BATCH = 256  # deferred wipes (World.defer_wipes) applied at once, at the most
FAULT_NOISE_COUNTS = 30.0
FAULT_DRIFT_COUNTS_S = 4.0


class World:
    def __init__(self, profile, limb_length_cm: float, diameters_cm, cream_sections, sections: int, seed: int,
                 settings: SimSettings | None = None):
        self.settings = settings or SimSettings()
        self.rng = np.random.default_rng(np.random.SeedSequence(seed))
        drift = (Drift(amplitude_m=self.settings.drift_amplitude_m, phase=float(self.rng.uniform(0, TWO_PI)))
                 if self.settings.drift else None)
        self.limb = Limb(limb_length_cm / 100.0, np.asarray(diameters_cm) / 100.0, drift)
        self.profile = profile
        self.effector = profile.effector
        tool = effectors.get(self.effector)
        self.geometry = tool.geometry(profile)
        self.cap = CapacitanceModel(tool.n_electrodes, self.rng, small=tool.small_electrodes)
        self._cream = CreamGrid(self.limb.length, sections, cream_sections, radius=self.limb.radius)
        self._cloth_load = 0.0  # cm² of cream the washcloth holds: a fresh cloth every trial
        self._wipes: list | None = None  # the ticks' wipes not yet applied, while deferred (defer_wipes)
        self.t = 0.0
        self.seq = 0
        self.pose = Pose(y=0.0, z=self.clearance_z())
        self.target = self.pose
        self.y_velocity = 0.0
        self.theta = np.zeros(2)  # actual tendon angle θ, rad from open
        self.goal_theta = np.zeros(2)
        self.cleaning_on = True
        self._press = None  # electrode presses at the last sensor reading

    # ----------------------------------------------------------- the cream
    @property
    def cream(self) -> CreamGrid:
        """The cream on the limb, with every tick's wipe so far applied."""
        self.apply_wipes()
        return self._cream

    @property
    def cloth_load(self) -> float:
        """cm² of cream the washcloth holds (a fresh cloth every trial)."""
        self.apply_wipes()
        return self._cloth_load

    def defer_wipes(self) -> None:
        """From now on apply the ticks' wipes in batches of up to :data:`WIPE_BATCH` (and whenever the
        cream or the cloth is looked at) instead of one at each advance: what only the cream depends on
        (the tool's wiping points, the washcloth's drape, the grid's columns) is then computed for
        the batch at once. The same cream and cloth bit for bit; for a trial not paced to the clock,
        where no tick waits for the physics (a batch takes a few ms)."""
        if self._wipes is None:
            self._wipes = []

    def apply_wipes(self) -> None:
        """Apply the deferred wipes (:meth:`defer_wipes`), in their order."""
        if self._wipes:
            batch, self._wipes = self._wipes, []
            self._wipe(batch)

    def _wipe(self, ticks: list[tuple]) -> None:
        """Wipe the cream with the tool at each of ``ticks`` (pose, θ, t), in order."""
        poses, thetas, ts = zip(*ticks)
        wiped = self.geometry.wipe_many(poses, thetas, self.limb, ts)
        ys = [p.y for p in poses]
        radii = self.limb.radius(np.array(ys, dtype=float)).tolist()  # the limb's radius under the tool at each
        self._cloth_load = washcloth.wipe_many(self._cream, self.profile.washcloth, ys, wiped, radii, self._cloth_load)

    # ----------------------------------------------------------- geometry helpers
    def clearance_z(self) -> float:
        """A safe height: the tool's face 8 cm above the thickest part of the limb."""
        return self.limb.max_radius + 0.08

    def surface_z(self, y: float) -> float:
        return float(self.limb.radius(y))

    def gaps(self):
        return self.geometry.sense(self.pose, self.theta, self.limb, self.t)

    # ----------------------------------------------------------- sensors
    def read_counts(self) -> np.ndarray:
        gap, press = self.gaps()
        self._press = press
        self.seq += 1
        counts = self.cap.read(gap, press, self.t)
        for electrode, fault in self.settings.electrode_faults.items():
            i = electrode - 1
            if fault == "dead":
                counts[i] = 0.0
            elif fault == "invalid":
                counts[i] = math.nan
            elif fault == "noisy":
                counts[i] += self.rng.normal(0.0, FAULT_NOISE_COUNTS)
            elif fault == "drifting":
                counts[i] += FAULT_DRIFT_COUNTS_S * self.t
            elif fault == "unresponsive":  # the foil is off its lead: the channel reads open air whatever touches it
                counts[i] = self.cap.base[i] + self.rng.normal(0.0, self.cap.noise)
            else:
                raise ValueError(f"unknown electrode fault {fault!r}")
        return counts

    # ----------------------------------------------------------- actuators
    def motor_state(self) -> MotorState:
        m = self.profile.motors
        units = m.units_per_rev / TWO_PI
        pos = [int(round(m.open_position + m.close_direction[side] * th * units))
               for side, th in zip(("left", "right"), self.theta.tolist())]
        press = (self._press if self._press is not None else self.gaps()[1]).tolist()
        # each finger's three presses, summed in order as numpy's sum of three does
        load = [60.0 + 40000.0 * (press[0] + press[1] + press[2]), 60.0 + 40000.0 * (press[3] + press[4] + press[5])]
        return MotorState(pos[0], pos[1], load[0], load[1])

    def set_motor_goals(self, left: int, right: int) -> None:
        m = self.profile.motors
        units = m.units_per_rev / TWO_PI
        self.goal_theta = np.array(
            [(left - m.open_position) * m.close_direction["left"] / units, (right - m.open_position) * m.close_direction["right"] / units]
        )

    def command(self, pose: Pose, y_velocity: float) -> None:
        self.target = pose
        self.y_velocity = y_velocity

    # ----------------------------------------------------------- time
    def advance(self, dt: float, pose: Pose | None = None) -> None:
        """Let ``dt`` pass. ``pose``: where a robot outside the world (the emulated rig's stand-in)
        put the tool; without it the world moves the tool toward its command itself."""
        if pose is not None:
            self.pose = pose
        else:
            self._move(dt)
        if self.profile.motors is not None:
            vmax = self.profile.motors.profile_velocity * 0.229 * TWO_PI / 60.0  # rad/s
            lim = vmax * dt  # each finger's step clipped to ±vmax dt (plain floats: min/max as numpy's on two values)
            self.theta = np.array([th + min(max(goal - th, -lim), lim)
                                   for th, goal in zip(self.theta.tolist(), self.goal_theta.tolist())])
        if self.cleaning_on:
            tick = (self.pose, self.theta, self.t)
            if self._wipes is None:
                self._wipe([tick])
            else:
                self._wipes.append(tick)
                if len(self._wipes) >= WIPE_BATCH:
                    self.apply_wipes()
        self.t += dt

    def _move(self, dt: float) -> None:
        s = self.settings
        p, q = self.pose, self.target
        # the base moves toward the commanded y at |y_velocity| and stops there; 0 holds it
        y = _toward(p.y, q.y, abs(self.y_velocity) * dt) if self.y_velocity else p.y
        y = min(max(y, 0.0), self.limb.length)
        self.pose = Pose(
            y=y,
            z=_toward(p.z, q.z, s.lift_speed_m_s * dt),
            x=_toward(p.x, q.x, s.xy_speed_m_s * dt),
            alpha=_toward(p.alpha, q.alpha, 1.0 * dt),
            gamma=_toward(p.gamma, q.gamma, 1.0 * dt),
            beta=_toward(p.beta, q.beta, s.beta_speed_rad_s * dt),
        )

    def place(self, pose: Pose, theta=None) -> None:
        """Put the tool somewhere directly (calibration set-up; no wiping)."""
        self.pose = self.target = pose
        if theta is not None:
            self.theta = self.goal_theta = np.asarray(theta, float)

    def cleaning_percent(self) -> dict[str, float]:
        return {v: self.cream.percent(v) for v in ("top", "side", "bottom")}

    def reset_cream(self) -> None:
        cream = self.cream
        cream.cream[:] = cream.initial
        self._cloth_load = 0.0
        cream.new_pass()

    def new_pass(self) -> None:
        """A new trajectory starts: the washcloth's next pass."""
        self.cream.new_pass()
