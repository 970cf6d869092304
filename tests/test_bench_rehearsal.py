"""A hardware study whose devices are the emulated bench is a rehearsal (issue 26, point 10): how
the tool knows (the fleet's marker, pseudo-terminal ports), what each attempt, registration and
calibration records, every export marking those rows rehearsal and leaving them out of the
statistics, the migration that fills in existing studies, and study verify holding."""

from __future__ import annotations

import csv
import json
import os
import sqlite3
import time

import pytest

from conftest import GOOD_ENROLLMENT, PILOT_PROTOCOL
from skingrip_cli.emulators.stretch.fleet import write_fleet
from skingrip_cli.study.devices import DeviceConfig

FLEET_ID = "stretch-re1-1001"
BOARDS = ("hello-pimu", "hello-wacc", "hello-dynamixel-wrist", "hello-dynamixel-head", "hello-motor-arm", "hello-motor-lift",
          "hello-motor-left-wheel", "hello-motor-right-wheel")


@pytest.fixture
def ptys():
    """Two pseudo-terminals' device paths (``/dev/pts/N``), open for the test."""
    pairs = [os.openpty() for _ in range(2)]
    yield [os.ttyname(slave) for _, slave in pairs]
    for fds in pairs:
        for fd in fds:
            os.close(fd)


def _env(root, fleet_id=FLEET_ID):
    return {"HELLO_FLEET_PATH": str(root), "HELLO_FLEET_ID": fleet_id}


def test_only_the_emulated_fleet_and_pseudo_terminals_mark_a_rig_emulated(tmp_path, ptys):
    from skingrip_cli.bench_marker import MARKER_FILE, emulated_rig

    write_fleet(tmp_path / "bench", FLEET_ID, {b: "/dev/null" for b in BOARDS}, dex_wrist=True)
    assert (tmp_path / "bench" / FLEET_ID / MARKER_FILE).is_file()
    real_fleet = tmp_path / "robot" / FLEET_ID  # a real robot's: its parameter files, no marker
    real_fleet.mkdir(parents=True)
    for name in ("stretch_configuration_params.yaml", "stretch_user_params.yaml"):
        (real_fleet / name).write_text("robot: {}\n")
    usb = DeviceConfig("skingrip", "/dev/serial/by-id/usb-cap", "/dev/serial/by-id/usb-motors", "study", "study")
    assert emulated_rig(usb, _env(tmp_path / "robot")) is None
    assert emulated_rig(usb, {}) is None
    assert emulated_rig(None, _env(tmp_path / "bench")) is None  # no study devices: not the hardware rig
    said = emulated_rig(usb, _env(tmp_path / "bench"))
    assert said and str(tmp_path / "bench" / FLEET_ID) in said
    (tmp_path / "by-id").mkdir()
    (tmp_path / "by-id" / "usb-looks-real").symlink_to(ptys[0])  # a stable-looking name for a pty
    said = emulated_rig(DeviceConfig("baseline", str(tmp_path / "by-id" / "usb-looks-real"), None, "study", None),
                        _env(tmp_path / "robot"))
    assert said and "capacitance port" in said and "pseudo-terminal" in said


def _csv(path):
    return list(csv.DictReader(open(path, encoding="utf-8")))


def _by_pid(rows):
    return {r["participant"]: r for r in rows}


def _hardware_study(cli, root):
    assert cli("study", "init", root, "--protocol", PILOT_PROTOCOL, "--rig", "hardware").code == 0
    for pid in ("P01", "P02"):
        r = cli("--study", root, "participant", "add", pid, *GOOD_ENROLLMENT, "--no-prompt")
        assert r.code == 0, r.output


def _run_attempt(s, pid, devices):
    """A registration, a calibration and one completed attempt (with a tick) of the pid's first
    skingrip arm slot, recorded through the tool's own functions with the rig's devices."""
    from skingrip_cli.bench_marker import emulated_rig
    from skingrip_cli.study import attempts as A
    from skingrip_cli.study.calibrations import save_calibration
    from skingrip_cli.study.registrations import save_registration

    reg = save_registration(s, pid, "arm", base_x_m=0.0, lift_m=0.63, arm_m=0.25, radius_m=0.03,
                            emulated=emulated_rig(devices))
    cal = save_calibration(s, pid, "skingrip", [1.0] * 8, [2.0] * 8, [0.01] * 8, {"s1": [0.7] * 6, "s2": 0.7, "s3": 0.7},
                           method="operator", limb="arm")
    slot = next(r["slot"] for r in s.conn.execute("SELECT slot, effector, limb FROM schedule WHERE participant=? ORDER BY slot",
                                                  (pid,)) if r["effector"] == "skingrip" and r["limb"] == "arm")
    aid, _ = A.start_attempt(s, pid, slot, cal.id, reg.id, devices=devices)
    A.record_sample(s, aid, {"tick": 1, "t_s": 0.0, "trajectory": 1, "phase": "approach"})
    A.finish_attempt(s, aid, "completed", 1.0)
    return slot


