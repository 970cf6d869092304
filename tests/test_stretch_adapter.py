"""The Stretch adapter's behaviours (the points of its module docstring), each shown twice: against
the in-process stand-in, and against the real, unmodified stretch_body driving the emulated
Stretch boards (``StretchBoardsEmulator``) in a child process (stretch_body reads its fleet
directory at import)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import textwrap

import pytest

from skingrip_cli.emulators.stretch import StretchBoardsEmulator
from skingrip_cli.emulators.stretch_standin import StretchStandIn
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import load_robot_profile
from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, RobotConfigError, RobotFault, RobotRunstopped, StretchRobot

PROFILE = load_robot_profile()


class Clock:
    def __init__(self):
        self.t = 10.0

    def __call__(self):
        return self.t


@pytest.fixture(autouse=True)
def keep_signal_handlers():
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def _standin(**kw):
    clock = Clock()
    return clock, StretchStandIn(clock=clock, lift_m=0.7, arm_m=0.25, **kw)


def _ticks(clock, robot, n, pose_at, dt=0.1):
    for i in range(n):
        clock.t += dt
        robot.body.update()
        robot.command(pose_at(i), 0.04)


# ------------------------------------------------------------------ against the stand-in


def test_1_base_follows_a_moving_setpoint_from_the_measured_position():
    clock, body = _standin()
    robot = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    # a setpoint a little faster than the base (4.5 mm a tick at 4 cm/s): the base falls behind...
    _ticks(clock, robot, 40, lambda i: Pose(y=0.0045 * (i + 1), z=0.1))
    assert 0.15 < robot.measured_y() < 0.17
    _ticks(clock, robot, 20, lambda i: Pose(y=0.18, z=0.1))  # ...and catches up once it holds still
    assert robot.measured_y() == pytest.approx(0.18, abs=0.001)  # increments summed would leave it ~2 cm short
    body.inject_blocked_base()  # the setpoint runs away from a base that cannot move
    with pytest.raises(RobotFault, match="from its target along the limb"):
        _ticks(clock, robot, 20, lambda i: Pose(y=0.4 + 0.004 * (i + 1), z=0.1))


def test_2_a_robot_without_the_dex_wrist_is_refused_with_the_fix():
    _, body = _standin(wrist={"wrist_yaw": 0.0})
    with pytest.raises(RobotConfigError, match="Dex Wrist.*tool_stretch_dex_wrist"):
        StretchRobot(body, PROFILE, SIM_TRUE_FRAME)


def test_3_planned_betas_are_checked_against_the_wrists_own_ranges():
    _, body = _standin()
    robot = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    robot.check_betas([0.0, math.radians(60), math.radians(-60)])  # the study's plan fits this mount
    with pytest.raises(RobotConfigError, match=r"beta \+80 deg.*wrist_pitch \[-1.571, \+0.451\]"):
        robot.check_betas([math.radians(80)])


def test_4_startup_keeps_the_processs_own_sigint_handler():
    _, body = _standin()
    mine = signal.getsignal(signal.SIGINT)
    StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    assert body.handlers_installed  # the stand-in, like stretch_body, installed its own
    assert signal.getsignal(signal.SIGINT) is mine


def test_5_stop_holds_every_joint_and_close_says_what_is_left_free():
    clock, body = _standin()
    robot = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    body.base.set_translate_velocity(0.05)  # velocity mode, as a careless stop would leave it
    body.push_command()
    robot.stop()
    assert body.base.mode == "position" and not body.base.free
    clock.t += 3.0  # longer than the wheel watchdog: position mode does not freewheel
    body.update()
    assert not body.base.free
    robot.close()
    assert "the base wheels (free to roll)" in robot.released


def test_6_lift_contact_is_not_a_fault_a_wheel_guarded_event_is():
    _, body = _standin()
    robot = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    body.inject_guarded_event("lift")
    robot.command(Pose(z=0.1), 0.0)  # the tool met the skin: go on
    assert robot.contacts == ["lift"]
    assert body.lift.motor_status["in_guarded_event"] == 0  # the next command cleared it
    body.base.left_wheel_status["in_guarded_event"] = 1
    with pytest.raises(RobotFault, match="left wheel: guarded contact"):
        robot.command(Pose(z=0.1), 0.0)


def test_7_nothing_is_sent_while_runstopped_and_nothing_is_replayed():
    clock, body = _standin()
    robot = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    lift0 = body.lift.status["pos"]
    body.press_runstop()
    pushes = body.pushes
    with pytest.raises(RobotRunstopped):
        robot.command(Pose(z=0.02), 0.0)
    with pytest.raises(RobotRunstopped):
        robot.back_away(0.05)
    assert body.pushes == pushes
    body.release_runstop()
    clock.t += 5.0
    body.update()
    assert body.lift.status["pos"] == lift0


def test_8_moves_wait_with_reachable_tolerances():
    clock, body = _standin()
    robot = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)

    def wait(dt):
        clock.t += dt
        body.update()

    target = Pose(y=0.0, z=0.05)
    assert robot.move_and_wait(target, 0.05, wait=wait)  # the steppers settle 0.2 mm short
    assert abs(robot.pose().z - 0.05) > 1e-5
    body.lift.free = True  # a lift that no longer follows (no fault reported): the wait ends at its timeout
    assert robot.move_and_wait(Pose(z=0.12), 0.05, wait=wait, timeout_s=2.0) is False


def test_9_old_stretch_body_is_asked_is_calibrated_and_a_robot_answering_neither_is_refused():
    _, body = _standin(legacy=True)
    StretchRobot(body, PROFILE, SIM_TRUE_FRAME)  # is_calibrated() answered
    _, body = _standin(legacy=True, homed=False)
    with pytest.raises(RobotConfigError, match="not homed"):
        StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    _, body = _standin(legacy=True)
    body.is_calibrated = None
    with pytest.raises(RobotConfigError, match="neither is_homed"):
        StretchRobot(body, PROFILE, SIM_TRUE_FRAME)


def test_9_a_missing_dependency_of_stretch_body_is_named(tmp_path):
    pkg = tmp_path / "stretch_body"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "robot.py").write_text("import aioserial_not_here\n")
    fleet = tmp_path / "fleet" / "stretch-re1-1001"
    fleet.mkdir(parents=True)
    for f in ("stretch_user_params.yaml", "stretch_configuration_params.yaml"):
        (fleet / f).write_text("{}\n")
    code = textwrap.dedent(f"""
        import sys, os
        sys.path.insert(0, {str(tmp_path)!r})
        os.environ.update(HELLO_FLEET_PATH={str(tmp_path / 'fleet')!r}, HELLO_FLEET_ID='stretch-re1-1001')
        from skingrip_cli.rig.stretch import stretch_body_robot, StretchUnavailable
        try:
            stretch_body_robot()
        except StretchUnavailable as exc:
            print(exc)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "stretch_body is installed but cannot import 'aioserial_not_here'" in out.stdout, out.stdout + out.stderr
    assert "pip install aioserial_not_here" in out.stdout and "not installed" not in out.stdout


