"""A third end effector is one record plus its profile: register a toy tool (a rigid flat tool
with two electrodes and a one-gain controller) and run a sim trial with it through the same
library path a study's trials take (enrol, --auto calibration, run_trial, stored samples)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict

from skingrip_cli import effectors
from skingrip_cli.calibration import auto
from skingrip_cli.effectors import Effector, Threshold
from skingrip_cli.effectors.geometry import BaselineGeometry
from skingrip_cli.export.samples import sample_columns
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import load_profile
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import attempts as A
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study
from skingrip_cli.usecases.calibration import calibrate_auto
from skingrip_cli.usecases.trial import run_trial

# ------------------------------------------------------------------ the toy tool's record


class ToyGains(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)
    K_z: float


@dataclass(frozen=True)
class ToyState:
    phase: str
    z: float


@dataclass(frozen=True)
class ToyControl:
    K_z: float
    step_m: float


def toy_step(state: ToyState, c_norm: np.ndarray, th: np.ndarray, gains: ToyControl) -> ToyState:
    """Lower until either electrode reaches its threshold, then hold the mean reading at the mean threshold."""
    if state.phase == "approach":
        if np.all(c_norm < th):
            return replace(state, z=state.z - gains.step_m)
        return replace(state, phase="cleaning")
    return replace(state, z=state.z + gains.K_z * float(np.mean(c_norm) - np.mean(th)))


class ToyGeometry(BaselineGeometry):
    """The baseline's flat face with two electrodes, 1 cm either side of its centre."""

    n = 2

    def __init__(self):
        super().__init__()
        self._u = np.array([0.010, -0.010])  # across the limb
        self._v = np.zeros(2)  # along it


TOY = Effector(
    name="toy",
    display_name="Toy tool",
    short_name="toy",
    colour="#2ca02c",
    roles=("grid", "grid"),
    roles_message="a toy profile has 2 grid electrodes",
    motors=False,
    gains_type=ToyGains,
    gains_message="a toy profile needs K_z",
    gains=lambda profile: ToyControl(profile.control.gains.K_z, profile.control.step_m),
    threshold_keys=(Threshold("t", (0, 1), "C_th^t: toy electrode"),),
    controller_thresholds=lambda t: np.asarray(t["t"], float),
    start=lambda z0: ToyState("approach", z0),
    step=toy_step,
    pose=lambda state, y, beta: Pose(y=y, z=state.z, beta=beta),
    theta=lambda state: None,
    retract=lambda state, backoff_m: ToyState("retract", state.z + backoff_m),
    sample_columns=(),
    participant_report=auto.flat_report((0, 1)),
    tight_contact=auto.rock_tight,
    comfortable_contact=auto.press_comfortable,
    geometry=lambda profile: ToyGeometry(),
    small_electrodes=(),
    sensor_key=2,
    margin_m=ToyGeometry.half_length,
    profiles_dir=Path(__file__).parent / "profiles",
)


@pytest.fixture
def toy():
    effectors.register(TOY)
    yield TOY
    effectors.unregister(TOY.name)


def _toy_protocol(tmp_path) -> Path:
    """The pilot protocol with the toy tool in the SkinGrip's place."""
    text = protocol_path("pilot").read_text()
    old = "  skingrip:\n    label: SkinGrip (soft two-finger gripper)\n    profile: skingrip\n"
    assert old in text
    path = tmp_path / "toy-pilot.yaml"
    path.write_text(text.replace(old, "  toy:\n    label: Toy flat tool (tests)\n    profile: toy\n"))
    return path


# ------------------------------------------------------------------ tests


def test_the_toy_profile_validates_only_while_its_tool_is_registered(toy):
    profile = load_profile("toy")
    assert profile.effector == "toy" and profile.n_electrodes == 2
    assert isinstance(profile.control.gains, ToyGains) and profile.control.gains.K_z == 0.002
    assert "toy" in effectors.names()
    effectors.unregister("toy")
    with pytest.raises(Exception, match="'skingrip' or 'baseline'"):
        load_profile(Path(__file__).parent / "profiles" / "toy.yaml")


def test_a_sim_trial_with_the_toy_tool(toy, tmp_path):
    study = init_study(tmp_path / "study", load_protocol(_toy_protocol(tmp_path)), seed=11)
    try:
        sp = simulated_participant("P01", 1, 11)
        P.enroll(study, "P01", P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
                 [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
        cal = calibrate_auto(study, "P01", "toy")
        assert set(cal.thresholds) == {"t"} and len(cal.thresholds["t"]) == 2 and len(cal.c_min) == 2
        assert all(0 < v < 1 for v in cal.thresholds["t"])

        slot = study.conn.execute(
            "SELECT slot FROM schedule WHERE participant='P01' AND effector='toy' ORDER BY slot LIMIT 1").fetchone()[0]
        r = run_trial(study, "P01", slot, reason="test: the toy tool's slot out of the planned order")
        assert r.status == "completed", r.reason
        assert r.effector == "toy" and r.cleaning["top"] > 20  # it wiped the top of the arm
        rows = A.read_samples(study, r.attempt_id)
        assert rows and sorted({row["trajectory"] for row in rows}) == [1, 2]
        assert {"approach", "cleaning", "retract"} <= {row["phase"] for row in rows}
        for row in rows:
            assert row["raw_1"] is not None and row["raw_2"] is not None
            assert all(row[f"raw_{i}"] is None and row[f"norm_{i}"] is None for i in range(3, 9))
            assert row["theta_left"] is None and row["motor_goal_left"] is None
        cleaning = [row for row in rows if row["phase"] == "cleaning"]
        # the contact law holds the tool on the skin: the readings sit near the thresholds
        mean_norm = np.mean([(row["norm_1"] + row["norm_2"]) / 2 for row in cleaning])
        assert math.isclose(mean_norm, float(np.mean(cal.thresholds["t"])), abs_tol=0.2)
    finally:
        study.close()
    names = [c.name for c in sample_columns("toy", 2)]
    assert "raw_2" in names and "raw_3" not in names and "theta_left" not in names
