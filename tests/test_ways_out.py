"""Every way out of a screen that moves the robot ends with the safe stop, and the screen and the
record say what the robot did, as measured (issue: "Safe on the operator's real path").

The sim rig here, at real pseudo-terminals and in process; the hardware rig against the
emulated bench is in tests/test_hardware_rig.py."""

from __future__ import annotations

import json
import os
import re
import time

import pexpect
import pytest

from calibration_helpers import DOWN, spawn_calibrate, stored
from calibration_helpers import make_study as make_calibration_study
from safety_support import attempts, events, make_study, samples, skingrip_cmd, slot_of
from skingrip_cli.errors import UsageError
from skingrip_cli.interfaces import Pose
from skingrip_cli.safety.stop import back_away_outcome, describe, safe_stop, tool_may_be_on_limb
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.study_rig import open_study_rig
from skingrip_cli.usecases.trial import run_trial
from terminal import Terminal, words

MEASURED = "The robot stopped, the fingers opened, the tool backed away"


def _spawn(*args, timeout=60, rows=40, cols=120):
    program, *rest = skingrip_cmd(*args)
    env = dict(os.environ, TERM="xterm", COLUMNS=str(cols), LINES=str(rows))
    return Terminal(program, rest, env=env, timeout=timeout, encoding="utf-8", dimensions=(rows, cols))


def _end(child) -> int:
    child.expect(pexpect.EOF)
    child.close()
    return child.exitstatus


# ------------------------------------------------------------------ session: the live view's stop keys


@pytest.mark.parametrize("key,name", [("q", "key q"), ("\x1b", "key Esc"), ("\x03", "Ctrl-C")])
def test_q_esc_and_ctrl_c_stop_a_trial_in_session(tmp_path, key, name):
    root = make_study(tmp_path / "study")
    child = _spawn("--study", root, "session", "--participant", "P01", "--calibration", "auto", "--realtime")
    # the other tool than the last calibration's: mount it first (tested on its own below), the
    # reference views skipped (tested in tests/test_session.py), then the start
    while child.expect([words(r"Done, and the robot may move\?"), words(r"\[y = take them, s = skip them"),
                        words(r"Start it \(the robot moves\)\?")]) != 2:
        child.sendline("s" if "reference views" in child.before else "y")
    child.sendline("y")
    child.expect(words(r"Keep these images\? \[r = retake them all, k = keep\] "))
    child.sendline("k")
    child.expect("q, Esc or Ctrl-C: safe stop")  # the live view is up and promises the keys
    child.expect("approach")
    child.send(key)
    child.expect(r"ABORTED: operator abort \(" + name + r"\)\. (.*)\.")
    said = child.match.group(1)
    child.expect(words(r"Keep these images\? \[r = retake them all, k = keep\] "))  # the after images
    child.sendline("k")
    child.expect(words(r"Offer slot \d again as a new attempt\?"))
    child.sendline("n")
    assert _end(child) == 0
    [att] = attempts(root)
    assert att["status"] == "aborted" and att["abort_reason"] == f"operator abort ({name})"
    ticks = len(samples(root, att["id"]))
    assert 1 <= ticks < 100  # stopped within seconds, not at the end of the trajectories
    report = json.loads(events(root, att["id"], "safe_stop_report")[0]["detail"])
    assert report["back_away"] == "ok" and report["z_after_m"] > report["z_before_m"]
    assert said.startswith(MEASURED)  # the screen says what the stop measured


# ------------------------------------------------------------------ calibration: discard and refusal stop safely


def _to_pressed(child):
    """Baseline calibration: open air, then the tool pressed 15 mm into the limb (its limit)."""
    child.expect("Press Enter to record open air")
    child.send("\r")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The tool rests on the limb, centred")
    child.send(DOWN * 15)
    child.expect([pexpect.TIMEOUT], timeout=1.5)


