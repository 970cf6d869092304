"""The supervisor's rules as plain functions, and the runner's promise that the safe stop always
runs: unexpected errors, port errors, SIGTERM, SystemExit, a second Ctrl-C during the stop, and
the operator's q / Esc key in the live view (a real terminal, through pexpect)."""

from __future__ import annotations

import json
import math
import os
import signal

import numpy as np
import pytest

from safety_support import attempts, events, make_study, samples, skingrip_cmd, slot_of
from skingrip_cli.interfaces import MotorState
from skingrip_cli.profiles import load_profile
from skingrip_cli.safety.supervisor import Limits, Supervisor
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.study_rig import open_study_rig
from skingrip_cli.usecases.trial import run_trial
from terminal import Terminal

NAN = float("nan")


def _sup(effector="skingrip", **over):
    limits = Limits.from_profile(load_profile(effector), z_min=-0.05)
    if over:
        limits = Limits(**{**limits.__dict__, **over})
    n = 8 if effector == "skingrip" else 6
    return Supervisor(limits, c_min=np.full(n, 200.0), c_max=np.full(n, 1200.0)), n


# ------------------------------------------------------------------ rules over plain data


def test_limits_come_from_the_profile():
    p = load_profile("skingrip")
    L = Limits.from_profile(p, z_min=-0.05)
    assert L.theta_max == p.motors.theta_max_rad and L.current_limit_ma == p.motors.current_limit_ma
    assert L.tight_ticks == round(p.safety.tight_contact_max_s * p.control.rate_hz)
    assert L.stale_ticks == p.safety.stale_ticks and L.max_press == p.safety.max_press_m
    assert L.counts_max == p.capacitance.counts_max and L.approach_max == p.control.approach_max_m
    assert L.closure_max_ticks == round(p.control.closure_max_s * p.control.rate_hz)
    assert Limits.from_profile(load_profile("baseline"), z_min=0).theta_max is None


def test_a_few_missing_or_invalid_samples_are_tolerated_then_the_trial_stops():
    sup, n = _sup()
    good = (500.0,) * n
    bad = (NAN,) * n
    assert [sup.sensor(True, bad), sup.sensor(False, None), sup.sensor(True, good)] == [None, None, None]
    assert sup.sensor(True, bad) is None and sup.sensor(True, bad) is None
    assert "invalid for 3 ticks" in sup.sensor(True, bad)
    sup, _ = _sup()
    sup.sensor(False, None), sup.sensor(False, None)
    assert "stale for 3 ticks" in sup.sensor(False, None)
    sup, _ = _sup()
    sup.sensor(False, None), sup.sensor(True, (NAN,) + good[1:])  # one invalid electrode is enough
    assert "stale or invalid" in sup.sensor(False, None)


def test_a_reading_far_above_c_max_stops_on_its_second_sample():
    sup, n = _sup()
    ok = np.full(n, 0.5)
    spike = [500.0] * n
    spike[2] = 200 + 1000 * 3.5  # normalized 3.5 > 3
    assert sup.contact(ok, spike) is None  # one sample: a spike
    assert sup.contact(ok, [500.0] * n) is None  # gone: counter reset
    assert sup.contact(ok, spike) is None
    why = sup.contact(ok, spike)
    assert why and "electrode 3 saturated" in why
    sup, _ = _sup()
    pegged = [500.0] * n
    pegged[0] = 65535.0  # the board's ceiling, whatever the calibration
    sup.c_min = sup.c_max = None
    sup.contact(None, pegged)
    assert "electrode 1 saturated" in sup.contact(None, pegged)


