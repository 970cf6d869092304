"""skingrip doctor: passes against the emulators, names each missing part otherwise."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys

import pytest

from skingrip_cli.emulators.capboard import CapBoardEmulator
from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
from skingrip_cli.emulators.stretch_standin import StretchStandIn
from skingrip_cli.profiles import load_profile, load_robot_profile
from skingrip_cli.rig.stretch import StretchRobot
from skingrip_cli.usecases.doctor import (
    FAIL,
    LATENCY_UDEV_RULE,
    PASS,
    SKIP,
    all_passed,
    check_latency_timer,
    check_motors,
    check_port_access,
    check_robot,
    check_sensor_rate,
    run_doctor,
)

SKINGRIP = load_profile("skingrip")
BASELINE = load_profile("baseline")
ROBOT = load_robot_profile()


def counts8():
    return [400.0] * 8


@pytest.fixture
def emulators():
    cap = CapBoardEmulator.from_profile(SKINGRIP, counts8).start()
    bus = DynamixelBusEmulator.from_profile(SKINGRIP.motors).start()
    yield cap, bus
    cap.stop()
    bus.stop()


def standin_robot(**kw):
    return lambda: StretchRobot(StretchStandIn(**kw), ROBOT)


def test_doctor_passes_against_the_emulators(emulators, tmp_path):
    cap, bus = emulators
    checks = run_doctor(SKINGRIP, ROBOT, capacitance_port=cap.path, motor_port=bus.path,
                        robot_factory=standin_robot(), sensor_seconds=1.2, sysfs_root=tmp_path)
    assert all_passed(checks), [c for c in checks if c.status == FAIL]
    by_name = {(c.part.split(" ")[0], c.name): c for c in checks}
    assert by_name[("capacitance", "sensor rate")].status == PASS
    assert "Hz" in by_name[("capacitance", "sensor rate")].detail
    assert by_name[("capacitance", "board identity")].detail == "arduino-nano, skingrip-nano 2.1.0"
    assert by_name[("tendon", "motor 1 (left)")].status == PASS
    assert "1020" in by_name[("tendon", "motor 2 (right)")].detail
    assert by_name[("tendon", "latency timer")].status == SKIP  # a pty has none
    assert by_name[("Stretch", "robot")].status == PASS


def test_doctor_names_every_missing_part(tmp_path, monkeypatch):
    monkeypatch.delenv("HELLO_FLEET_PATH", raising=False)
    monkeypatch.delenv("HELLO_FLEET_ID", raising=False)
    checks = run_doctor(SKINGRIP, ROBOT, capacitance_port=str(tmp_path / "ttyUSB0"),
                        motor_port=str(tmp_path / "ttyUSB1"), sysfs_root=tmp_path)
    assert not all_passed(checks)
    failed = {c.part: c for c in checks if c.status == FAIL}
    assert any(p.startswith("capacitance board (arduino-nano)") for p in failed)
    assert any(p.startswith("tendon motors (U2D2)") for p in failed)
    assert "Stretch RE1 robot" in failed and "HELLO_FLEET_PATH" in failed["Stretch RE1 robot"].detail
    for c in failed.values():
        assert c.fix, c
    # the checks that need a missing port are skipped, not failed again
    assert {c.name for c in checks if c.status == SKIP} == {"board identity", "sensor rate", "motors"}


@contextlib.contextmanager
def _board_on_the_port(kw: dict):
    """An emulated board as ``kw`` has it (CapBoardEmulator's keywords; ``silent``: it prints nothing)."""
    kw = dict(kw)
    silent = kw.pop("silent", False)
    n = kw.get("n_electrodes", 8)
    with CapBoardEmulator(lambda: [400.0] * n, **{"n_electrodes": 8, **kw}) as cap:
        if silent:
            cap.set_stale()
        yield cap


def test_doctor_tells_a_wrong_board_an_old_firmware_and_a_silent_board_apart():
    """On the SkinGrip's port: the baseline's Teensy, a Nano whose firmware does not answer the
    identity query, one whose banner names an older version, one that prints nothing; each
    fails the board identity check with its own sentence, and the right board passes."""
    boards = {
        "right": {},
        "wrong board": {"board": "teensy-lc", "n_electrodes": 6},
        "no identity query": {"identifies": False},
        "old version": {"firmware": ("skingrip-nano", "2.0.0")},
        "silent": {"rate_hz": 10, "silent": True},
        "another format": {"line_format": "capsense-tsv", "identifies": False},  # or another baud rate
    }
    said = {}
    for name, kw in boards.items():
        with _board_on_the_port(kw) as cap:
            checks = run_doctor(SKINGRIP, capacitance_port=cap.path, check_robot_too=False, sensor_seconds=0.5)
        (identity,) = [c for c in checks if c.name == "board identity"]
        said[name] = (identity.status, identity.detail)
    assert said["right"] == (PASS, "arduino-nano, skingrip-nano 2.1.0")
    assert all(status == FAIL for name, (status, _) in said.items() if name != "right"), said
    assert "this is a teensy-lc board, running skingrip-teensylc 1.2.0, not the arduino-nano" in said["wrong board"][1]
    assert "swap the ports" in said["wrong board"][1]
    assert "does not say what it is when asked" in said["no identity query"][1]
    assert "skingrip-nano 2.0.0, older than the 2.1.0 this tool expects" in said["old version"][1]
    assert said["silent"][1].startswith("nothing arrived, not even an answer to the identity query")
    assert said["another format"][1].startswith("bytes arrive but neither a banner nor a valid line")
    assert len({detail for _, detail in said.values()}) == len(said)  # each its own message


def test_baseline_profile_has_no_motor_checks(tmp_path):
    checks = run_doctor(BASELINE, capacitance_port=str(tmp_path / "ttyACM0"), check_robot_too=False)
    assert [c.part.split(" ")[0] for c in checks] == ["capacitance"] * 3
    assert "teensy-lc" in checks[0].part


def test_latency_timer(tmp_path):
    port = tmp_path / "ttyUSB7"
    port.write_text("")
    timer = tmp_path / "sys" / "bus" / "usb-serial" / "devices" / "ttyUSB7" / "latency_timer"
    timer.parent.mkdir(parents=True)
    timer.write_text("16\n")
    c = check_latency_timer("tendon motors", str(port), sysfs_root=tmp_path / "sys")
    assert c.status == FAIL and "16 ms" in c.detail
    assert LATENCY_UDEV_RULE in c.fix and str(timer) in c.fix
    timer.write_text("1\n")
    assert check_latency_timer("tendon motors", str(port), sysfs_root=tmp_path / "sys").status == PASS


def _access_as_unprivileged(port, part: str = "capacitance board", **kw) -> dict:
    """check_port_access(part, port, **kw) as a user who is not root (root can open anything): a
    forked child drops to uid/gid 65534 (nobody) and sends the result back through a pipe."""
    import json

    if os.geteuid() != 0:
        return check_port_access(part, port, **kw).to_dict()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: no exec, so it needs no access to the interpreter's files
        try:
            os.close(r)
            os.setgid(65534)
            os.setuid(65534)
            os.write(w, json.dumps(check_port_access(part, port, **kw).to_dict()).encode())
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        data = f.read()
    os.waitpid(pid, 0)
    return json.loads(data)


def test_permission_failure_says_which_group():
    import shutil
    import tempfile

    d = tempfile.mkdtemp()
    try:
        os.chmod(d, 0o755)
        port = os.path.join(d, "ttyUSB3")
        with open(port, "w"):
            pass
        os.chmod(port, 0o600)  # owned by the test user, not readable by the one checking
        c = _access_as_unprivileged(port)
        if os.geteuid() != 0:
            os.chmod(port, 0o000)
            c = check_port_access("capacitance board", port).to_dict()
        assert c["status"] == FAIL and "usermod -aG" in c["fix"]
        os.chmod(port, 0o666)
        c = _access_as_unprivileged(port)
        assert c["status"] == PASS
    finally:
        shutil.rmtree(d)


def test_motor_check_reports_wrong_model_and_hardware_error():
    with DynamixelBusEmulator((1, 2), model_number=1060) as emu:
        emu.inject_overload(2)
        checks = check_motors("tendon motors", emu.path, ids={"left": 1, "right": 2}, baud=57600)
    assert [c.status for c in checks] == [FAIL, FAIL]
    assert "model 1060" in checks[0].detail
    with DynamixelBusEmulator((1,)) as emu:
        emu.inject_overload(1)
        checks = check_motors("tendon motors", emu.path, ids={"left": 1, "right": 2}, baud=57600)
    assert checks[0].status == FAIL and "overload" in checks[0].detail
    assert checks[1].status == FAIL and "does not answer" in checks[1].detail


def test_sensor_rate_off_target_fails():
    with CapBoardEmulator(counts8, n_electrodes=8, rate_hz=4) as cap:
        (c,) = check_sensor_rate("capacitance board", cap.path, n_electrodes=8, baud=115200, rate_hz=10, seconds=1.0)
    assert c.status == FAIL and "expected 10 Hz" in c.detail


def test_runstopped_robot_fails():
    def factory():
        body = StretchStandIn()
        body.press_runstop()
        return StretchRobot(body, ROBOT)

    c = check_robot("Stretch RE1 robot", factory)
    assert c.status == FAIL and "runstop" in c.detail and "release" in c.fix


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "skingrip_cli", "doctor", *args], capture_output=True, text=True,
                          timeout=60)