def test_discarding_a_calibration_with_the_tool_pressed_in_backs_it_away(tmp_path):
    study = make_calibration_study(tmp_path, "sim")
    root = study.root
    study.close()
    child = spawn_calibrate(root, "baseline")
    _to_pressed(child)
    child.send("q")
    child.expect(r"quit without saving anything\? y: quit")
    child.send("y")
    child.expect(r"discarded by the operator; nothing was saved\. (.*)\r?\n")
    said = child.match.group(1)
    assert _end(child) == 130
    assert said.startswith("The robot stopped, the tool backed away"), said
    with open_study(root) as s:
        assert stored(s) == []


def test_a_calibration_discarded_in_session_backs_away_and_the_session_goes_on(tmp_path):
    root = make_study(tmp_path / "study", calibrate=False)
    first = "skingrip" if slot_of(root, "skingrip") == 1 else "baseline"
    child = _spawn("--study", root, "session", "--participant", "P01")
    if child.expect([words(r"Done, and the robot may move\?"), "Press Enter to record open air"]) == 0:
        child.sendline("y")  # the tool mounted by hand first (tested on its own below)
        child.expect("Press Enter to record open air")
    child.send("\r")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("Step 2/4")
    child.expect([pexpect.TIMEOUT], timeout=0.5)
    child.send("q")
    child.expect(r"quit without saving anything\? y: quit")
    child.send("y")
    child.expect(words(r"discarded by the operator; nothing was saved\. The robot stopped, the fingers opened, the tool backed away"))
    child.expect(words(rf"Calibrate the {first} again now \(the robot moves\)\? \[y = yes, n = stop the session\]"))
    child.sendline("n")
    child.expect("Session stopped")
    assert _end(child) == 0  # the discard did not end the session with 130: the operator stopped it


def test_session_asks_for_the_tool_and_the_limb_before_anything_moves(tmp_path):
    """After slot 1's questionnaire the next slot uses the other tool: nothing moves before y."""
    root = make_study(tmp_path / "study")
    with open_study(root) as s:
        run_trial(s, "P01", 1)
        from skingrip_cli.usecases.session import answer_simulated_questionnaire

        answer_simulated_questionnaire(s, "P01", 1, 1)
        row1 = s.conn.execute("SELECT effector, limb FROM schedule WHERE participant='P01' AND slot=1").fetchone()
        row2 = s.conn.execute("SELECT effector, limb FROM schedule WHERE participant='P01' AND slot=2").fetchone()
    assert (row1["effector"], row1["limb"]) != (row2["effector"], row2["limb"])
    child = _spawn("--study", root, "session", "--participant", "P01", "--calibration", "auto")
    child.expect("First, by hand:")
    if row2["effector"] != row1["effector"]:
        child.expect(rf"mount the {row2['effector']} tool on the robot's wrist \(take the {row1['effector']} off\)")
    if row2["limb"] != row1["limb"]:
        child.expect(rf"place P01's ([a-z ]+ \()?{row2['limb']}\)? on its holder")
    child.expect(words(r"Done, and the robot may move\? \[y = yes, n = stop the session\]"))
    child.sendline("n")
    child.expect("Session stopped")
    assert _end(child) == 0
    assert len(attempts(root)) == 1  # nothing ran


# ------------------------------------------------------------------ the record tells the truth


def _opener(action):
    opened = []

    def open_rig(*args, **kw):
        rig = open_study_rig(*args, **kw)
        action(rig)
        opened.append(rig)
        return rig

    return open_rig, opened


def _board_gone_after(rig, ticks: int, also=None) -> None:
    """The rig's capacitance board answers ``ticks`` reads, then fails with an I/O error (unplugged);
    ``also()`` runs at the last good read."""
    read = rig.capacitance.read
    calls = {"n": 0}

    def read_then_vanish():
        calls["n"] += 1
        if calls["n"] == ticks and also is not None:
            also()
        if calls["n"] > ticks:
            raise OSError(5, "Input/output error")
        return read()

    rig.capacitance.read = read_then_vanish


