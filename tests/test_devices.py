"""skingrip devices set|show: the study's ports per effector, the profile fallback, refusals
(exit 2, nothing written), stable /dev/serial/by-id names, and devices in study status."""

from __future__ import annotations

import json
import sqlite3

import pytest

from conftest import PILOT_PROTOCOL, db_rows, snapshot
from skingrip_cli.errors import UsageError
from skingrip_cli.profiles import load_profile
from skingrip_cli.study import store
from skingrip_cli.study.devices import (
    DeviceConfig,
    device_config,
    has_study_devices,
    serial_by_id,
    set_devices,
    stable_name,
)
from skingrip_cli.study.schema import MIGRATIONS, SCHEMA_VERSION
from skingrip_cli.study.study import open_study

SKINGRIP = load_profile("skingrip")
BASELINE = load_profile("baseline")


@pytest.fixture
def hw(tmp_path, exe):
    """A pilot study on the hardware rig, made by the installed executable."""
    root = tmp_path / "hw"
    r = exe("study", "init", root, "--protocol", PILOT_PROTOCOL, "--rig", "hardware")
    assert r.code == 0, r.output
    return root


@pytest.fixture
def ports(tmp_path):
    """Two device nodes that exist (plain files standing in for /dev/serial/by-id/... names)."""
    d = tmp_path / "by-id"
    d.mkdir()
    cap = d / "usb-1a86_USB_Serial-if00-port0"
    mot = d / "usb-FTDI_USB__-__Serial_Converter_FT4NQ6WE-if00-port0"
    cap.write_text("")
    mot.write_text("")
    return str(cap), str(mot)


def show(exe, root) -> dict:
    r = exe("--study", root, "devices", "show", "--json")
    assert r.code == 0, r.output
    return json.loads(r.out)


def test_show_falls_back_to_the_profiles_defaults(hw, exe):
    doc = show(exe, hw)
    assert list(doc["effectors"]) == ["skingrip", "baseline"]  # protocol order
    sk, bl = doc["effectors"]["skingrip"], doc["effectors"]["baseline"]
    assert (sk["capacitance_port"], sk["capacitance_source"]) == (SKINGRIP.capacitance.port, "profile")
    assert (sk["motor_port"], sk["motor_source"]) == (SKINGRIP.motors.port, "profile")
    assert (bl["capacitance_port"], bl["capacitance_source"]) == (BASELINE.capacitance.port, "profile")
    assert bl["motor_port"] is None and bl["motor_source"] is None
    text = exe("devices", "show", "--study", hw)
    assert text.code == 0 and text.out.count("profile default") == 3 and "(study)" not in text.out


def test_set_then_show_round_trip(hw, exe, ports):
    cap, mot = ports
    r = exe("--study", hw, "devices", "set", "--capacitance-port", cap, "--motor-port", mot)
    assert r.code == 0, r.output
    assert "skingrip" in r.out and cap in r.out and "warning" not in r.err  # the first effector by default
    doc = show(exe, hw)
    assert doc["effectors"]["skingrip"] | {"set_at": None} == {
        "capacitance_port": cap, "capacitance_source": "study",
        "motor_port": mot, "motor_source": "study", "set_at": None,
    }
    assert doc["effectors"]["skingrip"]["set_at"]
    assert doc["effectors"]["baseline"]["capacitance_source"] == "profile"  # untouched

    # baseline: capacitance only; a later change of one skingrip port keeps the other
    assert exe("--study", hw, "devices", "set", "--effector", "baseline",
               "--capacitance-port", "/dev/serial/by-id/usb-Teensyduino-if00").code == 0
    new_cap = str(hw.parent / "by-id" / "usb-1a86_other-if00-port0")
    assert exe("--study", hw, "devices", "set", "--capacitance-port", new_cap).code == 0
    doc = show(exe, hw)
    assert doc["effectors"]["skingrip"]["capacitance_port"] == new_cap
    assert doc["effectors"]["skingrip"]["motor_port"] == mot and doc["effectors"]["skingrip"]["motor_source"] == "study"
    assert doc["effectors"]["baseline"] == doc["effectors"]["baseline"] | {
        "capacitance_port": "/dev/serial/by-id/usb-Teensyduino-if00", "capacitance_source": "study", "motor_port": None,
    }
    # every change is a new version; nothing overwritten
    rows = db_rows(hw, "SELECT effector, version, capacitance_port, motor_port FROM devices ORDER BY id")
    assert rows == [("skingrip", 1, cap, mot), ("baseline", 1, "/dev/serial/by-id/usb-Teensyduino-if00", None),
                    ("skingrip", 2, new_cap, mot)]
    text = exe("--study", hw, "devices", "show")
    assert text.code == 0 and f"capacitance board {new_cap} (study)" in text.out and f"tendon motors {mot} (study)" in text.out


