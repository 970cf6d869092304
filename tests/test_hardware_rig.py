"""The hardware rig end to end: a ``--rig hardware`` study whose devices are the emulated bench
(``skingrip emulate --robot stretch-re1``), driven by the real drivers and the real, unmodified
stretch_body, in real time: doctor, the operator's registration and calibration at a
pseudo-terminal, a whole pilot session, the export, and Ctrl-C / kill -9 mid-trial.

Slow (real time, about 5 minutes): marked ``slow``; CI runs it."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time

import pexpect
import pytest

from bench_support import PID, BenchProcess, _cli, point_at
from calibration_helpers import DOWN, LEFT, RIGHT
from safety_support import real_time_permitted
from skingrip_cli import stretch_facts
from stretch_venvs import EVERY_RELEASE
from terminal import Terminal, words

pytestmark = pytest.mark.slow

ENROL = ["--age", "40", "--sex", "f", "--weight", "70", "--height", "170", "--arm-length", "55", "--arm-diameters",
         "6,7,8,9,10", "--leg-length", "40", "--leg-diameters", "8,9,10,11,12", "--no-prompt"]
HOME, END, PGDN = "\x1b[H", "\x1b[F", "\x1b[6~"


def _hardware_study(base, python=sys.executable, release=None, robot_python=None):
    """A pilot ``--rig hardware`` study with P01 enrolled and the bench pointed at (what the
    README says to paste), its tool run by ``python``, the bench in ``release``'s layout, the
    robot's process on ``robot_python`` (``devices set --robot-python``) when given. Stop
    ``["bench"]`` when done."""
    root = base / "study"
    assert _cli("study", "init", root, "--protocol", "protocols/pilot.yaml", "--rig", "hardware").returncode == 0
    assert _cli("--study", root, "participant", "add", PID, *ENROL).returncode == 0
    bench = BenchProcess(root, base / "fleet", extra=("--stretch-body", release) if release else ())
    try:
        env = {**point_at(root, bench), "TERM": "xterm-256color", "COLUMNS": "120", "LINES": "40"}
        env.pop("NO_COLOR", None)
        if robot_python:
            r = _cli("--study", root, "devices", "set", "--robot-python", robot_python)
            assert r.returncode == 0, r.stderr
    except BaseException:
        bench.stop()
        raise
    return {"root": root, "bench": bench, "env": env, "base": base, "python": python,
            "release": release or stretch_facts.installed_version(),
            "robot_python": robot_python or python}


@pytest.fixture(scope="module")
def hw(tmp_path_factory):
    hw = _hardware_study(tmp_path_factory.mktemp("hardware"))
    try:
        yield hw
    finally:
        hw["bench"].stop()


_SPAWNED: list = []
"""The operator commands a test started (pexpect children), ended after it whatever it did."""


@pytest.fixture(autouse=True)
def _no_command_outlives_its_test():
    """A test that fails mid-dialogue leaves its command blocked on a terminal nobody reads, its
    robot process holding the robot's lock: every later test of the module would then find the
    robot taken. After each test, what is still alive is killed with its process group; its robot
    process (a group of its own) sees its parent gone, stops the robot and lets the lock go, as
    after any kill -9 (the kill -9 test's own check), given a few seconds for it."""
    yield
    killed = False
    while _SPAWNED:
        child = _SPAWNED.pop()
        if child.isalive():
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.close(force=True)
            killed = True
    if killed:
        time.sleep(5.0)


def _spawn(hw, *args, timeout=60):
    child = Terminal(hw["python"], ["-m", "skingrip_cli", "--study", str(hw["root"]), *args], env=hw["env"],
                          dimensions=(40, 120), encoding="utf-8", timeout=timeout)
    _SPAWNED.append(child)
    return child


def _wait(child, seconds: float) -> None:
    """Let time pass while reading the screen (a pty nobody reads would stall the program)."""
    child.expect([pexpect.TIMEOUT], timeout=seconds)


def _register_at_terminal(child, bench, limb):
    """Jog from where the bench's tool is to the limb's true start, as an operator looking at it would."""
    child.expect("Jog the tool")
    _wait(child, 0.5)
    st = bench.say("status")
    j, surface = st["joints"], st["surface_z_at_start_m"]
    dy, dx = -j["base_x_m"], 0.25 - j["arm_m"]  # the limb's start lies at base 0, its axis at arm 0.25 m
    dz = (0.6 + surface) - j["lift_m"]  # the tool's face on the top line: lift 0.6 m + the start radius
    keys = [END if dy > 0 else HOME] * round(abs(dy) / 0.005) + [RIGHT if dx > 0 else LEFT] * round(abs(dx) / 0.005)
    keys += [PGDN] * int(-dz / 0.005) + [DOWN] * round((-dz - 0.005 * int(-dz / 0.005)) / 0.001)
    for k in keys:  # one whole key at a time: a cut escape sequence would read as Esc (quit)
        child.send(k)
        _wait(child, 0.05)
    _wait(child, 5.0)  # the base, lift and arm get there
    child.send("\r")
    child.expect(words(rf"Registered {PID}'s {limb}: version \d+ \([^)]*\); then the robot stopped, (the fingers opened, )?"
                       "the tool backed away"))  # what the safe stop after the confirm measured (wrapped in session)


def _enter_until(child, pattern, tries=40):
    """Enter, again while the screen says the tool is still on its way (the robot moves to the
    calibration site in real time; the calibrator takes Enter once it has arrived)."""
    for _ in range(tries):
        child.send("\r")
        if child.expect([pattern, pexpect.TIMEOUT], timeout=0.5) == 0:
            return
    raise AssertionError(f"{pattern!r} never came")


def _take_thresholds_and_save(child):
    """The participant said it is comfortable: take the thresholds, pass the review, save (no note)."""
    child.send("\r")
    child.expect("Thresholds taken")
    child.send("\r")
    child.expect("Every check passed")
    child.expect(r"Keys: Enter save")
    child.send("\r")
    child.expect("Operator note for this version")
    child.sendline("")


COMFORTABLE = "comfortable, full contact"


def _participant_says(bench) -> str:
    return bench.say("status")["participant_says"]["thresholds"]


def _skingrip_calibration(child, bench):
    child.expect("Press Enter to record open air")
    _enter_until(child, "Recording open air")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The palm rests on the limb; the fingers are open")
    child.expect("Enter close the fingers")
    child.send(DOWN * 15)  # tight contact as deep as the supervisor ever lets a trial press (max_press_m 15 mm)
    _wait(child, 2.5)
    child.send("\r")
    child.expect("Closing the fingers step by step")
    child.expect("Tight contact recorded", timeout=90)
    child.expect(r"C_max recorded")
    child.send("\r")
    child.expect("The palm rests on the limb; tighten the fingers")
    child.send("]" * 8)  # the palm stays where tight contact left it; the fingers close onto the limb
    for _ in range(60):
        _wait(child, 0.4)
        says = _participant_says(bench)
        if says == COMFORTABLE:
            # as an operator would: let the fingers come to rest and the participant confirm. The
            # thresholds are the last 0.5 s of readings; taken while a finger still closes, they
            # hold a pattern a trial's Closure cannot reach within eta_s (a CI run's did not:
            # electrodes 4-6 at 0.79 / 0.70 / 0.70, three attempts ended at the 300-tick limit)
            _wait(child, 1.5)
            if _participant_says(bench) == COMFORTABLE:
                break
            continue
        child.send("-" if says.startswith("too tight") else "+")
    else:
        raise AssertionError("the simulated participant never reported comfortable full contact")
    _take_thresholds_and_save(child)
    child.expect(r"Saved P01 skingrip calibration version 1 \(operator, rig hardware")


def _baseline_calibration(child, bench):
    child.expect("Press Enter to record open air")
    _enter_until(child, "Recording open air")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The tool rests on the limb, centred")
    child.send(DOWN * 15)
    _wait(child, 2.5)
    for k in LEFT * 4 + RIGHT * 8 + LEFT * 4:
        child.send(k)
        _wait(child, 0.25)
    _wait(child, 1.5)
    child.send("\r")
    child.expect("Tight contact recorded", timeout=90)
    child.send("\r")
    child.expect("The tool rests centrally on the limb at neutral orientation")
    for _ in range(20):
        _wait(child, 0.8)
        if bench.say("status")["participant_says"]["thresholds"] == "comfortable pressure":
            break
        child.send(DOWN)
    else:
        raise AssertionError("the simulated participant never reported comfortable pressure")
    _take_thresholds_and_save(child)


def _finish(child) -> int:
    child.expect(pexpect.EOF, timeout=120)
    child.close()
    return child.exitstatus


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


def _pilot_session(hw):
    """What an operator does on a study day, at a terminal: register the arm, calibrate SkinGrip,
    then ``session`` through every slot (registering and calibrating what the session asks for,
    q once in the first trial's live view), then the export. Returns each slot's first completed
    trial (the export's rows)."""
    bench = hw["bench"]
    bench.say("mount skingrip")
    bench.say("place arm")
    child = _spawn(hw, "register", "--participant", PID, "--limb", "arm")
    _register_at_terminal(child, bench, "arm")
    assert _finish(child) == 0
    child = _spawn(hw, "calibrate", "--participant", PID, "--effector", "skingrip")
    _skingrip_calibration(child, bench)
    assert _finish(child) == 0

    child = _spawn(hw, "session", "--participant", PID, timeout=180)
    prompts = [
        words(r"Next: slot (\d): (\w+) on the (\w+)(?: \(attempt \d+\))?\. Apply the shaving cream.*\[y = yes, n = stop the session\]"),
        words(r"still where it was registered .*\[y = yes, r = register again \(the robot moves\), q = stop\]"),
        r"Register P01's (\w+) before its first use",
        r"Calibrate the (\w+) before its first trial",
        r"Answer \(1-7, s to skip\): ",
        words(r"Keep these images\? \[r = retake them all, k = keep\] "),
        words(r"typed cleaning scores from your own labelling now\? \[y = yes, n = no\] "),
        r"Preferred end effector",
        r"Reasons \(numbers",
        r"Own reason",
        r"every slot completed, every questionnaire answered and every view scored",
        r"ABORTED",
        r"Note for slot \d \(Enter for none\): ",
        r"Next: \w+ with the (\w+) on the (\w+)(?: \(slot \d\))?\. First, by hand:",
        words(r"Offer slot \d again as a new attempt\? \[y = yes, n = stop the session\]"),
        words(r"\[c = complete it, d = dismiss it, l = later\]"),
    ]
    screens, aborts, hands_on, gaps = [], [], [], []
    while True:
        i = child.expect(prompts, timeout=240)
        if i == 0:
            slot, effector, limb = child.match.groups()
            bench.say(f"mount {effector}")
            bench.say(f"place {limb}")
            bench.say("cream")
            child.sendline("y")
        elif i == 1:
            child.sendline("y")
        elif i == 2:
            bench.say(f"place {child.match.group(1)}")
            _register_at_terminal(child, bench, child.match.group(1))
        elif i == 3:
            bench.say(f"mount {child.match.group(1)}")
            bench.say("place arm")  # calibration happens on the protocol's first limb
            (_skingrip_calibration if child.match.group(1) == "skingrip" else _baseline_calibration)(child, bench)
        elif i == 4:
            child.sendline("6")
        elif i == 5 and "Before images of P01 slot" in child.before:
            assert child.before.count("(automatic mask)") == 3, child.before
            child.sendline("k")
            child.expect(r"trajectory #1")
            _wait(child, 8.0)
            screens.append(child.before)
            if len(screens) == 1:  # the first trial: q in the live view makes the safe stop (issue: q did nothing in session)
                child.send("q")
                child.expect(r"ABORTED: operator abort \(key q\)", timeout=60)
                gaps.append(bench.say("status")["tool"]["face_to_skin_mm"])
        elif i == 5:  # the after images, once the tool has backed away
            child.sendline("k")
        elif i == 6:
            raise AssertionError("the cameras scored every view: no typed scores should be asked for")
        elif i == 7:
            child.sendline("1")
        elif i == 8:
            child.sendline("1,3")
        elif i == 9:
            child.sendline("")
        elif i == 10:
            break
        elif i == 12:
            child.sendline("")  # no note
        elif i == 13:  # another tool or limb: the operator's hands first, then y
            effector, limb = child.match.groups()
            bench.say(f"mount {effector}")
            bench.say(f"place {limb}")
            child.expect(words(r"Done, and the robot may move\? \[y = yes, n = stop the session\]"))
            hands_on.append((effector, limb))
            child.sendline("y")
        elif i == 14:  # after the operator's q: the slot again, as a new attempt
            child.sendline("y")
        elif i == 15:  # a safety stop's draft incident, offered before the next slot: later
            child.sendline("l")
        else:  # a safety stop: the session offers the slot again as a new attempt, as it would to an operator
            child.expect(r"[^\r\n]*")  # the reason, to the end of its line
            aborts.append(child.after.strip())
            # the one stop the bench may cause on a loaded machine (its base lags behind the
            # setpoint); any other reason is a defect, and more than a few a bench too slow to trust
            assert all("blocked or slipping" in a for a in aborts) and len(aborts) <= 4, aborts
    assert _finish(child) == 0
    assert len(hands_on) >= 1  # the baseline mounted by hand before it moved (issue: no question at an effector change)
    # each completed trial parked the tool: at clearance height, the wrist pointing down again (pitch_down_rad -1.1)
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    parked = con.execute("SELECT COUNT(*) FROM events e JOIN attempts a ON a.id = e.attempt_id "
                         "WHERE a.status='completed' AND e.kind='parked'").fetchone()[0]
    assert parked == con.execute("SELECT COUNT(*) FROM attempts WHERE status='completed'").fetchone()[0] >= 4
    assert bench.say("status")["joints"]["wrist_pitch"] == pytest.approx(-1.1, abs=0.03)
    assert len(screens) == 4 + 1 + len(aborts)  # the live view of each trial (and the one q stopped): phase, electrodes, ...
    assert len(gaps) == 1 and (gaps[0] is None or gaps[0] > 40.0), gaps  # after q the bench shows the tool off the skin
    [(q_report,)] = con.execute("SELECT e.detail FROM events e JOIN attempts a ON a.id = e.attempt_id WHERE "
                                "a.abort_reason = 'operator abort (key q)' AND e.kind = 'safe_stop_report'").fetchall()
    q_report = json.loads(q_report)
    assert q_report["robot_stop"] == "ok" and q_report["back_away"] == "ok", q_report  # measured on the robot
    for screen in screens:
        assert all(w in screen for w in ("trajectory #1", "phase", "electrode", "motors:" if "skingrip" in screen else "",
                                         "along the limb:"))
    (hw["base"] / "live-view.txt").write_text(re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", screens[0]))

    out = hw["base"] / "export"
    r = _cli("--study", hw["root"], "export", "--out", out, "--no-plots")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(out / "trials.csv")))
    # the bench is a rehearsal: every row says so and none counts for the study's statistics
    assert rows and all(t["rehearsal"] == "true" and t["emulated"] and t["counted"] == "false" for t in rows)
    trials = [t for t in rows if t["status"] == "completed"]
    trials = [next(t for t in trials if t["slot"] == str(s)) for s in (1, 2, 3, 4)]  # each slot's first completed attempt
    assert [(t["slot"], t["status"], t["rig"]) for t in trials] == [(str(s), "completed", "hardware") for s in (1, 2, 3, 4)]
    assert all(t["registration_version"] == "1" and t["cleaning_source"] == "automatic" for t in trials)
    images = [i for i in csv.DictReader(open(out / "images.csv")) if i["current"] == "true"]
    assert len(images) >= 4 * 3 * 2 and all(i["camera_source"].startswith("http://127.0.0.1:") for i in images)
    # each attempt records what drove the robot: stretch_body, its interpreter, the boards' firmware
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    robots = [json.loads(d) for (d,) in con.execute("SELECT e.detail FROM events e JOIN attempts a ON a.id = e.attempt_id "
                                                     "WHERE e.kind = 'robot'")]
    assert len(robots) == con.execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
    release = hw["release"]
    stepper = stretch_facts.BOARD_FIRMWARE[stretch_facts.NEWEST_FIRMWARE[stretch_facts.parse_version(release)[:2]]]["stepper"]
    assert all(r["stretch_body"] == release and r["python"] == hw["robot_python"] and
               r["firmware"]["hello-motor-lift"] == stepper for r in robots), robots[0]
    return trials