def test_a_rehearsal_on_the_bench_is_exported_as_rehearsal_and_left_out(cli, tmp_path, ptys, monkeypatch):
    from skingrip_cli.study.devices import device_config, set_devices
    from skingrip_cli.study.study import open_study

    root = tmp_path / "study"
    _hardware_study(cli, root)
    write_fleet(tmp_path / "fleet", FLEET_ID, {b: "/dev/null" for b in BOARDS}, dex_wrist=True)
    for k, v in _env(tmp_path / "fleet").items():
        monkeypatch.setenv(k, v)
    with open_study(root) as s:  # P01 on the bench
        set_devices(s, "skingrip", ptys[0], ptys[1])
        bench_slot = _run_attempt(s, "P01", device_config(s, "skingrip"))

    assert cli("--study", root, "export", "--out", tmp_path / "bench-only", "--no-plots").code == 0
    summary = json.loads((tmp_path / "bench-only" / "summary" / "summary.json").read_text())
    assert summary["data"].startswith("no study data") and summary["selection"]["slots_counted"] == 0
    assert "**No study data**" in (tmp_path / "bench-only" / "summary" / "summary.md").read_text()

    for k in ("HELLO_FLEET_PATH", "HELLO_FLEET_ID"):  # then P02 on the real robot
        monkeypatch.delenv(k)
    with open_study(root) as s:
        set_devices(s, "skingrip", "/dev/serial/by-id/usb-cap", "/dev/serial/by-id/usb-motors")
        _run_attempt(s, "P02", device_config(s, "skingrip"))

    out = tmp_path / "export"
    assert cli("--study", root, "export", "--out", out, "--no-plots").code == 0
    trials = _by_pid(_csv(out / "trials.csv"))
    assert trials["P01"]["rig"] == trials["P02"]["rig"] == "hardware"
    assert (trials["P01"]["rehearsal"], trials["P01"]["counted"]) == ("true", "false")
    assert "fleet directory" in trials["P01"]["emulated"] and "pseudo-terminal" in trials["P01"]["emulated"]
    assert (trials["P02"]["rehearsal"], trials["P02"]["counted"], trials["P02"]["emulated"]) == ("false", "true", "")
    for table in ("registrations", "calibrations"):
        rows = _by_pid(_csv(out / f"{table}.csv"))
        assert (rows["P01"]["rehearsal"], rows["P02"]["rehearsal"]) == ("true", "false"), table
    events = [e for e in _csv(out / "events.csv") if e["participant"] == "P01" and e["slot"]]
    assert all(e["rehearsal"] == "true" for e in events)
    sidecar = json.loads((out / "samples" / "P01" / f"P01_slot-{bench_slot}_attempt-1_samples.json").read_text())
    assert sidecar["Rehearsal"] is True and "fleet directory" in sidecar["Emulated"]
    summary = json.loads((out / "summary" / "summary.json").read_text())
    assert summary["data"].startswith("study data") and summary["selection"]["rehearsal_attempts_excluded"] == 1
    assert summary["selection"]["participants_counted"] == 1
    assert "1 rehearsal attempts (sim, emulated, or the hardware rig with emulated devices" in (out / "summary" / "summary.md").read_text()

    assert cli("--study", root, "export", "--format", "redcap", "--out", tmp_path / "redcap").code == 0
    records = [r for r in _csv(tmp_path / "redcap" / "records.csv") if r["redcap_repeat_instrument"] == "trial_questionnaire"]
    assert {r["record_id"]: r["trial_rehearsal"] for r in records} == {"P02": "0"}  # REDCap gets the counted trials only
    r = cli("--study", root, "study", "verify", "--json")
    assert r.code == 0, r.out


def _next_millisecond(store):
    """Wait until the store's clock (milliseconds) has moved on: two commands never share one."""
    t = store.now()
    while store.now() == t:
        time.sleep(0.0005)


def test_the_upgrade_marks_existing_bench_rows_from_the_devices_then(tmp_path, ptys, monkeypatch):
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study import schema, store
    from skingrip_cli.study.devices import set_devices
    from skingrip_cli.study.participants import enroll, validate_demographics, validate_limb
    from skingrip_cli.study.study import init_study, open_study
    from skingrip_cli.study.verify import verify_study

    root = tmp_path / "old"
    monkeypatch.setattr(store, "MIGRATIONS", schema.MIGRATIONS[:8])  # a study written by the tool before schema 9
    monkeypatch.setattr(store, "SCHEMA_VERSION", 8)
    with init_study(root, load_protocol(PILOT_PROTOCOL), rig="hardware", seed=3) as s:
        for pid in ("P01", "P02"):
            enroll(s, pid, validate_demographics(40, "f", 70, 170), [validate_limb(s, "arm", 55, [6, 7, 8, 9, 10])])
        set_devices(s, "skingrip", ptys[0], ptys[1])
        for pid in ("P01", "P02"):
            if pid == "P02":  # on the real robot's ports by then (a later millisecond: the store's clock)
                _next_millisecond(store)
                set_devices(s, "skingrip", "/dev/serial/by-id/usb-cap", "/dev/serial/by-id/usb-motors")
            slot = s.conn.execute("SELECT MIN(slot) FROM schedule WHERE participant=? AND effector='skingrip'", (pid,)).fetchone()[0]
            s.conn.execute("INSERT INTO attempts (participant, slot, attempt, rig, status, started_at) VALUES (?,?,1,"
                           "'hardware','completed',?)", (pid, slot, store.now()))
    assert sqlite3.connect(root / "study.sqlite").execute("PRAGMA user_version").fetchone()[0] == 8
    monkeypatch.undo()
    with open_study(root) as s:
        marked = dict(s.conn.execute("SELECT participant, emulated FROM attempts").fetchall())
        kind = s.conn.execute("SELECT kind FROM audit ORDER BY seq DESC LIMIT 1").fetchone()[0]
    assert marked["P02"] is None and marked["P01"].startswith("a pseudo-terminal port") and ptys[0] in marked["P01"]
    assert kind == "migration"  # the rows the upgrade changed are restated in the log
    report = verify_study(root)
    assert report.ok, [f.message() for f in report.findings]