def test_a_back_away_that_does_not_move_is_not_reported_ok_and_opens_an_incident(tmp_path):
    """The robot's boards gone: the adapter takes the request without an error and nothing moves."""
    root = make_study(tmp_path / "study")

    def boards_gone(rig):
        rig.robot.back_away = lambda distance: None
        _board_gone_after(rig, 60)

    open_rig, _ = _opener(boards_gone)
    with open_study(root) as s:
        result = run_trial(s, "P01", 1, open_rig=open_rig)
        assert result.status == "aborted"
        report = result.safe_stop
        assert report["back_away"].startswith("did not move: the tool stayed at z"), report
        assert report["z_after_m"] == pytest.approx(report["z_before_m"], abs=1e-3)
        assert tool_may_be_on_limb(report)
        text = describe(report)
        assert "the tool backed away" not in text and "THE TOOL MAY STILL BE ON THE PARTICIPANT" in text
        [inc] = s.conn.execute("SELECT status, description FROM incidents").fetchall()
        assert inc["status"] == "draft" and "the tool may still be on the participant" in inc["description"]


def test_a_robot_that_does_not_answer_is_reported_so():
    class Gone:
        def stop(self):
            pass

        def pose(self):
            raise OSError("the robot's process is gone")

        def runstopped(self):
            raise OSError("the robot's process is gone")

        def back_away(self, d):
            raise AssertionError("never asked: its pose cannot be read")

    class Rig:
        robot, motors, dt = Gone(), None, 0.1

        def clock(self):
            return time.monotonic()

        def advance(self, dt):
            pass

    class Profile:
        class safety:
            backoff_m = 0.05

    report = safe_stop(Rig(), Profile())
    assert report["robot_stop"].startswith("could not be asked")
    assert report["back_away"].startswith("could not be asked")
    assert tool_may_be_on_limb(report) and "MAY STILL BE ON THE PARTICIPANT" in describe(report)


def test_back_away_outcome_is_measured():
    assert back_away_outcome(0.0, 0.05, 0.05) == "ok"
    assert back_away_outcome(0.0, 0.0788, 0.08) == "ok"  # a stepper stops near its target: 78.8 of 80 mm is away
    assert back_away_outcome(0.0, 0.0, 0.05).startswith("did not move")
    assert back_away_outcome(0.0, 0.02, 0.05) == "did not move far enough: the tool rose 20.0 of 50 mm"
    assert back_away_outcome(0.0, 0.044, 0.05).startswith("did not move far enough")
    assert back_away_outcome(0.0, None, 0.05).startswith("could not be asked")


# ------------------------------------------------------------------ a pressed runstop refuses a trial, nothing written


def test_a_runstop_pressed_before_a_trial_refuses_it_and_writes_nothing(tmp_path):
    root = make_study(tmp_path / "study")
    open_rig, opened = _opener(lambda rig: rig.robot.press_runstop())
    before = []
    with open_study(root) as s:
        with pytest.raises(UsageError, match="runstop is pressed: release it"):
            run_trial(s, "P01", 1, open_rig=open_rig, on_ready=lambda: before.append("images"))
        assert s.conn.execute("SELECT COUNT(*) FROM attempts").fetchone()[0] == 0
        assert s.conn.execute("SELECT COUNT(*) FROM incidents").fetchone()[0] == 0
        assert s.conn.execute("SELECT COUNT(*) FROM deviations").fetchone()[0] == 0
    assert before == [] and len(opened) == 1  # the rig was opened (and closed), no before images taken


# ------------------------------------------------------------------ timeouts in seconds, on the rig's clock


def test_the_move_to_the_start_times_out_in_the_profiles_seconds_however_fast_advance_returns():
    """The hardware rig's advance returns as a board line arrives, which may be at once: the
    timeout is the wall clock's, not a count of calls."""
    from skingrip_cli.rig.stretch import move_and_wait

    class Never:
        class profile:
            motion_timeout_s = 0.6

        def command(self, pose, v):
            pass

        def arrived(self, pose):
            return False

    calls = []
    t0 = time.monotonic()
    assert move_and_wait(Never(), Pose(), 0.05, wait=calls.append, clock=time.monotonic) is False
    assert time.monotonic() - t0 >= 0.6
    assert len(calls) > 6  # far more than 0.6 s / 0.1 s calls of an advance that returns at once


