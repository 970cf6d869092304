"""Every refusal of the operator's calibration: a clear reason, nothing saved.

Dead, noisy and drifting electrodes come from the sim's electrode-fault hook
(``SimSettings.electrode_faults``); C_max too close to C_min and thresholds outside (0, 1) come
from what an operator can really do wrong (not pressing in; taking thresholds off the skin or
pressing harder than at tight contact)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration_helpers import (
    PID,
    RIGS,
    do_open_air,
    do_thresholds,
    do_tight,
    finish,
    make_study,
    open_session,
    spawn_calibrate,
    stored,
    ticks_until,
)
from skingrip_cli.calibration.auto import CalibrationResult
from skingrip_cli.calibration.checks import CalibrationRefused, open_air_stats
from skingrip_cli.errors import FaultError
from skingrip_cli.profiles import load_profile
from skingrip_cli.sim.world import SimSettings
from skingrip_cli.usecases.calibration import calibrate_auto, save_result


@pytest.fixture(params=RIGS)
def rig(request):
    return request.param


REDO_OR_QUIT = {"r": "redo this step", "q": "quit without saving"}


def _refused(session, keys=REDO_OR_QUIT):
    m = session.machine
    assert m.st.phase == "refused"
    v = m.view()
    assert v.doing.startswith("Refused") and dict(v.keys) == keys
    return list(m.problems)


def _quit(session, study):
    m = session.machine
    m.key("enter")  # nothing but r or q gets past a refusal
    assert m.st.phase == "refused" and m.outcome is None
    m.key("q")
    m.key("y")
    assert m.outcome == "discard"
    session.rig.close()
    assert stored(study) == []


@pytest.mark.parametrize("fault, electrode, expected", [
    ("dead", 3, "electrode 3 is dead: a flat line at 0 counts (no signal)"),
    ("invalid", 6, "electrode 6 is dead: 30 of 30 readings invalid"),
    ("noisy", 5, "electrode 5 is noisy: SD"),
    ("drifting", 2, "electrode 2 is drifting: +"),
])
def test_open_air_refuses_a_bad_electrode(tmp_path, rig, fault, electrode, expected):
    study = make_study(tmp_path, rig)
    s = open_session(study, "skingrip", SimSettings(electrode_faults={electrode: fault}))
    do_open_air(s)
    problems = _refused(s)
    assert len(problems) == 1 and problems[0].startswith(expected), problems
    assert s.machine.air.c_min is not None and s.machine.step == 1  # it does not go on to tight contact
    _quit(s, study)


def test_redo_after_a_refusal_records_open_air_again(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "baseline", SimSettings(electrode_faults={4: "noisy"}))
    do_open_air(s)
    assert _refused(s)[0].startswith("electrode 4 is noisy")
    s.rig.world.settings.electrode_faults.clear()  # the operator reseated the cable
    ticks_until(s, lambda m, v: m.st.phase == "ready", ["r"])
    do_open_air(s)
    assert s.machine.st.phase == "done" and s.machine.problems == ()
    s.rig.close()


def test_limits_come_from_the_profile():
    lim = load_profile("skingrip").calibration
    rng = np.random.default_rng(1)
    quiet = 200 + rng.normal(0, 2.0, (30, 2))
    assert open_air_stats(quiet, lim, 0.1).problems == ()
    loud = quiet.copy()
    loud[:, 1] = 200 + rng.normal(0, lim.noise_max_counts * 1.5, 30)
    assert open_air_stats(loud, lim, 0.1).problems[0].startswith("electrode 2 is noisy")
    ramp = quiet.copy()
    ramp[:, 0] += np.arange(30) * 0.1 * (2 * lim.drift_max_counts / 2.9)  # twice the limit over the window
    assert open_air_stats(ramp, lim, 0.1).problems[0].startswith("electrode 1 is drifting")
    spiky = quiet.copy()
    spiky[7, 0] += 600  # one spike is not noise
    stats = open_air_stats(spiky, lim, 0.1)
    assert stats.problems == () and stats.spikes[0] == 1 and stats.noise[0] < 3


def test_a_quiet_electrode_in_whole_counts_is_not_a_flat_line():
    """The firmware reads a quiet electrode in whole counts: most readings one value, a few one
    or two counts off (its MAD is 0). That is the board's resolution, not a dead electrode; a
    true flat line still is one."""
    lim = load_profile("skingrip").calibration
    x = np.full((30, 2), 220.0)
    x[[3, 11, 19, 26], 0] = [221, 219, 222, 221]
    stats = open_air_stats(x, lim, 0.1)
    assert stats.problems == ("electrode 2 is dead: a flat line at 220 counts (no signal)",)
    assert stats.spikes[0] == 0 and 0 < stats.noise[0] < 1


@pytest.mark.parametrize("effector", ["skingrip", "baseline"])
def test_an_electrode_that_does_not_respond_to_contact_is_refused_at_tight_contact(tmp_path, rig, effector):
    study = make_study(tmp_path, rig)
    s = open_session(study, effector, SimSettings(electrode_faults={4: "unresponsive"}))
    do_open_air(s)
    assert s.machine.st.phase == "done"  # open air cannot tell: its noise and level are normal
    do_tight(s)
    problems = _refused(s)
    assert len(problems) == 1 and problems[0].startswith("electrode 4: C_max") and "is not above C_min" in problems[0], problems
    assert s.machine.c_max is None
    _quit(s, study)


def test_recording_c_max_before_pressing_in_is_refused(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "baseline")
    do_open_air(s)
    ticks_until(s, lambda m, v: True, ["enter", "enter"])  # next step, and Enter at once: the tool is still up
    problems = _refused(s)
    assert len(problems) == 6 and all("is not above C_min" in p and "by 20 noise SDs" in p for p in problems), problems
    ticks_until(s, lambda m, v: m.arrived())
    assert s.rig.robot.pose().z == pytest.approx(s.machine.site.clear_z, abs=1e-9)  # a refused step sends the tool away from the body
    _quit(s, study)


def test_a_threshold_at_or_below_zero_is_refused(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "baseline")
    do_open_air(s)
    do_tight(s)
    do_thresholds(s, press=-40)  # taken with the tool 4 cm above the skin
    problems = _refused(s)
    assert problems and all(p.startswith("C_th^r of electrode") and "outside (0, 1)" in p for p in problems), problems
    assert s.machine.th_raw is None
    assert "comfortable full contact, then redo this step (r)" in " ".join(s.machine.view().todo)
    _quit(s, study)


def test_a_threshold_at_or_above_one_is_refused(tmp_path, rig):
    study = make_study(tmp_path, rig)
    s = open_session(study, "skingrip")
    do_open_air(s)
    do_tight(s, press=0)  # the palm only rests on the skin in tight contact ...
    do_thresholds(s, press=10)  # ... but presses 10 mm in when the thresholds are taken
    problems = _refused(s, {"2": "redo tight contact (step 2)", **REDO_OR_QUIT})
    assert any(p.startswith("C_th^s2 of electrode 7") for p in problems), problems
    assert any(p.startswith("C_th^s3 of electrode 8") for p in problems), problems
    # the advice names the step to redo and what to do differently, not the cables
    advice = " ".join(s.machine.view().todo)
    assert "C_max from step 2 was too low" in advice and "electrodes 7 and 8" in advice and "press or slide further" in advice
    assert "cables" not in advice
    s.machine.key("2")  # straight back to tight contact
    assert (s.machine.step, s.machine.st.phase) == (2, "position")


def test_saving_re_checks_everything_and_refuses_with_exit_2(tmp_path, rig):
    study = make_study(tmp_path, rig)
    good = CalibrationResult("baseline", (200.0,) * 6, (1200.0,) * 6, (2.0,) * 6, {"r": [0.2, 0.5, 0.2, 0.2, 0.5, 0.2]}, 0.05)
    bad_th = CalibrationResult("baseline", (200.0,) * 6, (1200.0,) * 6, (2.0,) * 6, {"r": [0.2, 1.2, 0.2, 0.2, 0.5, -0.1]}, 0.05)
    low_max = CalibrationResult("baseline", (200.0,) * 6, (200.0,) + (1200.0,) * 5, (2.0,) * 6, {"r": [0.2] * 6}, 0.05)
    for result, words in ((bad_th, ["C_th^r of electrode 2 is 1.200", "C_th^r of electrode 6 is -0.100"]),
                          (low_max, ["electrode 1: C_max 200 is not above C_min 200"])):
        with pytest.raises(CalibrationRefused) as exc:
            save_result(study, PID, result, method="operator", note=None)
        assert exc.value.exit_code == 2 and all(w in str(exc.value) for w in words), str(exc.value)
    with pytest.raises(CalibrationRefused, match="electrode 2 is dead"):
        save_result(study, PID, good, method="operator", note=None, dead=("electrode 2 is dead: a flat line",))
    assert stored(study) == []
    assert save_result(study, PID, good, method="operator", note=None).version == 1


def test_auto_calibration_refuses_a_dead_electrode_too(tmp_path, rig, monkeypatch):
    study = make_study(tmp_path, rig)
    import skingrip_cli.usecases.calibration as service

    real = service.open_calibration_rig
    monkeypatch.setattr(service, "open_calibration_rig",
                        lambda st, pid, setup, settings=None: real(st, pid, setup, SimSettings(electrode_faults={7: "dead"})))
    with pytest.raises(FaultError, match="electrode 7 is dead"):
        calibrate_auto(study, PID, "skingrip")
    assert stored(study) == []


def test_refusal_at_the_terminal_exits_2_with_one_message_and_saves_nothing(tmp_path, rig):
    study = make_study(tmp_path, rig)
    child = spawn_calibrate(study.root, "baseline")
    child.expect("Press Enter to record open air")
    child.send("\r")
    child.expect("Open air recorded")
    child.send("\r")
    child.expect("Tight contact: The tool is moving onto the limb")
    child.send("\r")  # C_max taken before the tool even reached the skin
    child.expect("Refused: these readings cannot make a calibration")
    child.expect("is not above C_min")
    child.expect(r"Keys: r redo this step · q quit without saving")
    child.send("q")
    child.expect(r"quit without saving anything\? y: quit · n: carry on")
    child.send("y")
    child.expect(r"error: calibration of P01 baseline refused, nothing saved: electrode 1: C_max \d+ is not above C_min")
    child.expect(r"The robot stopped, the tool backed away")  # the refusal's way out is the safe stop too, measured
    assert finish(child) == 2
    assert stored(study) == []
    assert json.loads(json.dumps(stored(study))) == []


def test_a_bad_calibration_section_in_a_profile_is_refused_with_file_line_and_key(tmp_path):
    import subprocess
    import sys

    from skingrip_cli.resources import data_dir

    text = (data_dir("profiles") / "skingrip.yaml").read_text()
    bad = (text.replace("  noise_max_counts: 8 ", "  noise_max_counts: -8 ")
           .replace("  hold_samples: 10 ", "  hold_samples: 10\n  hold_sample: 3 "))
    assert bad != text
    path = tmp_path / "bad.yaml"
    path.write_text(bad)
    line = bad.splitlines().index(next(ln for ln in bad.splitlines() if ln.startswith("  noise_max_counts: -8"))) + 1
    out = subprocess.run([sys.executable, "-m", "skingrip_cli", "profile", "validate", str(path)], capture_output=True, text=True)
    assert out.returncode == 2
    assert f"{path}:{line}: calibration.noise_max_counts: Input should be greater than 0" in out.stderr, out.stderr
    assert "calibration.hold_sample: unknown key" in out.stderr
