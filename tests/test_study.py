"""The study directory: study init, finding the study, study status, the frozen protocol and the
SQLite store (WAL, schema version)."""

from __future__ import annotations

import json
import sqlite3

import pytest
import yaml

from conftest import GOOD_ENROLLMENT, PILOT_PROTOCOL, STUDY_PROTOCOL, db_rows, edit, line_of, snapshot
from skingrip_cli.protocol import load_protocol, sha256_text
from skingrip_cli.randomization import plan_schedule
from skingrip_cli.study import store
from skingrip_cli.study.schema import SCHEMA_VERSION
from skingrip_cli.study.study import open_study

SRC = STUDY_PROTOCOL.read_text(encoding="utf-8")


def test_init_writes_the_frozen_protocol_and_the_full_allocation(study):
    assert sorted(p.name for p in study.iterdir() if not p.name.startswith("study.sqlite-")) == ["study.sqlite", "study.yaml"]
    meta = yaml.safe_load((study / "study.yaml").read_text(encoding="utf-8"))
    assert meta["protocol"] == SRC  # the exact text, frozen
    assert meta["protocol_sha256"] == sha256_text(SRC)
    assert meta["seed"] == 20250 and meta["rig"] == "sim"
    assert meta["protocol_source"] == str(STUDY_PROTOCOL)
    rows = db_rows(study, "SELECT participant, slot, effector, limb, repetition, trajectories, block FROM schedule"
                          " ORDER BY participant, slot")
    expected = [
        (s.participant, s.slot, s.effector, s.limb, s.repetition, json.dumps(list(s.trajectories)), s.block)
        for s in plan_schedule(load_protocol(STUDY_PROTOCOL).protocol, 20250)
    ]
    assert rows == expected and len(rows) == 96


def test_stored_schedule_matches_protocol_schedule_preview(study, cli):
    preview = json.loads(cli("protocol", "schedule", STUDY_PROTOCOL, "--json").out)
    status = json.loads(cli("--study", study, "study", "status", "--json").out)
    for planned, actual in zip(preview["participants"], status["participants"], strict=True):
        assert planned["id"] == actual["id"]
        assert [(s["slot"], s["effector"], s["limb"], s["repetition"], s["trajectories"]) for s in planned["slots"]] == [
            (s["slot"], s["effector"], s["limb"], s["repetition"], s["trajectories"]) for s in actual["slots"]
        ]