def test_10_the_base_position_survives_a_new_process():
    clock, body = _standin(base_x_m=0.3)
    first = StretchRobot(body, PROFILE, SIM_TRUE_FRAME)
    assert first.base_position() == pytest.approx(0.3)
    first.close()
    body.startup()  # the next process: stretch_body's odometry starts again at 0
    assert body.get_status()["base"]["x"] == 0.0
    second = StretchRobot(body, PROFILE, SIM_TRUE_FRAME, startup=False)
    assert second.base_position() == pytest.approx(0.3) and second.measured_y() == pytest.approx(0.3)


# ------------------------------------------------------------------ against the real stretch_body

REAL = textwrap.dedent("""
    import json, math, signal, sys, time
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.interfaces import Pose
    from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, RobotConfigError, RobotRunstopped, hardware_robot
    out = {}
    mine = signal.getsignal(signal.SIGINT)
    try:
        robot = hardware_robot(load_robot_profile(), SIM_TRUE_FRAME)
    except RobotConfigError as exc:
        print("@@RESULT " + json.dumps({"refused": str(exc)}), flush=True)
        sys.exit(0)
    out["sigint_kept"] = signal.getsignal(signal.SIGINT) is mine
    out["base_at_start"] = robot.base_position()
    try:
        robot.check_betas([math.radians(80)])
    except RobotConfigError as exc:
        out["beta80"] = str(exc)
    robot.check_betas([0.0, math.radians(60), math.radians(-60)])
    t0 = time.monotonic()
    for i in range(50):  # a setpoint moving along the limb at 4 cm/s for 5 s
        robot.command(Pose(y=out["base_at_start"] + 0.004 * (i + 1), z=0.10), 0.04)
        time.sleep(max(0.0, t0 + 0.1 * (i + 1) - time.monotonic()))
    # the base finishes its last increments: wait until it has stopped (a slow tick of the bench
    # must not read as a short move), at most 5 s
    last, still = robot.measured_y(), 0
    for _ in range(50):
        time.sleep(0.1)
        y = robot.measured_y()
        still = still + 1 if abs(y - last) < 1e-4 else 0
        last = y
        if still >= 5:
            break
    out["tracked_y"] = robot.measured_y()
    print("@@SYNC runstop", flush=True); sys.stdin.readline()
    time.sleep(0.3)
    try:
        robot.command(Pose(y=out["tracked_y"], z=0.05), 0.0)
    except RobotRunstopped:
        out["refused_while_runstopped"] = True
    print("@@SYNC released", flush=True); sys.stdin.readline()
    robot.stop()
    print("@@SYNC stopped", flush=True); sys.stdin.readline()
    robot.close()
    out["released"] = robot.released
    print("@@RESULT " + json.dumps(out), flush=True)
""")