def test_saturation_reads_invalid_and_degenerate_calibrations_as_numpy_does():
    """The rule runs on plain floats; its edge cases are numpy's: a NaN reading is no saturation, an
    electrode whose C_min equals its C_max saturates at any reading above it (n / 0 = inf), and an
    infinite reading saturates."""
    sup, n = _sup()
    flat = list(sup.c_min)  # readings at C_min: normalized 0
    nan = list(flat)
    nan[1] = math.nan
    assert sup.contact(None, nan) is None and sup.contact(None, nan) is None
    sup.c_max = tuple(sup.c_min[:3]) + tuple(sup.c_max[3:])  # electrodes 1-3: C_max = C_min
    above = list(flat)
    above[2] += 1.0
    sup.contact(None, above)
    assert "electrode 3 saturated" in sup.contact(None, above)
    sup, _ = _sup()
    inf = list(flat)
    inf[4] = math.inf
    sup.contact(None, inf)
    assert "electrode 5 saturated" in sup.contact(None, inf)


def test_tight_contact_for_too_long():
    sup, n = _sup()
    L = sup.limits
    tight = np.full(n, L.tight_norm + 0.01)
    results = [sup.contact(tight) for _ in range(L.tight_ticks)]
    assert results[:-1] == [None] * (L.tight_ticks - 1) and "tight-contact" in results[-1]
    sup, _ = _sup()
    for _ in range(3 * L.tight_ticks):  # tight, released, tight ...: never long enough
        assert sup.contact(tight) is None and sup.contact(np.full(n, 0.5)) is None


def test_approach_depth_and_closure_time_limits():
    sup, _ = _sup()
    z0 = 0.3
    assert sup.progress("approach", z0) is None
    assert sup.progress("approach", z0 - sup.limits.approach_max) is None
    assert "without finding the skin" in sup.progress("approach", z0 - sup.limits.approach_max - 0.003)
    sup, _ = _sup()
    results = [sup.progress("closure", 0.1) for _ in range(sup.limits.closure_max_ticks + 1)]
    assert results[:-1] == [None] * sup.limits.closure_max_ticks and "Closure" in results[-1]


def test_command_motor_and_robot_rules():
    sup, _ = _sup()
    assert sup.command((0.0, 1.0), 0.1) is None
    assert "left motor goal" in sup.command((-0.01, 1.0), 0.1)
    assert "right motor goal" in sup.command((1.0, sup.limits.theta_max + 0.1), 0.1)
    assert "right motor goal" in sup.command((1.0, NAN), 0.1)
    assert "approach floor" in sup.command(None, -0.06)
    sup.touched(0.05)
    assert "below where it touched" in sup.command(None, 0.05 - sup.limits.max_press - 0.001)
    fine = MotorState(2048, 2048, 100.0, 100.0)
    assert sup.motors(fine) is None
    assert "overload" in sup.motors(MotorState(2048, 2048, 100.0, 100.0, hardware_error_left=1 << 5))
    assert "electrical shock" in sup.motors(MotorState(2048, 2048, 100.0, 100.0, hardware_error_right=1 << 4))
    assert "current" in sup.motors(MotorState(2048, 2048, sup.limits.current_limit_ma + 1, 0.0))
    assert sup.robot(False) is None and "runstop" in sup.robot(True)


# ------------------------------------------------------------------ the safe stop always runs


@pytest.fixture
def broken():
    """A rig factory for ``run_trial`` (``broken["open_rig"]``): the study's sim rig, whose
    capacitance read misbehaves at a chosen tick (the sim itself is unchanged)."""
    state = {"rigs": [], "at": None, "action": None}

    def factory(*args, **kw):
        rig = open_study_rig(*args, **kw)
        read = rig.capacitance.read
        calls = {"n": 0}

        def misbehaving_read():
            calls["n"] += 1
            if state["at"] is not None and calls["n"] == state["at"]:
                state["action"](rig)
            return read()

        rig.capacitance.read = misbehaving_read
        state["rigs"].append(rig)
        return rig

    state["open_rig"] = factory
    return state


def _run_broken(tmp_path, broken, at, action):
    root = make_study(tmp_path / "study")
    broken["rigs"].clear()
    broken["at"], broken["action"] = at, action
    study = open_study(root)
    try:
        result = run_trial(study, "P01", slot_of(root, "skingrip"), open_rig=broken["open_rig"])
    finally:
        study.close()
    return root, result, broken["rigs"][0]