def test_the_operator_registers_and_calibrates_then_a_session_completes_every_slot(hw):
    trials = _pilot_session(hw)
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
        assert abs(float(t["cleaning_mean"]) - float(s["cleaning_mean"])) <= 5.0, (t, s)


def _trial_in_a_terminal(hw, slot):
    bench = hw["bench"]
    row = sqlite3.connect(hw["root"] / "study.sqlite").execute(
        "SELECT effector, limb FROM schedule WHERE participant=? AND slot=?", (PID, slot)).fetchone()
    bench.say(f"mount {row[0]}")
    bench.say(f"place {row[1]}")
    bench.say("cream")
    child = _spawn(hw, "run-trial", "--participant", PID, "--slot", str(slot), "--no-questionnaire", "--no-images", timeout=120)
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
    _wait(child, 2.0)  # approaching the limb: the lift is moving
    child.sendintr()
    assert _finish(child) == 130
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
    _wait(child, 0.5)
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
    child = _spawn(hw, "session", "--participant", PID, timeout=120)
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
    assert _finish(child) == 0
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
    _wait(child, 2.0)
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
    assert _finish(child) == 1  # a safety stop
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
    child = _spawn(hw, "calibrate", "--participant", PID, "--effector", "baseline", "--reason", reason, timeout=90)
    child.expect("Press Enter to record open air")
    _enter_until(child, "Recording open air")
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
    _wait(child, 3.0)
    pressed = bench.say("status")["joints"]["lift_m"]
    child.send("q")
    child.expect(r"quit without saving anything\? y: quit")
    child.send("y")
    child.expect(r"discarded by the operator; nothing was saved\. The robot stopped, the tool backed away", timeout=60)
    assert _finish(child) == 130
    assert bench.say("status")["joints"]["lift_m"] > pressed + 0.07  # measured on the bench: off the limb
    assert not (hw["root"] / ".tool-near-limb.json").exists()