def _run_real(emu, on_sync=None, python=sys.executable):
    env = {**__import__("os").environ, **emu.env, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([python, "-c", REAL], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    result = None
    try:
        for line in proc.stdout:
            if line.startswith("@@SYNC "):
                if on_sync is not None:
                    on_sync(line.split()[1])
                proc.stdin.write("\n")
                proc.stdin.flush()
            elif line.startswith("@@RESULT "):
                result = json.loads(line[len("@@RESULT "):])
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert result is not None, proc.stderr.read()[-3000:]
    return result


@pytest.mark.parametrize("release", ["0.7.31", "0.6.8", "0.5.7"])
def test_the_adapter_against_the_real_stretch_body(tmp_path, releases, release):
    from skingrip_cli.stretch_facts import parse_version

    python = releases(release)
    version = parse_version(release)
    with StretchBoardsEmulator(tmp_path, initial={"lift_m": 0.7, "arm_m": 0.25, "base_x_m": 0.2,
                                                  "wrist_pitch": PROFILE.pitch_down_rad}, stretch_body=version) as emu:
        seen = {}

        def on_sync(tag):
            import time

            if tag == "runstop":
                seen["lift_before"] = emu.joints()["lift_m"]
                emu.press_runstop()
            elif tag == "released":
                emu.release_runstop()
                time.sleep(1.0)
                seen["lift_after_release"] = emu.joints()["lift_m"]
            elif tag == "stopped":
                t = time.monotonic()
                time.sleep(1.5)
                seen["moved_after_stop"] = [j for tt, j, _ in emu.motion_log() if tt > t + 0.3]

        out = _run_real(emu, on_sync, python)
        base_after = emu.joints()["base_x_m"]
    assert out["sigint_kept"]  # point 4
    assert out["base_at_start"] == pytest.approx(0.2, abs=1e-3)  # point 10: from the wheels, not odometry (0 at startup)
    # point 3: the real parameters' range: 0.7's own Dex Wrist; before, stretch_tool_share's (range_t [650, 2048])
    assert ("wrist_pitch [-1.571, +0.451]" if version >= (0, 7, 0) else "wrist_pitch [-1.571, +0.574]") in out["beta80"]
    assert out["tracked_y"] == pytest.approx(0.2 + 0.2, abs=0.01)  # point 1: 20 cm at 4 cm/s, measured + increments
    assert base_after == pytest.approx(out["tracked_y"], abs=1e-3)
    assert out["refused_while_runstopped"]  # point 7
    assert seen["lift_after_release"] == pytest.approx(seen["lift_before"], abs=1e-4)  # nothing replayed
    assert seen["moved_after_stop"] == []  # point 5: held
    assert "the base wheels (free to roll)" in out["released"]
    assert ("the wrist (yaw torque off; pitch and roll float)" if version >= (0, 7, 0)
            else "the wrist (yaw and roll torque off; pitch holds)") in out["released"]


def test_a_standard_re1_without_the_dex_wrist_is_refused_by_the_adapter(tmp_path):
    with StretchBoardsEmulator(tmp_path, dex_wrist=False) as emu:
        out = _run_real(emu)
    assert "tool_stretch_gripper" in out["refused"] and "Dex Wrist" in out["refused"]  # point 2


def test_a_robot_that_cannot_start_says_why_in_the_doctors_report(tmp_path, exe):
    """stretch_body names each board it could not open (on its console, from its own process).
    The doctor opens the robot as the hardware rig does, so those words are in the robot check's
    message, and nothing of stretch_body's console reaches the operator's screen before the report."""
    with StretchBoardsEmulator(tmp_path / "bench") as emu:
        env = dict(emu.env)
    # the bench is gone: its ports no longer exist
    r = exe("doctor", "--capacitance-port", "/dev/null", "--motor-port", "/dev/null", env=env)
    assert r.code == 1, r.output
    lines = r.out.splitlines()
    assert lines[0].startswith(("PASS", "FAIL", "skip")), r.out[:500]  # the report, and nothing before it
    at = next(i for i, line in enumerate(lines)
              if line.startswith("FAIL  Stretch RE1 robot: robot: Stretch: stretch_body 0.7.31 startup() failed"))
    said = lines[at + 1:at + 12]
    assert said[0].strip() == "the Stretch robot's process wrote:"
    assert any("[ERROR] [pimu]" in line and "could not open port" in line for line in said), said
    assert any("[hello-motor-lift]" in line for line in said)
    assert not any("[WARNING]" in line for line in said)
    assert "[ERROR]" not in r.err


def test_a_second_process_on_the_robot_is_told_that_another_uses_it(tmp_path, monkeypatch):
    from skingrip_cli.rig.stretch import RobotError
    from skingrip_cli.rig.stretch_process import StretchProcess

    with StretchBoardsEmulator(tmp_path, initial={"lift_m": 0.7, "arm_m": 0.25, "base_x_m": 0.2,
                                                  "wrist_pitch": PROFILE.pitch_down_rad}) as emu:
        for name, value in emu.env.items():
            monkeypatch.setenv(name, value)
        first = StretchProcess(PROFILE, SIM_TRUE_FRAME)
        try:
            with pytest.raises(RobotError) as info:
                StretchProcess(PROFILE, SIM_TRUE_FRAME)
            assert first.runstopped() is False  # the first still has the robot
        finally:
            first.close()
    message = str(info.value)
    from skingrip_cli.rig.stretch import ROBOT_TAKEN_BY_ANOTHER

    # who holds the robot, from stretch_body's own lock file (the first process's child), and not
    # stretch_body's advice to run stretch_free_robot_process.py, which kills whatever holds it
    assert message.startswith(ROBOT_TAKEN_BY_ANOTHER), message
    assert "skingrip_cli.rig.stretch_process" in message and "stretch_free_robot_process" not in message, message