def test_schema_version_and_wal(study):
    assert db_rows(study, "PRAGMA user_version") == [(SCHEMA_VERSION,)]
    assert SCHEMA_VERSION >= 1
    assert db_rows(study, "PRAGMA journal_mode") == [("wal",)]
    tables = {r[0] for r in db_rows(study, "SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"participants", "limb_measurements", "schedule", "calibrations", "attempts", "samples", "events",
            "likert", "preferences", "cleaning_scores"} <= tables  # fmt: skip


def test_migrate_upgrades_an_empty_database(tmp_path):
    conn = store.connect(tmp_path / "fresh.sqlite")
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert conn.execute("SELECT COUNT(*) FROM schedule").fetchone()[0] == 0
    assert store.migrate(conn) == SCHEMA_VERSION  # idempotent
    conn.close()


def test_newer_schema_is_refused(study, cli):
    raw = sqlite3.connect(study / "study.sqlite")
    raw.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    raw.close()
    r = cli("--study", study, "study", "status")
    assert r.code == 2 and "newer skingrip" in r.err and "Traceback" not in r.output


def test_init_with_rig_and_seed(tmp_path, exe):
    root = tmp_path / "rehearsal"
    r = exe("study", "init", root, "--protocol", PILOT_PROTOCOL, "--rig", "emulated", "--seed", "7")
    assert r.code == 0, r.output
    meta = yaml.safe_load((root / "study.yaml").read_text())
    assert (meta["rig"], meta["seed"]) == ("emulated", 7)
    assert len(db_rows(root, "SELECT * FROM schedule")) == 2 * 4


def test_init_without_any_seed_draws_and_records_one(tmp_path, cli):
    path = tmp_path / "noseed.yaml"
    path.write_text(edit(SRC, "  seed: 20250 ", "  # no seed "))
    r = cli("study", "init", tmp_path / "s", "--protocol", path)
    assert r.code == 0, r.output
    seed = yaml.safe_load((tmp_path / "s" / "study.yaml").read_text())["seed"]
    assert isinstance(seed, int) and 0 <= seed < 2**63
    assert db_rows(tmp_path / "s", "SELECT COUNT(*) FROM schedule") == [(96,)]


def test_init_on_an_existing_study_exits_2_and_changes_nothing(study, cli, exe):
    before = snapshot(study)
    r = cli("study", "init", study, "--protocol", PILOT_PROTOCOL, "--seed", "1")
    assert r.code == 2 and "already holds a study" in r.err and "Traceback" not in r.output
    r = exe("study", "init", study, "--protocol", STUDY_PROTOCOL)
    assert r.code == 2 and "already holds a study" in r.err
    assert snapshot(study) == before  # same files, same bytes, same mtimes


@pytest.mark.parametrize("leftover", ["study.yaml", "study.sqlite"])
def test_init_refuses_a_directory_with_either_study_file(tmp_path, cli, leftover):
    root = tmp_path / "half"
    root.mkdir()
    (root / leftover).write_bytes(b"keep me")
    before = snapshot(root)
    r = cli("study", "init", root, "--protocol", STUDY_PROTOCOL)
    assert r.code == 2, r.output
    assert snapshot(root) == before


@pytest.mark.parametrize(
    "args,message",
    [
        (["--rig", "robot"], "unknown rig"),
        (["--seed", "-3"], "--seed"),
        (["--protocol", "nowhere.yaml"], "file not found"),
    ],
)
def test_init_refusals_leave_nothing_behind(tmp_path, cli, args, message):
    root = tmp_path / "new"
    argv = ["study", "init", root]
    if "--protocol" not in args:
        argv += ["--protocol", STUDY_PROTOCOL]
    r = cli(*argv, *args)
    assert r.code == 2 and message in r.err and "Traceback" not in r.output
    assert not root.exists()


def test_init_of_an_invalid_protocol_leaves_nothing_behind(tmp_path, cli):
    bad = tmp_path / "bad.yaml"
    bad.write_text(edit(SRC, "count: 12", "count: twelve"))
    r = cli("study", "init", tmp_path / "new", "--protocol", bad)
    assert r.code == 2 and f"{bad}:" in r.err
    assert not (tmp_path / "new").exists()


def test_init_where_a_directory_cannot_be_made(tmp_path, cli):
    (tmp_path / "afile").write_text("x")
    r = cli("study", "init", tmp_path / "afile" / "study", "--protocol", STUDY_PROTOCOL)
    assert r.code == 2 and "cannot create" in r.err and "Traceback" not in r.output
    r = cli("study", "init", tmp_path / "afile", "--protocol", STUDY_PROTOCOL)
    assert r.code == 2 and "not a directory" in r.err
    assert (tmp_path / "afile").read_text() == "x"


@pytest.mark.parametrize("existing_dir", [False, True])
@pytest.mark.parametrize("failure", [RuntimeError("disk on fire"), KeyboardInterrupt()])
def test_init_failing_midway_leaves_nothing_behind(tmp_path, cli, monkeypatch, existing_dir, failure):
    """A failure after the directory and files were started removes everything it made."""
    import skingrip_cli.study.study as study_mod

    def exploding_plan(*a, **k):
        raise failure

    monkeypatch.setattr(study_mod, "plan_schedule", exploding_plan)
    root = tmp_path / "new" / "deeper" / "study"
    if existing_dir:
        root.mkdir(parents=True)
    if isinstance(failure, KeyboardInterrupt):
        r = cli("study", "init", root, "--protocol", STUDY_PROTOCOL)
        assert r.code == 130
    else:
        with pytest.raises(RuntimeError, match="disk on fire"):
            cli("study", "init", root, "--protocol", STUDY_PROTOCOL)
    if existing_dir:
        assert root.is_dir() and list(root.iterdir()) == []
    else:
        assert not (tmp_path / "new").exists()  # the parents it made are gone too


# ------------------------------------------------------------------ finding the study


def test_init_add_status_json(tmp_path, exe):
    """The acceptance path, with the installed executable."""
    root = tmp_path / "s"
    assert exe("study", "init", root, "--protocol", STUDY_PROTOCOL).code == 0
    r = exe("--study", root, "participant", "add", "P01", *GOOD_ENROLLMENT)
    assert r.code == 0, r.output
    assert "Enrolled P01" in r.out
    r = exe("--study", root, "study", "status", "--json")
    assert r.code == 0, r.output
    doc = json.loads(r.out)
    assert set(doc) == {"study", "protocol", "protocol_sha256", "seed", "rig", "tool_version", "enrolled", "withdrawn",
                        "planned_participants", "slot_counts", "participants", "devices", "images", "incidents"}  # fmt: skip
    assert doc["study"] == str(root)
    assert doc["protocol_sha256"] == sha256_text(SRC) and doc["seed"] == 20250 and doc["rig"] == "sim"
    assert doc["enrolled"] == 1 and doc["planned_participants"] == 12
    assert doc["slot_counts"] == {"planned": 96, "running": 0, "completed": 0, "aborted": 0, "interrupted": 0, "cancelled": 0}
    assert doc["withdrawn"] == 0 and doc["incidents"]["open_drafts"] == 0
    ids = [p["id"] for p in doc["participants"]]
    assert ids == [f"P{n:02d}" for n in range(1, 13)]
    p01, p02 = doc["participants"][0], doc["participants"][1]
    assert p01["enrolled"] is True and p01["measured_limbs"] == ["arm", "leg"]
    assert p01["calibrations"] == {} and p01["next_slot"] == 1
    assert p02["enrolled"] is False and p02["measured_limbs"] == []
    assert p01["withdrawn"] is None and p01["outstanding"] == []
    assert len(p01["slots"]) == 8
    assert set(p01["slots"][0]) == {"slot", "effector", "limb", "repetition", "trajectories", "state", "attempts",
                                    "last_abort_reason", "counted_attempt", "counted_why"}  # fmt: skip
    assert p01["slots"][0]["counted_attempt"] is None and p01["consent_date"] is None
    assert all(s["state"] == "planned" and s["attempts"] == 0 for p in doc["participants"] for s in p["slots"])


def test_status_counts_attempts(study, cli):
    """States come from the attempts table: completed wins, else the latest attempt's state."""
    conn = sqlite3.connect(study / "study.sqlite")
    with conn:
        for slot, attempt, status, reason in [(1, 1, "aborted", "tight contact"), (1, 2, "completed", None), (2, 1, "interrupted", None)]:
            conn.execute(
                "INSERT INTO attempts (participant, slot, attempt, rig, status, abort_reason, started_at) VALUES (?,?,?,?,?,?,?)",
                ("P03", slot, attempt, "sim", status, reason, "2026-01-01T00:00:00Z"),
            )
    conn.close()
    doc = json.loads(cli("--study", study, "study", "status", "--json").out)
    p03 = doc["participants"][2]
    assert [s["state"] for s in p03["slots"][:3]] == ["completed", "interrupted", "planned"]
    assert p03["slots"][0]["attempts"] == 2 and p03["slots"][0]["last_abort_reason"] == "tight contact"
    assert p03["next_slot"] == 2
    assert doc["slot_counts"] == {"planned": 94, "running": 0, "completed": 1, "aborted": 0, "interrupted": 1, "cancelled": 0}


def test_status_text(study, cli):
    r = cli("--study", study, "study", "status")
    assert r.code == 0, r.output
    assert "0/12 enrolled" in r.out and "P12" in r.out and "planned 96" in r.out


def test_study_option_before_and_after_the_subcommand(study, cli, tmp_path):
    before = cli("--study", study, "study", "status", "--json")
    after = cli("study", "status", "--json", "--study", study)
    assert before.code == after.code == 0
    assert before.out == after.out
    r = cli("participant", "add", "P04", "--no-prompt", "--study", study)
    assert r.code == 0, r.output
    assert db_rows(study, "SELECT id FROM participants") == [("P04",)]
    # after the subcommand wins over before it
    r = cli("--study", tmp_path / "elsewhere", "study", "status", "--study", study)
    assert r.code == 0, r.output


def test_study_from_environment_and_cwd(study, cli, monkeypatch, tmp_path):
    monkeypatch.setenv("SKINGRIP_STUDY", str(study))
    monkeypatch.chdir(tmp_path)
    r = cli("study", "status", "--json")
    assert r.code == 0 and json.loads(r.out)["study"] == str(study)
    monkeypatch.delenv("SKINGRIP_STUDY")
    monkeypatch.chdir(study)
    r = cli("study", "status", "--json")
    assert r.code == 0, r.output
    assert json.loads(r.out)["protocol_sha256"] == sha256_text(SRC)
    monkeypatch.chdir(tmp_path)
    r = cli("study", "status")
    assert r.code == 2 and "no study in" in r.err and "--study" in r.err


def test_environment_with_the_installed_executable(study, exe, tmp_path):
    r = exe("participant", "add", "P05", "--no-prompt", env={"SKINGRIP_STUDY": str(study)})
    assert r.code == 0, r.output
    r = exe("study", "status", "--json", cwd=study)
    assert r.code == 0 and json.loads(r.out)["participants"][4]["enrolled"] is True


def test_option_beats_environment(study, cli, monkeypatch, tmp_path):
    monkeypatch.setenv("SKINGRIP_STUDY", str(tmp_path / "missing"))
    assert cli("study", "status").code == 2
    assert cli("--study", study, "study", "status").code == 0


# ------------------------------------------------------------------ damage is detected


def _edit_study_yaml(study, old, new):
    path = study / "study.yaml"
    path.write_text(edit(path.read_text(encoding="utf-8"), old, new), encoding="utf-8")


def test_editing_the_frozen_protocol_is_detected(study, cli):
    _edit_study_yaml(study, "  repetitions: 2 ", "  repetitions: 3 ")
    r = cli("--study", study, "study", "status")
    assert r.code == 2 and "no longer matches its sha256" in r.err and "Traceback" not in r.output
    r = cli("--study", study, "participant", "add", "P01", "--no-prompt")
    assert r.code == 2
    assert db_rows(study, "SELECT COUNT(*) FROM participants") == [(0,)]


def test_editing_the_frozen_protocol_and_its_hash_is_still_validated(study, cli):
    meta = yaml.safe_load((study / "study.yaml").read_text())
    bad = edit(meta["protocol"], "count: 12", "count: 0")
    _edit_study_yaml(study, meta["protocol_sha256"], sha256_text(bad))
    _edit_study_yaml(study, "    count: 12", "    count: 0")
    r = cli("--study", study, "study", "status")
    assert r.code == 2, r.output
    line = line_of((study / "study.yaml").read_text(), "    count: 0")  # its line in study.yaml itself
    assert r.err.startswith(f"error: {study / 'study.yaml'}:{line}: participants.count: "), r.err


@pytest.mark.parametrize(
    "old,new",
    [("\nseed: 20250", "\nseed: abc"), ("\nrig: sim", "\nrig: moon"), ("\nprotocol_sha256:", "\nprotocol_hash:")],
    ids=["seed", "rig", "hash-key"],
)
def test_damaged_study_yaml_is_refused(study, cli, old, new):
    _edit_study_yaml(study, old, new)
    r = cli("--study", study, "study", "status")
    assert r.code == 2 and "study.yaml" in r.err and "Traceback" not in r.output


@pytest.mark.parametrize("content", [b"not a database at all, just text" * 10, b""])
def test_damaged_database_is_refused(study, cli, content):
    for p in study.glob("study.sqlite*"):
        p.unlink()
    if content:
        (study / "study.sqlite").write_bytes(content)
        r = cli("--study", study, "study", "status")
        assert r.code == 2 and "study.sqlite" in r.err and "Traceback" not in r.output
    else:
        r = cli("--study", study, "study", "status")
        assert r.code == 2 and "study.sqlite is missing" in r.err


def test_open_study_reads_what_init_wrote(study):
    with open_study(study) as s:
        assert s.seed == 20250 and s.rig == "sim" and s.protocol.participants.count == 12
        assert s.protocol_text == SRC
        assert s.conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
