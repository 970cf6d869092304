"""A trial on the hardware rig whose SkinGrip capacitance board is its firmware itself: the ELF
built from firmware/ (what a lab flashes) running in simavr on the emulated bench
(``skingrip emulate --robot stretch-re1 --capacitance-board firmware``), its electrodes'
capacitances from the bench's physics. Registration, calibration and the trial at a terminal, in
real time, with the real drivers and the real stretch_body.

Slow (real time, about 3 minutes): marked ``slow``; CI runs it (with the AVR toolchain and
libsimavr it installs)."""

from __future__ import annotations

import os
import sqlite3
import statistics
import sys

import pytest

from bench_support import PID, BenchProcess, _cli
from firmware_support import BUILD_AND_SIMULATE, needs
from hardware_session import ENROL, finish, no_command_outlives_its_test, register_arm_and_calibrate_skingrip, spawn  # noqa: F401
from skingrip_cli import firmware
from skingrip_cli.emulators.firmware_board import PF_PER_COUNT
from skingrip_cli.rig.board_sweep import sweep

pytestmark = pytest.mark.slow


def _counts_per_pf() -> float:
    """The firmware's counts per pF (5 MOhm), measured in the simulator alone at 20 pF."""
    (row,) = sweep(firmware.build_simulator(), firmware.build().elf, [20.0], seconds=0.55)
    return row.counts / 20.0


def test_a_trial_against_the_simulated_nano_firmware_completes_with_the_firmwares_readings(tmp_path):
    needs(*BUILD_AND_SIMULATE)
    root = tmp_path / "study"
    assert _cli("study", "init", root, "--protocol", "protocols/pilot.yaml", "--rig", "hardware").returncode == 0
    assert _cli("--study", root, "participant", "add", PID, *ENROL).returncode == 0
    bench = BenchProcess(root, tmp_path / "fleet", effectors=("skingrip",), extra=("--capacitance-board", "firmware"))
    try:
        cap = bench.doc["effectors"]["skingrip"]
        assert cap["capacitance"]["board"] == "firmware"
        r = _cli("--study", root, "devices", "set", "--effector", "skingrip", "--capacitance-port", cap["capacitance"]["port"],
                 "--motor-port", cap["motors"]["port"])
        assert r.returncode == 0, r.stderr
        cameras = [a for v, url in bench.doc["cameras"].items() for a in ("--camera", f"{v}={url}")]
        assert _cli("--study", root, "devices", "set", *cameras, "--camera-size", "640x480").returncode == 0
        env = {**os.environ, **bench.doc["robot"]["env"], "TERM": "xterm-256color", "COLUMNS": "120", "LINES": "40"}
        env.pop("NO_COLOR", None)
        hw = {"root": root, "bench": bench, "env": env, "python": sys.executable}

        bench.say("mount skingrip")
        bench.say("place arm")
        resting = bench.say("status")["counts"]["skingrip"]  # open air, as the physics has it
        register_arm_and_calibrate_skingrip(hw)

        con = sqlite3.connect(root / "study.sqlite")
        slot = con.execute("SELECT slot FROM schedule WHERE participant=? AND effector='skingrip' AND limb='arm' "
                           "ORDER BY slot LIMIT 1", (PID,)).fetchone()[0]
        bench.say("cream")
        child = spawn(hw, "run-trial", "--participant", PID, "--slot", str(slot), "--no-questionnaire", "--no-images",
                      timeout=240)
        child.expect(r"still where it was registered")
        child.sendline("y")
        assert finish(child) == 0, child.before
    finally:
        bench.stop()

    attempt_id, state = con.execute("SELECT id, status FROM attempts WHERE participant=? AND slot=?", (PID, slot)).fetchone()
    assert state == "completed"
    rows = con.execute("SELECT phase, raw_1, raw_2, raw_3, raw_4, raw_5, raw_6, raw_7, raw_8 FROM samples "
                       "WHERE attempt_id=? ORDER BY tick", (attempt_id,)).fetchall()
    assert len(rows) > 200
    # a tick with no new line is stored without readings: the simulated board keeps its own clock
    # (simulated time paced to real time in 10 ms slices), so a line now and then comes just after
    # a tick instead of before it; the supervisor allows that, and so does this, up to 5 %
    missing = [(i, r) for i, r in enumerate(rows) if None in r[1:]]
    assert len(missing) <= 0.05 * len(rows), missing[:10]
    rows = [r for r in rows if None not in r[1:]]
    # the readings are the firmware's: the physics' open air, in pF, times the firmware's counts per pF
    # (the first ticks, before the tool nears the limb)
    k = _counts_per_pf() * PF_PER_COUNT
    first = rows[:5]
    for e in range(8):
        got = statistics.median(r[1 + e] for r in first)
        assert abs(got / (k * resting[e]) - 1.0) < 0.05, (e, got, k * resting[e])
    # and they rise as the fingers close on the limb: each electrode's highest well above its open air
    for e in range(6):
        assert max(r[1 + e] for r in rows) > 1.5 * statistics.median(r[1 + e] for r in first), e
