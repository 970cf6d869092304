"""The baseline: a flat rigid tool with a 2×3 electrode grid on its face, Algorithm 2."""

from __future__ import annotations

import numpy as np

from skingrip_cli.calibration import auto
from skingrip_cli.control import baseline as B
from skingrip_cli.effectors import Effector, Threshold
from skingrip_cli.effectors.geometry import BaselineGeometry
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import BaselineGains


def _pose(state: B.State, y: float, beta: float) -> Pose:
    return Pose(y=y, z=state.z, x=state.x, alpha=state.alpha, gamma=state.gamma, beta=beta)


def _retract(state: B.State, backoff_m: float) -> B.State:
    return B.State("retract", state.x, state.z + backoff_m, state.alpha, state.gamma)


BASELINE = Effector(
    name="baseline",
    display_name="Baseline",
    short_name="baseline",
    colour="#ff7f0e",
    roles=("grid",) * 6,
    roles_message="a baseline profile has 6 grid electrodes",
    motors=False,
    gains_type=BaselineGains,
    gains_message="a baseline profile needs K_r",
    gains=B.gains_from_profile,
    threshold_keys=(Threshold("r", (0, 1, 2, 3, 4, 5), "C_th^r: baseline electrode"),),
    controller_thresholds=lambda t: np.asarray(t["r"], float),
    start=B.start,
    step=B.step,
    pose=_pose,
    theta=lambda state: None,
    retract=_retract,
    sample_columns=(),
    participant_report=auto.flat_report((1, 4)),  # the middle electrodes, under the centre of the tool
    tight_contact=auto.rock_tight,
    comfortable_contact=auto.press_comfortable,
    geometry=lambda profile: BaselineGeometry(),
    small_electrodes=(),
    sensor_key=1,
    margin_m=BaselineGeometry.half_length,
)
