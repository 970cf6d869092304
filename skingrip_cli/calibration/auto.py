"""Unattended calibration on the sim and emulated rigs: the simulated participant answers.

1. Open air, tool away from the limb: C_min (mean) and noise (SD) per electrode.
2. Tight contact: the SkinGrip's fingers close step by step until capacitance stops rising (or
   the motor current limit), with the palm pressed in; the baseline is pressed in and rocked
   across the limb so each electrode presses. C_max.
3. Thresholds where the simulated participant reports comfortable full contact: SkinGrip,
   fingers tightened from open until every finger electrode touches; C_th^{s1} (1-6), C_th^{s2}
   (7), C_th^{s3} (8) from the normalized readings. Baseline, held centrally at neutral
   orientation at comfortable pressure: C_th^r (1-6).

Everything goes through the rig's interfaces, so the emulated rig's real drivers are exercised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skingrip_cli import effectors
from skingrip_cli.calibration.checks import open_air_stats
from skingrip_cli.control.normalize import normalize
from skingrip_cli.errors import FaultError
from skingrip_cli.interfaces import Pose
from skingrip_cli.trial.loop import theta_to_goal

CONTACT_SAMPLES = 15
COMFORT_PRESS_M = 0.002  # the simulated participant's comfortable pressure
FULL_CONTACT_PRESS_M = 0.0015  # every finger electrode pressing at least this much = full contact
TIGHT_PRESS_M = 0.015  # as deep as the supervisor ever lets the tool press (max_press_m)


@dataclass(frozen=True)
class CalibrationResult:
    effector: str
    c_min: tuple[float, ...]
    c_max: tuple[float, ...]
    noise: tuple[float, ...]
    thresholds: dict  # {"s1": [6], "s2": x, "s3": x} or {"r": [6]}
    position_y_m: float


SETTLE_BASE_SPEED = 0.05  # m/s along the limb while setting up a calibration pose
BETA_TOL_RAD = 0.001
EXACT_M = 1e-9  # on the target (the sim's tool)
STOPPED_M = 1e-4  # moved less than this in a tick: stopped


def _settle(rig, pose: Pose, ticks: int = 200) -> None:
    """Send ``pose`` each tick until the tool has stopped within the profile's ``arrive_tol_m``
    of it (real steppers stop near a target, not on it; a simulated tool lands on it exactly,
    which counts at once) or ``ticks`` pass."""
    tol = rig.profile.calibration.arrive_tol_m
    last = None
    for _ in range(ticks):
        rig.robot.command(pose, SETTLE_BASE_SPEED)
        rig.advance(rig.dt)
        p = rig.robot.pose()
        err = max(abs(p.z - pose.z), abs(p.y - pose.y), abs(p.x - pose.x))
        moved = math.inf if last is None else max(abs(p.z - last.z), abs(p.y - last.y), abs(p.x - last.x))
        if abs(p.beta - pose.beta) <= BETA_TOL_RAD and (err < EXACT_M or (err <= tol and moved < STOPPED_M)):
            return
        last = p


def _collect(rig, n: int) -> np.ndarray:
    rows = []
    for _ in range(n * 4):
        s = rig.capacitance.read()
        rig.advance(rig.dt)
        if s is not None and not any(math.isnan(v) for v in s.raw):
            rows.append(s.raw)
        if len(rows) >= n:
            break
    if len(rows) < n:
        raise FaultError("calibration: the capacitance board stopped sending samples")
    return np.asarray(rows)


def set_theta(rig, theta) -> None:
    """Send both fingers to tendon angles θ = (left, right), rad from open (shared with the
    operator's calibration)."""
    m = rig.profile.motors
    rig.motors.write_goals(theta_to_goal(theta[0], "left", m), theta_to_goal(theta[1], "right", m))


TOO_TIGHT_PRESS_M = 0.005  # the simulated participant finds more than this uncomfortable


def participant_report(world, step: str) -> str:
    """What the simulated participant says about the contact they feel (``step``: ``tight`` or
    ``thresholds``), by the same rules :func:`auto_calibrate` uses to answer for them."""
    _, press = world.gaps()
    return effectors.get(world.effector).participant_report(press, step)


def _tight_report(felt) -> str:
    p = float(np.max(felt))
    if p <= 0:
        return "I don't feel anything"
    if p < 0.8 * TIGHT_PRESS_M:
        return "firmer is still fine"
    return "that is the most I can take"


def fingers_report(press, step: str) -> str:
    """The SkinGrip's fingers (electrodes 1-6) wrapped around the limb."""
    felt = press[:6]
    if step == "thresholds":
        if not np.any(felt > 0):
            return "I don't feel the fingers yet"
        if not np.all(felt >= FULL_CONTACT_PRESS_M):
            return "the fingers are not all the way around yet"
        if np.max(press) > TOO_TIGHT_PRESS_M:
            return "too tight, please loosen"
        return "comfortable, full contact"
    return _tight_report(press)


def flat_report(centre: tuple[int, ...]):
    """A flat tool: what the participant feels under the ``centre`` electrodes (0-based)."""
    idx = list(centre)

    def report(press, step: str) -> str:
        felt = press[idx]
        if step == "thresholds":
            p = float(np.mean(felt))
            if p <= 0:
                return "I don't feel the tool yet"
            if p < 0.5 * COMFORT_PRESS_M:
                return "a bit more, I barely feel it"
            if p > TOO_TIGHT_PRESS_M:
                return "too hard, please ease off"
            return "comfortable pressure"
        return _tight_report(felt)

    return report


def close_fingers_tight(rig, y_m: float, surface: float) -> np.ndarray:
    """Tight contact of the fingers: close them step by step until capacitance stops rising (or
    the motor current limit); C_max; then open them again."""
    profile = rig.profile
    theta = np.zeros(2)
    last = None
    flat = 0
    limit = profile.motors.current_limit_ma
    while theta[0] < profile.motors.theta_max_rad:
        theta = theta + 0.1
        set_theta(rig, theta)
        for _ in range(3):
            rig.advance(rig.dt)
        state = rig.motors.read_state()
        level = _collect(rig, 1)[0][:6].mean()
        if last is not None and level - last < 0.001 * last:
            flat += 1
        else:
            flat = 0
        last = level
        if flat >= 5 or max(state.current_left_ma, state.current_right_ma) >= 0.9 * limit:
            break
    c_max = _collect(rig, CONTACT_SAMPLES).mean(axis=0)
    rig.motors.open_fingers()
    for _ in range(30):
        rig.advance(rig.dt)
    return c_max


def rock_tight(rig, y_m: float, surface: float) -> np.ndarray:
    """Tight contact of a flat tool: on a round limb it presses its outer electrodes only when
    rocked across the limb, so each electrode's highest reading over a sideways sweep."""
    levels = []
    for x in (-0.02, 0.0, 0.02):
        _settle(rig, Pose(y=y_m, z=surface - TIGHT_PRESS_M, x=x))
        levels.append(_collect(rig, CONTACT_SAMPLES).mean(axis=0))
    return np.max(levels, axis=0)


def close_fingers_comfortable(rig, world, y_m: float, surface: float) -> None:
    """Comfortable full contact of the fingers: tightened from open until every finger electrode touches."""
    _settle(rig, Pose(y=y_m, z=surface - COMFORT_PRESS_M))
    theta = np.zeros(2)
    while True:
        _, press = world.gaps()
        if np.all(press[:6] >= FULL_CONTACT_PRESS_M):
            break
        if theta[0] >= rig.profile.motors.theta_max_rad:
            raise FaultError("calibration: the fingers reached their tendon limit before full contact")
        theta = theta + 0.02
        set_theta(rig, theta)
        for _ in range(2):
            rig.advance(rig.dt)


def press_comfortable(rig, world, y_m: float, surface: float) -> None:
    """Comfortable contact of a flat tool: held centrally at neutral orientation at comfortable pressure."""
    _settle(rig, Pose(y=y_m, z=surface - COMFORT_PRESS_M))


def auto_calibrate(rig, world, y_m: float) -> CalibrationResult:
    """Calibrate at ``y_m`` along the limb. ``world`` is the simulated participant's body: it says
    how firmly each electrode touches (what a person would report)."""
    profile = rig.profile
    tool = effectors.get(profile.effector)
    surface = world.surface_z(y_m)
    world.cleaning_on = False
    try:
        # 1. open air
        if profile.motors is not None:
            rig.motors.open_fingers()
        _settle(rig, Pose(y=y_m, z=world.clearance_z()))
        air = open_air_stats(_collect(rig, profile.calibration.open_air_samples), profile.calibration, rig.dt)
        if air.problems:
            raise FaultError("calibration: " + "; ".join(air.problems))
        c_min, noise = air.c_min, air.noise

        # 2. tight contact
        _settle(rig, Pose(y=y_m, z=surface + 0.004))
        _settle(rig, Pose(y=y_m, z=surface - TIGHT_PRESS_M))
        c_max = tool.tight_contact(rig, y_m, surface)

        # 3. comfortable full contact
        tool.comfortable_contact(rig, world, y_m, surface)
        thresholds = tool.thresholds_from_norm(normalize(_collect(rig, 5).mean(axis=0), c_min, c_max))
        if profile.motors is not None:
            rig.motors.open_fingers()
        _settle(rig, Pose(y=y_m, z=world.clearance_z()))
    finally:
        world.cleaning_on = True
    return CalibrationResult(profile.effector, tuple(map(float, c_min)), tuple(map(float, c_max)), tuple(map(float, noise)),
                             thresholds, y_m)
