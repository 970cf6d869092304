"""The Stretch adapter in a process of its own (skingrip_cli/rig/stretch_process.py), here over
the stand-in body in the child. The real stretch_body against the emulated bench, kill -9
included, is tests/test_hardware_rig.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from skingrip_cli.emulators.stretch_standin import StretchStandIn
from skingrip_cli.errors import UsageError
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import load_robot_profile
from skingrip_cli.rig.stretch import LimbFrame, RobotConfigError, RobotError, StretchRobot, Wrist, pose_to_joints
from skingrip_cli.rig.stretch_process import StretchProcess
from waiting import process_alive, process_gone

PROFILE = load_robot_profile()
FRAME = LimbFrame(center_lift_m=0.7, center_arm_m=0.25, radius_m=0.05)
STANDIN = "skingrip_cli.emulators.stretch_standin:StretchStandIn"


@pytest.fixture
def robot():
    r = StretchProcess(PROFILE, FRAME, body=STANDIN)
    yield r
    r.close()


def test_the_adapter_answers_from_its_process_as_in_one(robot):
    here = StretchRobot(StretchStandIn(), PROFILE, FRAME)
    try:
        assert robot.end_of_arm_joints() == here.end_of_arm_joints()
        assert robot.joint_range("wrist_pitch") == here.joint_range("wrist_pitch")
        assert robot.runstopped() is False and robot.faults() == []
        target = Pose(y=0.0, z=0.04, beta=0.2)
        assert robot.move_and_wait(target, 0.05, timeout_s=20.0) is True
        j, want = robot.joints(), pose_to_joints(target, FRAME, Wrist.from_profile(PROFILE))
        assert abs(j.lift_m - want.lift_m) <= PROFILE.lift_tolerance_m
        assert abs(j.wrist_pitch_rad - want.wrist_pitch_rad) <= PROFILE.wrist_tolerance_rad
        assert abs(robot.pose().z - 0.04) < 0.01  # the pose read back through the child
    finally:
        here.close()


def test_what_the_adapter_refuses_is_raised_here_as_itself():
    with pytest.raises(RobotConfigError, match="not homed") as info:
        StretchProcess(PROFILE, FRAME, body=STANDIN, body_kwargs={"homed": False})
    assert isinstance(info.value, UsageError) and info.value.exit_code == 2  # nothing moved: exit 2
    r = StretchProcess(PROFILE, FRAME, body=STANDIN)
    try:
        with pytest.raises(RobotConfigError, match="outside this robot's ranges"):
            r.check_betas([3.0])
        assert r.runstopped() is False  # the process still answers after an error
    finally:
        r.close()


def test_close_holds_ends_communication_and_the_process(robot):
    pid = robot.pid
    robot.close()
    assert robot.released and "base wheels" in robot.released[0]
    assert process_gone(pid)
    with pytest.raises(RobotError, match="is gone"):
        robot.runstopped()
    robot.close()  # idempotent


def test_ctrl_c_and_a_closed_terminal_do_not_end_it(robot):
    assert os.getsid(robot.pid) == robot.pid  # a session of its own: the operator's terminal signals the trial only
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM, signal.SIGTSTP):
        os.kill(robot.pid, sig)
    time.sleep(0.3)
    assert process_alive(robot.pid)
    assert robot.runstopped() is False


def test_a_process_that_stops_answering_is_a_fault_then_refused_at_once(robot):
    robot.call_timeout_s = 0.5
    os.kill(robot.pid, signal.SIGSTOP)
    try:
        t = time.monotonic()
        with pytest.raises(RobotError, match="did not answer") as err:
            robot.runstopped()
        assert time.monotonic() - t < 2.0
        assert err.value.exit_code == 1  # during a trial: a fault, the safe stop
        t = time.monotonic()
        with pytest.raises(RobotError, match="cannot be used"):  # its late answer would not match the next call
            robot.pose()
        assert time.monotonic() - t < 0.2
    finally:
        os.kill(robot.pid, signal.SIGCONT)


def test_a_robot_whose_start_hangs_is_one_line_and_exit_2_nothing_moved(monkeypatch):
    from skingrip_cli.rig import stretch_process

    monkeypatch.setattr(stretch_process, "START_TIMEOUT_S", 1.5)
    t = time.monotonic()
    with pytest.raises(RobotError) as err:
        StretchProcess(PROFILE, FRAME, body="tests.forking_body:HangingStandIn")
    assert time.monotonic() - t < 8.0
    assert "the Stretch robot's process did not answer (start) within 1.5 s" in str(err.value)
    assert err.value.exit_code == 2  # nothing has moved yet


def test_a_process_that_died_is_a_fault_that_names_it(robot):
    os.kill(robot.pid, signal.SIGKILL)
    assert process_gone(robot.pid)
    with pytest.raises(RobotError, match="robot's process (ended|is gone)"):
        robot.command(Pose(z=0.05), 0.0)


FORKING = "tests.forking_body:ForkingStandIn"  # forks a worker at startup, as stretch_body does


def test_it_ends_with_what_the_body_forked_when_the_trial_process_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    pid_file = tmp_path / "worker.pid"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        from skingrip_cli.profiles import load_robot_profile
        from skingrip_cli.rig.stretch_process import StretchProcess
        r = StretchProcess(load_robot_profile(), body={FORKING!r}, body_kwargs={{"pid_file": {str(pid_file)!r}}})
        print(r.pid, flush=True)
        time.sleep(60)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=os.getcwd())
    try:
        child = int(parent.stdout.readline())
        worker = int(pid_file.read_text())
        assert process_alive(child) and process_alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=5)
        assert process_gone(child), "the robot's process outlived the killed trial process"
        assert process_gone(worker), "the body's forked worker outlived them (it would keep the boards' ports)"
    finally:
        parent.kill()


def test_what_the_body_forked_ends_when_the_robots_process_is_killed(tmp_path):
    pid_file = tmp_path / "worker.pid"
    r = StretchProcess(PROFILE, FRAME, body=FORKING, body_kwargs={"pid_file": str(pid_file)})
    worker = int(pid_file.read_text())
    os.kill(r.pid, signal.SIGKILL)
    with pytest.raises(RobotError):
        r.runstopped()
    r.close()
    assert process_gone(worker)


def test_close_ends_the_bodys_worker_through_its_own_stop(tmp_path):
    pid_file = tmp_path / "worker.pid"
    r = StretchProcess(PROFILE, FRAME, body=FORKING, body_kwargs={"pid_file": str(pid_file)})
    worker = int(pid_file.read_text())
    r.close()
    assert r.released and process_gone(worker)


def test_a_robot_another_process_holds_is_refused_without_stretch_bodys_advice_to_kill_it(tmp_path):
    """stretch_body's lock is held elsewhere: the message says another program uses the robot and
    who, if the lock says, never "run stretch_free_robot_process.py" (it kills whatever holds it)."""
    from skingrip_cli.rig.stretch import ROBOT_TAKEN_BY_ANOTHER, robot_taken_text

    with pytest.raises(RobotError) as err:
        StretchProcess(PROFILE, FRAME, body="tests.forking_body:TakenStandIn")
    text = str(err.value)
    assert text.startswith(ROBOT_TAKEN_BY_ANOTHER) and "stretch_free_robot_process" not in text, text
    assert err.value.exit_code == 2  # it did not start: nothing moved
    lock = tmp_path / "stretch_body_robot_pid.txt"
    holder = subprocess.Popen([sys.executable, "-c", "import time; print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        lock.write_text(str(holder.pid))
        assert f"(pid {holder.pid}: {sys.executable} -c import time" in robot_taken_text(str(lock))
        lock.write_text(str(os.getpid()))  # this process's own lock is not another program's
        assert "(pid" not in robot_taken_text(str(lock))
    finally:
        holder.kill()
        holder.wait()


def test_every_call_the_process_offers_is_one_its_child_answers():
    """Each StretchProcess method that asks the child names a call the child answers (CALLS): one
    missing made the safe stop read every robot as silent on the hardware rig."""
    import ast
    import inspect

    from skingrip_cli.rig import stretch_process

    tree = ast.parse(inspect.getsource(stretch_process.StretchProcess))
    asked = {node.args[0].value for node in ast.walk(tree) if isinstance(node, ast.Call)
             and isinstance(node.func, ast.Attribute) and node.func.attr == "_call" and node.args
             and isinstance(node.args[0], ast.Constant)}
    assert "status_stamp" in asked and asked <= stretch_process.CALLS, asked - stretch_process.CALLS
    r = StretchProcess(PROFILE, FRAME, body=STANDIN)
    try:
        assert isinstance(r.status_stamp(), float)
    finally:
        r.close()
