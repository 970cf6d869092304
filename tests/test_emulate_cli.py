"""skingrip emulate: standalone emulators on ptys that the real drivers (another process) can use."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from skingrip_cli.cli.app import app
from skingrip_cli.rig.capboard import CapBoardReader
from skingrip_cli.rig.dynamixel import DynamixelTendonMotors


def start(*args):
    proc = subprocess.Popen([sys.executable, "-m", "skingrip_cli", "emulate", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    return proc


def read_json(proc, timeout=30):
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.rstrip() == "}":
            return json.loads("".join(lines))
    proc.kill()
    raise AssertionError(f"no JSON from emulate: {''.join(lines)!r} {proc.stderr.read()!r}")


def stop(proc, sig=signal.SIGINT):
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=20)
    return proc.returncode, err


def test_the_root_registers_both_commands():
    names = {c.name for c in app.registered_commands}
    assert {"emulate", "doctor"} <= names
    out = CliRunner().invoke(app, ["emulate", "--help"])
    assert out.exit_code == 0 and "--effector" in out.output


def test_emulate_serves_the_real_drivers_until_ctrl_c():
    proc = start("--json")
    try:
        doc = read_json(proc)
        assert doc["effector"] == "skingrip" and doc["capacitance"]["n_electrodes"] == 8
        cap, mot = doc["capacitance"], doc["motors"]
        assert cap["port"].startswith("/dev/") and mot["port"].startswith("/dev/")
        with CapBoardReader(cap["port"], cap["n_electrodes"], baud=cap["baud"]) as reader:
            sample = None
            deadline = time.monotonic() + 5
            while sample is None and time.monotonic() < deadline:
                sample = reader.read()
                time.sleep(0.02)
            assert sample is not None and len(sample.raw) == 8 and all(v > 0 for v in sample.raw)
        motors = DynamixelTendonMotors(mot["port"], left_id=mot["ids"]["left"], right_id=mot["ids"]["right"],
                                       baud=mot["baud"], current_limit_ma=900, profile_velocity=200)
        try:
            motors.write_goals(2300, 1800)
            deadline = time.monotonic() + 5
            state = motors.read_state()
            while (state.present_left, state.present_right) != (2300, 1800) and time.monotonic() < deadline:
                time.sleep(0.02)
                state = motors.read_state()
            assert (state.present_left, state.present_right) == (2300, 1800)
        finally:
            motors.close()
    finally:
        code, err = stop(proc)
    assert code == 0, err
    assert "Traceback" not in err and "emulators stopped" in err


def test_emulate_baseline_has_no_motors_and_stops_on_sigterm():
    proc = start("--effector", "baseline", "--json")
    try:
        doc = read_json(proc)
        assert doc["motors"] is None
        assert doc["capacitance"]["board"] == "teensy-lc" and doc["capacitance"]["n_electrodes"] == 6
    finally:
        code, err = stop(proc, signal.SIGTERM)
    assert code == 0 and "Traceback" not in err


def test_emulate_plain_output_names_the_devices():
    proc = start()
    try:
        first = proc.stdout.readline()
        second = proc.stdout.readline()
    finally:
        code, err = stop(proc)
    assert first.startswith("capacitance board (arduino-nano, 8 electrodes") and "/dev/" in first
    assert second.startswith("tendon motors (XM430-W350-T") and "/dev/" in second
    assert code == 0 and "Traceback" not in err


@pytest.mark.parametrize("args", [["--effector", "gripper"]])
def test_emulate_bad_usage_exits_2(args):
    out = subprocess.run([sys.executable, "-m", "skingrip_cli", "emulate", *args], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 2 and "Traceback" not in out.stderr