def test_cli_doctor_exit_codes(emulators, tmp_path):
    cap, bus = emulators
    ok = _cli("--capacitance-port", cap.path, "--motor-port", bus.path, "--no-robot", "--sensor-seconds", "1")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "FAIL" not in ok.stdout and "motor 2 (right)" in ok.stdout
    bad = _cli("--capacitance-port", str(tmp_path / "ttyUSB0"), "--motor-port", str(tmp_path / "ttyUSB1"),
               "--no-robot", "--json")
    assert bad.returncode == 1
    assert "Traceback" not in bad.stderr
    import json

    doc = json.loads(bad.stdout)
    assert doc["ok"] is False
    failed_parts = {c["part"].split(" ")[0] for c in doc["checks"] if c["status"] == "fail"}
    assert failed_parts == {"capacitance", "tendon"}


# ---------------------------------------------------------------- the study's devices (hardware rig)


from skingrip_cli.usecases.doctor import USB_IDS, check_stable_names, doctor_for_study, permission_fix, udev_rule  # noqa: E402


@pytest.fixture
def hw_study(tmp_path):
    from conftest import PILOT_PROTOCOL
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study.study import init_study

    s = init_study(tmp_path / "hw", load_protocol(PILOT_PROTOCOL), rig="hardware", seed=1)
    yield s
    s.close()


