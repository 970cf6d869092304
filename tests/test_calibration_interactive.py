"""The operator's calibration end to end: through a real pseudo-terminal for both effectors,
Ctrl-C saving nothing, and trials recording which calibration version they used."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading

import numpy as np
import pexpect
import pytest

from calibration_helpers import (
    DOWN,
    LEFT,
    PID,
    RIGHT,
    RIGS,
    do_open_air,
    do_tight,
    finish,
    make_study,
    open_session,
    operator_calibration,
    phase,
    reach_m,
    settled,
    spawn_calibrate,
    stored,
    ticks_until,
)
from skingrip_cli.cli.keys import parse_keys
from skingrip_cli.study.calibrations import latest_calibration
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.calibration import calibrate_auto, save_operator_calibration
from skingrip_cli.usecases.interactive_calibration import MOTOR_TOL_UNITS
from skingrip_cli.usecases.trial import run_trial


@pytest.fixture(params=RIGS)
def rig(request):
    return request.param


def _check_stored(row, effector):
    c_min, c_max, noise, th = (json.loads(row[k]) for k in ("c_min", "c_max", "noise", "thresholds"))
    n = 8 if effector == "skingrip" else 6
    assert len(c_min) == len(c_max) == len(noise) == n
    assert all(hi > lo for lo, hi in zip(c_min, c_max))
    assert all(0 < sd < 8 for sd in noise)
    values = th["s1"] + [th["s2"], th["s3"]] if effector == "skingrip" else th["r"]
    assert sorted(th) == (["s1", "s2", "s3"] if effector == "skingrip" else ["r"])
    assert len(values) == n and all(0 < v < 1 for v in values), th
    return th


def _skingrip_at_terminal(child):
    child.expect("Press Enter to record open air")
    child.expect("Keys: Enter record open air · q quit without saving · Ctrl-C stop, save nothing")
    child.send("\r")
    child.expect("Open air recorded")
    child.expect("Keys: Enter next step · r redo open air")
    child.send("\r")
    child.expect("The palm rests on the limb; the fingers are open")
    child.expect("Enter close the fingers")
    child.send(DOWN * 8)
    child.expect([pexpect.TIMEOUT], timeout=0.8)  # the palm presses in (5 mm a tick)
    child.send("\r")
    child.expect("Closing the fingers step by step")
    child.expect("Keys: Esc/space STOP: open the fingers")
    child.expect("Tight contact recorded")
    child.expect(r"C_max recorded \((the motor current|capacitance stopped)")
    child.send("\r")
    child.expect("The palm rests on the limb; tighten the fingers")
    child.expect("Keys: \\+/- tighten/loosen the fingers 0.1 rad · \\]/\\[ 0.5 rad")
    child.send(DOWN * 2 + "]" * 8)
    for _ in range(40):
        if child.expect([pexpect.TIMEOUT, 'says: "comfortable, full contact"'], timeout=0.3) == 1:
            break
        child.send("+")
    else:
        raise AssertionError("the simulated participant never reported comfortable full contact")
    child.send("\r")
    child.expect("Thresholds taken")
    child.send("\r")


def _baseline_at_terminal(child):
    child.expect("Press Enter to record open air")
    child.send("\r")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The tool rests on the limb, centred")
    child.send(DOWN * 10)
    for k in LEFT * 4 + RIGHT * 8 + LEFT * 4:
        child.send(k)
        child.expect("x ")  # a frame was drawn after the key
    child.expect([pexpect.TIMEOUT], timeout=1.0)
    child.send("\r")
    child.expect("Tight contact recorded")
    child.send("\r")
    child.expect("The tool rests centrally on the limb at neutral orientation")
    for _ in range(12):
        if child.expect([pexpect.TIMEOUT, 'says: "comfortable pressure"'], timeout=0.6) == 1:
            break
        child.send(DOWN)
    else:
        raise AssertionError("the simulated participant never reported comfortable pressure")
    child.send("\r")
    child.expect("Thresholds taken")
    child.send("\r")


def _ctrl_c_at_terminal(child):
    child.expect("Press Enter to record open air")
    child.send("\r")
    child.expect("Recording open air")
    child.expect([pexpect.TIMEOUT], timeout=1.0)
    frames = child.before.count("Calibrate P01 · skingrip")  # every frame redraws the header
    assert frames >= 5, f"{frames} frames in 1 s"
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("The palm rests on the limb; the fingers are open")
    child.send("\r")
    child.expect("Closing the fingers step by step")
    child.sendintr()
    child.expect(r"error: interrupted \(Ctrl-C\): the robot stopped, the fingers opened, the tool backed away; nothing was saved")


SESSIONS = {  # name: (effector, extra arguments, the operator's keys, an auto calibration first)
    "skingrip": ("skingrip", [], _skingrip_at_terminal, True),
    "baseline": ("baseline", ["--note", "cuff on the left arm"], _baseline_at_terminal, True),
    "ctrl_c": ("skingrip", [], _ctrl_c_at_terminal, False),
}


@pytest.fixture(scope="module", params=RIGS)
def terminals(request, tmp_path_factory):
    """The operator sessions at real pseudo-terminals, run side by side (each paces itself in
    real time): {name: (study root, exit status or the exception its operator hit)}."""
    rig = request.param
    roots, out = {}, {}
    for name, (effector, _, _, auto_first) in SESSIONS.items():
        study = make_study(tmp_path_factory.mktemp(name), rig)
        if auto_first:
            calibrate_auto(study, PID, effector)  # an earlier version that must be kept
        roots[name] = study.root
        study.close()

    def operate(name):
        effector, extra, keys, _ = SESSIONS[name]
        try:
            child = spawn_calibrate(roots[name], effector, *extra)
            keys(child)
            if name != "ctrl_c":
                child.expect("Calibration to save")
                child.expect("Every check passed")
                child.expect(r"Keys: Enter save · 1/2/3 redo a step · q discard")
                child.send("\r")
                if "--note" not in extra:
                    child.expect(r"Operator note for this version \(Enter for none\)")
                    child.send("first session, participant lying flat\r")
                child.expect(rf"Saved {PID} {effector} calibration version 2 \(operator, rig {rig}")
            out[name] = finish(child)
        except BaseException as exc:  # reported by the test that reads it
            out[name] = exc

    threads = [threading.Thread(target=operate, args=(name,)) for name in SESSIONS]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    return rig, {name: (roots[name], out.get(name, TimeoutError(name))) for name in SESSIONS}


def _session(terminals, name):
    rig, runs = terminals
    root, status = runs[name]
    if isinstance(status, BaseException):
        raise status
    return rig, open_study(root), status


@pytest.mark.parametrize("effector", ["skingrip", "baseline"])
def test_operator_calibrates_at_a_terminal_and_a_new_version_is_stored(terminals, effector):
    rig, study, status = _session(terminals, effector)
    assert status == 0
    rows = stored(study, effector)
    assert [(r["version"], r["method"]) for r in rows] == [(1, "auto"), (2, "operator")]
    assert rows[1]["rig"] == rig and rows[1]["created_at"]
    assert rows[1]["note"] == ("first session, participant lying flat" if effector == "skingrip" else "cuff on the left arm")
    _check_stored(rows[1], effector)
    assert stored(study, "baseline" if effector == "skingrip" else "skingrip") == []
    study.close()


def test_ctrl_c_mid_calibration_opens_the_fingers_saves_nothing_and_exits_130(terminals):
    _, study, status = _session(terminals, "ctrl_c")
    assert status == 130
    assert stored(study) == []
    study.close()


def test_the_abort_opens_the_fingers_and_backs_the_tool_away(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "skingrip")
    ticks_until(s, settled(1, "ready"))
    ticks_until(s, phase("done"), ["enter"])
    ticks_until(s, settled(2, "position"), ["enter"])
    ticks_until(s, lambda m, v: m.theta[0] > 1.0 and s.rig.motors.read_state().present_left > 2300, ["enter"])
    z = s.rig.robot.pose().z
    s.abort()
    state = s.rig.motors.read_state()
    assert abs(state.present_left - 2048) <= 2 and abs(state.present_right - 2048) <= 2
    assert s.rig.robot.pose().z == pytest.approx(z + s.rig.profile.safety.backoff_m, abs=reach_m(rig))
    s.rig.close()
    assert stored(study) == []


def test_trials_record_the_version_they_used_across_a_recalibration(tmp_path, rig):
    study = make_study(tmp_path, rig, protocol="pilot")
    s = operator_calibration(study, "skingrip")
    first = save_operator_calibration(study, PID, s, "before trial 1")
    s.rig.close()
    slots = [r["slot"] for r in study.conn.execute(
        "SELECT slot FROM schedule WHERE participant=? AND effector='skingrip' ORDER BY slot", (PID,))]
    r1 = run_trial(study, PID, slots[0])
    s = operator_calibration(study, "skingrip")
    second = save_operator_calibration(study, PID, s, "recalibrated: the washcloth was changed")
    s.rig.close()
    r2 = run_trial(study, PID, slots[1])
    assert r1.status == r2.status == "completed", (r1.reason, r2.reason)
    assert (first.version, second.version) == (1, 2) and first.id != second.id
    used = study.conn.execute(
        "SELECT a.slot, c.version, c.method, c.note FROM attempts a JOIN calibrations c ON c.id = a.calibration_id"
        " WHERE a.participant=? ORDER BY a.id", (PID,)).fetchall()
    assert [tuple(u) for u in used] == [(slots[0], 1, "operator", "before trial 1"),
                                        (slots[1], 2, "operator", "recalibrated: the washcloth was changed")]
    assert (r1.calibration_version, r2.calibration_version) == (1, 2)
    assert latest_calibration(study, PID, "skingrip").version == 2
    assert [r["version"] for r in stored(study, "skingrip")] == [1, 2]  # both versions kept
    out = subprocess.run([sys.executable, "-m", "skingrip_cli", "--study", str(study.root), "study", "status", "--json"],
                         capture_output=True, text=True, check=True)
    me = next(p for p in json.loads(out.stdout)["participants"] if p["id"] == PID)
    assert me["calibrations"] == {"skingrip": 2}
    table = subprocess.run([sys.executable, "-m", "skingrip_cli", "--study", str(study.root), "study", "status"],
                           capture_output=True, text=True, check=True).stdout
    assert any(line.split()[:1] == [PID] and "Sv2" in line for line in table.splitlines()), table
    assert [s_["state"] for s_ in me["slots"] if s_["slot"] in slots] == ["completed", "completed"]


def test_review_can_redo_a_step_and_thresholds_follow_the_new_c_min(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = operator_calibration(study, "baseline")
    m = s.machine
    before = m.result()
    ticks_until(s, settled(1, "ready"), ["1"])  # redo open air from the review
    assert m.step == 1
    ticks_until(s, phase("done"), ["enter"])
    ticks_until(s, lambda m, v: m.step == 4, ["enter"])  # back to the review, not to step 2
    after = m.result()
    assert after.c_max == before.c_max and after.c_min != before.c_min
    expected = (np.asarray(m.th_raw) - np.asarray(after.c_min)) / (np.asarray(after.c_max) - np.asarray(after.c_min))
    assert np.allclose(after.thresholds["r"], expected, atol=1e-12)
    m.key("enter")
    assert m.outcome == "save"
    cal = save_operator_calibration(study, PID, s, None)
    s.rig.close()
    assert cal.version == 1 and all(0 < v < 1 for v in cal.thresholds["r"]) and not math.isnan(sum(cal.c_min))


def test_quit_asks_once_more_and_every_view_names_what_to_do_and_the_keys(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "skingrip")
    m = s.machine
    v = ticks_until(s, settled(1, "ready"))
    assert dict(v.keys)["Enter"] == "record open air" and "Press Enter to record open air" in " ".join(v.todo)
    m.key("q")
    assert m.outcome is None and "quit without saving" in m.message
    assert dict(m.view().keys) == {"y": "quit, save nothing", "n": "carry on"}  # only y or n now
    for k in ("x", "enter", "q", "up"):  # text typed now is not read as keys: nothing happens, the question stays
        m.key(k)
        assert m.outcome is None and m.confirm_quit and m.message == "quit without saving anything? y: quit · n: carry on"
    assert m.st.phase == "ready"  # the Enter did not record open air
    m.key("n")
    assert m.outcome is None and m.message == "not quitting: carry on"
    ticks_until(s, phase("done"), ["enter"])
    v = ticks_until(s, settled(2, "position"), ["enter"])
    assert dict(v.keys)["Enter"] == "close the fingers" and "↑/↓" in dict(v.keys) and v.todo
    assert len(v.electrodes) == 8 and v.theta == (0.0, 0.0) and v.motor_present == (2048, 2048)
    m.key("q")
    m.key("y")
    assert m.outcome == "discard"
    s.rig.close()
    assert stored(study) == []


def test_the_key_reader_names_arrows_pages_and_enter():
    keys, rest = parse_keys("+\x1b[A\x1b[B\x1b[C\x1b[D\x1b[5~\x1b[6~\r \x1b")
    assert keys == ["+", "up", "down", "right", "left", "pgup", "pgdn", "enter", "space", "esc"] and rest == ""
    assert parse_keys("\x1b[", final=False) == ([], "\x1b[")  # the rest of an arrow key is on its way
    assert parse_keys("q\x1b[1;5A]")[0] == ["q", "]"]  # unknown sequences are skipped, not typed


def test_esc_stops_the_closing_fingers_at_once_and_opens_them(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "skingrip")
    m = s.machine
    ticks_until(s, settled(1, "ready"))
    ticks_until(s, phase("done"), ["enter"])
    ticks_until(s, settled(2, "position"), ["enter"])
    ticks_until(s, lambda m, v: m.theta[0] >= 1.0, ["enter"])
    v = s.tick(["esc"])
    assert m.st.phase == "position" and m.theta.tolist() == [0.0, 0.0] and m.c_max is None
    assert v.message == "stopped: the fingers open; Enter closes them again"
    ticks_until(s, lambda m, v: m.arrived() and m.reading.motors.present_left == 2048)
    ticks_until(s, phase("done"), ["enter"])  # closing again runs to tight contact
    assert m.c_max is not None and m.tight_reason
    s.rig.close()


def test_thresholds_asked_for_while_the_fingers_close_are_taken_once_they_are_still(tmp_path, rig):
    """Enter pressed with the keys that close the fingers: the window then would hold a finger
    still closing. The thresholds wait until the fingers and the tool have been still for a
    whole window; a key that adjusts, or Esc, cancels the wait."""
    study = make_study(tmp_path, rig)
    s = open_session(study, "skingrip")
    m = s.machine
    window = m.profile.control.window
    do_open_air(s)
    do_tight(s)
    ticks_until(s, settled(3, "adjust"), ["enter"])
    v = s.tick(["]"] * 3 + ["enter"])
    assert m.st.phase == "settling" and m.th_raw is None
    assert v.doing.startswith("Taking the thresholds once the fingers and tool are still (5 samples)")
    v = s.tick(["esc"])  # cancelled: nothing taken, and Enter is needed again
    assert m.st.phase == "adjust" and v.message == "not taken: adjust, then Enter"
    for _ in range(3 * window):
        s.tick()
    assert m.st.phase == "adjust" and m.th_raw is None
    v = s.tick(["]"] * 4 + ["enter"])
    holds, lefts = [], []  # still samples in a row before each tick of the wait; the left finger's position
    while m.st.phase == "settling":
        holds.append(m.st.hold)
        s.tick()
        lefts.append(m.reading.motors.present_left)
        assert len(holds) < 200, v.doing
    assert m.st.phase == "done" and m.th_raw is not None
    # the fingers moved first, then the tick that completed a whole still window took them
    assert 0 in holds[:3] and holds[-1] == window - 1 and len(holds) > window, holds
    assert max(lefts) - min(lefts) > 100 and max(lefts[-window:]) - min(lefts[-window:]) <= 2 * MOTOR_TOL_UNITS
    s.rig.close()


def test_without_a_known_limb_the_operator_jogs_the_tool_onto_it(tmp_path, rig):
    """The hardware path: the rig cannot say where the skin is, so nothing moves by itself."""
    from skingrip_cli.usecases.interactive_calibration import Calibrator, Session, Site

    study = make_study(tmp_path, rig)
    sim = open_session(study, "baseline")
    start = sim.rig.robot.pose()
    s = Session(sim.rig, Calibrator(sim.rig.profile, Site(start.y), start))
    m = s.machine
    v = ticks_until(s, settled(1, "ready"))
    assert v.pose == start
    ticks_until(s, phase("done"), ["enter"])
    ticks_until(s, settled(2, "position"), ["enter"])
    assert s.rig.robot.pose().z == start.z  # the tool waits where the operator left it
    surface = sim.machine.site.touch_z
    presses = int(round((start.z - surface) / 0.005)) + 2  # PgDn: 5 mm, down to 10 mm into the limb
    ticks_until(s, lambda m, v: m.arrived(), ["pgdn"] * presses)
    assert s.rig.robot.pose().z == pytest.approx(start.z - presses * 0.005, abs=reach_m(rig))
    ticks_until(s, phase("done"), ["enter"])
    assert m.c_max is not None and all(m.c_max > m.air.c_min + 100)
    ticks_until(s, lambda m, v: m.arrived())  # without a known limb the tool backs straight up from where it pressed
    assert s.rig.robot.pose().z == pytest.approx(start.z - presses * 0.005 + s.rig.profile.safety.backoff_m, abs=reach_m(rig))
    s.rig.close()


def test_bad_input_is_refused_with_one_message_and_exit_2(tmp_path, rig):
    study = make_study(tmp_path, rig)
    child = spawn_calibrate(study.root, "gripper")
    child.expect(r"error: effector 'gripper' is not in this study's protocol \(skingrip, baseline\)")
    assert finish(child) == 2
    out = subprocess.run([sys.executable, "-m", "skingrip_cli", "--study", str(study.root), "calibrate", "--participant", PID,
                          "--effector", "skingrip"], stdin=subprocess.DEVNULL, capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.strip().startswith("error: the operator's calibration needs a terminal")
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1
    assert stored(study) == []


@pytest.mark.parametrize("cols", [80, 200])
def test_the_calibration_screen_shows_every_number_in_full_at_any_width(tmp_path, cols):
    """At 80×24 the numbers the operator calibrates by come first and whole; the bars shrink."""
    import re

    import pexpect

    study = make_study(tmp_path, "sim")
    root = study.root
    study.close()
    child = spawn_calibrate(root, "skingrip", rows=24, cols=cols)
    try:
        child.expect("Press Enter to record open air")
        child.send("\r")
        child.expect("Open air recorded")
        child.expect("Keys:")
        screen = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "\n", child.before)
        child.send("q")
        child.send("y")
        child.expect(pexpect.EOF)
    finally:
        child.close()
    rows = [line for line in screen.splitlines() if re.match(r"^\s*[1-8] (left|right)_\w+\s", line)]
    assert len({r.split()[1] for r in rows}) == 8, screen
    for r in rows:
        assert "…" not in r and len(r.rstrip()) <= cols, r
        fields = r.split()
        assert re.fullmatch(r"\d+", fields[2]) and re.fullmatch(r"\d+", fields[4]) and re.fullmatch(r"\d+\.\d", fields[6]), r
        bars = [f for f in fields[7:] if set(f) <= {"█", "·"}]
        assert len(bars) == 2 and all(4 <= len(b) <= 16 for b in bars), r