def _stopped_safely(root, result, rig, ticks):
    profile = load_profile("skingrip")
    assert result.status == "aborted"
    assert len(samples(root, result.attempt_id)) == ticks
    assert rig.motors.goals == (profile.motors.open_position,) * 2 and max(abs(rig.world.theta)) < 0.02
    report = json.loads(events(root, result.attempt_id, "safe_stop_report")[0]["detail"])
    assert report["robot_stop"] == report["open_fingers"] == report["back_away"] == "ok"
    assert report["z_after_m"] - report["z_before_m"] == pytest.approx(profile.safety.backoff_m, abs=0.005)
    [att] = attempts(root, result.slot)
    assert att["status"] == "aborted" and att["abort_reason"] == result.reason
    return report


def _raise(exc):
    def action(rig):
        raise exc
    return action


def test_an_unexpected_error_mid_trial_still_ends_in_a_safe_stop(tmp_path, broken):
    root, result, rig = _run_broken(tmp_path, broken, 120, _raise(ZeroDivisionError("boom")))
    assert result.reason == "internal error: ZeroDivisionError: boom"
    _stopped_safely(root, result, rig, 119)


def test_a_port_error_is_a_communication_failure(tmp_path, broken):
    root, result, rig = _run_broken(tmp_path, broken, 90, _raise(OSError(5, "Input/output error")))
    assert result.reason.startswith("communication failure: OSError") and not result.by_operator
    _stopped_safely(root, result, rig, 89)


@pytest.mark.parametrize("signame,reason,operator", [
    ("SIGTERM", "the process received SIGTERM during the trial", False),
    ("SIGHUP", "the process received SIGHUP during the trial", False),  # the operator's terminal closed
    ("SIGQUIT", "the process received SIGQUIT during the trial", False),
    ("SIGTSTP", "operator abort (Ctrl-Z)", True),  # not a suspended process with the robot moving
])
def test_signals_during_a_trial_make_a_safe_stop(tmp_path, broken, signame, reason, operator):
    sig = getattr(signal, signame)

    def outside(signum, frame):  # what the signal does outside a trial here (the default would end or stop pytest)
        raise RuntimeError(f"{signame} reached the handler outside the trial")

    previous = signal.signal(sig, outside)
    try:
        root, result, rig = _run_broken(tmp_path, broken, 100, lambda rig: os.kill(os.getpid(), sig))
        assert signal.getsignal(sig) is outside  # put back after the trial
    finally:
        signal.signal(sig, previous)
    assert result.reason == reason and result.by_operator == operator
    _stopped_safely(root, result, rig, 99)


def test_a_second_ctrl_c_cannot_cut_the_safe_stop_short(tmp_path, broken):
    def ctrl_c_twice(rig):
        stop = rig.robot.stop

        def stop_and_press_again():
            os.kill(os.getpid(), signal.SIGINT)  # the operator presses Ctrl-C again during the stop
            stop()

        rig.robot.stop = stop_and_press_again
        raise KeyboardInterrupt

    try:
        root, result, rig = _run_broken(tmp_path, broken, 100, ctrl_c_twice)
    except KeyboardInterrupt:
        pytest.fail("the second Ctrl-C escaped the safe stop")
    assert result.reason == "operator abort (Ctrl-C)" and result.by_operator
    _stopped_safely(root, result, rig, 99)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_system_exit_mid_trial_stops_safely_records_and_goes_on(tmp_path, broken):
    root = make_study(tmp_path / "study")
    broken["rigs"].clear()
    broken["at"], broken["action"] = 80, _raise(SystemExit(3))
    with open_study(root) as study, pytest.raises(SystemExit):
        run_trial(study, "P01", 1, open_rig=broken["open_rig"])
    [att] = attempts(root, 1)
    assert att["status"] == "aborted" and att["abort_reason"] == "process exiting (SystemExit)"
    rig = broken["rigs"][0]
    assert rig.motors.goals == (2048, 2048) and len(samples(root, att["id"])) == 79