def test_ctrl_c_in_a_calibration_and_q_in_a_registration_back_the_tool_away_on_the_bench(hw):
    assert "trials" in hw, "needs the session test's calibrations and registrations first"
    bench = hw["bench"]
    child = _baseline_calibration_at_tight_contact(hw, "test: Ctrl-C")
    child.send(DOWN * 10)
    _wait(child, 3.0)
    pressed = bench.say("status")["joints"]["lift_m"]
    child.sendintr()
    child.expect(words(r"interrupted \(Ctrl-C\): the robot stopped, the tool backed away; nothing was saved"), timeout=60)
    assert _finish(child) == 130
    assert bench.say("status")["joints"]["lift_m"] > pressed + 0.07

    con = sqlite3.connect(hw["root"] / "study.sqlite")
    registrations = con.execute("SELECT COUNT(*) FROM registrations").fetchone()[0]
    child = _spawn(hw, "register", "--participant", PID, "--limb", "arm", "--effector", "baseline", timeout=90)
    child.expect("Jog the tool")
    for _ in range(4):
        child.send(PGDN)  # 20 mm toward the skin
        _wait(child, 0.1)
    _wait(child, 2.0)
    lowered = bench.say("status")["joints"]["lift_m"]
    child.send("q")
    child.expect(words(r"registration quit: nothing was saved; the robot stopped, the tool backed away"), timeout=60)
    assert _finish(child) == 130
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
    _wait(child, 3.0)
    pressed = bench.say("status")["joints"]["lift_m"]
    bench.say("unplug baseline-capacitance")
    child.expect(words(r"the robot stopped, the tool backed away"), timeout=60)
    assert _finish(child) not in (0, None)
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
    assert _finish(child) == 1
    last = _attempts(hw, 1)[-1]
    con = sqlite3.connect(hw["root"] / "study.sqlite")
    report = json.loads(con.execute("SELECT detail FROM events WHERE attempt_id=? AND kind='safe_stop_report'",
                                    (last["id"],)).fetchone()[0])
    assert report["back_away"] != "ok" and report["robot_stop"] != "ok", report
    [(desc,)] = con.execute("SELECT description FROM incidents WHERE slot=1 AND attempt=? AND status='draft'", (last["attempt"],))
    assert "the tool may still be on the participant" in desc
    assert (hw["root"] / ".tool-near-limb.json").exists()  # the next command will ask first


RUNS = [("0.6.8", "two interpreters")] + ([("0.5.7", "one environment"), ("0.6.8", "one environment"),
                                           ("0.7.31", "two interpreters")] if EVERY_RELEASE else [])
"""The pilot session beyond the installed stretch_body's (the module's fixture; last in the module,
so that the fixture's bench and study go on from the session test to the drills after it): each release in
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
    hw = _hardware_study(tmp_path, python, release, robot_python)
    try:
        assert hw["bench"].doc["robot"]["stretch_body_layout"] == release
        doctor = subprocess.run([python, "-m", "skingrip_cli", "--study", str(hw["root"]), "doctor"], capture_output=True,
                                text=True, env=hw["env"], timeout=180)
        assert doctor.returncode == 0, doctor.stdout + doctor.stderr
        [robot] = [line for line in doctor.stdout.splitlines() if "Stretch RE1 robot" in line]
        assert f"stretch_body {release} from " in robot and f"({hw['robot_python']})" in robot, robot
        trials = _pilot_session(hw)  # the robot events of every attempt name the release and interpreter
    finally:
        hw["bench"].stop()
    assert [t["slot"] for t in trials] == ["1", "2", "3", "4"]