def test_hardware_doctor_uses_the_study_devices(hw_study, tmp_path):
    from skingrip_cli.study.devices import set_devices

    by_id = tmp_path / "by-id"
    by_id.mkdir()
    cap = CapBoardEmulator.from_profile(SKINGRIP, counts8).start()
    bus = DynamixelBusEmulator.from_profile(SKINGRIP.motors).start()
    bcap = CapBoardEmulator.from_profile(BASELINE, lambda: [400.0] * 6).start()
    try:
        (by_id / "usb-1a86_USB_Serial-if00-port0").symlink_to(cap.path)
        set_devices(hw_study, "skingrip", str(by_id / "usb-1a86_USB_Serial-if00-port0"), bus.path)
        set_devices(hw_study, "baseline", bcap.path, None)
        checks = doctor_for_study(hw_study, sensor_seconds=1.0, check_robot_too=False, by_id_dir=by_id, sysfs_root=tmp_path)
    finally:
        for emu in (cap, bus, bcap):
            emu.stop()
    failed = [c for c in checks if c.status == FAIL]  # every device passes; no cameras are set, and the pilot applies cream
    assert [(c.part, c.name) for c in failed] == [("cameras", "camera")], failed
    parts = [c.part for c in checks]
    assert any(str(by_id / "usb-1a86_USB_Serial-if00-port0") in p for p in parts)  # the study's port, not the profile's
    assert any(bus.path in p for p in parts) and any(bcap.path in p for p in parts)
    assert not any(SKINGRIP.capacitance.port in p or BASELINE.capacitance.port in p for p in parts)
    assert [c.status for c in checks if c.name == "study devices"] == [PASS, PASS]
    names = next(c for c in checks if c.name == "stable names")
    assert names.status == PASS and "usb-1a86_USB_Serial-if00-port0" in names.detail and "skingrip capacitance board" in names.detail
    assert {c.name for c in checks if c.status == PASS} >= {"port", "permission", "sensor rate", "motor 1 (left)"}


