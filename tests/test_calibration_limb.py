"""Calibration and the limb it is used on (issue: the operator's workflow, item 3).

An operator calibration taken on the arm that passed every check ended leg trials at closure on
the motors' current limit. The cause was the closure law, not the limit nor the thresholds:
eq. (1) acts on the mean of the last five readings, about 0.2 s late at 10 Hz, and its first
steps (0.5 rad a tick) closed the fingers a whole radian past full contact before the mean said
so. ``control.theta_step_max_rad`` limits each step. The protocol's ``calibration:`` option
says whether each limb needs its own calibration; after a stop by the grip the tool says so and
offers to calibrate on the trial's limb.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration_helpers import PID, do_open_air, do_tight, make_study, open_session, settled, ticks_until
from skingrip_cli.control import skingrip as S
from skingrip_cli.errors import UsageError
from skingrip_cli.profiles import load_profile
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.safety.supervisor import grip_stop
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import calibrations as C
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study
from skingrip_cli.usecases.calibration import calibrate_auto, recalibration_advice, save_operator_calibration
from skingrip_cli.usecases.session import next_step
from skingrip_cli.usecases.trial import prepare, run_trial


def _slot(study, effector, limb):
    return study.conn.execute("SELECT slot FROM schedule WHERE participant=? AND effector=? AND limb=? ORDER BY slot LIMIT 1",
                              (PID, effector, limb)).fetchone()[0]


def _tight_operator_calibration(study, extra: int = 3):
    """An operator who tightens until the simulated participant says "comfortable, full
    contact", then ``extra`` steps more while they still say so: every check passes."""
    s = open_session(study, "skingrip")
    do_open_air(s)
    do_tight(s)
    ticks_until(s, settled(3, "adjust"), ["enter"])
    ticks_until(s, lambda m, v: m.arrived(), ["down"] * 2 + ["]"] * 7)
    said = []
    for _ in range(40):
        ticks_until(s, lambda m, v: m.arrived(), ["+"])
        said.append(ticks_until(s, lambda m, v: True).participant)
        if (said[-1] or "").startswith("comfortable"):
            break
    for _ in range(extra):
        ticks_until(s, lambda m, v: m.arrived(), ["+"])
        said.append(ticks_until(s, lambda m, v: True).participant)
    assert said[-1].startswith("comfortable"), said
    ticks_until(s, lambda m, v: m.st.phase in ("done", "refused"), ["enter"])
    assert s.machine.st.phase == "done", s.machine.problems
    ticks_until(s, lambda m, v: m.step == 4, ["enter"])
    s.rig.close()
    return save_operator_calibration(study, PID, s, "tight", "arm")


def _peak_current(study, attempt_id):
    return study.conn.execute("SELECT MAX(MAX(motor_current_left_ma, motor_current_right_ma)) FROM samples WHERE attempt_id=?",
                              (attempt_id,)).fetchone()[0]


def test_eq1_steps_are_limited_per_tick():
    K = np.array([[0.2] * 3 + [0.0] * 3, [0.0] * 3 + [0.2] * 3])
    e = np.array([0.8, 0.8, 0.8, 0.05, 0.05, 0.05])
    assert np.allclose(S.motor_step(np.zeros(2), e, K), [0.48, 0.03])  # unlimited: eq. (1) as printed
    assert np.allclose(S.motor_step(np.zeros(2), e, K, 0.2), [0.2, 0.03])  # only the large step is cut
    assert np.allclose(S.motor_step(np.ones(2), -e, K, 0.2), [0.8, 0.97])  # loosening too
    assert load_profile("skingrip").control.theta_step_max_rad == pytest.approx(0.2)
    assert S.gains_from_profile(load_profile("skingrip")).theta_step_max == pytest.approx(0.2)


def test_a_tight_arm_calibration_no_longer_ends_leg_trials_at_the_current_limit(tmp_path):
    study = make_study(tmp_path, "sim", seed=6)
    cal = _tight_operator_calibration(study)
    assert cal.limb == "arm" and min(cal.thresholds["s1"]) > 0.85
    leg = _slot(study, "skingrip", "leg")
    profile = load_profile("skingrip")
    limit = profile.motors.current_limit_ma

    # the closure law as it was (no step limit): past full contact into the current limit
    unlimited = profile.model_copy(update={"control": profile.control.model_copy(update={"theta_step_max_rad": None})})
    before = run_trial(study, PID, leg, profile=unlimited, reason="test: the leg slot first")
    assert before.status == "aborted" and grip_stop(before.reason) and "motor current" in before.reason, before.reason
    # the tick whose reading stopped the trial is stored with the others: its current is the reason
    assert _peak_current(study, before.attempt_id) > limit

    after = run_trial(study, PID, leg, reason="test: the leg slot again")
    assert after.status == "completed", after.reason
    assert _peak_current(study, after.attempt_id) < 0.85 * limit