def test_the_rigs_clock_is_the_simulated_worlds_time(tmp_path):
    root = make_study(tmp_path / "study")
    from skingrip_cli.profiles import load_profile

    with open_study(root) as s:
        from skingrip_cli.study.participants import limb_measurements
        from skingrip_cli.usecases.study_rig import rig_setup, simulated_world

        profile = load_profile("skingrip")
        devices, reg = rig_setup(s, "skingrip", "P01", "arm")
        world = simulated_world(s, profile, "P01", "arm", limb_measurements(s, "P01")["arm"], key=(1, 1, 1))
        rig = open_study_rig(s, profile, world, devices=devices, registration=reg)
        try:
            t0 = rig.clock()
            for _ in range(5):
                rig.advance(rig.dt)
            assert rig.clock() - t0 == pytest.approx(5 * rig.dt)
        finally:
            rig.close()


def test_a_robot_whose_boards_are_gone_is_not_reported_stopped_nor_backed_away(tmp_path):
    """The emulated rig's Stretch stops sending status mid-trial (its boards gone): stretch_body's
    last status stays, so positions look still; the board's own timestamp shows nothing answers."""
    root = make_study(tmp_path / "study", rig="emulated")

    def boards_gone_at_tick_60(rig):
        def robot_silent():
            rig.standin.update = lambda *a, **k: None  # the robot's boards stop answering

        _board_gone_after(rig, 60, robot_silent)

    open_rig, _ = _opener(boards_gone_at_tick_60)
    with open_study(root) as s:
        result = run_trial(s, "P01", 1, open_rig=open_rig)
        report = result.safe_stop
    assert report["robot_stop"].startswith("not confirmed: the robot's status stopped updating"), report
    assert report["back_away"].startswith("did not move"), report
    assert "THE TOOL MAY STILL BE ON THE PARTICIPANT" in describe(report)
    assert not describe(report).startswith("The robot stopped")


def test_the_baseline_calibration_screens_never_speak_of_fingers(tmp_path):
    from calibration_helpers import do_open_air, do_thresholds, do_tight, open_session

    study = make_calibration_study(tmp_path, "sim")
    s = open_session(study, "baseline")
    texts = []
    tick = s.tick

    def watched(keys=()):
        v = tick(keys)
        texts.append(" ".join([v.title, v.doing, *v.todo, *(f"{k} {w}" for k, w in v.keys), v.message or ""]))
        return v

    s.tick = watched
    try:
        for step in (do_open_air, do_tight, do_thresholds):
            step(s)
    finally:
        s.rig.close()
        study.close()
    assert len(texts) > 50
    assert not [t for t in texts if "finger" in t.lower()], {t for t in texts if "finger" in t.lower()}


def test_at_80_columns_prompts_wrap_between_words(tmp_path):
    """The session's start question at 80x24: wrapped by the tool at word boundaries, never by the
    terminal in the middle of a word ("Start it (the robo|t moves)?")."""
    root = make_study(tmp_path / "study")
    child = _spawn("--study", root, "session", "--participant", "P01", "--calibration", "auto", rows=24, cols=80)
    child.expect(words(r"Done, and the robot may move\? \[y = yes, n = stop the session\] "))
    shown = (child.before + child.after).replace("\r", "").split("\n")
    assert "makes a safe stop." in " ".join(shown) and all(len(line) <= 79 for line in shown), shown  # the header too
    child.sendline("y")
    child.expect(r"(First the reference views[\s\S]*?\[y = take them,\s+s = skip them[^\]]*\]) ")  # wrapped too
    lines = child.match.group(1).replace("\r", "").split("\n")
    assert len(lines) >= 2 and all(len(line) <= 79 for line in lines), lines
    assert "[y = take them, s = skip them (the masks come from the images alone)]" in " ".join(lines)
    child.sendline("s")
    child.expect(r"(Next: slot 1:[\s\S]*?\[y = yes,\s+n = stop the session\]) ")
    lines = child.match.group(1).replace("\r", "").split("\n")
    assert len(lines) >= 2 and all(len(line) <= 79 for line in lines), lines
    text = " ".join(lines)
    assert "Start it (the robot moves)? [y = yes, n = stop the session]" in text  # every word whole
    child.sendline("n")
    child.expect("Session stopped")
    assert _end(child) == 0


