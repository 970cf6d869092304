"""Fault drills through the real CLI: every fault x effector (where it applies) x rig.

Each case runs ``skingrip run-trial --inject FAULT@SECONDS`` and checks that the trial stopped
within 3 ticks of the fault, exited 1 (130 for the operator), recorded the attempt as aborted
with the reason and the fault as an event, kept every sample up to the fault, ended with the
fingers open and the tool backed away, and that the slot then runs again as attempt 2.

The ``rig`` axis covers every backend that registers drills (``registry.BACKENDS[name].drills``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import pytest

from safety_support import FIRST, attempts, cli, events, make_study, samples, slot_of
from skingrip_cli.errors import UsageError
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig import registry
from skingrip_cli.safety.faults import FAULTS, RIG_FAULTS, FaultPlan, Injection, applies, parse_spec, parse_specs
from skingrip_cli.usecases import trial as runner
from skingrip_cli.usecases.study_rig import open_study_rig

RIGS = ["sim", "emulated"]
EFFECTORS = ["skingrip", "baseline"]
AT_S = 10.0  # cleaning, trajectory #1, for both tools in the pilot study (P01, seed 7)

REASON = {
    "sensor-disconnect": "disconnected",
    "sensor-stale": "stale",
    "sensor-garbage": "invalid",
    "electrode-saturated": "saturated",
    "motor-no-reply": "no status packet",
    "motor-crc": "CRC",
    "motor-overload": "overload",
    "runstop": "runstop",
    "operator-abort": "operator abort (key q",
    "ctrl-c": "operator abort (Ctrl-C)",
}
OPERATOR = {"operator-abort", "ctrl-c"}

CASES = [pytest.param(rig, eff, fault, id=f"{rig}-{eff}-{fault}")
         for rig in RIGS for eff in EFFECTORS for fault in FAULTS if applies(fault, eff == "skingrip")]


def test_the_matrix_covers_every_fault_and_skips_only_motor_faults_on_the_baseline():
    assert set(REASON) == set(FAULTS)
    combos = {(c.values[1], c.values[2]) for c in CASES}
    assert {f for e, f in combos if e == "skingrip"} == set(FAULTS)
    assert {f for e, f in combos if e == "baseline"} == {f for f, d in FAULTS.items() if d.part != "motors"}


@pytest.fixture
def opened(monkeypatch):
    """Watches the rigs the command's trials open (the study's rig, unchanged, through the runner's
    rig factory): keeps each rig and the tool's actual height when the safe stop began (the
    moment ``robot.stop`` is called)."""
    seen = []

    def spy(*args, **kw):
        rig = open_study_rig(*args, **kw)
        rig.z_at_stop = []
        stop = rig.robot.stop

        def watched_stop():
            rig.z_at_stop.append(rig.robot.pose().z)
            stop()

        rig.robot.stop = watched_stop
        seen.append(rig)
        return rig

    monkeypatch.setattr(runner, "run_trial", functools.partial(runner.run_trial, open_rig=spy))
    return seen


def _fingers(rig):
    """(goal positions last sent, actual θ of both fingers)."""
    if rig.name == "emulated":  # what the motors on the bus were last told, as they stopped with the rig
        ids = rig.profile.motors.ids
        goals = (rig.devices_report.goal_positions[ids.left], rig.devices_report.goal_positions[ids.right])
    else:
        goals = tuple(rig.motors.goals)
    return goals, tuple(float(t) for t in rig.world.theta)


@pytest.mark.parametrize("rig,effector,fault", CASES)
def test_fault_drill_ends_in_a_safe_stop(tmp_path, capsys, opened, rig, effector, fault):
    pid = FIRST[effector]  # whose next slot is this effector's
    root = make_study(tmp_path / "study", rig=rig, pids=(pid,))
    opened.clear()
    slot = slot_of(root, effector, pid=pid)
    assert slot == 1
    profile = load_profile(effector)
    dt = 1.0 / profile.control.rate_hz

    code, out, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", pid, "--next", "--inject",
                         f"{fault}@{AT_S:g}")

    assert code == (130 if fault in OPERATOR else 1), err
    assert "ABORTED" in err and REASON[fault] in err
    [att] = attempts(root, slot, pid)
    assert att["status"] == "aborted" and REASON[fault] in att["abort_reason"]
    # the drill and the stop are in the events, at trial time
    [plan] = events(root, att["id"], "fault_plan")
    assert plan["detail"] == f"drill: {fault}@{AT_S:g}"
    [fired] = events(root, att["id"], "fault_injected")
    assert fired["detail"].startswith(fault) and fired["t_s"] == pytest.approx(AT_S, abs=1e-6)
    [stop] = events(root, att["id"], "safe_stop")
    assert stop["detail"] == att["abort_reason"]
    report = json.loads(events(root, att["id"], "safe_stop_report")[0]["detail"])
    assert report["robot_stop"] == "ok"
    # every sample up to the fault is kept, contiguous, and the stop came within 3 ticks
    rows = samples(root, att["id"])
    assert [r["tick"] for r in rows] == list(range(1, len(rows) + 1))
    before = [r for r in rows if r["t_s"] < AT_S - 1e-9]
    assert len(before) == round(AT_S / dt)  # all ticks before the fault's time
    stop_tick = len(rows) + 1  # the tick during which the supervisor stopped (not stored)
    assert 1 <= stop_tick - len(before) <= 3, (len(before), stop_tick)
    assert stop["t_s"] == pytest.approx(len(rows) * dt)
    # the rig after the safe stop: fingers open, tool backed away (held, under a runstop)
    [r] = opened
    assert len(r.z_at_stop) == 1
    z_stop, z_end = r.z_at_stop[0], r.robot.pose().z
    if fault == "runstop":
        assert report["back_away"].startswith("skipped")
        assert z_end == pytest.approx(z_stop, abs=1e-3)  # holds still while the runstop is pressed
    else:
        assert report["back_away"] == "ok"
        assert z_end - z_stop == pytest.approx(profile.safety.backoff_m, abs=0.005)
    if profile.motors is not None:
        goals, theta = _fingers(r)
        assert goals == (profile.motors.open_position,) * 2
        assert max(abs(t) for t in theta) < 0.02
        assert max(abs(rows[-1]["theta_left"]), abs(rows[-1]["theta_right"])) > 0.5  # they were closed on the limb
        if fault in ("motor-no-reply", "motor-crc"):  # sent, but the motors cannot be read back: the report says so
            assert report["open_fingers"].startswith("sent, not confirmed: the motors do not answer")
        else:
            assert report["open_fingers"] == "ok"

    # the slot runs again as attempt 2 and completes
    code, out, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", pid, "--next")
    assert code == 0, err
    assert f"Slot {slot} attempt 2 completed" in out
    again = attempts(root, slot, pid)
    assert [(a["attempt"], a["status"]) for a in again] == [(1, "aborted"), (2, "completed")]


@pytest.mark.parametrize("fault,at_s", [
    ("sensor-disconnect", 0.0),  # before the first tick
    ("sensor-stale", 0.0),
    ("sensor-garbage", 0.2),  # while the control window fills
    ("electrode-saturated", 0.0),
    ("motor-overload", 2.0),  # approach
    ("motor-no-reply", 6.0),  # closure
    ("runstop", 6.0),
    ("ctrl-c", 2.0),
])
def test_faults_in_other_phases_stop_within_3_ticks(tmp_path, capsys, opened, fault, at_s):
    root = make_study(tmp_path / "study")
    opened.clear()
    slot = slot_of(root, "skingrip")
    code, _, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", "P01", "--slot", slot, "--inject",
                       f"{fault}@{at_s:g}")
    assert code == (130 if fault in OPERATOR else 1), err
    [att] = attempts(root, slot)
    assert att["status"] == "aborted" and REASON[fault] in att["abort_reason"]
    rows = samples(root, att["id"])
    before = [r for r in rows if r["t_s"] < at_s - 1e-9]
    assert len(before) == round(at_s * 10)
    assert 1 <= len(rows) + 1 - len(before) <= 3
    [r] = opened
    goals, theta = _fingers(r)
    assert goals == (2048, 2048) and max(abs(t) for t in theta) < 0.02


def test_two_drills_in_one_trial_the_first_one_stops_it(tmp_path, capsys, opened):
    root = make_study(tmp_path / "study")
    slot = slot_of(root, "skingrip")
    code, _, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", "P01", "--slot", slot,
                       "--inject", "motor-crc@12", "--inject", "sensor-disconnect@9.5")
    assert code == 1
    [att] = attempts(root, slot)
    assert "disconnected" in att["abort_reason"]
    assert [e["detail"].split()[0] for e in events(root, att["id"], "fault_injected")] == ["sensor-disconnect"]
    [left] = events(root, att["id"], "fault_not_injected")
    assert left["detail"].startswith("motor-crc@12")


def test_a_drill_after_the_trial_ends_is_reported_and_the_trial_completes(tmp_path, capsys, opened):
    root = make_study(tmp_path / "study")
    slot = slot_of(root, "skingrip")
    code, out, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", "P01", "--slot", slot, "--inject",
                         "runstop@900")
    assert code == 0
    assert "never fired" in err and "runstop@900" in err
    [att] = attempts(root, slot)
    assert att["status"] == "completed"
    assert len(events(root, att["id"], "fault_not_injected")) == 1


# ------------------------------------------------------------------ refusals: exit 2, nothing written


def _nothing_written(root):
    assert attempts(root) == []


@pytest.mark.parametrize("spec,message", [
    ("bogus@3", "unknown fault 'bogus'"),
    ("motor-crc", "say when"),
    ("motor-crc@", "FAULT@SECONDS"),
    ("@3", "FAULT@SECONDS"),
    ("motor-crc@-1", "FAULT@SECONDS"),
    ("motor-crc@nan", "FAULT@SECONDS"),
    ("motor-crc@inf", "FAULT@SECONDS"),
    ("motor-crc@1e3", "FAULT@SECONDS"),
    ("motor-crc@99999", "beyond any trial"),
    ("motor-crc@3@4", "FAULT@SECONDS"),
])
def test_malformed_or_unknown_drills_are_refused(tmp_path, capsys, spec, message):
    root = make_study(tmp_path / "study")
    code, out, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", "P01", "--next", "--inject", spec)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    _nothing_written(root)


def test_motor_drills_are_refused_for_the_baseline(tmp_path, capsys):
    root = make_study(tmp_path / "study")
    code, _, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", "P01", "--slot", slot_of(root, "baseline"),
                       "--inject", "motor-overload@3")
    assert code == 2 and "no tendon motors" in err
    _nothing_written(root)


def test_drills_are_refused_on_the_hardware_rig(tmp_path, capsys):
    root = make_study(tmp_path / "study", rig="hardware", calibrate=False)
    code, _, err = cli(capsys, "--study", root, "run-trial", "--no-images", "--participant", "P01", "--next", "--inject", "runstop@3")
    assert code == 2 and "hardware" in err and len(err.strip().splitlines()) == 1
    _nothing_written(root)
    # the library refuses too, whoever calls it
    plan = parse_specs(["runstop@3"])
    with pytest.raises(UsageError, match="hardware"):
        plan.check(dataclasses.replace(registry.backend("hardware"), drills=RIG_FAULTS), "skingrip", True)


def test_a_rig_without_the_drill_refuses_it_before_the_trial():
    plan = parse_specs("sensor-garbage@1")
    with pytest.raises(UsageError, match="does not support the sensor-garbage drill"):
        plan.check(dataclasses.replace(registry.backend("emulated"), drills=frozenset({"sensor-stale"})), "skingrip", True)
    no_drills = dataclasses.replace(registry.backend("emulated"), drills=frozenset())
    parse_specs("operator-abort@1").check(no_drills, "baseline", False)  # operator drills need no rig support


# ------------------------------------------------------------------ the parser and the plan


def test_parse_spec():
    assert parse_spec("motor-crc@12.5") == Injection("motor-crc", 12.5)
    assert parse_spec(" Runstop@0 ") == Injection("runstop", 0.0)
    assert parse_spec("ctrl-c@.5") == Injection("ctrl-c", 0.5)
    assert str(parse_spec("sensor-stale@3.")) == "sensor-stale@3"


def test_plan_fires_each_drill_once_at_its_tick_in_time_order():
    class FakeRig:
        def __init__(self):
            self.got = []

        def inject(self, name):
            self.got.append(name)

    plan = FaultPlan([Injection("runstop", 0.3), Injection("sensor-stale", 0.1)])
    rig, recorded = FakeRig(), []
    for k in range(6):
        plan.before_tick(k * 0.1, rig, lambda inj, t: recorded.append((inj.fault, round(t, 6))))
    assert rig.got == ["sensor-stale", "runstop"]
    assert recorded == [("sensor-stale", 0.1), ("runstop", 0.3)]  # 3 * 0.1 = 0.30000000000000004 is due at 0.3
    assert plan.pending == []


def test_operator_drills_raise_what_the_operator_would():
    from skingrip_cli.errors import OperatorAbort

    with pytest.raises(OperatorAbort):
        parse_specs("operator-abort@0").before_tick(0.0, None)
    with pytest.raises(KeyboardInterrupt):
        parse_specs("ctrl-c@0").before_tick(0.0, None)
    assert math.isfinite(parse_spec("ctrl-c@3600").at_s)
