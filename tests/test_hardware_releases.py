"""A whole pilot session on the hardware rig for each stretch_body release, each in its own study
and bench (tests/hardware_session.py): in a module of its own, so that no other bench is running
beside it (the drills' bench of tests/test_hardware_rig.py is stopped at that module's end).

Slow (real time, about 5 minutes each): marked ``slow``."""

from __future__ import annotations

import subprocess

import pytest

from hardware_session import hardware_study, no_command_outlives_its_test, pilot_session  # noqa: F401
from stretch_venvs import EVERY_RELEASE

pytestmark = pytest.mark.slow

RUNS = [("0.6.8", "two interpreters")] + ([("0.5.7", "one environment"), ("0.6.8", "one environment"),
                                           ("0.7.31", "two interpreters")] if EVERY_RELEASE else [])
"""The pilot session beyond the installed stretch_body's (tests/test_hardware_rig.py's): each release in
the tool's environment ("one environment"), or in the robot's own Python beside a tool whose
environment has no stretch_body ("two interpreters", ``devices set --robot-python``). The
default test command runs the robot as a lab most often has it (about 5 minutes each); CI runs
them all. (0.5.7 under two interpreters: its doctor, tests/test_stretch_versions.py.)"""


@pytest.mark.parametrize("release,layout", RUNS)
def test_a_pilot_session_completes_on_each_stretch_body_release(tmp_path, releases, release, layout):
    from stretch_venvs import robot_only_venv, tool_only_venv

    if layout == "one environment":
        python, robot_python = releases(release), None
    else:
        python, robot_python = tool_only_venv(tmp_path), robot_only_venv(tmp_path, release)
        assert subprocess.run([python, "-c", "import stretch_body"], capture_output=True).returncode != 0
        assert subprocess.run([robot_python, "-c", "import pydantic"], capture_output=True).returncode != 0
    hw = hardware_study(tmp_path, python, release, robot_python)
    try:
        assert hw["bench"].doc["robot"]["stretch_body_layout"] == release
        doctor = subprocess.run([python, "-m", "skingrip_cli", "--study", str(hw["root"]), "doctor"], capture_output=True,
                                text=True, env=hw["env"], timeout=180)
        assert doctor.returncode == 0, doctor.stdout + doctor.stderr
        [robot] = [line for line in doctor.stdout.splitlines() if "Stretch RE1 robot" in line]
        assert f"stretch_body {release} from " in robot and f"({hw['robot_python']})" in robot, robot
        trials = pilot_session(hw)  # the robot events of every attempt name the release and interpreter
    finally:
        hw["bench"].stop()
    assert [t["slot"] for t in trials] == ["1", "2", "3", "4"]
