"""Hardware and tuning profiles (YAML): electrodes, boards, motors, gains, step sizes, safety limits.

Everything rig- and tuning-specific lives here, never in code, so nobody's safety depends on
reading the code.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Literal, Sequence

from pydantic import BaseModel, ConfigDict, Field, PlainValidator, field_validator, model_validator

from skingrip_cli import effectors, resources, yamlfile
from skingrip_cli.errors import ConfigError
from skingrip_cli.yamlfile import FieldError

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
Unit = Annotated[float, Field(gt=0, le=1)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Electrode(_Strict):
    index: Annotated[int, Field(ge=1, le=16)]
    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]
    role: Literal["finger", "inner", "grid"]
    """finger: SkinGrip electrodes 1-6 (C_th^{s1}); inner: 7 and 8 (C_th^{s2}, C_th^{s3}); grid: baseline 1-6."""


class CapacitanceBoard(_Strict):
    board: Literal["arduino-nano", "teensy-lc"]
    port: Annotated[str, Field(min_length=1)]
    baud: Annotated[int, Field(ge=1200, le=4_000_000)]
    line_format: Literal["skingrip-v1", "capsense-tsv"] = "skingrip-v1"
    rate_hz: Annotated[float, Field(gt=0, le=1000)] = 10.0
    counts_max: Annotated[int, Field(gt=0)] = 65535
    """Largest raw count the firmware can report (CapacitiveSensor sums, touchRead)."""


class MotorIds(_Strict):
    left: Annotated[int, Field(ge=0, le=252)]
    right: Annotated[int, Field(ge=0, le=252)]

    @model_validator(mode="after")
    def _distinct(self):
        if self.left == self.right:
            raise FieldError(("right",), "left and right motors need distinct IDs")
        return self


class TendonMotors(_Strict):
    model: Literal["XM430-W350-T"] = "XM430-W350-T"
    model_number: Literal[1020] = 1020
    port: Annotated[str, Field(min_length=1)]
    baud: Literal[9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000] = 57600
    protocol: Literal[2.0] = 2.0  # type: ignore[valid-type]  # pydantic checks a float literal; PEP 586 allows none
    ids: MotorIds
    operating_mode: Literal["position", "extended_position", "current_based_position"] = "current_based_position"
    spool_radius_m: Annotated[float, Field(gt=0, le=0.05)]
    """Tendon displacement = θ × spool radius."""
    open_position: Annotated[int, Field(ge=-1_048_575, le=1_048_575)]
    """Present position (motor units, 4096 per turn) of both motors with the fingers open (θ = 0)."""
    close_direction: dict[Literal["left", "right"], Literal[1, -1]]
    """+1 if a larger motor position pulls that tendon (closes the finger)."""
    theta_max_rad: Pos
    """Tendon limit: θ in [0, theta_max_rad]; 0 is open. The supervisor refuses goals outside."""
    current_limit_ma: Annotated[float, Field(gt=0, le=2300)]
    profile_velocity: Annotated[int, Field(ge=0, le=32767)] = 200
    units_per_rev: Literal[4096] = 4096
    current_unit_ma: Literal[2.69] = 2.69  # type: ignore[valid-type]  # as protocol above


class SkinGripGains(_Strict):
    K_theta: Annotated[list[Annotated[list[float], Field(min_length=6, max_length=6)]], Field(min_length=2, max_length=2)]
    """K_p^θ (2×6, rad per unit of normalized error): θ_t = θ_{t-1} + K_p^θ e_s (eq. 1)."""
    K_s: Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]], Field(min_length=2, max_length=2)]
    """K_p^s (2×2 diagonal): [z, γ]_t = [z, γ]_{t-1} + K_p^s [z_s, γ_s] (eq. 2); z in m, γ in rad."""


class BaselineGains(_Strict):
    K_r: Annotated[list[Annotated[list[float], Field(min_length=4, max_length=4)]], Field(min_length=4, max_length=4)]
    """K_p^r (4×4 diagonal): [x, z, α, γ]_t = [x, z, α, γ]_{t-1} + K_p^r [x_r, z_r, α_r, γ_r] (eq. 3)."""


def _gains(v):
    """A ``gains:`` mapping as the registered effector's gains model whose keys it uses (the
    first registered tool's when none match), so errors name only that kind's keys."""
    tools = effectors.all_effectors()
    kinds = [t.gains_type for t in tools]
    if isinstance(v, tuple(kinds)):
        return v
    if isinstance(v, dict):
        kind = next((k for k in kinds if set(v) & set(k.model_fields)), kinds[0])
        return kind.model_validate(v)
    return kinds[0].model_validate(v)


class Control(_Strict):
    rate_hz: Annotated[float, Field(gt=0, le=1000)] = 10.0
    window: Annotated[int, Field(ge=1, le=50)] = 5
    """Samples averaged before normalization (the paper: the last 5, C_{t-4:t})."""
    step_m: Annotated[float, Field(gt=0, le=0.01)] = 0.003
    """Δ_s / Δ_r: approach step along z per tick."""
    eta_s: Annotated[float, Field(gt=0, le=1)] = 0.01
    """η_s: Closure ends once ‖e_s‖ < η_s."""
    approach_max_m: Annotated[float, Field(gt=0, le=0.5)] = 0.2
    """Give up the approach (safe stop) after lowering this far without contact."""
    closure_max_s: Pos = 20.0
    theta_step_max_rad: Annotated[float, Field(gt=0, le=10)] | None = None
    """SkinGrip: the most eq. (1) may move a finger's goal in one tick (None: no limit). The
    readings it acts on are a window mean, late by about half the window: an unlimited step
    closes the fingers past full contact before the window says so."""
    gains: Annotated[BaseModel, PlainValidator(_gains)]
    """The effector's gains (its record's ``gains_type``: SkinGrip K_theta and K_s, baseline K_r)."""


class Safety(_Strict):
    tight_contact_norm: Annotated[float, Field(gt=0, le=2)] = 1.05
    """Normalized reading above which an electrode counts as pressing into the skin."""
    tight_contact_max_s: Pos = 1.5
    """Longest time any electrode may stay above tight_contact_norm."""
    stale_ticks: Annotated[int, Field(ge=1, le=50)] = 3
    """Sensor data older than this many ticks stops the trial."""
    backoff_m: Annotated[float, Field(gt=0, le=0.3)] = 0.08
    """How far the tool is backed away from the limb on a safe stop."""
    max_press_m: Annotated[float, Field(gt=0, le=0.05)] = 0.015
    """The tool may never go deeper than this below the height where the approach found the skin."""


class CalibrationLimits(_Strict):
    """The operator's calibration (``skingrip calibrate``): what the open-air and contact readings
    must meet before a calibration may be saved, and the operator's step sizes."""

    open_air_samples: Annotated[int, Field(ge=10, le=600)] = 30
    """Samples recorded in open air for C_min and the noise (30 = 3 s at 10 Hz)."""
    noise_max_counts: Pos = 8.0
    """An electrode whose open-air SD (spikes excluded) is above this is too noisy to calibrate."""
    drift_max_counts: Pos = 6.0
    """An electrode whose open-air reading changes by more than this over the window (least-squares
    slope × window duration) is drifting."""
    dead_sd_counts: NonNeg = 0.05
    """An open-air SD at or below this (a flat line) means no signal: the electrode is dead."""
    floor_counts: NonNeg = 5.0
    """An open-air mean at or below this means no signal: the electrode is dead."""
    spike_sigma: Annotated[float, Field(ge=3)] = 8.0
    """Open-air samples this many robust SDs from the median are spikes, left out of C_min and noise."""
    spikes_max_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.1
    """More spikes than this share of the open-air samples: the electrode is noisy."""
    margin_sigma: Pos = 20.0
    """C_max must exceed C_min by this many open-air noise SDs."""
    threshold_sigma: Pos = 3.0
    """A threshold must lie this many noise SDs above C_min (and below C_max): C_th in (0, 1)."""
    jog_z_m: Annotated[float, Field(gt=0, le=0.01)] = 0.001
    """↑/↓ move the tool this far along the approach axis; PgUp/PgDn five times as far."""
    jog_x_m: Annotated[float, Field(gt=0, le=0.02)] = 0.005
    """←/→ slide the baseline tool this far across the limb (rocking it over the electrodes)."""
    rock_max_m: Annotated[float, Field(gt=0, le=0.1)] = 0.03
    """How far across the limb the baseline tool may be slid from the centre."""
    finger_step_rad: Annotated[float, Field(gt=0, le=1)] = 0.1
    """+/- tighten or loosen both fingers by this tendon angle θ."""
    close_step_rad: Annotated[float, Field(gt=0, le=1)] = 0.1
    """Tight contact: the fingers close by this θ per tick until capacitance stops rising."""
    plateau_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.01
    """Capacitance has stopped rising once the finger electrodes' mean rose by less than this share
    of its rise above C_min over the last ``plateau_ticks`` ticks."""
    plateau_ticks: Annotated[int, Field(ge=2, le=50)] = 5
    current_stop_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.75
    """Closing (and tightening with +) stops once a motor draws this share of its current limit."""
    hold_samples: Annotated[int, Field(ge=1, le=100)] = 10
    """Tight contact is held this many samples after the fingers stop closing, then they open."""
    arrive_tol_m: Annotated[float, Field(gt=0, le=0.01)] = 0.001
    """The tool has arrived once within this of where it was sent."""

    @model_validator(mode="after")
    def _ordered(self):
        if not self.dead_sd_counts < self.noise_max_counts:
            raise ValueError("dead_sd_counts must be below noise_max_counts")
        return self


