"""The real, unmodified stretch_body (0.7.31) against StretchBoardsEmulator.

stretch_body reads $HELLO_FLEET_PATH/$HELLO_FLEET_ID at import and keeps class-level state, so
every scenario runs it in its own subprocess (this interpreter, ``sys.executable``). The
scenario script and this process meet at ``sync(tag)`` points: the child prints ``@@SYNC tag``
and waits for a line on stdin, while this side acts on the emulator (press the runstop, push on
a joint, ...). The child ends by printing ``@@RESULT <json>``.

hello_utils imports pyrealsense2 at module level (no Robot code path uses it); its wheel needs
the system libusb-1.0 (``.ci/run`` installs it). stretch_body or anything it imports missing is
a failure, not a skip.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from skingrip_cli.emulators.stretch import WRIST_PITCH_RANGE_RAD, StretchBoardsEmulator, boards

PRELUDE = textwrap.dedent("""
    import json, sys, time

    def sync(tag):
        print("@@SYNC " + tag, flush=True)
        sys.stdin.readline()

    def result(**kw):
        print("@@RESULT " + json.dumps(kw), flush=True)

    def wait_for(pred, timeout=8.0):
        t = time.time()
        while time.time() - t < timeout:
            if pred():
                return time.time() - t
            time.sleep(0.02)
        return None
""")

STARTUP = textwrap.dedent("""
    import stretch_body.robot
    robot = stretch_body.robot.Robot()
    ok = robot.startup()