def test_hardware_doctor_without_study_devices_fails_and_names_the_fix(hw_study, tmp_path):
    from skingrip_cli.study.devices import set_devices

    gone = str(tmp_path / "gone" / "usb-1a86_USB_Serial-if00-port0")
    set_devices(hw_study, "skingrip", gone, None)  # the motors still on the profile's default
    checks = doctor_for_study(hw_study, sensor_seconds=0.1, check_robot_too=False, by_id_dir=tmp_path / "none")
    assert not all_passed(checks)
    dev = {c.part: c for c in checks if c.name == "study devices"}
    sk, bl = dev["skingrip devices"], dev["baseline devices"]
    assert sk.status == FAIL and "tendon motors" in sk.detail and SKINGRIP.motors.port in sk.detail
    assert "devices set --effector skingrip --motor-port" in sk.fix and "--capacitance-port" not in sk.fix
    assert bl.status == FAIL and "devices set --effector baseline --capacitance-port" in bl.fix and "--motor-port" not in bl.fix
    missing = next(c for c in checks if c.name == "port" and gone in c.part)
    assert missing.status == FAIL and gone in missing.detail
    assert "devices set --effector skingrip --capacitance-port" in missing.fix
    stable = next(c for c in checks if c.name == "stable names")
    assert stable.status == SKIP and "none" in stable.detail


def test_cli_doctor_on_a_hardware_study_without_devices(hw_study):
    import json

    r = _cli("--study", str(hw_study.root), "--no-robot", "--json")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    doc = json.loads(r.stdout)
    failed = {(c["part"], c["name"]) for c in doc["checks"] if c["status"] == "fail"}
    assert ("skingrip devices", "study devices") in failed and ("baseline devices", "study devices") in failed


def test_stable_names_tag_the_ports_the_study_uses(tmp_path):
    from skingrip_cli.study.devices import DeviceConfig

    by_id = tmp_path / "by-id"
    by_id.mkdir()
    for tty in ("ttyUSB0", "ttyUSB1", "ttyACM0"):
        (tmp_path / tty).write_text("")
    (by_id / "usb-FTDI_FT232H_U2D2-if00-port0").symlink_to("../ttyUSB1")
    (by_id / "usb-1a86_USB_Serial-if00-port0").symlink_to("../ttyUSB0")
    (by_id / "usb-hello-pimu").symlink_to("../ttyACM0")
    configs = [DeviceConfig("skingrip", str(tmp_path / "ttyUSB0"), str(by_id / "usb-FTDI_FT232H_U2D2-if00-port0"), "study", "study")]
    c = check_stable_names(None, configs, by_id)
    assert c.status == PASS and c.detail.startswith(f"3 in {by_id}:")
    lines = c.detail.splitlines()[1:]
    assert [line.split(" -> ")[0].strip() for line in lines] == sorted(str(p) for p in by_id.iterdir())
    u2d2 = next(line for line in lines if "U2D2" in line)
    assert u2d2.endswith("(skingrip tendon motors)")
    nano = next(line for line in lines if "1a86" in line)
    assert f"skingrip capacitance board, set as {tmp_path / 'ttyUSB0'}: prefer this name" in nano
    assert next(line for line in lines if "pimu" in line).endswith(str(tmp_path / "ttyACM0"))  # used by nobody


