"""The safe stop: stop the robot, open the fingers, back the tool away from the limb, and say
what each step did, as measured on the robot afterwards.

Used wherever the robot may be near a limb when something ends: a trial that stops early
(:mod:`skingrip_cli.usecases.trial`), every way out of the operator's calibration
(:mod:`skingrip_cli.usecases.interactive_calibration`), and ``skingrip back-away``.

A step's outcome in the report (``robot_stop``, ``open_fingers``, ``back_away``) is one of:

- ``ok``: asked, and the robot shows it done (the fingers read open; the tool rose by the
  profile's ``backoff_m``, less 5 mm);
- ``did not move: ...``/``did not open: ...``: asked without an error, but the readings
  afterwards show it did not happen (a robot whose boards are gone keeps its last readings);
- ``sent, not confirmed: ...``: asked without an error, but nothing can be read back;
- ``failed: ...``: the request raised;
- ``could not be asked: ...``: the robot did not answer at all;
- ``not confirmed: ...`` (``robot_stop``): the robot's status stopped updating, so its readings
  are the last ones it sent (a robot whose boards are gone);
- ``skipped: the runstop ...``: the tool holds while the runstop is pressed.

:func:`tool_may_be_on_limb` says whether the report leaves the tool possibly on the limb; the
records then open a draft incident that says so.
"""

from __future__ import annotations

import time

SAFE_STOP_OPEN_TRIES = 3
SAFE_STOP_SETTLE_S = 3.0  # longest the safe stop waits for the fingers to open, then for the back-away
SETTLED_TOL_M = 1e-3  # the stop waits (up to SAFE_STOP_SETTLE_S) for the tool to come within a millimetre
REACHED_TOL_M = 0.005  # the back-away counts as done within 5 mm of its distance (steppers stop near a target, not on it)
MOVED_M = 1e-3  # less than this is no movement
FINGER_TOL_UNITS = 20
STEPS = {"robot_stop": "the robot stopped", "open_fingers": "the fingers opened", "back_away": "the tool backed away"}
RUNSTOP_SKIP = "skipped: the runstop is pressed; the tool holds its position until it is released"


def settle(rig, done, limit_s: float = SAFE_STOP_SETTLE_S) -> bool:
    """Let the rig carry out a motion until ``done()`` or ``limit_s`` seconds of the rig's own
    clock (:meth:`~skingrip_cli.rig.rig.Rig.clock`: the simulated world's on sim and emulated
    rigs, the wall clock on hardware, however fast its ``advance`` returns). Returns ``done()``."""
    t0 = rig.clock()
    while True:
        try:
            if done():
                return True
        except Exception:
            return False
        if rig.clock() - t0 >= limit_s:
            return False
        try:
            rig.advance(rig.dt)
        except Exception:  # a device gone (the capacitance board that stopped the trial): time passes anyway
            if rig.world is not None:
                return False  # a simulated world that cannot step: nothing more will happen
            time.sleep(rig.dt)


def safe_stop(rig, profile) -> dict:
    """Stop the robot, open the fingers, back the tool away (in that order: the fingers let go of
    the limb before the tool moves). Every step is tried whatever the others did; returns what
    happened, measured (see the module docstring), with ``z_before_m``/``z_after_m`` and the
    motors' ``motor_present`` as read.

    With the runstop pressed the robot holds still and the tool is not backed away (stretch_body
    drops what is sent meanwhile): ``skingrip back-away`` does it once the operator has released
    the runstop."""
    report: dict = {}

    def z_now():
        try:
            return float(rig.robot.pose().z)
        except Exception:
            return None

    _ask(report, "robot_stop", rig.robot.stop)
    z_before = z_now()
    if z_before is None and report["robot_stop"] == "ok":
        report["robot_stop"] = "could not be asked: the robot does not answer (its pose cannot be read)"
    elif report["robot_stop"] == "ok" and not _answering(rig):
        report["robot_stop"] = ("not confirmed: the robot's status stopped updating (its boards may be gone or "
                                "unpowered); what it reads is its last status")
    if rig.motors is not None:
        if _ask(report, "open_fingers", rig.motors.open_fingers, SAFE_STOP_OPEN_TRIES):
            if not settle(rig, lambda: _fingers_open(rig, profile)):
                report["open_fingers"] = _fingers_not_open(rig, profile)
    try:
        runstopped = bool(rig.robot.runstopped())
    except Exception:
        runstopped = False
    distance = profile.safety.backoff_m
    if runstopped:
        report["back_away"] = RUNSTOP_SKIP
    elif z_before is None:
        report["back_away"] = "could not be asked: the robot does not answer (its pose cannot be read)"
    elif _ask(report, "back_away", lambda: rig.robot.back_away(distance)):
        def risen() -> bool:
            if rig.motors is not None:  # a read keeps the motors' Bus Watchdog fed while the tool rises
                _fingers_open(rig, profile)
            return (z := z_now()) is None or z >= z_before + distance - SETTLED_TOL_M

        settle(rig, risen)
        report["back_away"] = back_away_outcome(z_before, z_now(), distance)
    report["z_before_m"], report["z_after_m"] = z_before, z_now()
    if rig.motors is not None:
        try:
            st = rig.motors.read_state()
            report["motor_present"] = [st.present_left, st.present_right]
        except Exception as exc:
            report["motor_present"] = f"unknown: {type(exc).__name__}: {exc}"
    return report


