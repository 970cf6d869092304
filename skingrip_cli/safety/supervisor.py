"""Rules the supervisor checks every tick, between the controllers and the rig.

The controllers' outputs reach the rig only after the supervisor's rules pass; any rule that
fails names the reason, and the runner makes the safe stop (stop the robot, open the fingers,
back the tool away, record why, keep every sample). Each tick the runner checks, in order:
:meth:`Supervisor.sensor` (fresh, valid capacitance), :meth:`Supervisor.contact` (tight contact,
saturated electrodes), :meth:`Supervisor.progress` (approach depth, closure time),
:meth:`Supervisor.command` (tendon limits, approach floor, press depth), :meth:`Supervisor.robot`
(runstop) and :meth:`Supervisor.motors` (hardware error, current). Errors the rig raises
(SensorDisconnected, MotorCommError, MotorFault) and the operator's abort stop the trial as well.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from skingrip_cli.dynamixel_facts import decode_hardware_error

TIGHT_CONTACT = "tight-contact"
MOTOR_CURRENT = "motor current"


def grip_stop(reason: str | None) -> bool:
    """True if a trial's stop came from the grip itself: tight contact, or the fingers' motor
    current at its limit. Calibrating on the limb being washed is the usual remedy."""
    if not reason:
        return False
    return f"above the {TIGHT_CONTACT} limit" in reason or f"{MOTOR_CURRENT} " in reason


@dataclass(frozen=True)
class Limits:
    theta_max: float | None  # rad; tendon limits are [0, theta_max]
    current_limit_ma: float | None
    tight_norm: float
    tight_ticks: int
    stale_ticks: int
    z_min: float  # the tool may not go below this (m, approach coordinate)
    max_press: float = 0.015  # below the height where the approach first found the skin
    saturation_norm: float = 3.0
    """A single reading this far above C_max (normalized with C_min, C_max) is no contact the
    calibration knows: a saturated or shorted electrode, or pressing far harder than full contact."""
    saturation_ticks: int = 2  # such readings in a row stop at once (one is tolerated as a spike)
    counts_max: float | None = None  # the board's largest count: a reading there is saturated
    approach_max: float | None = None  # m the approach may lower the tool without finding the skin
    closure_max_ticks: int | None = None  # ticks Closure may take to reach full contact

    @classmethod
    def from_profile(cls, profile, z_min: float) -> "Limits":
        m = profile.motors
        s = profile.safety
        c = profile.control
        rate = c.rate_hz
        return cls(
            theta_max=m.theta_max_rad if m else None,
            current_limit_ma=m.current_limit_ma if m else None,
            tight_norm=s.tight_contact_norm,
            tight_ticks=max(1, int(round(s.tight_contact_max_s * rate))),
            stale_ticks=s.stale_ticks,
            z_min=z_min,
            max_press=s.max_press_m,
            counts_max=float(profile.capacitance.counts_max),
            approach_max=c.approach_max_m,
            closure_max_ticks=max(1, int(round(c.closure_max_s * rate))),
        )


def _floats(values) -> tuple[float, ...]:
    return tuple(np.asarray(values, float).tolist())


def _divide(n: float, d: float) -> float:
    """n / d as numpy divides floats: ±inf (or NaN for 0/0) when d is 0."""
    if d != 0.0:
        return n / d
    if n == 0.0 or math.isnan(n):
        return math.nan
    return math.copysign(math.inf, n) * math.copysign(1.0, d)


def _nan_to_num(v: float) -> float:
    """np.nan_to_num of one float: NaN -> 0, ±inf -> the largest finite float of that sign."""
    if math.isnan(v):
        return 0.0
    if math.isinf(v):
        return math.copysign(sys.float_info.max, v)
    return v


class Supervisor:
    """``c_min``/``c_max``: the calibration, for the saturation ceiling on single readings."""

    def __init__(self, limits: Limits, c_min=None, c_max=None):
        self.limits = limits
        self.stale = 0
        self.invalid = 0  # of the stale ticks, how many had a sample with invalid (NaN) readings
        self.tight = 0
        self.saturated = 0
        self.contact_z: float | None = None  # where the approach found the skin
        self.z0: float | None = None  # where the approach started
        self.closure_ticks = 0
        self.c_min = None if c_min is None else _floats(c_min)
        self.c_max = None if c_max is None else _floats(c_max)

    def touched(self, z: float) -> None:
        """The approach ended at ``z``: from now on the tool may press at most ``max_press`` deeper."""
        if self.contact_z is None:
            self.contact_z = z

    def sensor(self, got_sample: bool, raw) -> str | None:
        """Sensor freshness and validity: ``stale_ticks`` ticks in a row without a sample, or with a
        sample holding invalid (NaN) readings, stop the trial; fewer are tolerated."""
        if got_sample and raw is not None and not any(math.isnan(v) for v in raw):
            self.stale = 0
            self.invalid = 0
            return None
        self.stale += 1
        if got_sample and raw is not None:
            self.invalid += 1
        if self.stale >= self.limits.stale_ticks:
            if self.invalid == self.stale:
                return f"sensor readings invalid for {self.stale} ticks in a row (limit {self.limits.stale_ticks})"
            if self.invalid:
                return (f"sensor data stale or invalid for {self.stale} ticks in a row ({self.invalid} invalid; "
                        f"limit {self.limits.stale_ticks})")
            return f"sensor data stale for {self.stale} ticks: no new sample (limit {self.limits.stale_ticks})"
        return None

    def saturation(self, raw) -> str | None:
        """A reading far above C_max (or at the board's ceiling) on ``saturation_ticks`` samples in a
        row: the tight-contact rule's hard ceiling, which does not wait ``tight_contact_max_s``."""
        L = self.limits
        if raw is None:
            return None
        x = [float(v) for v in raw]
        c_min, c_max = self.c_min, self.c_max
        cal = list(zip(c_min, c_max)) if c_min is not None and c_max is not None and len(c_min) == len(x) else None
        first = None
        for i, v in enumerate(x):
            if cal is not None:
                lo, hi = cal[i]
                span, lift = hi - lo, v - lo
                q = lift / span if span else _divide(lift, span)
                if (q if math.isfinite(q) else _nan_to_num(q)) > L.saturation_norm:
                    first = i
                    break
            if L.counts_max is not None and (v if math.isfinite(v) else _nan_to_num(v)) >= L.counts_max:
                first = i
                break
        if first is None:
            self.saturated = 0
            return None
        self.saturated += 1
        if self.saturated >= L.saturation_ticks:
            i = first
            return (f"electrode {i + 1} saturated: it reads {x[i]:.0f} counts, far above its calibrated C_max "
                    f"{'' if c_max is None else f'{c_max[i]:.0f} '}for {self.saturated} samples "
                    "(tight contact cannot be excluded)")
        return None

    def contact(self, c_norm, raw=None) -> str | None:
        """Any electrode pressing above the tight-contact limit for too long; with ``raw``, also
        single readings far above C_max (:meth:`saturation`)."""
        why = self.saturation(raw)
        if why:
            return why
        if c_norm is None:
            return None
        values = c_norm.tolist() if isinstance(c_norm, np.ndarray) else list(c_norm)
        if all(math.isnan(v) for v in values):
            return None
        over = [i for i, v in enumerate(values) if v > self.limits.tight_norm]
        if over:
            self.tight += 1
            if self.tight >= self.limits.tight_ticks:
                names = ", ".join(str(i + 1) for i in over)
                return f"electrode {names} above the {TIGHT_CONTACT} limit {self.limits.tight_norm:g} for {self.tight} ticks"
        else:
            self.tight = 0
        return None

    def progress(self, phase: str, z: float) -> str | None:
        """The profile's limits on the phases: the approach may lower the tool at most
        ``approach_max_m`` without finding the skin; Closure may last at most ``closure_max_s``."""
        L = self.limits
        if phase == "approach":
            if self.z0 is None:
                self.z0 = z
            if L.approach_max is not None and math.isfinite(z) and self.z0 - z > L.approach_max + 1e-9:
                return (f"the approach lowered the tool {100 * (self.z0 - z):.0f} cm without finding the skin "
                        f"(limit {100 * L.approach_max:.0f} cm)")
        elif phase == "closure":
            self.closure_ticks += 1
            if L.closure_max_ticks is not None and self.closure_ticks > L.closure_max_ticks:
                return f"Closure did not reach full contact within {L.closure_max_ticks} ticks"
        return None

    def robot(self, runstopped: bool) -> str | None:
        return "robot runstop pressed" if runstopped else None

    def command(self, theta, z: float) -> str | None:
        """The controller's command: tendon limits and the approach floor."""
        L = self.limits
        if theta is not None and L.theta_max is not None:
            for side, th in zip(("left", "right"), theta):
                if not (0.0 - 1e-9 <= th <= L.theta_max) or not math.isfinite(th):
                    return f"{side} motor goal θ = {th:.3f} rad outside the tendon limits [0, {L.theta_max:g}]"
        if not math.isfinite(z) or z < L.z_min:
            return f"tool commanded to z = {z:.3f} m, below the approach floor {L.z_min:.3f} m"
        if self.contact_z is not None and z < self.contact_z - L.max_press:
            depth = (self.contact_z - z) * 1000
            return f"tool commanded {depth:.0f} mm below where it touched the skin (limit {L.max_press * 1000:.0f} mm)"
        return None

    def motors(self, state) -> str | None:
        if state is None:
            return None
        for side, err in (("left", state.hardware_error_left), ("right", state.hardware_error_right)):
            if err:
                names = ", ".join(name.replace("_", " ") for name in decode_hardware_error(err))
                return f"{side} motor hardware error: {names or hex(err)}"
        L = self.limits
        if L.current_limit_ma is not None:
            for side, cur in (("left", state.current_left_ma), ("right", state.current_right_ma)):
                if abs(cur) > L.current_limit_ma:
                    return f"{side} {MOTOR_CURRENT} {abs(cur):.0f} mA above the limit {L.current_limit_ma:g} mA"
        return None
