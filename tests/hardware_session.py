"""What the tests of the hardware rig share: a ``--rig hardware`` study pointed at the emulated
bench, the operator at a pseudo-terminal (registration, both calibrations) and a whole pilot
session through ``skingrip session`` with its export; and that no command a test started
outlives it (``no_command_outlives_its_test``, imported by each module as an autouse fixture)."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import sqlite3
import sys
import time

import pexpect
import pytest

from bench_support import PID, BenchProcess, _cli, point_at
from calibration_helpers import DOWN, LEFT, RIGHT
from skingrip_cli import stretch_facts
from terminal import Terminal, words

ENROL = ["--age", "40", "--sex", "f", "--weight", "70", "--height", "170", "--arm-length", "55", "--arm-diameters",
         "6,7,8,9,10", "--leg-length", "40", "--leg-diameters", "8,9,10,11,12", "--no-prompt"]
HOME, END, PGDN = "\x1b[H", "\x1b[F", "\x1b[6~"


def hardware_study(base, python=sys.executable, release=None, robot_python=None):
    """A pilot ``--rig hardware`` study with P01 enrolled and the bench pointed at (what the
    docs/operator.md says to paste), its tool run by ``python``, the bench in ``release``'s layout, the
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


SPAWNED: list = []
"""The operator commands a test started (pexpect children), ended after it whatever it did."""


@pytest.fixture(autouse=True)
def no_command_outlives_its_test():
    """A test that fails mid-dialogue leaves its command blocked on a terminal nobody reads, its
    robot process holding the robot's lock: every later test of the module would then find the
    robot taken. After each test, what is still alive is killed with its process group; its robot
    process (a group of its own) sees its parent gone, stops the robot and lets the lock go, as
    after any kill -9 (the kill -9 test's own check), given a few seconds for it."""
    yield
    killed = False
    while SPAWNED:
        child = SPAWNED.pop()
        if child.isalive():
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.close(force=True)
            killed = True
    if killed:
        time.sleep(5.0)


def spawn(hw, *args, timeout=60):
    child = Terminal(hw["python"], ["-m", "skingrip_cli", "--study", str(hw["root"]), *args], env=hw["env"],
                          dimensions=(40, 120), encoding="utf-8", timeout=timeout)
    SPAWNED.append(child)
    return child


def wait(child, seconds: float) -> None:
    """Let time pass while reading the screen (a pty nobody reads would stall the program)."""
    child.expect([pexpect.TIMEOUT], timeout=seconds)


def register_at_terminal(child, bench, limb):
    """Jog from where the bench's tool is to the limb's true start, as an operator looking at it would."""
    child.expect("Jog the tool")
    wait(child, 0.5)
    st = bench.say("status")
    j, surface = st["joints"], st["surface_z_at_start_m"]
    dy, dx = -j["base_x_m"], 0.25 - j["arm_m"]  # the limb's start lies at base 0, its axis at arm 0.25 m
    dz = (0.6 + surface) - j["lift_m"]  # the tool's face on the top line: lift 0.6 m + the start radius
    keys = [END if dy > 0 else HOME] * round(abs(dy) / 0.005) + [RIGHT if dx > 0 else LEFT] * round(abs(dx) / 0.005)
    keys += [PGDN] * int(-dz / 0.005) + [DOWN] * round((-dz - 0.005 * int(-dz / 0.005)) / 0.001)
    for k in keys:  # one whole key at a time: a cut escape sequence would read as Esc (quit)
        child.send(k)
        wait(child, 0.05)
    wait(child, 5.0)  # the base, lift and arm get there
    child.send("\r")
    child.expect(words(rf"Registered {PID}'s {limb}: version \d+ \([^)]*\); then the robot stopped, (the fingers opened, )?"
                       "the tool backed away"))  # what the safe stop after the confirm measured (wrapped in session)


def enter_until(child, pattern, tries=40):
    """Enter, again while the screen says the tool is still on its way (the robot moves to the
    calibration site in real time; the calibrator takes Enter once it has arrived)."""
    for _ in range(tries):
        child.send("\r")
        if child.expect([pattern, pexpect.TIMEOUT], timeout=0.5) == 0:
            return
    raise AssertionError(f"{pattern!r} never came")


def take_thresholds_and_save(child):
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


def participant_says(bench) -> str:
    return bench.say("status")["participant_says"]["thresholds"]


