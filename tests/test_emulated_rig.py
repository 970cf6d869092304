"""Trials and calibration on the emulated rig: the real pyserial reader, dynamixel-sdk driver and
Stretch adapter against the wire-level emulators, fed by the simulator."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import run_trial_any_order as run_trial
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import attempts as A
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study
from skingrip_cli.usecases.calibration import calibrate_auto
from skingrip_cli.usecases.study_rig import open_study_rig


@pytest.fixture()
def emulated(tmp_path):
    study = init_study(tmp_path / "study", load_protocol(protocol_path("pilot")), rig="emulated", seed=11)
    sp = simulated_participant("P01", 1, 11)
    P.enroll(study, "P01", P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
             [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
    yield study
    study.close()


def test_calibrate_and_run_both_effectors_on_the_emulated_rig(emulated):
    for effector in ("skingrip", "baseline"):
        cal = calibrate_auto(emulated, "P01", effector)
        assert cal.rig == "emulated"
    opened_rigs = []

    def keep(*args, **kw):  # the study's own rig, kept to look at its emulators afterwards
        rig = open_study_rig(*args, **kw)
        opened_rigs.append(rig)
        return rig

    for slot in (1, 3):
        r = run_trial(emulated, "P01", slot, open_rig=keep)
        assert r.status == "completed", r.reason
        att = A.attempt(emulated, r.attempt_id)
        assert att["rig"] == "emulated"
        rows = A.read_samples(emulated, r.attempt_id)
        rig = opened_rigs[-1]
        assert len(opened_rigs) == (1 if slot == 1 else 2)
        if r.effector == "skingrip":
            # every tick's present positions came back through a sync read of the real driver
            seen = rig.devices_report.bus_instructions  # what reached the bus, as it stopped
            assert seen["sync_read"] >= len(rows)
            # and only that one: the tick's read back is also what shows the physics that the bus
            # took the goals (EmulatedRig.advance makes no round trip of its own then)
            assert seen["sync_read"] <= len(rows) + 2, (seen, len(rows))
            assert seen["sync_write"] >= len(rows)
            presents = [(row["motor_present_left"], row["motor_present_right"]) for row in rows]
            assert all(isinstance(v, int) for pair in presents for v in pair)
            assert len(set(presents)) > 20  # they moved with the fingers
            m = rig.profile.motors
            assert max(abs(row["motor_present_left"] - m.open_position) for row in rows) > 1000
        else:
            assert rig.bus is None
        assert sorted({row["trajectory"] for row in rows}) == ([1, 2] if r.effector == "skingrip" else [1, 2, 3])
        # the board's integer counts crossed the pty through the real reader
        assert all(float(row["raw_1"]).is_integer() for row in rows)
        assert rig.capacitance.reader.garbage_lines == 0


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "skingrip_cli", *map(str, args)], capture_output=True, text=True, timeout=120, env=env)


def test_doctor_passes_on_the_emulated_rig(emulated):
    r = _cli("--study", emulated.root, "doctor", "--sensor-seconds", "1", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["ok"] and "emulated" in doc["target"]
    parts = {c["part"].split(" /dev")[0] for c in doc["checks"]}
    assert {"capacitance board (arduino-nano)", "capacitance board (teensy-lc)", "tendon motors (U2D2)", "Stretch RE1 robot"} <= parts


def test_doctor_names_every_missing_part_on_a_hardware_study(tmp_path):
    import os

    init_study(tmp_path / "hw", load_protocol(protocol_path("pilot")), rig="hardware", seed=1).close()
    env = {k: v for k, v in os.environ.items() if not k.startswith("HELLO_FLEET")}
    r = _cli("--study", tmp_path / "hw", "doctor", env=env)
    assert r.returncode == 1
    assert "Traceback" not in r.stdout + r.stderr
    for part in ("/dev/ttyUSB0", "/dev/ttyUSB1", "/dev/ttyACM0", "Stretch RE1 robot"):
        assert part in r.stdout
    assert r.stdout.count("FAIL") >= 4


@pytest.mark.sim_study  # the demo's whole simulated participants, each rig opening its devices' process
def test_demo_on_the_emulated_rig(tmp_path):
    r = _cli("demo", "--rig", "emulated", "--participants", "1", "--out", tmp_path / "d")
    assert r.returncode == 0, r.stderr
    assert "on the emulated rig" in r.stdout
    import sqlite3

    con = sqlite3.connect(tmp_path / "d" / "study.sqlite")
    assert con.execute("SELECT DISTINCT rig, status FROM attempts").fetchall() == [("emulated", "completed")]
    assert (tmp_path / "d" / "export" / "summary" / "summary.json").is_file()
