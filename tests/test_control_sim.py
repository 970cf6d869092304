"""Closed-loop control on the sim rig (Algorithms 1-2, eqs. 1-4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import run_trial_any_order as run_trial
from skingrip_cli.control import baseline as B
from skingrip_cli.control.normalize import normalize
from skingrip_cli.profiles import load_profile
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.sim.world import SimSettings
from skingrip_cli.study import attempts as A
from skingrip_cli.study import participants as P
from skingrip_cli.study.calibrations import get_calibration
from skingrip_cli.study.study import init_study
from skingrip_cli.usecases.calibration import calibrate_auto

DRIFT = SimSettings(drift=True, drift_amplitude_m=0.003)


def _study(tmp_path, protocol="skingrip-study", n=1, seed=5):
    study = init_study(tmp_path / "study", load_protocol(protocol_path(protocol)), seed=seed)
    for k in range(1, n + 1):
        pid = f"P{k:02d}"
        sp = simulated_participant(pid, k, seed)
        P.enroll(study, pid, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
                 [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
        for e in ("skingrip", "baseline"):
            calibrate_auto(study, pid, e)
    return study


def _slot_of(study, pid, effector, limb):
    return study.conn.execute("SELECT slot FROM schedule WHERE participant=? AND effector=? AND limb=? ORDER BY slot LIMIT 1",
                              (pid, effector, limb)).fetchone()[0]


@pytest.fixture(scope="module")
def one(tmp_path_factory):
    study = _study(tmp_path_factory.mktemp("ctl"))
    results = {}
    for eff in ("skingrip", "baseline"):
        for limb in ("arm", "leg"):
            results[(eff, limb)] = run_trial(study, "P01", _slot_of(study, "P01", eff, limb), settings=DRIFT)
    yield study, results
    study.close()


def test_trials_complete_with_the_papers_trajectories(one):
    study, results = one
    profile = {"skingrip": load_profile("skingrip"), "baseline": load_profile("baseline")}
    for (eff, limb), r in results.items():
        assert r.status == "completed", r.reason
        rows = A.read_samples(study, r.attempt_id)
        trajs = sorted({row["trajectory"] for row in rows})
        assert trajs == ([1, 2] if eff == "skingrip" else [1, 2, 3])
        dt = 1 / profile[eff].control.rate_hz
        for n, beta_deg in ((1, 0), (2, 60), (3, -60)):
            clean = [row for row in rows if row["trajectory"] == n and row["phase"] == "cleaning"]
            if n == 3 and eff == "skingrip":
                assert not clean
                continue
            assert clean, (eff, limb, n)
            if n > 1:  # after the rotate phase, β sits at the trajectory's value
                assert all(math.isclose(row["beta_rad"], math.radians(beta_deg), abs_tol=1e-9) for row in clean)
            else:
                assert all(row["beta_rad"] == 0.0 for row in clean)
            speeds = np.abs(np.diff([row["y_m"] for row in clean])) / dt
            assert np.median(speeds) == pytest.approx(0.04, abs=1e-9)
        # trajectory #1 runs start -> end, #2 back
        t1 = [row["y_m"] for row in rows if row["trajectory"] == 1 and row["phase"] == "cleaning"]
        t2 = [row["y_m"] for row in rows if row["trajectory"] == 2 and row["phase"] == "cleaning"]
        assert t1[-1] > t1[0] and t2[-1] < t2[0]
        assert r.calibration_version == 1


def test_sample_record_has_the_export_columns(one):
    study, results = one
    sk = A.read_samples(study, results[("skingrip", "arm")].attempt_id)[-1]
    for col in ["t_s", "trajectory", "phase", *(f"raw_{i}" for i in range(1, 9)), *(f"norm_{i}" for i in range(1, 9)),
                "theta_left", "theta_right", "motor_goal_left", "motor_goal_right", "motor_present_left", "motor_present_right",
                "y_m", "z_m", "x_m", "alpha_rad", "gamma_rad", "beta_rad"]:
        assert col in sk and sk[col] is not None, col
    base = A.read_samples(study, results[("baseline", "arm")].attempt_id)[-1]
    assert base["raw_7"] is None and base["theta_left"] is None and base["raw_6"] is not None


def _cal(study, r):
    att = A.attempt(study, r.attempt_id)
    return get_calibration(study, att["calibration_id"])


def test_normalized_values_recomputed_from_raw(one):
    study, results = one
    for key, r in results.items():
        n = 8 if key[0] == "skingrip" else 6
        cal = _cal(study, r)
        rows = A.read_samples(study, r.attempt_id)
        raw = np.array([[row[f"raw_{i}"] for i in range(1, n + 1)] for row in rows])
        checked = 0
        for k, row in enumerate(rows):
            stored = [row[f"norm_{i}"] for i in range(1, n + 1)]
            if k < 4:
                assert all(v is None for v in stored)  # Algorithm line 3: the first samples only fill the window
                continue
            expect = normalize(raw[k - 4:k + 1].mean(axis=0), np.array(cal.c_min), np.array(cal.c_max))
            if row["phase"] in ("retract",) and all(v is None for v in stored):
                continue
            np.testing.assert_allclose(stored, expect, rtol=0, atol=1e-9)
            checked += 1
        assert checked > 100


def test_skingrip_motor_steps_follow_eq1(one):
    study, results = one
    K = np.asarray(load_profile("skingrip").control.gains.K_theta)
    eta = load_profile("skingrip").control.eta_s
    cap = load_profile("skingrip").control.theta_step_max_rad
    for limb in ("arm", "leg"):
        r = results[("skingrip", limb)]
        th1 = np.array(_cal(study, r).thresholds["s1"])
        rows = A.read_samples(study, r.attempt_id)
        stepped = capped = 0
        for prev, row in zip(rows, rows[1:]):
            step = np.array([row["theta_left"] - prev["theta_left"], row["theta_right"] - prev["theta_right"]])
            if row["phase"] == "retract":  # the end of the trial: fingers open
                assert row["theta_left"] == row["theta_right"] == 0.0
                continue
            if row["phase"] not in ("closure", "cleaning", "rotate"):
                assert np.all(step == 0.0)
                continue
            e_s = th1 - np.array([row[f"norm_{i}"] for i in range(1, 7)])
            if row["phase"] == "closure" and np.linalg.norm(e_s) < eta:
                assert np.all(step == 0.0)  # closure ends here: "until ||e_s|| < eta_s"
                continue
            np.testing.assert_allclose(step, np.clip(K @ e_s, -cap, cap), rtol=0, atol=1e-9)
            stepped += 1
            capped += bool(np.any(np.abs(K @ e_s) > cap))
        assert stepped > 200
        assert capped > 0  # the closure's first steps are limited (theta_step_max_rad)


def _phase_rows(rows, phase):
    return [r for r in rows if r["phase"] == phase]


def test_skingrip_loop_is_stable_with_limb_drift(one):
    study, results = one
    for limb in ("arm", "leg"):
        r = results[("skingrip", limb)]
        cal = _cal(study, r)
        th1 = np.array(cal.thresholds["s1"])
        rows = A.read_samples(study, r.attempt_id)
        phases = [row["phase"] for row in rows]
        assert "closure" in phases and "cleaning" in phases  # Approach ended, Closure ended
        closure = _phase_rows(rows, "closure")
        last = closure[-1]
        e_last = th1 - np.array([last[f"norm_{i}"] for i in range(1, 7)])
        assert np.linalg.norm(e_last) < load_profile("skingrip").control.eta_s
        cleaning = _phase_rows(rows, "cleaning")
        near = [np.all(np.abs(th1 - np.array([row[f"norm_{i}"] for i in range(1, 7)])) < 0.1) for row in cleaning]
        assert np.mean(near) >= 0.9, np.mean(near)


def test_baseline_keeps_alignment_small_with_limb_drift(one):
    study, results = one
    for limb in ("arm", "leg"):
        r = results[("baseline", limb)]
        th = np.array(_cal(study, r).thresholds["r"])
        cleaning = _phase_rows(A.read_samples(study, r.attempt_id), "cleaning")
        terms = np.array([B.alignment(np.array([row[f"norm_{i}"] for i in range(1, 7)]), th) for row in cleaning])
        # alignment: lateral x_r, yaw alpha_r, tilt gamma_r stay small; z_r keeps contact
        small = np.all(np.abs(terms[:, [0, 2, 3]]) < 0.25, axis=1)
        assert np.mean(small) >= 0.9, np.mean(small)
        assert np.median(np.abs(terms[:, 1])) < 0.3
        in_contact = [max(row["norm_2"], row["norm_5"]) > 0.1 for row in cleaning]
        assert np.mean(in_contact) >= 0.9


def _flipped(profile, path, index):
    g = profile.control.gains.model_dump()
    matrix = [list(row) for row in g[path]]
    i, j = index
    matrix[i][j] = -matrix[i][j]
    if path == "K_theta":
        matrix[1] = [-v for v in matrix[1]]
        matrix[0] = [-abs(v) for v in matrix[0]]
    g[path] = matrix
    gains = type(profile.control.gains).model_validate(g)
    return profile.model_copy(update={"control": profile.control.model_copy(update={"gains": gains})})


@pytest.mark.parametrize("effector,path,index", [
    ("skingrip", "K_theta", (0, 0)),  # the fingers open instead of closing
    ("skingrip", "K_s", (0, 0)),  # the tool dives when it should back off
    ("baseline", "K_r", (1, 1)),  # the rigid tool dives into the limb
])
def test_a_flipped_gain_makes_the_loop_fail(tmp_path, effector, path, index):
    study = _study(tmp_path)
    slot = _slot_of(study, "P01", effector, "arm")
    good = run_trial(study, "P01", slot, settings=DRIFT)
    assert good.status == "completed"
    bad = run_trial(study, "P01", slot, settings=DRIFT, profile=_flipped(load_profile(effector), path, index))
    assert bad.status == "aborted", "a flipped gain should end in a safe stop"
    assert bad.reason
    study.close()


@pytest.mark.sim_study
def test_twelve_participants_skingrip_cleans_more(tmp_path):
    from skingrip_cli.usecases.demo import cleaning_table

    study = _study(tmp_path, n=12, seed=20250)
    for k in range(1, 13):
        pid = f"P{k:02d}"
        for limb in ("arm", "leg"):
            for eff in ("skingrip", "baseline"):
                r = run_trial(study, pid, _slot_of(study, pid, eff, limb))
                assert r.status == "completed", r.reason
    table = cleaning_table(study)
    for limb in ("arm", "leg"):
        for view in ("top", "side", "bottom"):
            assert table[("skingrip", limb)][view] > table[("baseline", limb)][view], (limb, view, table)
        assert table[("skingrip", limb)]["bottom"] - table[("baseline", limb)]["bottom"] >= 20
    study.close()


def test_an_approach_that_never_finds_the_skin_stops(tmp_path):
    """A threshold the readings can never reach: the supervisor ends the approach, nothing hangs."""
    study = _study(tmp_path)
    slot = _slot_of(study, "P01", "baseline", "arm")
    study.conn.execute("UPDATE calibrations SET thresholds=? WHERE effector='baseline'", ('{"r": [5, 5, 5, 5, 5, 5]}',))
    r = run_trial(study, "P01", slot)
    assert r.status == "aborted" and "the approach lowered the tool" in r.reason, r.reason
    rows = A.read_samples(study, r.attempt_id)
    assert rows[0]["z_m"] - min(row["z_m"] for row in rows) <= load_profile("baseline").control.approach_max_m + 0.01
    study.close()


def test_a_closure_that_never_converges_stops(tmp_path):
    study = _study(tmp_path)
    slot = _slot_of(study, "P01", "skingrip", "arm")
    cal = study.conn.execute("SELECT thresholds FROM calibrations WHERE effector='skingrip'").fetchone()[0]
    import json

    th = json.loads(cal)
    th["s1"] = [0.99, 0.2, 0.99, 0.2, 0.99, 0.2]  # no single finger bend meets these
    study.conn.execute("UPDATE calibrations SET thresholds=? WHERE effector='skingrip'", (json.dumps(th),))
    profile = load_profile("skingrip")
    profile = profile.model_copy(update={"control": profile.control.model_copy(update={"closure_max_s": 5.0})})
    r = run_trial(study, "P01", slot, profile=profile)
    assert r.status == "aborted" and "Closure did not reach full contact" in r.reason, r.reason
    study.close()