def skingrip_calibration(child, bench):
    child.expect("Press Enter to record open air")
    enter_until(child, "Recording open air")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The palm rests on the limb; the fingers are open")
    child.expect("Enter close the fingers")
    child.send(DOWN * 15)  # tight contact as deep as the supervisor ever lets a trial press (max_press_m 15 mm)
    wait(child, 2.5)
    child.send("\r")
    child.expect("Closing the fingers step by step")
    child.expect("Tight contact recorded", timeout=90)
    child.expect(r"C_max recorded")
    child.send("\r")
    child.expect("The palm rests on the limb; tighten the fingers")
    child.send("]" * 8)  # the palm stays where tight contact left it; the fingers close onto the limb
    for _ in range(60):
        wait(child, 0.4)
        says = participant_says(bench)
        if says == COMFORTABLE:
            # as an operator would: let the fingers come to rest and the participant confirm. The
            # thresholds are the last 0.5 s of readings; taken while a finger still closes, they
            # hold a pattern a trial's Closure cannot reach within eta_s (a CI run's did not:
            # electrodes 4-6 at 0.79 / 0.70 / 0.70, three attempts ended at the 300-tick limit)
            wait(child, 1.5)
            if participant_says(bench) == COMFORTABLE:
                break
            continue
        child.send("-" if says.startswith("too tight") else "+")
    else:
        raise AssertionError("the simulated participant never reported comfortable full contact")
    take_thresholds_and_save(child)
    child.expect(r"Saved P01 skingrip calibration version 1 \(operator, rig hardware")


def baseline_calibration(child, bench):
    child.expect("Press Enter to record open air")
    enter_until(child, "Recording open air")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The tool rests on the limb, centred")
    child.send(DOWN * 15)
    wait(child, 2.5)
    for k in LEFT * 4 + RIGHT * 8 + LEFT * 4:
        child.send(k)
        wait(child, 0.25)
    wait(child, 1.5)
    child.send("\r")
    child.expect("Tight contact recorded", timeout=90)
    child.send("\r")
    child.expect("The tool rests centrally on the limb at neutral orientation")
    for _ in range(20):
        wait(child, 0.8)
        if bench.say("status")["participant_says"]["thresholds"] == "comfortable pressure":
            break
        child.send(DOWN)
    else:
        raise AssertionError("the simulated participant never reported comfortable pressure")
    take_thresholds_and_save(child)


def finish(child) -> int:
    child.expect(pexpect.EOF, timeout=120)
    child.close()
    return child.exitstatus


def register_arm_and_calibrate_skingrip(hw):
    """The SkinGrip mounted and the arm in the holder, the operator registers the arm, then
    calibrates the SkinGrip on it, each at a terminal."""
    bench = hw["bench"]
    bench.say("mount skingrip")
    bench.say("place arm")
    child = spawn(hw, "register", "--participant", PID, "--limb", "arm")
    register_at_terminal(child, bench, "arm")
    assert finish(child) == 0
    child = spawn(hw, "calibrate", "--participant", PID, "--effector", "skingrip")
    skingrip_calibration(child, bench)
    assert finish(child) == 0


def pilot_session(hw):
    """What an operator does on a study day, at a terminal: register the arm, calibrate SkinGrip,
    then ``session`` through every slot (registering and calibrating what the session asks for,
    q once in the first trial's live view), then the export. Returns each slot's first completed
    trial (the export's rows)."""
    bench = hw["bench"]
    register_arm_and_calibrate_skingrip(hw)

    child = spawn(hw, "session", "--participant", PID, timeout=180)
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
        words(r"First the reference views of P01's bare (\w+): .*\[y = take them, s = skip them"),
    ]
    screens, aborts, hands_on, gaps, references = [], [], [], [], []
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
            register_at_terminal(child, bench, child.match.group(1))
        elif i == 3:
            bench.say(f"mount {child.match.group(1)}")
            bench.say("place arm")  # calibration happens on the protocol's first limb
            (skingrip_calibration if child.match.group(1) == "skingrip" else baseline_calibration)(child, bench)
        elif i == 4:
            child.sendline("6")
        elif i == 5 and "Before images of P01 slot" in child.before:
            assert child.before.count("(automatic mask)") == 3, child.before
            child.sendline("k")
            child.expect(r"trajectory #1")
            wait(child, 8.0)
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
        elif i == 16:  # the bare limb on its holder before its first cream
            bench.say(f"place {child.match.group(1)}")
            references.append(child.match.group(1))
            child.sendline("y")
        else:  # a safety stop: the session offers the slot again as a new attempt, as it would to an operator
            child.expect(r"[^\r\n]*")  # the reason, to the end of its line
            aborts.append(child.after.strip())
            # the one stop the bench may cause on a loaded machine (its base lags behind the
            # setpoint); any other reason is a defect, and more than a few a bench too slow to trust
            assert all("blocked or slipping" in a for a in aborts) and len(aborts) <= 4, aborts
    assert finish(child) == 0
    assert len(hands_on) >= 1  # the baseline mounted by hand before it moved (issue: no question at an effector change)
    assert sorted(references) == ["arm", "leg"]  # each limb's reference views, once, before its first cream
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
