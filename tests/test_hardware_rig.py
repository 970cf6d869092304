"""The hardware rig end to end: a ``--rig hardware`` study whose devices are the emulated bench
(``skingrip emulate --robot stretch-re1``), driven by the real drivers and the real, unmodified
stretch_body, in real time: doctor, the operator's registration and calibration at a
pseudo-terminal, a whole pilot session, the export, and Ctrl-C / kill -9 mid-trial.

Slow (real time, about 5 minutes): marked ``slow``; CI runs it."""

from __future__ import annotations

import csv
import json
import os
import signal
import sqlite3
import time

import pexpect
import pytest

from bench_support import PID, _cli
from calibration_helpers import DOWN
from hardware_session import (  # noqa: F401
    ENROL,
    PGDN,
    baseline_calibration,
    enter_until,
    finish,
    hardware_study,
    no_command_outlives_its_test,
    pilot_session,
    register_at_terminal,
    skingrip_calibration,
    spawn,
    wait,
)
from safety_support import real_time_permitted
from terminal import words

pytestmark = pytest.mark.slow

@pytest.fixture(scope="module")
def hw(tmp_path_factory):
    hw = hardware_study(tmp_path_factory.mktemp("hardware"))
    try:
        yield hw
    finally:
        hw["bench"].stop()


def test_doctor_names_every_device_and_the_dex_wrist(hw):
    r = _cli("--study", hw["root"], "doctor", env=hw["env"])
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    for d in hw["bench"].doc["effectors"].values():
        assert d["capacitance"]["port"] in out
        if d["motors"]:
            assert d["motors"]["port"] in out
    [robot] = [line for line in out.splitlines() if "Stretch RE1 robot" in line]
    assert robot.startswith("PASS") and "end of arm tool_stretch_dex_wrist" in robot, robot
    assert all(j in robot for j in ("wrist_yaw", "wrist_pitch", "wrist_roll")), robot
    assert "0 failed" in out and "Traceback" not in r.stderr


def test_the_operator_registers_and_calibrates_then_a_session_completes_every_slot(hw):
    trials = pilot_session(hw)
    hw["trials"] = trials

    # the same participant on the sim rig: the simulated participant calibrates, the same plan runs
    sim = hw["base"] / "sim"
    assert _cli("study", "init", sim, "--protocol", "protocols/pilot.yaml", "--rig", "sim").returncode == 0
    assert _cli("--study", sim, "participant", "add", PID, *ENROL).returncode == 0
    assert _cli("--study", sim, "session", "--participant", PID, "--auto").returncode == 0
    assert _cli("--study", sim, "export", "--out", hw["base"] / "sim-export", "--no-plots").returncode == 0
    sim_trials = {t["slot"]: t for t in csv.DictReader(open(hw["base"] / "sim-export" / "trials.csv")) if t["counted"] == "true"}
    for t in trials:
        s = sim_trials[t["slot"]]
        assert (t["effector"], t["limb"]) == (s["effector"], s["limb"])
        assert abs(float(t["cleaning_mean"]) - float(s["cleaning_mean"])) <= CLEANING_AGREES[t["effector"]], (t, s)


CLEANING_AGREES = {"skingrip": 5.0, "baseline": 10.0}
"""How far (points) a slot's cleaning on the bench may be from the sim rig's. The baseline
finds the skin by descending 3 mm a tick until its electrodes read contact, from where the
registration says the limb is: the operator's registration on the bench is a mm or two from
the sim's exact frame, so the tick that reads contact lands anywhere in a 3 mm window, and the
baseline's cleaning follows that depth. Measured over three runs of this test: contact at 22.9
and 20.7 mm against the sim's 22.0, cleaning on the arm 61.0, 67.1 and 68.6 against 61.7 (the
sim trial given the bench's own thresholds: 61.7 again). SkinGrip's closed loop holds its
contact: within 2.2 points in the same runs."""


def _trial_in_a_terminal(hw, slot):
    bench = hw["bench"]
    row = sqlite3.connect(hw["root"] / "study.sqlite").execute(
        "SELECT effector, limb FROM schedule WHERE participant=? AND slot=?", (PID, slot)).fetchone()
    bench.say(f"mount {row[0]}")
    bench.say(f"place {row[1]}")
    bench.say("cream")
    child = spawn(hw, "run-trial", "--participant", PID, "--slot", str(slot), "--no-questionnaire", "--no-images", timeout=120)
    child.expect_exact(f"Protocol deviation: {PID} slot {slot} already completed")  # the session ran every slot
    child.expect_exact("Reason (recorded; Enter gives none and stops): ")
    child.sendline("fault drill on the emulated bench")
    child.expect(r"still where it was registered")
    child.sendline("y")
    child.expect(r"trajectory #1", timeout=120)
    return child


