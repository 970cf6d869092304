"""Limb registration: stored in versions, used by trials (a sloppy one gives a worse trial on the
sim), required on the hardware rig; the operator's screen in a pseudo-terminal."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from skingrip_cli.interfaces import Pose
from skingrip_cli.study.registrations import latest_registration
from skingrip_cli.usecases.registration import register_auto

ARGS = ["--age", "40", "--sex", "f", "--weight", "70", "--height", "170", "--arm-length", "55", "--arm-diameters",
        "6,7,8,9,10", "--leg-length", "40", "--leg-diameters", "8,9,10,11,12", "--no-prompt"]


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "skingrip_cli", *map(str, args)], capture_output=True, text=True, timeout=300)


def _study(tmp_path, rig):
    root = tmp_path / f"study-{rig}"
    assert _cli("study", "init", root, "--protocol", "protocols/pilot.yaml", "--rig", rig, "--seed", "5").returncode == 0
    r = _cli("--study", root, "participant", "add", "P01", *ARGS)
    assert r.returncode == 0, r.stderr
    return root


def test_versions_and_error_against_the_simulated_limb(tmp_path):
    root = _study(tmp_path, "sim")
    from skingrip_cli.study.study import open_study

    with open_study(root) as s:
        good = register_auto(s, "P01", "arm")
        sloppy = register_auto(s, "P01", "arm", miss=Pose(y=0.02, z=0.004, x=0.015))
        assert (good.version, sloppy.version) == (1, 2)
        assert good.error_mm < 1.0
        assert sloppy.error_mm == pytest.approx(((20 ** 2) + (4 ** 2) + (15 ** 2)) ** 0.5, abs=2.0)
        assert latest_registration(s, "P01", "arm").id == sloppy.id
        assert latest_registration(s, "P01", "leg") is None


def test_a_sloppy_registration_gives_a_worse_trial_and_the_attempt_names_it(tmp_path):
    from skingrip_cli.study import attempts as A
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.trial import run_trial

    results = {}
    # 20 cm up the forearm, 3 cm off the top line (with the washcloth model of issue 16 a 15 cm miss
    # costs only about 4 points over the three views: the cloth's drape still takes cream up there)
    for name, miss in (("good", Pose()), ("sloppy", Pose(y=0.20, x=0.03))):
        root = _study(tmp_path / name, "sim")
        with open_study(root) as s:
            calibrate_auto(s, "P01", "skingrip")  # before the registration: the same calibration for both
            reg = register_auto(s, "P01", "arm", miss=miss)
            slot = next(r["slot"] for r in s.conn.execute("SELECT slot, effector, limb FROM schedule WHERE participant='P01' "
                                                          "ORDER BY slot") if r["effector"] == "skingrip" and r["limb"] == "arm")
            r = run_trial(s, "P01", slot)
            assert A.attempt(s, r.attempt_id)["registration_id"] == reg.id
            results[name] = r
    assert results["good"].status == "completed"
    good = sum(results["good"].cleaning.values())
    sloppy = sum(results["sloppy"].cleaning.values()) if results["sloppy"].status == "completed" else 0.0
    assert sloppy < good - 5.0, (results["good"].cleaning, results["sloppy"].cleaning, results["sloppy"].reason)


def test_hardware_trials_need_devices_then_a_registration(tmp_path):
    root = _study(tmp_path, "hardware")
    db = root / "study.sqlite"
    before = sqlite3.connect(db).execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
    r = _cli("--study", root, "run-trial", "--participant", "P01", "--next", "--no-questionnaire")
    assert r.returncode == 2 and "calibration" in r.stderr  # first things first: no calibration yet
    # with a calibration row in place, the next refusals are the devices, then the registration
    con = sqlite3.connect(db)
    with con:
        for eff in ("skingrip", "baseline"):
            n = 8 if eff == "skingrip" else 6
            con.execute("INSERT INTO calibrations (participant, effector, version, created_at, rig, method, c_min, c_max, noise,"
                        " thresholds, note) VALUES ('P01', ?, 1, 'now', 'hardware', 'operator', ?, ?, ?, '{}', NULL)",
                        (eff, str([1] * n), str([2] * n), str([0] * n)))
    r = _cli("--study", root, "run-trial", "--participant", "P01", "--next", "--no-questionnaire")
    assert r.returncode == 2 and "devices set" in r.stderr and "Traceback" not in r.stderr, r.stderr
    for eff in ("skingrip", "baseline"):
        extra = ["--motor-port", "/dev/null-motors"] if eff == "skingrip" else []
        assert _cli("--study", root, "devices", "set", "--effector", eff, "--capacitance-port", f"/dev/null-{eff}",
                    *extra).returncode == 0
    r = _cli("--study", root, "run-trial", "--participant", "P01", "--next", "--no-questionnaire")
    assert r.returncode == 2 and "skingrip register --participant P01 --limb" in r.stderr, r.stderr
    assert sqlite3.connect(db).execute("SELECT COUNT(*) FROM attempts").fetchone()[0] == before
    r = _cli("--study", root, "register", "--participant", "P01", "--limb", "arm", "--auto")
    assert r.returncode == 2 and "simulated limb" in r.stderr
    assert sqlite3.connect(db).execute("SELECT COUNT(*) FROM registrations").fetchone()[0] == 0


def test_the_export_names_the_registration_each_trial_used(tmp_path):
    import csv

    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.trial import run_trial

    root = _study(tmp_path, "sim")
    with open_study(root) as s:
        calibrate_auto(s, "P01", "skingrip")
        register_auto(s, "P01", "arm")
        second = register_auto(s, "P01", "arm", miss=Pose(x=0.004))
        slot = next(r["slot"] for r in s.conn.execute("SELECT slot, effector, limb FROM schedule WHERE participant='P01'")
                    if r["effector"] == "skingrip" and r["limb"] == "arm")
        run_trial(s, "P01", slot)
    r = _cli("--study", root, "export", "--out", tmp_path / "out", "--no-plots")
    assert r.returncode == 0, r.stderr
    trials = list(csv.DictReader(open(tmp_path / "out" / "trials.csv")))
    assert [t["registration_version"] for t in trials] == [str(second.version)]
    regs = list(csv.DictReader(open(tmp_path / "out" / "registrations.csv")))
    assert [(g["limb"], g["version"]) for g in regs] == [("arm", "1"), ("arm", "2")]
    assert float(regs[1]["error_mm"]) == pytest.approx(4.0, abs=0.5)