def test_udev_rules_carry_the_boards_usb_ids():
    assert udev_rule("0403", "6014", "hello-skingrip-u2d2") == (
        'SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6014", MODE="0666", GROUP="dialout", '
        'SYMLINK+="hello-skingrip-u2d2"'
    )
    assert ("0403", "6014") in [(v, p) for v, p, _ in USB_IDS["u2d2"]]
    assert {(v, p) for v, p, _ in USB_IDS["arduino-nano"]} == {("1a86", "7523"), ("0403", "6001")}
    assert [(v, p) for v, p, _ in USB_IDS["teensy-lc"]] == [("16c0", "0483")]
    fix = permission_fix("/nonexistent/ttyACM0", "root", board="teensy-lc", symlink="hello-baseline-capacitance")
    assert "usermod -aG dialout $USER" in fix and "usermod -aG root" not in fix
    assert 'ATTRS{idVendor}=="16c0", ATTRS{idProduct}=="0483"' in fix and 'SYMLINK+="hello-baseline-capacitance"' in fix
    assert "0403" not in fix and "udevadm control --reload-rules" in fix
    for line in fix.splitlines():  # every rule line is a valid udev line: no trailing comment
        if "SUBSYSTEM==" in line:
            assert "#" not in line


def test_permission_failure_gives_the_dialout_group_and_a_udev_rule():
    import shutil
    import tempfile

    d = tempfile.mkdtemp()
    try:
        os.chmod(d, 0o755)
        port = os.path.join(d, "ttyUSB1")
        with open(port, "w"):
            pass
        os.chmod(port, 0o600 if os.geteuid() == 0 else 0o000)
        c = _access_as_unprivileged(port, "tendon motors", board="u2d2", symlink="hello-skingrip-u2d2")
        assert c["status"] == FAIL and port in c["detail"]
        fix = c["fix"]
        assert "sudo usermod -aG" in fix and "log out" in fix
        if os.geteuid() == 0:  # the file's group is root: never suggest joining it
            assert "usermod -aG dialout $USER" in fix
        assert ('SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6014", ATTRS{serial}=="SERIAL", '
                'MODE="0666", GROUP="dialout", SYMLINK+="hello-skingrip-u2d2"') in fix
        nano = _access_as_unprivileged(port, "tendon motors", board="arduino-nano")["fix"]
        assert 'ATTRS{idVendor}=="1a86", ATTRS{idProduct}=="7523"' in nano and 'ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6001"' in nano
    finally:
        shutil.rmtree(d)


# ---------------------------------------------------------------- cameras


def test_doctor_checks_each_simulated_camera(tmp_path):
    from conftest import PILOT_PROTOCOL
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study.study import init_study

    s = init_study(tmp_path / "sim", load_protocol(PILOT_PROTOCOL), rig="sim", seed=4)
    try:
        checks = doctor_for_study(s)
    finally:
        s.close()
    cams = [c for c in checks if c.name == "camera"]
    assert [c.part for c in cams] == ["camera top (sim:top)", "camera side (sim:side)", "camera bottom (sim:bottom)"]
    assert all(c.status == PASS and "not black, saturated or frozen" in c.detail for c in cams), cams
    assert all_passed(checks)


def test_doctor_reports_a_failing_camera_by_view(hw_study):
    import numpy as np

    from skingrip_cli.camera_settings import CameraSettings
    from skingrip_cli.imaging.mjpeg import MjpegServer
    from skingrip_cli.study.devices import set_cameras
    from skingrip_cli.usecases.doctor import camera_checks

    missing = camera_checks(hw_study)  # none set: failed (the protocol applies cream: no images, no cleaning), naming the command
    assert len(missing) == 1 and missing[0].status == FAIL and missing[0].part == "cameras"
    assert "devices set --camera top=SOURCE" in missing[0].detail and "devices set --camera top=SOURCE" in missing[0].fix
    set_cameras(hw_study, {"top": "0"})
    partly = camera_checks(hw_study)  # some views only: failed, naming the rest
    assert [c.status for c in partly] == [FAIL] and "for side, bottom" in partly[0].detail

    rng = np.random.default_rng(0)
    frame = lambda: np.clip(110 + rng.normal(0, 5, (48, 64, 3)), 0, 255).astype(np.uint8)  # noqa: E731
    with MjpegServer({"top": frame, "side": frame}) as server:
        server.set_fault("side", "frozen")
        dead = f"http://127.0.0.1:{server.port}/bottom.mjpg"
        set_cameras(hw_study, {"top": server.url("top"), "side": server.url("side"), "bottom": dead},
                    CameraSettings(width=64, height=48, warmup_frames=3))
        checks = camera_checks(hw_study, open_timeout_ms=1500, read_timeout_ms=1500)
        set_cameras(hw_study, {"top": server.url("top"), "side": server.url("side"), "bottom": dead},
                    CameraSettings(warmup_frames=3))  # 1280x720 asked, 64x48 delivered
        wrong_size = camera_checks(hw_study, open_timeout_ms=1500, read_timeout_ms=1500)[0]
    assert wrong_size.status == FAIL and "delivers 64x48 frames, but the study asks for 1280x720" in wrong_size.detail
    assert "--camera-size 64x48" in wrong_size.fix
    by_part = {c.part: c for c in checks}
    assert list(by_part) == [f"camera top ({server.url('top')})", f"camera side ({server.url('side')})", f"camera bottom ({dead})"]
    top, side, bottom = checks
    assert top.status == PASS and "delivers 64x48 frames" in top.detail
    assert side.status == FAIL and side.detail.startswith("the image is frozen") and "--camera side=SOURCE" in side.fix
    assert bottom.status == FAIL and bottom.detail.startswith("the stream does not open")
    from skingrip_cli.usecases.doctor import DoctorFailed

    assert "camera side" in str(DoctorFailed(checks)) and "camera bottom" in str(DoctorFailed(checks))


