"""Where the limb is (issue 26, point 9): the emulated bench says it (its ``status``, its JSON, the
facts beside its fleet), and the registration screen shows the robot's own joint readings, the
tool's offset from the limb's start only where something knows it (the simulated limb, the
bench), and never a height over a guessed axis. Also the bench's ready-to-paste setup lines,
``help`` and ``unplug DEVICE``."""

from __future__ import annotations

import errno
import io
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time

import pexpect
import pytest
from rich.console import Console

from conftest import GOOD_ENROLLMENT, PILOT_PROTOCOL
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import load_robot_profile
from skingrip_cli.usecases.registration import Jog, RegistrationSession
from terminal import Terminal

MARKER_FILE = "skingrip_emulated.json"  # skingrip_cli.bench_marker's

TOOL = load_robot_profile().tool_length_m


def _study(cli, root, rig):
    assert cli("study", "init", root, "--protocol", PILOT_PROTOCOL, "--rig", rig).code == 0
    r = cli("--study", root, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt")
    assert r.code == 0, r.output


def _screen(r, radius_m: float = 0.031, width: int = 160) -> str:
    from skingrip_cli.cli.register import _render

    console = Console(file=io.StringIO(), width=width, highlight=False, color_system=None)
    console.print(_render(r, "Register P01 · arm", radius_m))
    return console.file.getvalue()


class _Joints:
    def __init__(self, lift, arm):
        self.lift_m, self.arm_m = lift, arm


class _Robot:  # what joint_reading asks of the Stretch adapter
    def base_position(self):
        return 0.060

    def joints(self):
        return _Joints(0.712, 0.280)


class _Rig:
    world = None
    robot = _Robot()


def _session(limb="arm", emulated="the robot's fleet directory ... was written by the emulated bench"):
    return RegistrationSession(None, "P01", limb, _Rig(), 0.031, Jog(Pose()), load_robot_profile(), emulated)  # type: ignore[arg-type]


def test_on_a_real_robot_the_screen_shows_the_joints_and_says_the_height_is_not_known(monkeypatch, tmp_path):
    from skingrip_cli.usecases.registration import reading

    monkeypatch.setenv("HELLO_FLEET_PATH", str(tmp_path))  # a real robot's fleet: no marker
    monkeypatch.setenv("HELLO_FLEET_ID", "stretch-re1-2001")
    r = reading(_session(emulated=None))
    assert (r.base_x_m, r.lift_m, r.arm_m) == (0.060, 0.712, 0.280) and r.to_start_mm is None and r.known_by is None
    text = _screen(r)
    assert "base +0.060 m" in text and "lift 0.712 m" in text and "arm 0.280 m" in text
    assert "not known until you confirm" in text and "above the axis" not in text and "Jog the tool" in text


def test_on_the_bench_the_screen_shows_where_the_limb_start_is(monkeypatch, tmp_path):
    from skingrip_cli.bench_marker import write_marker
    from skingrip_cli.usecases.registration import reading

    fleet = tmp_path / "stretch-re1-1001"
    fleet.mkdir()
    write_marker(fleet, {"written_by": "the bench", "bench": {"limb": "arm", "mounted": "skingrip",
                                                               "start_top": {"base_x_m": 0.0, "lift_m": 0.632, "arm_m": 0.25}}})
    monkeypatch.setenv("HELLO_FLEET_PATH", str(tmp_path))
    monkeypatch.setenv("HELLO_FLEET_ID", "stretch-re1-1001")
    r = reading(_session())
    assert r.known_by == "the emulated bench"
    assert r.to_start_mm == pytest.approx((60.0, 80.0, 30.0))
    text = _screen(r)
    assert "(by the emulated bench;" in text and "lift +80.0 mm" in text and "lift 0.712 m" in text
    narrow = _screen(r, width=80).splitlines()  # at 80 columns each reading stays on its line, whole
    assert any("base +0.060 m" in ln and "arm 0.280 m" in ln for ln in narrow), narrow
    assert any("base +60.0 mm" in ln and "arm +30.0 mm" in ln for ln in narrow), narrow
    other = reading(_session(limb="leg"))  # the bench holds the arm: its facts are not the leg's
    assert other.to_start_mm is None and "`place leg`" in (other.problem or "") and "`place leg`" in _screen(other)


def test_the_sim_registration_screen_at_a_terminal_shows_the_simulated_limb(cli, tmp_path):
    root = tmp_path / "s"
    _study(cli, root, "sim")
    child = Terminal(sys.executable, ["-m", "skingrip_cli", "--study", str(root), "register", "--participant", "P01",
                                           "--limb", "arm"], env={**os.environ, "TERM": "xterm"}, dimensions=(40, 160),
                          encoding="utf-8", timeout=60)
    child.expect("Jog the tool")
    child.expect(r"base \+60\.0 mm")  # the sim's tool starts 6 cm along, 3 cm across, above the start
    screen = child.before
    child.expect(r"arm \+30\.0 mm")
    child.send("q")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 130
    assert "by the simulated limb" in screen + child.before and "above the axis" not in screen


def _bench(root, fleet):
    proc = subprocess.Popen([sys.executable, "-m", "skingrip_cli", "emulate", "--robot", "stretch-re1", "--study", str(root),
                             "--participant", "P01", "--fleet", str(fleet), "--effector", "skingrip", "--effector",
                             "baseline", "--json"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True, bufsize=1)
    lines = []
    while (line := proc.stdout.readline()) != "}\n":
        assert line, "the bench ended before printing its ports"
        lines.append(line)
    return proc, json.loads("".join(lines) + "}")


def _say(proc, line):
    proc.stdin.write(line + "\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def _hung_up(fd, seconds=10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            if os.read(fd, 4096) == b"":
                return True
        except BlockingIOError:
            time.sleep(0.05)
        except OSError as exc:
            return exc.errno == errno.EIO
    return False


def test_the_bench_says_what_is_where_prints_its_setup_and_unplugs_a_device(cli, tmp_path):
    root, fleet = tmp_path / "hw", tmp_path / "fleet"
    _study(cli, root, "hardware")
    proc, doc = _bench(root, fleet)
    try:
        where = doc["where"]
        assert (where["limb"], where["mounted"]) == ("arm", "skingrip")
        assert where["limb_axis"] == {"lift_m": pytest.approx(0.6 + TOOL), "arm_m": 0.25, "base_x_m": 0.0}
        assert where["start_top"]["lift_m"] == pytest.approx(0.6 + TOOL + 0.062 / 2)  # the wrist's diameter 6.2 cm
        marker = json.loads((fleet / "stretch-re1-1001" / MARKER_FILE).read_text())
        assert {k: v for k, v in marker["bench"].items() if k != "participant_says"} == where
        assert set(marker["bench"]["participant_says"]) == {"tight", "thresholds"}  # for the calibration screen

        # the printed lines are the whole setup: the fleet's environment and each devices set
        export, *sets = doc["commands"]
        assert export == f"export HELLO_FLEET_PATH={fleet} HELLO_FLEET_ID=stretch-re1-1001"
        assert any("--camera-size 640x480" in line for line in sets)
        for line in sets:
            words = shlex.split(line)
            assert words[0] == "skingrip"
            r = cli(*words[1:])
            assert r.code == 0, r.output
        shown = json.loads(cli("--study", root, "devices", "show", "--json").out)
        assert json.dumps(shown).count("/dev/pts/") >= 3 and "640" in json.dumps(shown)

        st = _say(proc, "status")
        assert st["where"] == where and st["tool"]["over_limb"] is True  # 6 cm along the arm, 8 cm over its thickest part
        assert st["tool"]["face_to_skin_mm"] > 80.0
        assert _say(proc, "place leg")["where"]["limb"] == "leg"
        assert json.loads((fleet / "stretch-re1-1001" / MARKER_FILE).read_text())["bench"]["limb"] == "leg"

        helped = _say(proc, "help")
        assert "unplug DEVICE" in helped["commands"] and "skingrip-capacitance" in helped["devices"]
        port = doc["effectors"]["skingrip"]["capacitance"]["port"]
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            assert _say(proc, "unplug skingrip-capacitance")["ok"] is True
            assert _hung_up(fd)
        finally:
            os.close(fd)
        bad = _say(proc, "unplug toaster")
        assert bad["ok"] is False and "hello-motor-lift" in bad["error"]
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)


def test_the_bench_prints_where_the_limb_is_and_the_setup_lines_for_a_person(cli, tmp_path):
    root, fleet = tmp_path / "hw", tmp_path / "fleet"
    _study(cli, root, "hardware")
    proc = subprocess.Popen([sys.executable, "-m", "skingrip_cli", "emulate", "--robot", "stretch-re1", "--study", str(root),
                             "--participant", "P01", "--fleet", str(fleet)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, bufsize=1)
    watchdog = threading.Timer(60.0, proc.kill)  # a bench that never prints the lines ends, and so does the wait
    watchdog.start()
    try:
        lines = []
        while not (lines and "--camera-size 640x480" in lines[-1]):
            line = proc.stdout.readline()
            assert line, f"the bench ended: {lines}"
            lines.append(line)
    finally:
        watchdog.cancel()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    text = "".join(lines)
    assert f"bench: the arm in the holder, its axis at lift {0.6 + TOOL:.3f} m, arm 0.250 m" in text and "skingrip mounted" in text
    assert f"  export HELLO_FLEET_PATH={fleet} HELLO_FLEET_ID=stretch-re1-1001\n" in text
    assert re.search(r"  skingrip --study \S+ devices set --effector skingrip --capacitance-port /dev/pts/\d+ --motor-port "
                     r"/dev/pts/\d+\n", text)
