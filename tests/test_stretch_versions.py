"""The hardware rig on the stretch_body a lab's robot runs (issue: "The hardware rig on the robot
as a lab has it"): 0.5.7, 0.6.8 and 0.7.31 against the emulated bench in each release's layout
and firmware, each release the real one from the package registry in an environment of its own
(tests/stretch_venvs.py); 0.4 refused before anything moves; what stretch_body refuses or raises
is one line, never a traceback. The adapter's motions per release: tests/test_stretch_adapter.py."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
from pathlib import Path

import pexpect
import pytest
import yaml

from bench_support import PID, BenchProcess, _cli, point_at
from skingrip_cli import stretch_facts
from skingrip_cli.emulators.stretch.fleet import write_fleet
from skingrip_cli.emulators.stretch.robot import StretchBoardsEmulator
from stretch_venvs import every_release_or
from terminal import Terminal

ENROL = ["--age", "40", "--sex", "f", "--weight", "70", "--height", "170", "--arm-length", "55", "--arm-diameters",
         "6,7,8,9,10", "--no-prompt"]
BOARDS = ["hello-pimu", "hello-wacc", "hello-dynamixel-wrist", "hello-dynamixel-head", "hello-motor-lift",
          "hello-motor-arm", "hello-motor-left-wheel", "hello-motor-right-wheel"]


# ------------------------------------------------------------------ the facts, as plain functions


def test_only_releases_from_0_5_are_driven():
    assert stretch_facts.refusal("0.7.31") is None and stretch_facts.refusal("0.5.7") is None
    assert stretch_facts.refusal("0.8.1") is None  # a newer release behaves as the newest known
    why = stretch_facts.refusal("0.4.33")
    assert why is not None and "stretch_body 0.4.33 is installed" in why and "oldest this tool drives is 0.5.0" in why
    assert "pip install" in why
    assert "cannot read" in (stretch_facts.refusal("unknown") or "")


def test_a_board_whose_firmware_the_release_does_not_speak_is_named():
    boards = {"hello-pimu": ("pimu", "Pimu.v0.7.0p5"), "hello-wacc": ("wacc", "Wacc.v0.5.1p3"),
              "hello-motor-lift": ("stepper", "Stepper.v0.7.5p5"), "hello-motor-arm": ("stepper", "Stepper.v0.7.5p5")}
    why = stretch_facts.firmware_refusal((0, 6, 8), boards)
    assert why is not None and "stretch_body 0.6.8" in why
    assert "hello-pimu: Pimu.v0.7.0p5" in why and "hello-motor-lift, hello-motor-arm: Stepper.v0.7.5p5" in why
    assert "hello-wacc" not in why and "update stretch_body" in why
    assert stretch_facts.firmware_refusal((0, 7, 31), boards) is None
    older = {k: (kind, stretch_facts.BOARD_FIRMWARE["p2"][kind]) for k, (kind, _) in boards.items()}
    assert all(stretch_facts.firmware_refusal(v, older) is None for v in [(0, 5, 7), (0, 6, 8), (0, 7, 31)])


@pytest.mark.parametrize("release,dex_params", [((0, 5, 7), True), ((0, 6, 8), True), ((0, 7, 31), False)])
def test_the_fleet_is_written_as_each_release_has_it(tmp_path, release, dex_params):
    fleet = write_fleet(tmp_path, "stretch-re1-1001", {b: "/dev/null" for b in BOARDS}, dex_wrist=True, stretch_body=release)
    user = yaml.safe_load((fleet / "stretch_user_params.yaml").read_text())
    assert (user.get("params") == [stretch_facts.DEX_WRIST_PARAMS_MODULE]) is dex_params
    cfg = yaml.safe_load((fleet / "stretch_configuration_params.yaml").read_text())
    assert cfg["robot"]["tool"] == "tool_stretch_dex_wrist"  # the same key in every release


@pytest.mark.parametrize("release,stepper", [((0, 5, 7), "Stepper.v0.5.1p3"), ((0, 6, 8), "Stepper.v0.6.3p4"),
                                             ((0, 7, 31), "Stepper.v0.7.5p5")])
def test_the_bench_boards_print_the_newest_firmware_the_release_speaks(tmp_path, release, stepper):
    emu = StretchBoardsEmulator(tmp_path, stretch_body=release)
    assert {s.firmware for s in emu.steppers.values()} == {stepper}
    assert stretch_facts.protocol_of(emu.pimu.firmware) in stretch_facts.SUPPORTED_PROTOCOLS[release[:2]]["pimu"]
    assert StretchBoardsEmulator(tmp_path, stretch_body=release, firmware="p2").pimu.firmware == "Pimu.v0.3.1p2"
    with pytest.raises(ValueError, match="unknown firmware"):
        StretchBoardsEmulator(tmp_path, firmware="p9")


# ------------------------------------------------------------------ each release against the bench


def _study(tmp_path):
    root = tmp_path / "study"
    assert _cli("study", "init", root, "--protocol", "protocols/pilot.yaml", "--rig", "hardware").returncode == 0
    assert _cli("--study", root, "participant", "add", PID, *ENROL).returncode == 0
    return root


def _run(python, root, env, *args, timeout=120):
    return subprocess.run([python, "-m", "skingrip_cli", "--study", str(root), *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


@pytest.mark.slow  # each starts the bench and the real stretch_body of a release (15-30 s)
@pytest.mark.parametrize("release", ["0.5.7", "0.6.8", "0.7.31"])
def test_doctor_passes_on_each_release_and_names_it(tmp_path, releases, release):
    python = releases(release)
    root = _study(tmp_path)
    bench = BenchProcess(root, tmp_path / "fleet", extra=("--stretch-body", release))
    try:
        assert bench.doc["robot"]["stretch_body_layout"] == release
        env = point_at(root, bench)
        r = _run(python, root, env, "doctor")
    finally:
        bench.stop()
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    [line] = [ln for ln in out.splitlines() if ln.startswith(("PASS", "FAIL")) and "Stretch RE1 robot" in ln]
    assert line.startswith("PASS") and f"stretch_body {release} from " in line
    assert os.path.dirname(os.path.dirname(python)) in line or release == "0.7.31"  # imported from its own environment
    assert stretch_facts.BOARD_FIRMWARE[stretch_facts.NEWEST_FIRMWARE[stretch_facts.parse_version(release)[:2]]]["stepper"] in line
    assert "Traceback" not in out


@pytest.mark.slow  # each starts the bench and the real stretch_body of a release (15-30 s)
def test_boards_newer_than_the_release_speaks_are_one_line_and_nothing_moves(tmp_path, releases):
    python = releases("0.6.8")
    root = _study(tmp_path)
    bench = BenchProcess(root, tmp_path / "fleet", extra=("--stretch-body", "0.6.8", "--firmware", "p5"))
    try:
        env = point_at(root, bench)
        r = _run(python, root, env, "doctor")
        moved = bench.say("motion")
    finally:
        bench.stop()
    out = r.stdout + r.stderr
    assert r.returncode == 1 and "Traceback" not in out, out
    [line] = [ln for ln in out.splitlines() if ln.startswith(("PASS", "FAIL")) and "Stretch RE1 robot" in ln]
    assert "stretch_body 0.6.8 does not speak the firmware of these boards" in line and "Stepper.v0.7.5p5" in line
    assert "another program may be using the robot" not in line
    assert [j for j in moved["last_move"] if " motor " not in j] == [], moved  # no joint of the robot ever moved


@pytest.mark.slow  # each starts the bench and the real stretch_body of a release (15-30 s)
def test_0_4_is_refused_in_doctor_and_in_a_trial_before_anything_moves(tmp_path, releases):
    python = releases("0.4.33")
    root = _study(tmp_path)
    bench = BenchProcess(root, tmp_path / "fleet", extra=("--stretch-body", "0.5.7"))
    try:
        env = point_at(root, bench)
        doctor = _run(python, root, env, "doctor")
        # the first command of a study that moves the robot: the registration, at a terminal
        child = Terminal(python, ["-m", "skingrip_cli", "--study", str(root), "register", "--participant", PID,
                                       "--limb", "arm"], env=env, timeout=60, encoding="utf-8")
        child.expect(pexpect.EOF)
        child.close()
        moved = bench.say("motion")
    finally:
        bench.stop()
    for out in (doctor.stdout + doctor.stderr, child.before):
        assert "Traceback" not in out
        assert "stretch_body 0.4.33 is installed; the oldest this tool drives is 0.5.0" in " ".join(out.split()), out
    assert doctor.returncode == 1 and child.exitstatus == 2
    assert [j for j in moved["last_move"] if " motor " not in j] == [], moved
    assert sqlite3.connect(root / "study.sqlite").execute("SELECT COUNT(*) FROM registrations").fetchone()[0] == 0


def _misname_the_tool(fleet: Path) -> None:
    user = fleet / "stretch_user_params.yaml"
    doc = yaml.safe_load(user.read_text()) or {}
    doc.setdefault("robot", {})["tool"] = "tool_stretch_dex_wirst"  # a typo in the lab's own parameters
    user.write_text(yaml.safe_dump(doc))


def _break_the_yaml(fleet: Path) -> None:
    user = fleet / "stretch_user_params.yaml"
    user.write_text(user.read_text() + "\nlift: {contact_models: [\n")


def _old_contact_model(fleet: Path) -> None:
    user = fleet / "stretch_user_params.yaml"
    doc = yaml.safe_load(user.read_text()) or {}
    doc.setdefault("lift", {})["contact_thresh_max_N"] = [-100, 100]  # an RE1 never run through RE1_migrate_contacts.py
    user.write_text(yaml.safe_dump(doc))


FAULTS = {
    # what goes wrong -> (how, what the one line says: by release prefix, "" for the rest)
    "a tool the parameters misname": (_misname_the_tool, {
        "0.7": "TOOL_STRETCH_DEX_WIRST not supported for robot",  # robot_params.py: print, sys.exit(1) on import
        "": "its parameters name 'tool_stretch_dex_wirst', which it does not define"}),  # robot.py: KeyError
    "a parameter file that is not YAML": (_break_the_yaml, {  # robot_params.py reads it on import
        "": ("could not be imported: ParserError: while parsing a flow node", "stretch_user_params.yaml\", line ")}),
    "the contact model of before 0.4": (_old_contact_model, {  # stretch_body would sys.exit(1) at the first move
        "": "the robot's contact parameters are from before stretch_body 0.4 (lift: contact_thresh_max_N)"}),
    "another program holding the robot": ("hold", {  # 0.5: no lock, the ports busy; 0.6: sys.exit; 0.7: False
        "": "another program is using the robot (pid {pid}: "}),
    "a board that does not answer": ("unplug hello-motor-lift", {  # startup() False, or an exception in 0.5
        "": "startup() failed: these boards did not answer: hello-motor-lift ("}),
}


@pytest.mark.slow  # the bench and the real stretch_body of a release, five faults (about 2 minutes each)
@pytest.mark.parametrize("release", every_release_or("0.7.31"))
def test_what_goes_wrong_inside_stretch_body_is_one_line_in_doctor_and_in_a_trial_and_nothing_moves(tmp_path, releases,
                                                                                                     release):
    import time

    python = releases(release)
    root = _study(tmp_path)
    bench = BenchProcess(root, tmp_path / "fleet", extra=("--stretch-body", release))
    said = {}
    try:
        env = point_at(root, bench)
        _registered_and_calibrated(root, env)
        fleet = Path(env["HELLO_FLEET_PATH"]) / env["HELLO_FLEET_ID"]
        pristine = {f: (fleet / f).read_bytes() for f in ("stretch_user_params.yaml", "stretch_configuration_params.yaml")}
        for fault, (how, lines) in FAULTS.items():
            holder = None
            if how == "hold":
                holder = subprocess.Popen([python, "-c", "import time, stretch_body.robot as r; b = r.Robot(); "
                                           "print('held', b.startup(), flush=True); time.sleep(300)"], env=env,
                                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                          start_new_session=True)  # with its collision worker (0.7), which holds the ports too
                assert holder.stdout.readline().strip() == "held True"
            elif isinstance(how, str):  # the last: the bench cannot plug it back
                assert _run(python, root, env, "doctor").returncode == 0  # every fault before undone, the robot is fine
                bench.say(how)
            else:
                how(fleet)
            t = time.monotonic()
            try:
                doctor = _run(python, root, env, "doctor")
                trial = _run(python, root, env, "run-trial", "--participant", PID, "--slot", "1", "--no-questionnaire",
                             "--no-images")
            finally:
                if holder is not None:
                    os.killpg(holder.pid, signal.SIGKILL)
                    holder.wait()
                for f, data in pristine.items():
                    (fleet / f).write_bytes(data)
            expected, *also = (w.format(pid=holder.pid if holder else "")
                               for w in [next(v for k, v in lines.items() if release.startswith(k))] for w in
                               ([w] if isinstance(w, str) else w))
            out = doctor.stdout + doctor.stderr
            [line] = [ln for ln in out.splitlines() if ln.startswith(("PASS", "FAIL")) and "Stretch RE1 robot" in ln]
            said[fault] = line
            assert doctor.returncode == 1 and "Traceback" not in out, (fault, out)
            assert line.startswith("FAIL") and all(w in line for w in (expected, *also)), (fault, line)
            errors = [ln for ln in trial.stderr.splitlines() if ln.startswith("error:")]
            assert trial.returncode == 2 and "Traceback" not in trial.stdout + trial.stderr, (fault, trial.stderr)
            assert len(errors) == 1 and expected in errors[0] and "nothing moved" in errors[0], (fault, trial.stderr)
            assert errors[0].count("nothing moved") == 1 and "tool's ports" not in errors[0], errors[0]  # the robot's, said once
            assert f"stretch_body {release}" in errors[0] or expected.startswith("another program"), errors[0]
            moved = bench.say("motion")
            assert _quiet_since(moved, t) == [], (fault, moved)  # no joint or motor moved
        attempts = sqlite3.connect(root / "study.sqlite").execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
        assert attempts == 0  # nothing was recorded as a trial: none began
    finally:
        bench.stop()
    (tmp_path / "said.txt").write_text("\n".join(f"{k}: {v}" for k, v in said.items()))


def _quiet_since(motion: dict, t: float) -> list[str]:
    return [k for k, last in motion["last_move"].items() if last > t]


def _registered_and_calibrated(root, env) -> None:
    """A registration of P01's arm and a SkinGrip calibration on it, as the bench's (recorded
    through the tool's functions: the faults are about what comes after)."""
    from unittest import mock

    from skingrip_cli.bench_marker import emulated_rig
    from skingrip_cli.study.calibrations import save_calibration
    from skingrip_cli.study.devices import device_config
    from skingrip_cli.study.registrations import save_registration
    from skingrip_cli.study.study import open_study

    with mock.patch.dict(os.environ, env), open_study(root) as s:
        emulated = emulated_rig(device_config(s, "skingrip"))
        save_registration(s, PID, "arm", base_x_m=0.0, lift_m=0.63, arm_m=0.25, radius_m=0.03, emulated=emulated)
        save_calibration(s, PID, "skingrip", [1.0] * 8, [2.0] * 8, [0.01] * 8, {"s1": [0.7] * 6, "s2": 0.7, "s3": 0.7},
                         method="operator", limb="arm")


class _Raising:
    """A robot whose every call does what stretch_body may do inside one: raise or exit."""

    def __init__(self, exc):
        self.exc = exc

    def pose(self):
        raise self.exc


@pytest.mark.parametrize("exc,said", [(KeyError("py_module_name"), "raised KeyError: 'py_module_name' (pose)"),
                                      (SystemExit(1), "exited (1) (pose)"),
                                      (OSError("device reports readiness to read but returned no data"),
                                       "raised OSError: device reports readiness")])
def test_what_stretch_body_raises_in_a_call_is_the_tools_own_error_naming_the_release(exc, said):
    from skingrip_cli.errors import FaultError
    from skingrip_cli.rig.stretch_process import _call

    with pytest.raises(FaultError) as caught:
        _call(_Raising(exc), "pose", ())
    assert str(caught.value).startswith(f"Stretch: stretch_body {stretch_facts.installed_version()} ")
    assert said in str(caught.value)


@pytest.mark.slow  # builds the robot's environment, then the bench and the real stretch_body (about 60 s)
@pytest.mark.parametrize("release", ["0.5.7"])  # 0.6.8 and 0.7.31: their whole sessions so (tests/test_hardware_releases.py)
def test_the_robot_runs_under_its_own_interpreter_beside_the_lab_s_stretch_body(tmp_path, release):
    from stretch_venvs import robot_only_venv, tool_only_venv

    robot_python = robot_only_venv(tmp_path, release)
    tool_python = tool_only_venv(tmp_path)
    assert subprocess.run([tool_python, "-c", "import stretch_body"], capture_output=True).returncode != 0
    gone = subprocess.run([robot_python, "-c", "import pydantic"], capture_output=True)
    assert gone.returncode != 0  # the robot's environment has none of the tool's packages
    root = _study(tmp_path)
    bench = BenchProcess(root, tmp_path / "fleet", extra=("--stretch-body", release))
    try:
        env = point_at(root, bench)
        r = _cli("--study", root, "devices", "set", "--robot-python", robot_python)
        assert r.returncode == 0 and robot_python in r.stdout, r.stdout + r.stderr
        shown = _cli("--study", root, "devices", "show", "--json")
        doctor = subprocess.run([tool_python, "-m", "skingrip_cli", "--study", str(root), "doctor"], capture_output=True,
                                text=True, env=env, timeout=120)
    finally:
        bench.stop()
    import json

    assert json.loads(shown.stdout)["robot"]["python"] == robot_python
    out = doctor.stdout + doctor.stderr
    assert doctor.returncode == 0 and "Traceback" not in out, out
    [line] = [ln for ln in out.splitlines() if ln.startswith(("PASS", "FAIL")) and "Stretch RE1 robot" in ln]
    assert f"stretch_body {release} from {os.path.dirname(os.path.dirname(robot_python))}" in line and f"({robot_python})" in line


def test_a_robot_python_that_is_not_one_is_refused_and_nothing_is_written(tmp_path):
    root = _study(tmp_path)
    for bad, said in [("python3", "absolute path"), ("/nonexistent/python3", "cannot run it"),
                      ("/bin/true", "not a Python interpreter")]:
        r = _cli("--study", root, "devices", "set", "--robot-python", bad)
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sqlite3.connect(root / "study.sqlite").execute("SELECT COUNT(*) FROM robot_devices").fetchone()[0] == 0


def test_the_messages_to_the_robots_process_need_no_package_on_its_side():
    import pickle

    import numpy as np

    from skingrip_cli.interfaces import Pose
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig.stretch_process import as_profile, plain, plain_value

    profile = load_robot_profile()
    message = pickle.dumps(plain(profile))
    assert b"pydantic" not in message and b"skingrip_cli.profiles" not in message
    back = as_profile(pickle.loads(message))
    assert back.lift_m.max == profile.lift_m.max and back.wrist_joints == profile.wrist_joints
    args = plain_value((Pose(y=np.float64(0.1), z=np.float32(0.25)), [np.int64(3)], {"v": np.float64(1.5)}))
    assert b"numpy" not in pickle.dumps(args)
    assert args[0].y == 0.1 and type(args[0].y) is float and args[1] == [3] and args[2] == {"v": 1.5}