def test_library_api(hw, ports):
    cap, mot = ports
    with open_study(hw) as s:
        assert not has_study_devices(s, "skingrip") and not has_study_devices(s, "baseline")
        assert device_config(s, "skingrip") == DeviceConfig("skingrip", SKINGRIP.capacitance.port, SKINGRIP.motors.port,
                                                            "profile", "profile")
        c = set_devices(s, None, cap, None)
        assert c == DeviceConfig("skingrip", cap, SKINGRIP.motors.port, "study", "profile")
        assert not has_study_devices(s, "skingrip")  # the motors still ride on the profile's default
        c = set_devices(s, "skingrip", None, mot)
        assert c == DeviceConfig("skingrip", cap, mot, "study", "study") == device_config(s, "skingrip")
        assert has_study_devices(s, "skingrip")
        set_devices(s, "skingrip", cap, mot)  # the same again: no new version
        assert s.conn.execute("SELECT COUNT(*) FROM devices").fetchone()[0] == 2
        b = set_devices(s, "baseline", "/dev/ttyACM3", None)
        assert b == DeviceConfig("baseline", "/dev/ttyACM3", None, "study", None) and has_study_devices(s, "baseline")
        with pytest.raises(UsageError, match="not in this study's protocol"):
            device_config(s, "gripper")
        with pytest.raises(UsageError, match="no tendon motors"):
            set_devices(s, "baseline", None, mot)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--effector", "gripper", "--capacitance-port", "/dev/ttyUSB0"], "'gripper' is not in this study's protocol"),
        (["--effector", "baseline", "--motor-port", "/dev/ttyUSB1"], "has no tendon motors"),
        (["--effector", "baseline", "--capacitance-port", "/dev/ttyACM0", "--motor-port", "/dev/ttyUSB1"], "has no tendon motors"),
        ([], "nothing to set"),
        (["--effector", "skingrip"], "nothing to set"),
        (["--capacitance-port", ""], "port is empty"),
        (["--capacitance-port", "ttyUSB0"], "not an absolute device path"),
        (["--motor-port", "/dev/ttyUSB1\n"], "control characters"),
        (["--capacitance-port", "/dev/ttyUSB4", "--motor-port", "/dev/ttyUSB4"], "cannot share one port"),
        (["--capacitance-port", "/dev/ttyUSB1"], "cannot share one port"),  # the motors' (profile) port
    ],
)
def test_refusals_exit_2_and_write_nothing(hw, exe, args, message):
    before = snapshot(hw)
    r = exe("--study", hw, "devices", "set", *args)
    assert r.code == 2, r.output
    assert message in r.err
    assert r.err.startswith("error: ") and len(r.err.strip().splitlines()) == 1 and "Traceback" not in r.err
    assert r.out == ""
    assert snapshot(hw) == before
    assert db_rows(hw, "SELECT COUNT(*) FROM devices") == [(0,)]


def test_refusal_after_a_setting_keeps_it(hw, exe, ports):
    cap, mot = ports
    assert exe("--study", hw, "devices", "set", "--capacitance-port", cap, "--motor-port", mot).code == 0
    before = snapshot(hw)
    r = exe("--study", hw, "devices", "set", "--motor-port", cap)  # onto the board's port
    assert r.code == 2 and "cannot share one port" in r.err
    assert snapshot(hw) == before
    assert show(exe, hw)["effectors"]["skingrip"]["motor_port"] == mot


def test_a_missing_device_is_stored_with_a_warning(hw, exe, tmp_path):
    gone = str(tmp_path / "unplugged" / "usb-FTDI-if00-port0")
    r = exe("--study", hw, "devices", "set", "--motor-port", gone)
    assert r.code == 0, r.output
    assert "warning:" in r.err and gone in r.err and "does not exist now" in r.err
    assert show(exe, hw)["effectors"]["skingrip"]["motor_port"] == gone