def _attempts(hw, slot):
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    con.row_factory = sqlite3.Row
    return con.execute("SELECT * FROM attempts WHERE participant=? AND slot=? ORDER BY attempt", (PID, slot)).fetchall()


def _quiet_since(motion: dict, t: float) -> list[str]:
    """Joints and motors that moved after ``t``."""
    return [k for k, last in motion["last_move"].items() if last > t]


def _children(pid: int, module: str) -> list[int]:
    """Processes whose parent is ``pid`` running ``python -m module``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if ppid == pid and module.encode() in argv:
            out.append(int(entry))
    return out


def test_ctrl_c_during_a_hardware_trial(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    child = _trial_in_a_terminal(hw, 1)
    wait(child, 2.0)  # approaching the limb: the lift is moving
    child.sendintr()
    assert finish(child) == 130
    last = _attempts(hw, 1)[-1]
    assert last["status"] == "aborted" and last["abort_reason"] == "operator abort (Ctrl-C)"
    st = hw["bench"].say("status")
    assert not st["runstop"]
    time.sleep(1.0)
    t = time.monotonic()
    time.sleep(1.5)
    assert _quiet_since(hw["bench"].say("motion"), t) == []  # holding: nothing drifts or rolls
    fingers = hw["bench"].say("status")["tendon_motors"]
    assert fingers and all(abs(m["present"] - 2048) <= 30 for m in fingers.values()), fingers  # open


def test_kill_9_during_a_hardware_trial(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    child = _trial_in_a_terminal(hw, 2)
    child.expect("closure", timeout=60)  # the fingers are closing on the limb: the tendon motors are moving
    wait(child, 0.5)
    [robot_process] = _children(child.pid, "skingrip_cli.rig.stretch_process")  # stretch_body in its own
    # the ticks run at real-time priority where the system lets them (HardwareRig.ticking)
    assert os.sched_getscheduler(child.pid) == (os.SCHED_FIFO if real_time_permitted() else os.SCHED_OTHER)
    os.kill(child.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    child.close(force=True)
    time.sleep(2.5)
    moved = _quiet_since(hw["bench"].say("motion"), t_kill + 1.0)
    assert moved == [], f"still moving more than 1 s after kill -9: {moved}"
    assert not os.path.exists(f"/proc/{robot_process}"), "the robot's process outlived the trial's"
    with pytest.raises(ProcessLookupError):  # stretch_body's collision worker too (it would keep the boards' ports)
        os.killpg(robot_process, 0)
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    aid = con.execute("SELECT id FROM attempts WHERE participant=? AND slot=2 ORDER BY attempt DESC LIMIT 1", (PID,)).fetchone()[0]
    ticks = [r[0] for r in con.execute("SELECT tick FROM samples WHERE attempt_id=? ORDER BY tick", (aid,))]
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) > 10  # every committed tick kept
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"

    # the next session notices: the interrupted attempt, its draft incident, the tool on the limb, the back-away first
    bench = hw["bench"]
    lift_left = bench.say("status")["joints"]["lift_m"]
    attempt = _attempts(hw, 2)[-1]["attempt"]
    child = spawn(hw, "session", "--participant", PID, timeout=120)
    child.expect(words(rf"Slot 2 attempt {attempt} was interrupted: the process ended during the trial; draft incident \d+ is open"))
    child.expect(words(rf"Careful: slot 2 attempt {attempt} \(\w+ on P01's \w+, started [^)]+\) did not end with the tool "
                       r"measured away from the limb"))  # wrapped to the terminal, between words
    child.expect(words(r"Back the tool away from the limb now \(the fingers open, the tool rises; the robot moves\)\? "
                       r"\[y = yes, n = leave it where it is\]"))
    child.sendline("y")
    child.expect(r"The robot stopped, (the fingers opened, )?the tool backed away\.", timeout=60)
    # every slot is done: the session offers what is open (the draft incidents: later), or a slot (stop)
    while (i := child.expect([words(r"\[c = complete it, d = dismiss it, l = later\]"),
                              words(r"\[y = yes, n = stop the session\]"), pexpect.EOF], timeout=60)) != 2:
        child.sendline("l" if i == 0 else "n")
    assert finish(child) == 0
    st = bench.say("status")
    assert st["joints"]["lift_m"] > lift_left + 0.07  # measured on the bench: the tool rose by backoff_m
    fingers = st["tendon_motors"]
    assert not fingers or all(abs(m["present"] - 2048) <= 30 for m in fingers.values()), fingers  # open
    assert _attempts(hw, 2)[-1]["status"] == "interrupted"
    [(desc,)] = con.execute("SELECT description FROM incidents WHERE slot=2 AND attempt=? AND source='interrupted'", (attempt,))
    assert "the tool may have been left on the participant" in desc
    assert not (hw["root"] / ".tool-near-limb.json").exists()


def test_a_wrong_port_is_refused_before_anything_is_written(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    real = hw["bench"].doc["effectors"]["skingrip"]["capacitance"]["port"]
    before = len(_attempts(hw, 1))
    assert _cli("--study", hw["root"], "devices", "set", "--effector", "skingrip", "--capacitance-port",
                "/dev/ttyUSB-not-here").returncode == 0
    try:
        r = _cli("--study", hw["root"], "run-trial", "--participant", PID, "--slot", "1", "--no-questionnaire", "--no-images",
                 "--reason", "wrong-port drill", env=hw["env"])
    finally:
        assert _cli("--study", hw["root"], "devices", "set", "--effector", "skingrip", "--capacitance-port", real).returncode == 0
    assert r.returncode == 1, r.stderr
    [line] = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert "/dev/ttyUSB-not-here" in line and "skingrip devices show" in line and "nothing was recorded" in line
    assert "Traceback" not in r.stderr
    assert len(_attempts(hw, 1)) == before


def test_a_runstop_holds_the_tool_until_the_operator_releases_it_and_asks(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    bench = hw["bench"]
    child = _trial_in_a_terminal(hw, 3)
    wait(child, 2.0)
    bench.say("runstop press")
    child.expect("ABORTED", timeout=30)
    child.expect(words("The runstop is pressed: the robot holds where it is"))
    child.expect(words(r"Back the tool away from the limb now \(the fingers open, the tool rises; the robot moves\)\? "
                       r"\[y = yes, n = leave it where it is\]"))
    lift_held = bench.say("status")["joints"]["lift_m"]
    child.sendline("y")  # not yet released: refused, asked again
    child.expect("the runstop is still pressed")
    child.expect(words(r"Back the tool away from the limb now"))
    assert bench.say("status")["joints"]["lift_m"] == pytest.approx(lift_held, abs=1e-4)  # nothing was replayed
    bench.say("runstop release")
    child.sendline("y")
    child.expect(r"The robot stopped, (the fingers opened, )?the tool backed away\.", timeout=60)  # measured: it rose by backoff_m
    assert finish(child) == 1  # a safety stop
    last = _attempts(hw, 3)[-1]
    assert last["status"] == "aborted" and "runstop" in last["abort_reason"]
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    kinds = [k for (k,) in con.execute("SELECT kind FROM events WHERE attempt_id=? ORDER BY id", (last["id"],))]
    assert kinds[-1] == "back_away"
    report = json.loads(con.execute("SELECT detail FROM events WHERE attempt_id=? AND kind='back_away'", (last["id"],)).fetchone()[0])
    assert report["back_away"] == "ok" and report["z_after_m"] - report["z_before_m"] == pytest.approx(0.08, abs=0.005)
    assert bench.say("status")["joints"]["lift_m"] > lift_held + 0.07


def test_a_runstop_pressed_before_a_trial_refuses_it_and_writes_nothing(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    bench = hw["bench"]
    before = len(_attempts(hw, 4))
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    incidents = con.execute("SELECT COUNT(*) FROM incidents").fetchone()[0]
    bench.say("runstop press")
    try:
        r = _cli("--study", hw["root"], "run-trial", "--participant", PID, "--slot", "4", "--no-questionnaire",
                 "--reason", "test: a runstop before the trial", env=hw["env"])
    finally:
        bench.say("runstop release")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "runstop is pressed: release it" in r.stderr and "Traceback" not in r.stderr
    assert "Back the tool away" not in r.stdout + r.stderr  # nothing moved: nothing to back away
    assert len(_attempts(hw, 4)) == before
    assert con.execute("SELECT COUNT(*) FROM incidents").fetchone()[0] == incidents


def _baseline_calibration_at_tight_contact(hw, reason: str):
    """A baseline calibration again on the bench's arm (a deviation: ``reason``), through open air
    to tight contact, the tool resting on the limb."""
    hw["bench"].say("mount baseline")
    hw["bench"].say("place arm")
    child = spawn(hw, "calibrate", "--participant", PID, "--effector", "baseline", "--reason", reason, timeout=90)
    child.expect("Press Enter to record open air")
    enter_until(child, "Recording open air")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The tool rests on the limb, centred")
    return child


def test_a_discarded_calibration_backs_the_tool_away_on_the_bench(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    bench = hw["bench"]
    child = _baseline_calibration_at_tight_contact(hw, "test: discarded")
    child.send(DOWN * 15)  # pressed in to the limit
    child.expect(r'Simulated participant says: "[^"]+"', timeout=10)  # on the bench the screen hears the participant
    wait(child, 3.0)
    pressed = bench.say("status")["joints"]["lift_m"]
    child.send("q")
    child.expect(r"quit without saving anything\? y: quit")
    child.send("y")
    child.expect(r"discarded by the operator; nothing was saved\. The robot stopped, the tool backed away", timeout=60)
    assert finish(child) == 130
    assert bench.say("status")["joints"]["lift_m"] > pressed + 0.07  # measured on the bench: off the limb
    assert not (hw["root"] / ".tool-near-limb.json").exists()


def test_ctrl_c_in_a_calibration_and_q_in_a_registration_back_the_tool_away_on_the_bench(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    bench = hw["bench"]
    child = _baseline_calibration_at_tight_contact(hw, "test: Ctrl-C")
    child.send(DOWN * 10)
    wait(child, 3.0)
    pressed = bench.say("status")["joints"]["lift_m"]
    child.sendintr()
    child.expect(words(r"interrupted \(Ctrl-C\): the robot stopped, the tool backed away; nothing was saved"), timeout=60)
    assert finish(child) == 130
    assert bench.say("status")["joints"]["lift_m"] > pressed + 0.07

    con = sqlite3.connect(hw["root"] / "study.sqlite")
    registrations = con.execute("SELECT COUNT(*) FROM registrations").fetchone()[0]
    child = spawn(hw, "register", "--participant", PID, "--limb", "arm", "--effector", "baseline", timeout=90)
    child.expect("Jog the tool")
    for _ in range(4):
        child.send(PGDN)  # 20 mm toward the skin
        wait(child, 0.1)
    wait(child, 2.0)
    lowered = bench.say("status")["joints"]["lift_m"]
    child.send("q")
    child.expect(words(r"registration quit: nothing was saved; the robot stopped, the tool backed away"), timeout=60)
    assert finish(child) == 130
    assert bench.say("status")["joints"]["lift_m"] > lowered + 0.07
    assert con.execute("SELECT COUNT(*) FROM registrations").fetchone()[0] == registrations
    assert not (hw["root"] / ".tool-near-limb.json").exists()


def test_a_capacitance_board_lost_in_a_calibration_backs_the_tool_away_on_the_bench(hw):
    """Next to last: the baseline's board stays unplugged (a new cable is a new port). The tool
    pressed into the limb when the board goes: the safe stop still raises it, measured."""
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    bench = hw["bench"]
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    saved = con.execute("SELECT COUNT(*) FROM calibrations").fetchone()[0]
    child = _baseline_calibration_at_tight_contact(hw, "test: board lost")
    child.send(DOWN * 15)
    wait(child, 3.0)
    pressed = bench.say("status")["joints"]["lift_m"]
    bench.say("unplug baseline-capacitance")
    child.expect(words(r"the robot stopped, the tool backed away"), timeout=60)
    assert finish(child) not in (0, None)
    assert bench.say("status")["joints"]["lift_m"] > pressed + 0.07  # measured on the bench: off the limb
    assert not (hw["root"] / ".tool-near-limb.json").exists()
    assert con.execute("SELECT COUNT(*) FROM calibrations").fetchone()[0] == saved  # nothing saved


def test_a_bench_gone_mid_trial_is_reported_as_the_tool_maybe_on_the_participant(hw):
    """Last: it kills the bench. Its boards, the robot's with them, vanish mid-trial: the record
    and the screen say the tool may still be on the participant, never that it backed away."""
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    child = _trial_in_a_terminal(hw, 1)
    child.expect("cleaning", timeout=90)
    hw["bench"].kill()
    child.expect("ABORTED", timeout=60)
    child.expect(words("THE TOOL MAY STILL BE ON THE PARTICIPANT"), timeout=60)  # wrapped between words
    child.expect(words(r"Back the tool away from the limb now"), timeout=60)
    child.sendline("n")
    assert finish(child) == 1
    last = _attempts(hw, 1)[-1]
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    report = json.loads(con.execute("SELECT detail FROM events WHERE attempt_id=? AND kind='safe_stop_report'",
                                    (last["id"],)).fetchone()[0])
    assert report["back_away"] != "ok" and report["robot_stop"] != "ok", report
    [(desc,)] = con.execute("SELECT description FROM incidents WHERE slot=1 AND attempt=? AND status='draft'", (last["attempt"],))
    assert "the tool may still be on the participant" in desc
    assert (hw["root"] / ".tool-near-limb.json").exists()  # the next command will ask first
