"""The Stretch adapter against the in-process stand-in; stretch_body stays out of the CLI."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import textwrap

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skingrip_cli.emulators.stretch_standin import SETTLE_M, StretchStandIn
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import load_robot_profile
from skingrip_cli.rig.stretch import (
    LimbFrame,
    RobotConfigError,
    RobotError,
    RobotFault,
    RobotRunstopped,
    StretchRobot,
    StretchUnavailable,
    Wrist,
    fleet_problems,
    hardware_robot,
    joints_to_pose,
    pose_to_joints,
)

PROFILE = load_robot_profile()
FRAME = LimbFrame(center_lift_m=0.7, center_arm_m=0.25, radius_m=0.05)


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def advance(self, dt):
        self.t += dt


@pytest.fixture(autouse=True)
def keep_signal_handlers():
    """The stand-in's startup() installs stretch_body-like SIGINT/SIGTERM handlers, as the real
    one does; put the test process's own back afterwards."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def standin(clock):
    return StretchStandIn(clock=clock, lift_m=0.85, arm_m=0.25)


@pytest.fixture
def robot(standin):
    return StretchRobot(standin, PROFILE, FRAME)


def run(clock, robot, seconds, dt=0.1, command=None):
    """Let time pass; with ``command`` (pose, y_velocity) re-send it every tick, as a trial does
    (the base moves at most base_step_max_m per command)."""
    for _ in range(int(round(seconds / dt))):
        clock.advance(dt)
        robot.body.update()
        if command is not None:
            robot.command(*command)


@settings(max_examples=200, deadline=None)
@given(
    # z from 15 mm inside the skin (the profiles' max_press_m: deeper never reaches the joints) up;
    # z = -radius puts the face on the limb's axis, where the angle around it is undefined
    z=st.floats(-0.015, 0.2), x=st.floats(-0.1, 0.1), beta=st.floats(-1.2, 1.2),
    alpha=st.floats(-1.5, 1.5), gamma=st.floats(-0.35, 0.35),
)
def test_pose_joint_mapping_inverts(z, x, beta, alpha, gamma):
    """Round trip: the same placement of the tool (a lateral x comes back as the equivalent turn
    of beta around the limb), so mapping the result again gives the same joints."""
    pose = Pose(y=0.3, z=z, x=x, alpha=alpha, gamma=gamma, beta=beta)
    j = pose_to_joints(pose, FRAME)
    back = joints_to_pose(j, 0.3, FRAME)
    if (back.beta >= 0) != (beta >= 0):  # across the top of the limb: the other wrist side, same placement
        return
    again = pose_to_joints(back, FRAME)
    for name in ("lift_m", "arm_m", "wrist_roll_rad", "wrist_yaw_rad", "wrist_pitch_rad"):
        assert math.isclose(getattr(again, name), getattr(j, name), abs_tol=1e-9), name
    if x == 0:
        for name in ("z", "alpha", "gamma", "beta"):
            assert math.isclose(getattr(back, name), getattr(pose, name), abs_tol=1e-9), name


def test_mapping_uses_stretch_bodys_pitch_convention():
    """Pitch 0 is horizontal, -pi/2 straight down; the profile's pitch_down_rad points the tool
    down; beta > 0 turns it toward the robot, beta < 0 reaches the far side with the wrist yawed back."""
    L = Wrist().tool_length_m  # the module default wrist
    j = pose_to_joints(Pose(z=0.1, x=0.02, gamma=0.0, alpha=-0.2), FRAME)
    assert math.isclose(j.lift_m, 0.7 + 0.05 + 0.1 + L) and math.isclose(j.arm_m, 0.25 + 0.02)
    assert (j.wrist_roll_rad, j.wrist_yaw_rad) == (-0.2, 0.0)
    assert math.isclose(j.wrist_pitch_rad, -math.pi / 2)  # the module default: a straight mount
    j60 = pose_to_joints(Pose(z=0.1, beta=math.radians(60)), FRAME)
    assert math.isclose(math.hypot(j60.lift_m - 0.7, j60.arm_m - 0.25), 0.15 + L)
    assert j60.arm_m < 0.25 and math.isclose(j60.wrist_pitch_rad, -math.pi / 2 + math.radians(60))
    jm60 = pose_to_joints(Pose(z=0.1, beta=math.radians(-60)), FRAME)
    assert jm60.arm_m > 0.25 and math.isclose(jm60.wrist_yaw_rad, math.pi)
    assert math.isclose(jm60.wrist_pitch_rad, -math.pi / 2 + math.radians(60))