def test_a_tty_name_with_a_stable_name_gets_the_suggestion(hw, exe, tmp_path):
    dev = tmp_path / "dev"
    by_id = dev / "serial" / "by-id"
    by_id.mkdir(parents=True)
    tty = dev / "ttyUSB3"
    tty.write_text("")
    (dev / "ttyACM0").write_text("")
    link = by_id / "usb-FTDI_USB__-__Serial_Converter_FT4NQ6WE-if00-port0"
    link.symlink_to("../../ttyUSB3")  # udev's links are relative
    (by_id / "usb-Teensyduino_USB_Serial_123-if00").symlink_to("../../ttyACM0")

    assert serial_by_id(by_id) == [(str(link), str(tty)), (str(by_id / "usb-Teensyduino_USB_Serial_123-if00"), str(dev / "ttyACM0"))]
    assert stable_name(str(tty), by_id) == str(link)
    assert stable_name(str(link), by_id) is None  # already the stable name
    assert stable_name(str(dev / "ttyUSB9"), by_id) is None
    assert serial_by_id(tmp_path / "nothing-here") == []

    r = exe("--study", hw, "devices", "set", "--motor-port", tty, "--serial-by-id", by_id)
    assert r.code == 0, r.output
    assert f"{tty} is {link}" in r.out and f"--motor-port {link}" in r.out
    assert show(exe, hw)["effectors"]["skingrip"]["motor_port"] == str(tty)  # stored as given, not refused
    r = exe("--study", hw, "devices", "set", "--motor-port", link, "--serial-by-id", by_id)
    assert r.code == 0 and "note:" not in r.output


def test_study_status_shows_the_devices(hw, exe, ports):
    cap, mot = ports
    assert exe("--study", hw, "devices", "set", "--capacitance-port", cap, "--motor-port", mot).code == 0
    r = exe("--study", hw, "study", "status", "--json")
    assert r.code == 0, r.output
    devices = json.loads(r.out)["devices"]
    assert devices["skingrip"]["capacitance_port"] == cap and devices["skingrip"]["motor_source"] == "study"
    assert devices["baseline"]["capacitance_port"] == BASELINE.capacitance.port
    assert devices["baseline"]["capacitance_source"] == "profile"
    text = exe("--study", hw, "study", "status")
    assert text.code == 0
    assert f"devices skingrip: capacitance {cap} (study), motors {mot} (study)" in text.out
    assert f"devices baseline: capacitance {BASELINE.capacitance.port} (profile)" in text.out


def test_an_older_study_gains_the_devices_table(tmp_path):
    path = tmp_path / "old.sqlite"
    raw = sqlite3.connect(path)
    raw.executescript(MIGRATIONS[0])
    raw.execute("PRAGMA user_version=1")
    raw.commit()
    raw.close()
    conn = store.connect(path)
    try:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION >= 2
        cols = [r["name"] for r in conn.execute("PRAGMA table_info(devices)")]
        assert {"effector", "version", "capacitance_port", "motor_port", "set_at"} <= set(cols)
    finally:
        conn.close()


# ---------------------------------------------------------------- cameras


def test_cameras_set_then_show_round_trip(hw, exe, ports):
    r = exe("--study", hw, "devices", "set", "--camera", "top=0", "--camera", "side=/dev/video2",
            "--camera", "bottom=http://10.0.0.5/video.mjpg", "--camera-exposure", "200", "--camera-size", "1920x1080")
    assert r.code == 0, r.output
    assert "top camera 0 (1920x1080, exposure 200" in r.out and "warning" not in r.err
    cams = show(exe, hw)["cameras"]
    assert {v: c["source"] for v, c in cams.items()} == {"top": "0", "side": "/dev/video2", "bottom": "http://10.0.0.5/video.mjpg"}
    assert cams["top"]["settings"] == {"width": 1920, "height": 1080, "exposure": 200.0, "white_balance_k": 4600,
                                       "focus": 30.0, "warmup_frames": 5}
    assert all(c["version"] == 1 and c["set_at"] for c in cams.values())
    # settings alone apply to every camera; a port with a camera in one command; each change a new version
    cap, _ = ports
    assert exe("--study", hw, "devices", "set", "--camera-focus", "12").code == 0
    r = exe("--study", hw, "devices", "set", "--capacitance-port", cap, "--camera", "side=/dev/video4")
    assert r.code == 0, r.output
    assert cap in r.out and "side camera /dev/video4" in r.out
    doc = show(exe, hw)
    assert doc["effectors"]["skingrip"]["capacitance_port"] == cap
    assert doc["cameras"]["side"]["source"] == "/dev/video4" and doc["cameras"]["side"]["version"] == 3
    assert doc["cameras"]["top"]["settings"]["focus"] == 12.0 and doc["cameras"]["top"]["version"] == 2
    rows = db_rows(hw, "SELECT view, version, source FROM cameras ORDER BY id")
    assert rows[:3] == [("top", 1, "0"), ("side", 1, "/dev/video2"), ("bottom", 1, "http://10.0.0.5/video.mjpg")]
    assert len(rows) == 7 and rows[-1] == ("side", 3, "/dev/video4")
    text = exe("--study", hw, "devices", "show")
    assert text.code == 0 and "top camera 0 (1920x1080" in text.out and "side camera /dev/video4" in text.out