@pytest.mark.parametrize("key,how", [("q", "quit"), ("\x1b", "quit"), ("ctrl-c", "interrupted (Ctrl-C)"), ("\r", None)])
def test_every_way_out_of_registration_raises_the_tool_off_the_limb(tmp_path, key, how):
    root = make_study(tmp_path / "study")
    child = _spawn("--study", root, "register", "--participant", "P01", "--limb", "arm")
    child.expect("Jog the tool")
    child.send("\x1b[6~" * 4)  # PgDn: 20 mm lower, toward the skin
    child.expect([pexpect.TIMEOUT], timeout=1.0)
    if key == "ctrl-c":
        child.sendintr()
    else:
        child.send(key)
    stopped = "the robot stopped, (the fingers opened, )?the tool backed away"
    if how is None:  # Enter: saved, and the screen says what the stop after it measured
        child.expect(r"Registered P01's arm: version 1 \(base [^)]*\); then " + stopped)
    else:
        child.expect(rf"registration {re.escape(how)}: nothing was saved; " + stopped)
    assert _end(child) == (0 if how is None else 130)
    with open_study(root) as s:
        assert s.conn.execute("SELECT COUNT(*) FROM registrations").fetchone()[0] == (1 if how is None else 0)


def test_a_key_that_does_nothing_on_the_calibration_screen_says_so(tmp_path):
    from calibration_helpers import open_session

    study = make_calibration_study(tmp_path, "sim")
    s = open_session(study, "baseline")
    try:
        v = s.tick(["x"])  # the tool is still on its way to open air
        assert v.message is not None and v.message.startswith("x: nothing to do now (wait: the tool is moving)"), v.message
        v = s.tick(["down"])  # the arrows have their own word in step 1
        assert v.message is not None and "only while you position it" in v.message
    finally:
        s.rig.close()
        study.close()


def test_the_back_away_is_waited_for_when_the_board_that_stopped_the_trial_is_gone():
    """A real robot's rig whose capacitance board is gone: its advance raises, yet the robot is
    fine and rises in its own time; the stop waits for it on the wall clock and sees it rise."""
    from skingrip_cli.interfaces import Pose

    class Rising:
        def __init__(self):
            self.z0, self.asked = 0.0, None

        def stop(self):
            pass

        def pose(self):
            if self.asked is None:
                return Pose(z=self.z0)
            return Pose(z=self.z0 + min(0.08, 0.2 * (time.monotonic() - self.asked)))  # 0.4 s to rise 8 cm

        def runstopped(self):
            return False

        def back_away(self, d):
            self.asked = time.monotonic()

    class Rig:
        robot, motors, world, dt = Rising(), None, None, 0.1

        def clock(self):
            return time.monotonic()

        def advance(self, dt):
            raise OSError(5, "Input/output error: the capacitance board is gone")

    class Profile:
        class safety:
            backoff_m = 0.08

    report = safe_stop(Rig(), Profile())
    assert report["back_away"] == "ok", report
    assert report["z_after_m"] == pytest.approx(0.08, abs=1e-3)


def test_a_session_for_an_unknown_id_is_refused_before_it_says_anything(tmp_path, capsys):
    from safety_support import cli

    root = make_study(tmp_path / "study")
    code, out, err = cli(capsys, "--study", root, "session", "--participant", "P1", "--auto")
    assert code == 2 and "P1" in err and "Traceback" not in err
    assert "Session for" not in out + err