class Washcloth(_Strict):
    """The simulator's washcloth and foam on the tool (skingrip_cli/sim/washcloth.py, docs/rigs.md
    "Simulated cleaning"). Omitted: the bare geometry wipes."""

    drape_m: Annotated[float, Field(ge=0, le=0.2)] = 0.0  # cloth dragged on the skin past the contact's edges
    drape_strength: Annotated[float, Field(ge=0, le=1)] = 0.0  # its wiping strength at the edge, share of the edge's
    foam_press_m: Annotated[float, Field(gt=0, le=1)] | None = None  # foam compression at which its grip nears full; None: linear
    capacity_cm2: Annotated[float, Field(gt=0)] | None = None  # cream load that halves what the cloth takes up; None: unlimited


class Profile(_Strict):
    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]*$")]
    effector: str
    """A registered end effector (:mod:`skingrip_cli.effectors`): ``skingrip`` or ``baseline``."""
    electrodes: Annotated[list[Electrode], Field(min_length=1, max_length=16)]
    capacitance: CapacitanceBoard
    motors: TendonMotors | None = None
    control: Control
    safety: Safety = Safety()
    calibration: CalibrationLimits = CalibrationLimits()
    washcloth: Washcloth | None = None

    @field_validator("effector")
    @classmethod
    def _registered(cls, name: str) -> str:
        known = effectors.names()
        if name not in known:
            listed = [repr(n) for n in known]
            raise ValueError("Input should be " + (", ".join(listed[:-1]) + " or " if len(listed) > 1 else "") + listed[-1])
        return name

    @model_validator(mode="after")
    def _consistent(self):
        for i, e in enumerate(self.electrodes):
            if e.index != i + 1:
                raise FieldError(("electrodes", i, "index"), f"electrodes must be numbered 1..N in order: expected {i + 1}")
        tool = effectors.get(self.effector)
        _check_roles([e.role for e in self.electrodes], list(tool.roles), tool.roles_message)
        if tool.motors and self.motors is None:
            raise FieldError(("motors",), f"a {tool.name} profile needs its tendon motors")
        if not tool.motors and self.motors is not None:
            raise FieldError(("motors",), f"the {tool.name} tool has no tendon motors")
        if not isinstance(self.control.gains, tool.gains_type):
            raise FieldError(("control", "gains"), tool.gains_message)
        return self

    @property
    def n_electrodes(self) -> int:
        return len(self.electrodes)