def _per_limb_study(tmp_path, mode):
    text = protocol_path("skingrip-study").read_text() + f"\ncalibration: {mode}\n"
    path = tmp_path / f"{mode}.yaml"
    path.write_text(text)
    study = init_study(tmp_path / mode, load_protocol(path), rig="sim", seed=5)
    sp = simulated_participant(PID, 1, 5)
    P.enroll(study, PID, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
             [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
    return study


def test_per_effector_calibration_serves_both_limbs_unless_a_limb_has_its_own(tmp_path):
    study = _per_limb_study(tmp_path, "per_effector")
    assert study.protocol.calibration == "per_effector"
    arm = calibrate_auto(study, PID, "skingrip")
    assert arm.limb == "arm"  # the protocol's first limb
    assert C.calibration_for(study, PID, "skingrip", "leg").version == arm.version
    assert prepare(study, PID, _slot(study, "skingrip", "leg"), "test: out of order").calibration.version == arm.version
    leg = calibrate_auto(study, PID, "skingrip", limb="leg")
    assert (leg.limb, leg.version) == ("leg", 2)
    assert C.calibration_for(study, PID, "skingrip", "leg").version == 2
    assert C.calibration_for(study, PID, "skingrip", "arm").version == 1  # the arm keeps its own
    assert "and on any limb without a calibration of its own" in C.scope(study, "leg")
    import csv

    from skingrip_cli.export import export_study

    export_study(study, tmp_path / "out", "csv", False)
    with open(tmp_path / "out" / "calibrations.csv", newline="") as f:
        assert [(r["version"], r["limb"]) for r in csv.DictReader(f) if r["effector"] == "skingrip"] == [("1", "arm"), ("2", "leg")]


def test_per_effector_and_limb_needs_a_calibration_on_each_limb(tmp_path):
    study = _per_limb_study(tmp_path, "per_effector_and_limb")
    calibrate_auto(study, PID, "skingrip")  # on the arm
    arm_slot, leg_slot = _slot(study, "skingrip", "arm"), _slot(study, "skingrip", "leg")
    assert prepare(study, PID, arm_slot, "test: out of order").calibration.limb == "arm"
    with pytest.raises(UsageError, match=r"no skingrip calibration taken on the leg .*--limb leg"):
        prepare(study, PID, leg_slot)
    # the session asks for the leg's calibration before the first leg trial (the arm slots are
    # taken out of this test study's plan so that the leg slot comes next)
    with study.conn:
        study.conn.execute("DELETE FROM schedule WHERE participant=? AND slot<?", (PID, leg_slot))
    step = next_step(study, PID)
    assert (step.kind, step.effector, step.limb) == ("calibrate", "skingrip", "leg")
    calibrate_auto(study, PID, "skingrip", limb="leg")
    assert next_step(study, PID).kind == "trial"
    assert C.scope(study, "leg") == "on the leg"


def test_after_a_grip_stop_the_tool_says_to_calibrate_on_the_trials_limb(tmp_path):
    study = _per_limb_study(tmp_path, "per_effector")
    cal = calibrate_auto(study, PID, "skingrip")
    why = "left motor current 955 mA above the limit 900 mA"
    advice = recalibration_advice(study, PID, "skingrip", "leg", why, cal.version)
    assert "taken on the arm, the trial ran on the leg" in advice
    assert "skingrip calibrate --participant P01 --effector skingrip --limb leg" in advice
    same = recalibration_advice(study, PID, "skingrip", "arm", "electrode 8 above the tight-contact limit 1.05 for 15 ticks", cal.version)
    assert "taken on the arm: calibrate again there with a looser comfortable contact" in same
    assert recalibration_advice(study, PID, "skingrip", "leg", "robot runstop pressed", cal.version) is None
    assert recalibration_advice(study, PID, "skingrip", "leg", None, cal.version) is None


def test_the_operator_is_offered_the_recalibration_and_only_y_starts_it(tmp_path, monkeypatch, capsys):
    from types import SimpleNamespace

    import skingrip_cli.cli.trial as T

    study = _per_limb_study(tmp_path, "per_effector")
    cal = calibrate_auto(study, PID, "skingrip")
    result = SimpleNamespace(participant=PID, effector="skingrip", limb="leg", calibration_version=cal.version,
                             reason="right motor current 912 mA above the limit 900 mA")
    started = []
    monkeypatch.setattr(T, "operator_calibration", lambda s, pid, eff, note, limb=None: started.append((pid, eff, limb)))
    answers = iter(["", "sure", "n"])
    monkeypatch.setattr("builtins.input", lambda prompt="": next(answers))
    T.offer_recalibration(study, result, True)
    assert started == []  # Enter and other words are not answers; n declines
    err = capsys.readouterr()
    assert "calibrate on the leg" in err.err and err.out.count("type y or n, then Enter") == 2
    answers = iter(["y"])
    T.offer_recalibration(study, result, True)
    assert started == [(PID, "skingrip", "leg")]
    T.offer_recalibration(study, result, False)  # no operator at the terminal: advice only
    assert len(started) == 1
