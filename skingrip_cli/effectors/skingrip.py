"""SkinGrip: two tendon-driven soft fingers (electrodes 1-6) on a palm (7, 8), Algorithm 1."""

from __future__ import annotations

import numpy as np

from skingrip_cli.calibration import auto
from skingrip_cli.control import skingrip as S
from skingrip_cli.effectors import Effector, Threshold
from skingrip_cli.effectors.geometry import SkinGripGeometry
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import SkinGripGains

MOTOR_COLUMNS = ("theta_left", "theta_right", "motor_goal_left", "motor_goal_right", "motor_present_left",
                 "motor_present_right", "motor_current_left_ma", "motor_current_right_ma")


def _thresholds(t: dict) -> S.Thresholds:
    return S.Thresholds(tuple(t["s1"]), float(t["s2"]), float(t["s3"]))


def _pose(state: S.State, y: float, beta: float) -> Pose:
    return Pose(y=y, z=state.z, gamma=state.gamma, beta=beta)


def _retract(state: S.State, backoff_m: float) -> S.State:
    return S.State("retract", np.zeros(2), state.z + backoff_m, state.gamma, state.e_norm)


SKINGRIP = Effector(
    name="skingrip",
    display_name="SkinGrip (Ours)",
    short_name="SkinGrip",
    colour="#1f77b4",
    roles=("finger",) * 6 + ("inner",) * 2,
    roles_message="a skingrip profile has 8 electrodes: 6 finger (1-6) then 2 inner (7, 8)",
    motors=True,
    gains_type=SkinGripGains,
    gains_message="a skingrip profile needs K_theta and K_s",
    gains=S.gains_from_profile,
    threshold_keys=(
        Threshold("s1", (0, 1, 2, 3, 4, 5), "C_th^{s1}: SkinGrip finger electrode"),
        Threshold("s2", (6,), "C_th^{s2}: SkinGrip left inner electrode 7"),
        Threshold("s3", (7,), "C_th^{s3}: SkinGrip right inner electrode 8"),
    ),
    controller_thresholds=_thresholds,
    start=S.start,
    step=S.step,
    pose=_pose,
    theta=lambda state: state.theta,
    retract=_retract,
    sample_columns=MOTOR_COLUMNS,
    participant_report=auto.fingers_report,
    tight_contact=auto.close_fingers_tight,
    comfortable_contact=auto.close_fingers_comfortable,
    geometry=lambda profile: SkinGripGeometry(profile.motors.spool_radius_m),
    small_electrodes=(6, 7),
    sensor_key=0,
    margin_m=SkinGripGeometry.finger_width / 2,
    wipe_pattern="wrap",
)