ANSWER_WAIT_S = 0.5  # stretch_body reads each board's status many times a second


def _answering(rig) -> bool:
    """Whether the robot's status still updates (a robot without a status stamp: assumed so)."""
    stamp = getattr(rig.robot, "status_stamp", None)
    if not callable(stamp):
        return True
    try:
        first = stamp()
        return settle(rig, lambda: stamp() != first, ANSWER_WAIT_S)
    except Exception:
        return False


def back_away_outcome(z_before: float, z_after: float | None, distance_m: float) -> str:
    """A back-away's outcome from the tool's height before and after it (see the module docstring)."""
    if z_after is None:
        return "could not be asked: the robot stopped answering (its pose cannot be read)"
    rose = z_after - z_before
    if rose >= distance_m - REACHED_TOL_M:
        return "ok"
    if rose < MOVED_M:
        return f"did not move: the tool stayed at z {z_after * 1000:.1f} mm (asked to rise {distance_m * 1000:.0f} mm)"
    return f"did not move far enough: the tool rose {rose * 1000:.1f} of {distance_m * 1000:.0f} mm"


def _ask(report: dict, name: str, action, tries: int = 1) -> bool:
    err: Exception | None = None
    for _ in range(tries):
        try:
            action()
            report[name] = "ok"
            return True
        except Exception as exc:
            err = exc
    report[name] = f"failed: {type(err).__name__}: {err}"
    return False


def _fingers_open(rig, profile) -> bool:
    try:
        st = rig.motors.read_state()
    except Exception:
        return False
    o = profile.motors.open_position
    return abs(st.present_left - o) <= FINGER_TOL_UNITS and abs(st.present_right - o) <= FINGER_TOL_UNITS


def _fingers_not_open(rig, profile) -> str:
    try:
        st = rig.motors.read_state()
    except Exception as exc:
        return f"sent, not confirmed: the motors do not answer ({type(exc).__name__}: {exc})"
    return f"did not open: the motors read {st.present_left} and {st.present_right} (open is {profile.motors.open_position})"


def tool_may_be_on_limb(report: dict | None) -> bool:
    """Whether the tool may still be on or near the limb after this stop: its back-away did not
    happen as measured (the runstop, a robot that is gone or did not move)."""
    return report is not None and report.get("back_away", "ok") != "ok"


def describe(report: dict | None) -> str:
    """One sentence on what the safe stop did, from what it measured."""
    text = what_stopped(report)
    return text[0].upper() + text[1:]


def what_stopped(report: dict | None) -> str:
    """:func:`describe` as a phrase for the middle of a sentence (lower case first)."""
    if not report:
        return "nothing had moved yet"
    done = [w for k, w in STEPS.items() if report.get(k) == "ok"]
    failed = [f"{k.replace('_', ' ')} {v}" for k, v in report.items() if k in STEPS and v != "ok"]
    text = ", ".join(done) if done else "no step of the safe stop succeeded"
    text += "" if not failed else " (" + "; ".join(failed) + ")"
    if tool_may_be_on_limb(report) and report.get("back_away") != RUNSTOP_SKIP:
        text += ". THE TOOL MAY STILL BE ON THE PARTICIPANT: check, and free them by hand if the robot does not answer"
    return text