def _check_roles(roles: Sequence[str], expected: Sequence[str], message: str) -> None:
    """Point at the first electrode whose role is wrong, else at the list (wrong count)."""
    for i, (got, want) in enumerate(zip(roles, expected)):
        if got != want:
            raise FieldError(("electrodes", i, "role"), f"{message}; electrode {i + 1} must be {want!r}")
    if len(roles) != len(expected):
        raise FieldError(("electrodes",), f"{message}; this one has {len(roles)}")


class Range(_Strict):
    min: float
    max: float

    @model_validator(mode="after")
    def _ordered(self):
        if not self.min < self.max:
            raise FieldError(("max",), "min must be below max")
        return self


class RobotProfile(_Strict):
    """The Stretch RE1 mobile manipulator (profiles/stretch-re1.yaml)."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]*$")]
    model: Literal["stretch-re1"]
    base_speed_max_m_s: Annotated[float, Field(gt=0, le=0.3)] = 0.1
    """stretch_body caps translate_by at 0.1 m/s unless the robot is stowed."""
    lift_m: Range
    arm_m: Range
    wrist_roll_rad: Range
    wrist_yaw_rad: Range
    beta_rad: Range
    """β, the tool's rotation around the limb."""
    lift_speed_m_s: Pos = 0.05
    arm_speed_m_s: Pos = 0.05
    end_of_arm_tool: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")] = "tool_stretch_dex_wrist"
    """The stretch_body end-of-arm tool the mount needs (robot params ``robot.tool``)."""
    wrist_joints: list[Literal["wrist_yaw", "wrist_pitch", "wrist_roll"]] = ["wrist_yaw", "wrist_pitch", "wrist_roll"]
    """The end-of-arm joints the tool is moved with; a robot without one is refused."""
    pitch_down_rad: Annotated[float, Field(ge=-3.2, le=3.2)] = -1.1
    """wrist_pitch that points the tool straight down at the limb, in stretch_body's convention
    (0 horizontal, -pi/2 down): -pi/2 for a straight mount, above it for a mount angled down."""
    gamma_max_rad: Annotated[float, Field(gt=0, le=1.0)] = 0.35
    """Room for the roll gamma (about the limb's direction) that every planned beta must leave
    both ways within the wrist's pitch range (checked before a trial); beyond it the pitch
    target is clipped to the joint's range and noted."""
    far_side_yaw_rad: Annotated[float, Field(ge=-3.2, le=4.5)] = 3.1416
    """wrist_yaw that turns the tool back toward the robot to reach the far side of the limb (beta < 0)."""
    tool_length_m: NonNeg = 0.10
    """From the wrist pitch axis to the centre of the tool's contact face."""
    base_step_max_m: Annotated[float, Field(gt=0, le=0.01)] = 0.01
    """Largest translate_by increment: a process that dies leaves at most this much base motion to run."""
    base_tracking_error_max_m: Pos = 0.03
    """Largest allowed gap between the commanded and the measured base position along the limb."""
    lift_tolerance_m: Pos = 0.005
    arm_tolerance_m: Pos = 0.005
    wrist_tolerance_rad: Pos = 0.05
    """How close a joint must come to its target to count as arrived (what the hardware reaches)."""
    motion_timeout_s: Pos = 20.0
    """Longest a positioning move (to the trial start, back to clearance) may take."""