def test_camera_library_api(hw):
    from skingrip_cli.camera_settings import CameraSettings
    from skingrip_cli.study.devices import camera_config, set_cameras

    with open_study(hw) as s:
        assert camera_config(s) == {}
        got = set_cameras(s, {"bottom": "rtsp://cam/stream", "top": "1"}, None)
        assert list(got) == ["top", "bottom"]  # view order
        assert got["top"].source == "1" and got["top"].settings == CameraSettings() and got["top"].version == 1
        set_cameras(s, {"top": "1"}, None)  # the same again: no new version
        assert s.conn.execute("SELECT COUNT(*) FROM cameras").fetchone()[0] == 2
        got = set_cameras(s, {}, {"white_balance_k": 5000})
        assert got["top"].settings == CameraSettings(white_balance_k=5000) == got["bottom"].settings
        assert got["top"].version == got["bottom"].version == 2
        got = set_cameras(s, {"side": "/dev/video0"}, CameraSettings(640, 480))
        assert got["side"].settings == CameraSettings(640, 480) and got["top"].version == 2
        with pytest.raises(UsageError, match="cannot share one source"):
            set_cameras(s, {"side": "1"}, None)  # top's
        assert camera_config(s)["side"].source == "/dev/video0"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--camera", "top=foo"], "the top camera's source 'foo' is not a device index (0), a /dev path"),
        (["--camera", "top="], "the top camera's source is empty"),
        (["--camera", "left=0"], "unknown camera view 'left'"),
        (["--camera", "top"], "give VIEW=SOURCE"),
        (["--camera", "top=0", "--camera", "side=0"], "the top and side cameras cannot share one source (0)"),
        (["--camera", "top=0", "--camera-size", "big"], "--camera-size 'big': give WIDTHxHEIGHT"),
        (["--camera", "top=0", "--camera-exposure", "-5"], "exposure -5.0 must be a number >= 0"),
        (["--camera-exposure", "100"], "no camera is set in this study"),
        (["--capacitance-port", "/dev/ttyUSB5", "--camera", "top=bad"], "the top camera's source 'bad'"),  # the port is not stored either
    ],
)
def test_camera_refusals_exit_2_and_write_nothing(hw, exe, args, message):
    before = snapshot(hw)
    r = exe("--study", hw, "devices", "set", *args)
    assert r.code == 2, r.output
    assert message in r.err
    assert r.err.startswith("error: ") and len(r.err.strip().splitlines()) == 1 and "Traceback" not in r.err
    assert r.out == ""
    assert snapshot(hw) == before
    assert db_rows(hw, "SELECT COUNT(*) FROM cameras") == [(0,)] and db_rows(hw, "SELECT COUNT(*) FROM devices") == [(0,)]


def test_a_region_of_interest_per_view_is_set_shown_checked_and_cleared(hw, exe):
    assert exe("--study", hw, "devices", "set", "--camera", "top=0", "--camera", "side=1", "--camera-size", "640x480").code == 0
    r = exe("--study", hw, "devices", "set", "--camera-roi", "top=60,120,540,240")
    assert r.code == 0, r.output
    assert "top camera 0 (640x480, exposure 156, white balance 4600 K, focus 30; automatic modes off; region of interest " \
           "60,120,540,240 (x,y,w,h); version 2)" in r.out
    cams = show(exe, hw)["cameras"]
    assert cams["top"]["settings"]["roi"] == [60, 120, 540, 240] and "roi" not in cams["side"]["settings"]
    assert cams["side"]["version"] == 1  # only the view given changed
    before = snapshot(hw)
    for args, message in [(["--camera-roi", "top=60,120,640,240"], "reaches beyond the 640x480 image"),
                          (["--camera-roi", "top=1,2,3"], "give VIEW=x,y,w,h in pixels"),
                          (["--camera-roi", "top=0,0,0,10"], "w and h > 0"),
                          (["--camera-roi", "left=1,1,1,1"], "unknown camera view 'left'"),
                          (["--camera-roi", "bottom=1,1,1,1"], "no bottom camera is set"),
                          (["--camera-roi", "top=1,1,9,9", "--camera-roi", "top=none"], "--camera-roi top is given twice"),
                          (["--camera-size", "320x240"], "reaches beyond the 320x240 image")]:  # a smaller size the roi outgrows
        r = exe("--study", hw, "devices", "set", *args)
        assert r.code == 2 and message in r.err and len(r.err.strip().splitlines()) == 1, (args, r.err)
    assert snapshot(hw) == before
    assert exe("--study", hw, "devices", "set", "--camera-roi", "top=none").code == 0
    assert "roi" not in show(exe, hw)["cameras"]["top"]["settings"]