""")


@pytest.fixture(scope="module", autouse=True)
def _stretch_body_importable():
    probe = subprocess.run([sys.executable, "-c", PRELUDE + "import stretch_body.robot_params"],
                           capture_output=True, text=True, env={**os.environ, "HELLO_FLEET_PATH": "/nonexistent",
                                                               "HELLO_FLEET_ID": "x"})
    if "No module named 'stretch_body'" in probe.stderr or "ModuleNotFoundError" in probe.stderr:
        pytest.fail("stretch_body cannot be imported in this environment (install the test extra and "
                    "`pip install --no-deps hello-robot-stretch-body==0.7.31`):\n" + probe.stderr[-2000:])


def run_scenario(emu: StretchBoardsEmulator, body: str, on_sync=None, timeout: float = 40.0, kill_at: str | None = None):
    """Run PRELUDE + body in a child with the emulator's env; returns (result dict, info)."""
    if body.startswith(STARTUP):
        body = STARTUP + textwrap.dedent(body[len(STARTUP):])
    script = PRELUDE + textwrap.dedent(body)
    env = {**os.environ, **emu.env, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    info: dict = {}
    out: dict | None = None
    deadline = time.monotonic() + timeout
    try:
        for line in proc.stdout:
            if time.monotonic() > deadline:
                break
            if line.startswith("@@SYNC "):
                tag = line.split(None, 1)[1].strip()
                if kill_at == tag:
                    info["killed_at"] = time.monotonic()
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.wait(5)
                    return None, info
                if on_sync is not None:
                    on_sync(tag, emu, info)
                proc.stdin.write("\n")
                proc.stdin.flush()
            elif line.startswith("@@RESULT "):
                out = json.loads(line.split(None, 1)[1])
        proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        try:  # what stretch_body forked survives its parent's kill -9: take the whole session down
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    if out is None:
        pytest.fail(f"scenario produced no result (rc={proc.returncode}):\n{proc.stderr.read()[-4000:]}")
    return out, info


@pytest.fixture
def emu(tmp_path):
    e = StretchBoardsEmulator(tmp_path / "fleet").start()
    yield e
    e.stop()


def test_startup_versions_and_lift_move(emu):
    res, _ = run_scenario(emu, STARTUP + """
        joints = sorted(robot.end_of_arm.joints)
        fw = robot.lift.motor.board_info['firmware_version']
        versions = [robot.lift.motor.transport.version, robot.pimu.transport.version, robot.wacc.transport.version]
        homed = bool(robot.is_homed())
        start = robot.lift.status['pos']
        robot.lift.move_to(start + 0.1)
        robot.push_command()
        took = wait_for(lambda: abs(robot.lift.status['pos'] - (start + 0.1)) < 0.002)
        result(ok=ok, joints=joints, fw=fw, versions=versions, homed=homed, start=start, took=took,
               pimu_fw=robot.pimu.board_info['firmware_version'], end=robot.lift.status['pos'])
        robot.stop()
    """)
    assert res["ok"] is True
    assert {"wrist_pitch", "wrist_roll", "wrist_yaw", "stretch_gripper"} <= set(res["joints"])
    assert res["fw"] == boards.STEPPER_FIRMWARE and res["pimu_fw"] == boards.PIMU_FIRMWARE
    assert res["versions"] == [1, 1, 1]  # switched to transport V1 after the V0 board-info RPC
    assert res["homed"] is True
    assert abs(res["start"] - 0.5) < 1e-6
    # 0.1 m at the RE1 lift's default 0.095 m/s, 0.15 m/s^2: about 1.7 s
    assert res["took"] is not None and 0.9 < res["took"] < 4.0
    assert abs(emu.joints()["lift_m"] - 0.6) < 0.002


def test_translate_by_adds_to_measured_position(emu):
    res, _ = run_scenario(emu, STARTUP + """
        robot.base.translate_by(0.05)
        robot.push_command()
        time.sleep(0.3)
        x_mid = robot.base.status['x']
        robot.base.translate_by(0.05)
        robot.push_command()
        time.sleep(2.5)
        result(ok=ok, x_mid=x_mid, x_end=robot.base.status['x'])
        robot.stop()
    """)
    truth = emu.joints()["base_x_m"]
    assert res["ok"]
    assert 0.002 < res["x_mid"] < 0.045  # the first move was still under way
    # firmware: x_des_incr = measured + increment, so the end is x_mid + 0.05, not 0.10
    assert abs(truth - (res["x_mid"] + 0.05)) < 0.008
    assert truth < 0.09
    assert abs(res["x_end"] - truth) < 0.002  # stretch_body's odometry agrees with the truth


def test_runstop_drops_commands_sent_while_active(emu):
    def on_sync(tag, e, info):
        if tag == "press":
            e.press_runstop()
            info["t_press"] = time.monotonic()
        elif tag == "release":
            info["lift_at_release"] = e.joints()["lift_m"]
            e.release_runstop()
            info["t_release"] = time.monotonic()
        elif tag == "after":
            info["lift_after"] = e.joints()["lift_m"]

    res, info = run_scenario(emu, STARTUP + """
        sync("press")
        time.sleep(0.3)
        ev = robot.get_status()['pimu']['runstop_event']
        rs_on = robot.lift.motor.status['runstop_on']
        robot.lift.move_to(0.7)
        robot.push_command()
        time.sleep(0.5)
        mode = robot.lift.motor.status['mode']
        sync("release")
        time.sleep(1.5)
        ev_after = robot.get_status()['pimu']['runstop_event']
        sync("after")
        robot.lift.move_to(0.55)
        robot.push_command()
        moved = wait_for(lambda: abs(robot.lift.status['pos'] - 0.55) < 0.002)
        result(ok=ok, ev=ev, rs_on=rs_on, mode=mode, ev_after=ev_after, moved=moved)
        robot.stop()
    """, on_sync=on_sync)
    assert res["ok"] and res["ev"] is True and res["rs_on"] is True
    assert res["mode"] == boards.MODE_SAFETY
    assert res["ev_after"] is False
    assert abs(info["lift_at_release"] - 0.5) < 1e-6 and abs(info["lift_after"] - 0.5) < 1e-6  # never replayed
    assert not [m for m in emu.motion_log() if m[1] == "lift_m" and info["t_press"] <= m[0] <= info["t_release"] + 1.4]
    assert res["moved"] is not None  # a command sent after the release works


def test_guarded_contact_latches_until_next_command(emu):
    def on_sync(tag, e, info):
        if tag == "push":
            e.set_effort("arm", 80.0)  # above the arm's default contact threshold (45 %)
        elif tag == "unpush":
            e.set_effort("arm", 0.0)
            info["arm_at_unpush"] = e.joints()["arm_m"]

    res, info = run_scenario(emu, STARTUP + """
        robot.arm.move_to(0.4)
        robot.push_command()
        time.sleep(0.4)
        sync("push")
        time.sleep(0.4)
        s1 = dict(robot.arm.motor.status)
        sync("unpush")
        time.sleep(0.5)
        s2 = dict(robot.arm.motor.status)
        robot.arm.move_to(0.15)
        robot.push_command()
        time.sleep(0.5)
        s3 = dict(robot.arm.motor.status)
        result(ok=ok, g1=s1['in_guarded_event'], m1=s1['mode'], n1=s1['guarded_event'],
               g2=s2['in_guarded_event'], g3=s3['in_guarded_event'], m3=s3['mode'], pos2=robot.arm.status['pos'])
        robot.stop()
    """, on_sync=on_sync)
    assert res["ok"]
    assert res["g1"] is True and res["m1"] == boards.MODE_SAFETY and res["n1"] > 0
    assert res["g2"] is True  # the effort is gone but the latch holds: only a new command clears it
    assert info["arm_at_unpush"] < 0.35  # stopped at contact, short of the 0.4 target
    assert res["g3"] is False and res["m3"] == boards.MODE_POS_TRAJ


def test_wrist_pitch_clipped_to_dex_wrist_range(emu):
    lo, hi = WRIST_PITCH_RANGE_RAD
    assert abs(lo + 1.571) < 0.002 and abs(hi - 0.451) < 0.002

    def on_sync(tag, e, info):
        info[tag] = e.joints()["wrist_pitch"]

    res, info = run_scenario(emu, STARTUP + """
        robot.end_of_arm.move_to('wrist_pitch', 1.2)
        time.sleep(1.5)
        sync("up")
        robot.end_of_arm.move_to('wrist_pitch', -2.5)
        time.sleep(2.0)
        sync("down")
        result(ok=ok)
        robot.stop()
    """, on_sync=on_sync)
    assert res["ok"]
    assert abs(info["up"] - hi) < 0.02
    assert abs(info["down"] - lo) < 0.02


def test_without_dex_wrist(tmp_path):
    with StretchBoardsEmulator(tmp_path / "fleet", dex_wrist=False) as e:
        res, _ = run_scenario(e, STARTUP + """
            result(ok=ok, joints=sorted(robot.end_of_arm.joints), tool=robot.params['tool'])
            robot.stop()
        """)
        assert res["ok"]
        assert res["tool"] == "tool_stretch_gripper"
        assert "wrist_pitch" not in res["joints"] and "wrist_roll" not in res["joints"]
        assert "wrist_yaw" in res["joints"]
        assert set(e.joints()) == {"lift_m", "arm_m", "base_x_m", "wrist_yaw"}


def test_robot_stop_leaves_each_joint_as_the_firmware_does(emu):
    res, _ = run_scenario(emu, STARTUP + """
        robot.base.set_translate_velocity(0.05)
        robot.push_command()
        time.sleep(0.3)
        robot.stop()
        result(ok=ok)
    """)
    assert res["ok"]
    modes = {s.joint: s.cmd.mode for s in emu.steppers.values()}
    assert set(modes.values()) == {boards.MODE_SAFETY}
    assert emu.stepper("lift").config & boards.CONFIG_SAFETY_HOLD  # RE1 lift: hold/float in safety
    assert not emu.stepper("arm").config & boards.CONFIG_SAFETY_HOLD  # arm and wheels freewheel
    assert not emu.stepper("base_left").config & boards.CONFIG_SAFETY_HOLD
    x = emu.joints()["base_x_m"]
    time.sleep(0.3)
    assert emu.joints()["base_x_m"] == x  # the base stopped with the stop
    reg = emu.wrist_bus.register
    assert reg(13, "torque_enable") == 0 and reg(14, "torque_enable") == 0  # yaw, gripper: torque off
    assert reg(15, "operating_mode") == 0  # pitch: float_on_stop -> current mode
    assert reg(16, "operating_mode") == 5  # roll: float_on_stop -> current-based position
    assert emu.head_bus.register(11, "torque_enable") == 0
    assert emu.pimu.triggers_seen & boards.Pimu.TRIGGER_FAN_OFF


def test_client_killed_mid_motion(emu):
    info: dict = {}

    def on_sync(tag, e, inf):
        pass

    _, info = run_scenario(emu, STARTUP + """
        robot.lift.move_to(0.62)
        robot.base.set_translate_velocity(0.05)
        robot.push_command()
        time.sleep(0.3)
        sync("kill")
    """, on_sync=on_sync, kill_at="kill")
    t_kill = info["killed_at"]
    time.sleep(2.5)
    log = emu.motion_log()
    base_moves = [t for t, j, _ in log if j == "base_x_m" and t > t_kill]
    # the wheels' velocity watchdog: MODE_SAFETY 1 s after the last command (sent ~0.3 s before the kill)
    assert base_moves and max(base_moves) < t_kill + 1.0
    assert abs(emu.joints()["lift_m"] - 0.62) < 0.002  # the position move ran to its end
    assert emu.stepper("base_left").cmd.mode == boards.MODE_SAFETY
    t = time.monotonic()
    time.sleep(0.5)
    assert not emu.motion_log.since(t)  # and then nothing moves


OPEN_PORTS = textwrap.dedent("""
    import gc, serial
    def open_ports():
        gc.collect()
        return sorted(o.port for o in gc.get_objects() if isinstance(o, serial.Serial) and o.is_open)
""")


def test_robot_stop_leaves_the_servos_own_ports_open_and_the_adapter_closes_them(emu):
    # stretch_body 0.7.31 as shipped (behaviour 11 of rig/stretch.py): each servo of the end of
    # arm (4) and the head (2) opened a port of its own, which Robot.stop() does not close
    res, _ = run_scenario(emu, STARTUP + OPEN_PORTS + textwrap.dedent("""
        before = len(open_ports())
        robot.stop()
        left = open_ports()
        result(ok=ok, before=before, left=left)
    """))
    assert res["ok"]
    assert len(res["left"]) == 6 and res["before"] > 6, res
    # the adapter's close, after the same stop, leaves none, and a second robot in the same process
    # (the next trial) leaves none either
    res, _ = run_scenario(emu, OPEN_PORTS + textwrap.dedent("""
        import stretch_body.robot
        from skingrip_cli.profiles import load_robot_profile
        from skingrip_cli.rig.stretch import StretchRobot
        left = []
        for trial in range(2):
            robot = StretchRobot(stretch_body.robot.Robot(), load_robot_profile())
            robot.close()
            left.append(open_ports())
        result(left=left)
    """), timeout=90.0)
    assert res["left"] == [[], []], res