def test_doctor_on_the_sim_rig_says_what_it_checks_and_where_the_device_checks_are(tmp_path, cli):
    assert cli("study", "init", tmp_path / "s", "--protocol", "pilot").code == 0
    r = cli("--study", tmp_path / "s", "doctor")
    assert r.code == 0, r.output
    lines = r.out.splitlines()
    assert any(line.startswith("PASS  skingrip profile 'skingrip'") and "8 electrodes at 10 Hz" in line for line in lines)
    assert any(line.startswith("PASS  baseline profile 'baseline'") and "no motors" in line for line in lines)
    assert any(line.startswith("PASS  robot profile 'stretch-re1'") for line in lines)
    assert sum(line.startswith("PASS  camera ") for line in lines) == 3
    assert "--rig emulated" in r.out and "--rig hardware" in r.out and "8 passed, 0 failed" in r.out
    assert any(line.startswith("PASS  the study's disk (") and "MB free on the study's disk" in line for line in lines)
    from skingrip_cli import __version__

    assert f"checked by skingrip {__version__} (Python " in r.out  # the tool's own version


# ------------------------------------------------------------------ skingrip devices udev

NANO_CLONE = {"device": "/dev/ttyUSB0", "vid": 0x1A86, "pid": 0x7523, "serial": None, "location": "1-2.3:1.0"}
TEENSY = {"device": "/dev/ttyACM0", "vid": 0x16C0, "pid": 0x0483, "serial": "12345670", "location": "1-2.4:1.0"}
U2D2 = {"device": "/dev/ttyUSB1", "vid": 0x0403, "pid": 0x6014, "serial": "FT4TFSV8", "location": "1-2.1:1.0"}
ROBOTS_OWN_FTDI = {"device": "/dev/ttyUSB2", "vid": 0x0403, "pid": 0x6014, "serial": "FT3WHEAD", "location": "1-1.2:1.0"}
A_MOUSE_DONGLE = {"device": "/dev/ttyUSB3", "vid": 0x1234, "pid": 0x5678, "serial": "X", "location": "1-3:1.0"}


def _names():
    from skingrip_cli.profiles import load_profile
    from skingrip_cli.usecases.doctor import stable_names

    return stable_names([load_profile("skingrip"), load_profile("baseline")])