def test_command_moves_toward_the_pose(clock, robot, standin):
    assert standin.started
    target = Pose(y=0.2, z=0.06, x=0.0, alpha=0.1, gamma=-0.1, beta=0.2)
    robot.command(target, y_velocity=0.04)
    assert standin.pushes >= 1
    run(clock, robot, 8.0, command=(target, 0.04))
    got = robot.pose()
    for name in ("y", "z", "x", "alpha", "gamma", "beta"):
        assert math.isclose(getattr(got, name), getattr(target, name), abs_tol=2e-3), name
    assert standin.base.last_translate_speed == pytest.approx(0.04)


def test_a_reached_wrist_goal_is_not_sent_again_but_a_lost_one_is(clock, robot, standin):
    """Each wrist move_to is a round trip on the wrist's bus: once a joint holds its goal the
    adapter stops sending it; a new goal, or a joint knocked off its goal, is sent again."""
    sent: list[tuple[str, float]] = []
    move_to = standin.end_of_arm.move_to

    def counting(joint, x_r, *args, **kwargs):
        sent.append((joint, x_r))
        return move_to(joint, x_r, *args, **kwargs)

    standin.end_of_arm.move_to = counting
    target = Pose(y=0.0, z=0.06, x=0.0, alpha=0.1, gamma=-0.1, beta=0.2)
    run(clock, robot, 6.0, command=(target, 0.0))
    assert {j for j, _ in sent} == set(robot.wrist_joints)  # every wrist joint was sent its goal
    sent.clear()
    run(clock, robot, 2.0, command=(target, 0.0))
    assert sent == []  # 20 ticks at the goal: nothing on the wrist's bus
    run(clock, robot, 2.0, command=(Pose(y=0.0, z=0.06, x=0.0, alpha=0.3, gamma=-0.1, beta=0.2), 0.0))
    assert sent and {j for j, _ in sent} < set(robot.wrist_joints)  # a new alpha: only the joints it moves
    moved = sent[0][0]
    sent.clear()
    standin.end_of_arm.move_to(moved, 0.9)  # knocked off its goal (or a command that never arrived)
    sent.clear()
    run(clock, robot, 0.2, command=(Pose(y=0.0, z=0.06, x=0.0, alpha=0.3, gamma=-0.1, beta=0.2), 0.0))
    assert any(j == moved for j, _ in sent)  # sent its goal again


def test_base_moves_at_the_commanded_speed(clock, robot):
    robot.command(Pose(y=0.5, z=0.1), y_velocity=0.04)
    run(clock, robot, 2.0, command=(Pose(y=0.5, z=0.1), 0.04))
    assert robot.pose().y == pytest.approx(0.08, abs=1e-6)  # 4 cm/s for 2 s, not further


def test_stepper_commands_wait_for_push_command(clock, standin):
    standin.startup()
    standin.lift.move_to(0.5)
    clock.advance(5)
    assert standin.get_status()["lift"]["pos"] == pytest.approx(0.85)
    standin.push_command()
    clock.advance(5)
    assert standin.get_status()["lift"]["pos"] == pytest.approx(0.5, abs=SETTLE_M + 1e-9)  # settles near, not on


def test_base_speed_is_clipped_and_said_so(clock, robot, standin):
    robot.command(Pose(y=0.5, z=0.1), y_velocity=0.3)
    assert "base" in robot.clipped
    assert any("0.1" in n and "stowed" in n for n in robot.notes)
    assert standin.base.last_translate_speed <= 0.1 + 1e-9
    run(clock, robot, 1.0, command=(Pose(y=0.5, z=0.1), 0.3))
    assert 0.09 <= robot.pose().y <= 0.1 + 1e-6


def test_targets_are_clipped_to_the_profile(robot):
    robot.command(Pose(z=0.1, alpha=3.0, gamma=3.0), y_velocity=0.0)
    assert "wrist_roll" in robot.clipped and "wrist_pitch" in robot.clipped
    assert robot.body.end_of_arm.motors["wrist_roll"].target == PROFILE.wrist_roll_rad.max


def test_runstop_blocks_commands_and_back_away(clock, robot, standin):
    standin.press_runstop()
    assert robot.runstopped()
    with pytest.raises(RobotRunstopped):
        robot.command(Pose(z=0.0), y_velocity=0.04)
    pushes = standin.pushes
    with pytest.raises(RobotRunstopped):  # stretch_body would drop it: backing away waits for release
        robot.back_away(0.05)
    assert standin.pushes == pushes
    standin.release_runstop()
    assert not robot.runstopped()
    robot.command(Pose(z=0.1), y_velocity=0.0)