def test_the_stop_keeps_going_when_a_step_fails(tmp_path, broken):
    def stop_fails(rig):
        def no():
            raise RuntimeError("stop refused")
        rig.robot.stop = no
        rig.inject("sensor-disconnect")

    root, result, rig = _run_broken(tmp_path, broken, 100, stop_fails)
    report = json.loads(events(root, result.attempt_id, "safe_stop_report")[0]["detail"])
    assert report["robot_stop"] == "failed: RuntimeError: stop refused"
    assert report["open_fingers"] == report["back_away"] == "ok"
    assert max(abs(rig.world.theta)) < 0.02


# ------------------------------------------------------------------ the abort key in the live view


@pytest.mark.parametrize("key,name", [("q", "q"), ("\x1b", "Esc")])
def test_the_abort_key_in_a_real_terminal(tmp_path, key, name):
    import pexpect

    root = make_study(tmp_path / "study")
    program, *args = skingrip_cmd("--study", root, "run-trial", "--participant", "P01", "--next", "--realtime", "--no-images")
    child = Terminal(program, args, env=dict(os.environ, TERM="xterm"), timeout=30, encoding="utf-8", dimensions=(40, 100))
    try:
        child.expect("approach")  # the live view is up; the trial is running
        child.send(key)
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert child.exitstatus == 130, child.before
    [att] = attempts(root, 1)
    assert att["status"] == "aborted" and att["abort_reason"] == f"operator abort (key {name})"
    assert len(samples(root, att["id"])) >= 1
    report = json.loads(events(root, att["id"], "safe_stop_report")[0]["detail"])
    assert report["open_fingers"] == report["back_away"] == "ok"


def test_a_short_burst_of_garbage_lines_is_ridden_out(tmp_path, broken):
    """Invalid readings for fewer than stale_ticks ticks: the window mean skips them, the trial
    completes, and those ticks are stored with their raw readings missing (NULL)."""
    def two_garbage_lines(rig):
        read = rig.capacitance.read
        left = {"n": 2}

        def garbled():
            sample = read()
            if left["n"] > 0:
                left["n"] -= 1
                return type(sample)(sample.t, sample.seq, (float("nan"),) * len(sample.raw))
            return sample

        rig.capacitance.read = garbled

    root, result, rig = _run_broken(tmp_path, broken, 150, two_garbage_lines)
    assert result.status == "completed", result.reason
    rows = samples(root, result.attempt_id)
    missing = [r["tick"] for r in rows if r["raw_1"] is None]
    assert missing == [151, 152]


def test_at_a_terminal_the_sim_runs_in_real_time_and_the_last_frame_is_the_final_state(tmp_path):
    """An operator at a terminal watches a sim trial as it would run on the robot; a --fast
    trial's live view ends on where the trial ended (retract, 100 %), not on its last redraw."""
    import re

    import pexpect

    root = make_study(tmp_path / "study")
    program, *args = skingrip_cmd("--study", root, "run-trial", "--participant", "P01", "--next", "--no-images", "--no-questionnaire")
    child = Terminal(program, args, env=dict(os.environ, TERM="xterm"), timeout=30, encoding="utf-8", dimensions=(40, 100))
    try:
        child.expect("Running in real time, as on the robot")
        child.expect("approach")
        child.send("q")  # in real time the trial is still near its start: the operator stops it
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert child.exitstatus == 130
    [att] = attempts(root, 1)
    assert att["abort_reason"] == "operator abort (key q)" and att["duration_s"] < 20

    program, *args = skingrip_cmd("--study", root, "run-trial", "--participant", "P01", "--slot", "1", "--fast", "--no-images",
                                  "--no-questionnaire")
    child = Terminal(program, args, env=dict(os.environ, TERM="xterm"), timeout=60, encoding="utf-8", dimensions=(40, 100))
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    screen = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", child.before)
    last = screen[screen.rindex("trajectory #"):]
    assert "phase retract" in last and "100%" in last, last[:400]