def _resolve(name_or_path: str, kind: str) -> Path:
    """The shipped profile of that name or the path, else a registered tool's profile of that name."""
    path = resources.shipped(name_or_path, kind)
    if not path.exists():
        for folder in effectors.profile_dirs():
            if (folder / f"{name_or_path}.yaml").is_file():
                return folder / f"{name_or_path}.yaml"
    return path


@functools.lru_cache(maxsize=16)
def _parse(raw: bytes, path: Path):
    return yamlfile.parse(raw, path)


def _load(path: Path):
    """(data, lines) of a profile file. Every trial loads its profile and the YAML parse is
    what costs (~5 ms), so it is cached on the file's bytes; validation still builds a fresh
    model each time (it copies, never shares or changes the cached data)."""
    try:
        raw = path.read_bytes()
    except OSError:
        yamlfile.load(path)  # raises the ConfigError that says why
        raise
    data, lines, _ = _parse(raw, path)
    return data, lines


def load_profile(name_or_path: str | Path) -> Profile:
    """A tool profile by name (``skingrip``) from the shipped profiles, or by path."""
    path = _resolve(str(name_or_path), "profiles")
    data, lines = _load(path)
    return yamlfile.validate(Profile, data, lines, path)


def load_robot_profile(name_or_path: str | Path = "stretch-re1") -> RobotProfile:
    path = _resolve(str(name_or_path), "profiles")
    data, lines = _load(path)
    return yamlfile.validate(RobotProfile, data, lines, path)


def validate_any(path: str | Path):
    """Validate a profile file, choosing the model from its ``model:``/``effector:`` key."""
    data, lines, _ = yamlfile.load(path)
    if "model" in data and "effector" not in data:
        return yamlfile.validate(RobotProfile, data, lines, path)
    if "effector" not in data:
        raise ConfigError(path, [(yamlfile.line_of(lines, ()), "effector", "required key is missing (skingrip or baseline)")])
    return yamlfile.validate(Profile, data, lines, path)