def test_the_udev_rules_name_each_board_of_the_tool_and_none_of_the_robot():
    from skingrip_cli.usecases.doctor import LATENCY_UDEV_RULE, udev_rules

    lines = udev_rules([NANO_CLONE, TEENSY, U2D2, ROBOTS_OWN_FTDI, A_MOUSE_DONGLE], _names(), {"/dev/ttyUSB2"})
    rules = [ln for ln in lines if not ln.startswith("#")]
    assert ('SUBSYSTEM=="tty", ATTRS{idVendor}=="1a86", ATTRS{idProduct}=="7523", KERNELS=="1-2.3", MODE="0660", '
            'GROUP="dialout", SYMLINK+="hello-skingrip-capacitance"') in rules  # no serial: its USB socket
    assert any('ATTRS{serial}=="12345670"' in r and 'SYMLINK+="hello-baseline-capacitance"' in r for r in rules)
    assert any('ATTRS{serial}=="FT4TFSV8"' in r and 'SYMLINK+="hello-skingrip-u2d2"' in r for r in rules)
    assert LATENCY_UDEV_RULE in rules and len(rules) == 4  # not the robot's own FTDI chain, not the dongle
    assert not any("FT3WHEAD" in ln or "5678" in ln for ln in lines)
    assert any("keep it in that socket" in ln for ln in lines if "Nano" in ln)


def test_two_boards_of_one_kind_are_both_offered_commented_out():
    from skingrip_cli.usecases.doctor import udev_rules

    other = {**NANO_CLONE, "device": "/dev/ttyUSB4", "location": "1-2.2:1.0"}
    lines = udev_rules([NANO_CLONE, other], _names(), set())
    assert sum(ln.startswith('# SUBSYSTEM=="tty"') for ln in lines) == 2 and not any(ln.startswith("SUBSYSTEM") for ln in lines)
    assert sum("more than one found" in ln for ln in lines) == 2


def test_devices_udev_prints_the_rules_for_what_is_plugged_in_or_says_nothing_is(cli, monkeypatch):
    from serial.tools import list_ports
    from serial.tools.list_ports_common import ListPortInfo

    monkeypatch.setattr(list_ports, "comports", lambda: [])
    r = cli("devices", "udev")
    assert r.code == 1 and "no board of the tool's" in r.err and r.out == ""

    def port(d):
        info = ListPortInfo(d["device"], skip_link_detection=True)
        info.vid, info.pid, info.serial_number, info.location = d["vid"], d["pid"], d["serial"], d["location"]
        return info

    monkeypatch.setattr(list_ports, "comports", lambda: [port(U2D2), port(TEENSY)])
    r = cli("devices", "udev")
    assert r.code == 0, r.err
    assert r.out.startswith("# skingrip devices udev: save as /etc/udev/rules.d/99-skingrip-serial.rules")
    assert 'SYMLINK+="hello-skingrip-u2d2"' in r.out and 'SYMLINK+="hello-baseline-capacitance"' in r.out


def test_the_hardware_rig_opens_nothing_else_before_the_board_says_what_it_is(tmp_path):
    """The hardware rig asks the board on the tool's port what it is before it opens the motors
    or starts the robot: the baseline's Teensy, an old firmware and a silent board each refused
    with its own sentence (exit 2); the right board gets past it to the next device (here a
    motor port with nothing on it)."""
    from skingrip_cli.errors import SkingripError, UsageError
    from skingrip_cli.rig.hardware import open_hardware
    from skingrip_cli.rig.stretch import SIM_TRUE_FRAME
    from skingrip_cli.study.devices import DeviceConfig

    cases = {
        "wrong board": ({"board": "teensy-lc", "n_electrodes": 6}, "this is a teensy-lc board"),
        "old firmware": ({"firmware": ("skingrip-nano", "1.0.0")}, "skingrip-nano 1.0.0, older than"),
        "silent": ({"silent": True}, "nothing arrived, not even an answer to the identity query"),
        "right": ({}, "tendon motors"),
    }
    for name, (kw, said) in cases.items():
        with _board_on_the_port(kw) as cap:
            devices = DeviceConfig("skingrip", cap.path, str(tmp_path / "no-u2d2"), "study", "study")
            with pytest.raises(SkingripError) as info:
                open_hardware(SKINGRIP, devices=devices, frame=SIM_TRUE_FRAME)
        text = str(info.value)
        assert said in text and "nothing moved" in text, (name, text)
        if name == "right":  # past the board: the motors' port is the next to fail
            assert text.startswith("tendon motors: cannot open"), text
        else:
            assert isinstance(info.value, UsageError) and info.value.exit_code == 2
            assert text.startswith(f"the skingrip tool's capacitance board on {devices.capacitance_port}: "), text
