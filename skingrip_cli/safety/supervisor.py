"""Rules the supervisor checks every tick, between the controllers and the rig.

The controllers' outputs reach the rig only through :meth:`Supervisor.check`; any rule that
fails names the reason, and the runner makes the safe stop (stop the robot, open the fingers,
back the tool away, record why, keep every sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Hardware Error Status bits (XM430, address 70)
HW_ERROR_BITS = {0: "input voltage", 2: "overheating", 3: "motor encoder", 4: "electrical shock", 5: "overload"}


def decode_hardware_error(value: int) -> list[str]:
    return [name for bit, name in HW_ERROR_BITS.items() if value & (1 << bit)]


@dataclass(frozen=True)
class Limits:
    theta_max: float | None  # rad; tendon limits are [0, theta_max]
    current_limit_ma: float | None
    tight_norm: float
    tight_ticks: int
    stale_ticks: int
    z_min: float  # the tool may not go below this (m, approach coordinate)
    max_press: float = 0.015  # below the height where the approach first found the skin
    approach_max: float = 0.2  # m lowered without finding the skin
    closure_max_ticks: int = 300  # Closure must reach ||e_s|| < eta_s within this many ticks

    @classmethod
    def from_profile(cls, profile, z_min: float) -> "Limits":
        m = profile.motors
        s = profile.safety
        rate = profile.control.rate_hz
        return cls(
            theta_max=m.theta_max_rad if m else None,
            current_limit_ma=m.current_limit_ma if m else None,
            tight_norm=s.tight_contact_norm,
            tight_ticks=max(1, int(round(s.tight_contact_max_s * rate))),
            stale_ticks=s.stale_ticks,
            z_min=z_min,
            max_press=s.max_press_m,
            approach_max=profile.control.approach_max_m,
            closure_max_ticks=max(1, int(round(profile.control.closure_max_s * rate))),
        )


class Supervisor:
    def __init__(self, limits: Limits):
        self.limits = limits
        self.stale = 0
        self.tight = 0
        self.contact_z: float | None = None  # where the approach found the skin

    def touched(self, z: float) -> None:
        """The approach ended at ``z``: from now on the tool may press at most ``max_press`` deeper."""
        if self.contact_z is None:
            self.contact_z = z

    def sensor(self, got_sample: bool, raw) -> str | None:
        """Sensor freshness and validity."""
        if got_sample and raw is not None and not any(math.isnan(v) for v in raw):
            self.stale = 0
            return None
        self.stale += 1
        if self.stale >= self.limits.stale_ticks:
            return f"sensor data stale for {self.stale} ticks (limit {self.limits.stale_ticks})"
        return None

    def contact(self, c_norm) -> str | None:
        """Any electrode pressing above the tight-contact limit for too long."""
        if c_norm is None or not np.nanmax(c_norm, initial=-np.inf) > self.limits.tight_norm:
            self.tight = 0
            return None
        over = np.nonzero(c_norm > self.limits.tight_norm)[0]
        if len(over):
            self.tight += 1
            if self.tight >= self.limits.tight_ticks:
                names = ", ".join(str(i + 1) for i in over)
                return f"electrode {names} above the tight-contact limit {self.limits.tight_norm:g} for {self.tight} ticks"
        else:
            self.tight = 0
        return None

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

    def progress(self, phase: str, z_start: float, z: float, phase_ticks: int) -> str | None:
        """Approach and Closure must end: no endless lowering, no endless squeezing."""
        L = self.limits
        if phase == "approach" and z_start - z > L.approach_max:
            return f"approach lowered the tool {(z_start - z) * 100:.0f} cm without reaching its contact threshold (limit {L.approach_max * 100:.0f} cm)"
        if phase == "closure" and phase_ticks > L.closure_max_ticks:
            return f"closure did not reach ||e_s|| < eta_s within {L.closure_max_ticks} ticks"
        return None

    def motors(self, state) -> str | None:
        if state is None:
            return None
        for side, err in (("left", state.hardware_error_left), ("right", state.hardware_error_right)):
            if err:
                return f"{side} motor hardware error: {', '.join(decode_hardware_error(err)) or hex(err)}"
        L = self.limits
        if L.current_limit_ma is not None:
            for side, cur in (("left", state.current_left_ma), ("right", state.current_right_ma)):
                if abs(cur) > L.current_limit_ma:
                    return f"{side} motor current {abs(cur):.0f} mA above the limit {L.current_limit_ma:g} mA"
        return None