def test_joint_faults_block_commands(robot, standin):
    standin.inject_safety_event("lift")
    assert any("lift" in f for f in robot.faults())
    with pytest.raises(RobotFault, match="lift: safety event"):
        robot.command(Pose(z=0.0), y_velocity=0.0)
    standin.inject_safety_event("lift", on=False)
    standin.inject_wrist_error("wrist_roll", 0x20)
    with pytest.raises(RobotFault, match="wrist_roll: hardware error 32 .overload"):
        robot.command(Pose(z=0.0), y_velocity=0.0)


def test_stop_halts_the_base(clock, robot):
    robot.command(Pose(y=1.0, z=0.1), y_velocity=0.04)
    run(clock, robot, 1.0, command=(Pose(y=1.0, z=0.1), 0.04))
    robot.stop()
    y = robot.pose().y
    run(clock, robot, 2.0)
    assert robot.pose().y == pytest.approx(y, abs=1e-6)
    assert 0.03 < y < 0.05
    assert robot.body.base.mode == "position"  # held, not velocity 0 (which freewheels)


def test_back_away_raises_the_tool_along_the_approach_axis(clock, robot):
    robot.command(Pose(z=0.02, beta=0.5), y_velocity=0.0)
    run(clock, robot, 6.0)
    robot.back_away(0.08)
    run(clock, robot, 6.0)
    p = robot.pose()
    assert p.z == pytest.approx(0.10, abs=2e-3) and p.beta == pytest.approx(0.5, abs=1e-2)  # steppers settle within 0.2 mm


def test_close_stops_and_ends_communication(robot, standin):
    robot.close()
    assert standin.stopped
    with pytest.raises(RobotError):
        robot.command(Pose(), 0.0)
    robot.close()


def test_missing_wrist_joint_is_refused(clock):
    body = StretchStandIn(clock=clock, wrist={"wrist_yaw": 0.0})
    with pytest.raises(RobotConfigError, match="tool_stretch_gripper.*has no wrist_pitch, wrist_roll.*Dex Wrist"):
        StretchRobot(body, PROFILE, FRAME)


def test_not_homed_is_refused(clock):
    with pytest.raises(RobotConfigError, match="not homed"):
        StretchRobot(StretchStandIn(clock=clock, homed=False), PROFILE, FRAME)


def test_fleet_problems(tmp_path):
    assert len(fleet_problems({})) == 2
    d = tmp_path / "stretch-re1-1001"
    d.mkdir()
    (d / "stretch_user_params.yaml").write_text("{}")
    problems = fleet_problems({"HELLO_FLEET_PATH": str(tmp_path), "HELLO_FLEET_ID": "stretch-re1-1001"})
    assert problems == [f"{d / 'stretch_configuration_params.yaml'} is missing (run RE1_migrate_params.py)"]
    (d / "stretch_configuration_params.yaml").write_text("{}")
    assert fleet_problems({"HELLO_FLEET_PATH": str(tmp_path), "HELLO_FLEET_ID": "stretch-re1-1001"}) == []


def test_hardware_factory_checks_the_fleet_before_importing(monkeypatch):
    monkeypatch.delenv("HELLO_FLEET_PATH", raising=False)
    monkeypatch.delenv("HELLO_FLEET_ID", raising=False)
    with pytest.raises(StretchUnavailable, match="HELLO_FLEET_PATH is not set"):
        hardware_robot(PROFILE)
    assert "stretch_body" not in sys.modules


GUARD = textwrap.dedent(
    """
    import sys
    attempts = []
    class Guard:
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] == 'stretch_body':
                attempts.append(name)
            return None
    sys.meta_path.insert(0, Guard())
    """
)


def _run_guarded(code: str) -> str:
    script = GUARD + textwrap.dedent(code) + textwrap.dedent(
        """
        loaded = [m for m in sys.modules if m.split('.')[0] == 'stretch_body']
        print('ATTEMPTS', attempts, 'LOADED', loaded)
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_import_and_help_never_import_stretch_body():
    out = _run_guarded(
        """
        import skingrip_cli
        import skingrip_cli.rig.stretch, skingrip_cli.emulators.stretch_standin, skingrip_cli.usecases.doctor
        from skingrip_cli.cli.app import main
        for argv in (['--help'], ['doctor', '--help'], ['emulate', '--help']):
            try:
                main(argv)
            except SystemExit as exc:
                assert exc.code == 0, (argv, exc.code)
        """
    )
    assert "ATTEMPTS [] LOADED []" in out
    assert "doctor" in out and "emulate" in out
