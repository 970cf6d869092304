"""The fleet directory stretch_body reads at import: ``$HELLO_FLEET_PATH/$HELLO_FLEET_ID/``.

stretch_body robot_params.py RobotParams (the same in 0.4.33, 0.5.7, 0.6.8 and 0.7.31) (class body, so at import) reads
``stretch_configuration_params.yaml`` and ``stretch_user_params.yaml`` there and exits the process
if either is missing; the model (``robot.model_name``) selects ``robot_params_RE1V0.nominal_params``,
``robot.tool`` the end-of-arm; then configuration, then user params override the nominal ones
(hello_utils.overwrite_dict). device.py Device creates ``$HELLO_FLEET_PATH/log/stretch_body_logger``
(via hello_utils.get_stretch_directory) at import.

The configuration here is what robot_params_RE1V0.configuration_params_template holds for a real
RE1 (serial numbers, batch, calibrated ranges, zero ticks, baud 115200), plus what a migrated RE1
configuration file carries that the template leaves to calibration: the stepper serial numbers,
the contact-model defaults (``contact_models.effort_pct.contact_thresh_default``, which
prismatic_joint.py PrismaticJoint.contact_thresh_to_motor_current needs and the nominal params
lack; a migrated file has them *instead of* the legacy ``contact_thresh_N`` /
``contact_thresh_max_N`` / ``homing_force_N``, whose presence makes every move exit the process,
hello_utils.check_deprecated_contact_model_prismatic_joint / _base), and every ``usb_name``
pointed at the emulator's ptys. Beside them, :data:`~skingrip_cli.bench_marker.MARKER_FILE`
(stretch_body never reads it): how the tool knows this robot is emulated, never study data.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from skingrip_cli.bench_marker import write_marker
from skingrip_cli.stretch_facts import DEX_WRIST_PARAMS_MODULE, needs_tool_share

BATCH_NAME = "Guthrie"


def configuration_params(fleet_id: str, ports: dict[str, str], *, dex_wrist: bool) -> dict:
    tool = "tool_stretch_dex_wrist" if dex_wrist else "tool_stretch_gripper"
    wrist, head = ports["hello-dynamixel-wrist"], ports["hello-dynamixel-head"]
    serial = fleet_id.split("-")[-1]
    cfg: dict = {
        "robot": {
            "batch_name": BATCH_NAME,
            "serial_no": fleet_id,
            "model_name": "RE1V0",
            "tool": tool,
            "d435i": {"serial_no": "NA"},
        },
        "arm": {
            "usb_name": ports["hello-motor-arm"],
            "i_feedforward": 0,
            "range_m": [0.0, 0.52],
            "contact_models": {"effort_pct": {"contact_thresh_default": [-45.0, 45.0],
                                              "contact_thresh_homing": [-45.0, 45.0]}},
        },
        "lift": {
            "usb_name": ports["hello-motor-lift"],
            "i_feedforward": 0.54,
            "range_m": [0.0, 1.10],
            "contact_models": {"effort_pct": {"contact_thresh_default": [-69.0, 69.0],
                                              "contact_thresh_homing": [-69.0, 69.0]}},
        },
        "base": {
            "usb_name_left_wheel": ports["hello-motor-left-wheel"],
            "usb_name_right_wheel": ports["hello-motor-right-wheel"],
            "wheel_separation_m": 0.3153,
        },
        "pimu": {
            "usb_name": ports["hello-pimu"],
            "config": {
                "cliff_zero": [0.0, 0.0, 0.0, 0.0],
                "gyro_zero_offsets": [0.0, 0.0, 0.0],
                "gravity_vector_scale": 1.0,
                "mag_offsets": [0.0, 0.0, 0.0],
                "mag_softiron_matrix": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                "rate_gyro_vector_scale": 1.0,
            },
        },
        "wacc": {"usb_name": ports["hello-wacc"], "config": {"accel_gravity_scale": 1.0}},
        "head": {"usb_name": head, "baud": 115200},
        "head_pan": {"usb_name": head, "range_t": [0, 3827], "zero_t": 1165, "baud": 115200,
                     "use_multiturn": 0, "use_pos_current_ctrl": 0},
        "head_tilt": {"usb_name": head, "range_t": [1775, 3150], "zero_t": 2048, "baud": 115200},
        "end_of_arm": {"usb_name": wrist, "baud": 115200},
        "wrist_yaw": {"usb_name": wrist, "range_t": [0, 9340], "zero_t": 7175, "baud": 115200},
        "stretch_gripper": {"usb_name": wrist, "range_t": [0, 8022], "zero_t": 5212, "baud": 115200},
        tool: {"usb_name": wrist, "baud": 115200},
    }
    if dex_wrist:
        cfg["wrist_pitch"] = {"usb_name": wrist}
        cfg["wrist_roll"] = {"usb_name": wrist}
    for i, board in enumerate(("hello-motor-arm", "hello-motor-lift", "hello-motor-left-wheel", "hello-motor-right-wheel")):
        cfg[board] = {"serial_no": f"{serial}{i:02d}-EMU"}
    return cfg


def user_params(*, dex_wrist: bool = True, stretch_body: tuple[int, int, int] = (0, 7, 31)) -> dict:
    """robot_params_RE1V0.user_params_template, plus: no background collision process model needs;
    and, for a Dex Wrist under stretch_body before 0.7, the line Hello Robot's Dex Wrist installer
    (stretch_tool_share) adds there, which is where that release takes ``tool_stretch_dex_wrist``
    and its wrist_pitch / wrist_roll joints from (skingrip_cli.stretch_facts)."""
    doc: dict = {"robot": {"use_collision_manager": 0}}
    if dex_wrist and needs_tool_share(stretch_body):
        doc["params"] = [DEX_WRIST_PARAMS_MODULE]
    return doc


def write_fleet(root_dir: Path, fleet_id: str, ports: dict[str, str], *, dex_wrist: bool,
                stretch_body: tuple[int, int, int] = (0, 7, 31)) -> Path:
    """The fleet directory as a robot running ``stretch_body`` (a version) has it: the same two
    files in every release from 0.4 to 0.7 (robot_params.py RobotParams reads both in each);
    only where the Dex Wrist comes from differs (:func:`user_params`)."""
    fleet_dir = Path(root_dir) / fleet_id
    (fleet_dir / "calibration_steppers").mkdir(parents=True, exist_ok=True)
    (Path(root_dir) / "log" / "stretch_body_logger").mkdir(parents=True, exist_ok=True)
    header_cfg = "#Parameters that are specific to this robot\n#Do not edit, instead edit stretch_user_params.yaml\n"
    header_user = "#User parameters\n#You can override nominal settings here\n"
    (fleet_dir / "stretch_configuration_params.yaml").write_text(
        header_cfg + yaml.safe_dump(configuration_params(fleet_id, ports, dex_wrist=dex_wrist), sort_keys=True))
    (fleet_dir / "stretch_user_params.yaml").write_text(header_user + yaml.safe_dump(
        user_params(dex_wrist=dex_wrist, stretch_body=stretch_body), sort_keys=True))
    write_marker(fleet_dir, {"written_by": "skingrip's emulated Stretch boards", "fleet_id": fleet_id})
    return fleet_dir
