"""Issue 13, the audit part: the operator of every write, the hash-chained audit log,
``study verify`` (the tamper cases open the database directly, as the sqlite3 shell would) and
``study backup`` (also during a real-time trial in another process)."""

from __future__ import annotations

import io
import json
import os
import sqlite3
import subprocess
import sys
import time

import pytest

from conftest import GOOD_ENROLLMENT, PILOT_PROTOCOL, TEST_OPERATOR, db_rows, snapshot
from safety_support import attempts, make_study, spawn
from skingrip_cli.study.schema import AUDIT_VERSION

OPERATOR_TABLES = ("calibrations", "attempts", "likert", "preferences", "cleaning_scores", "masks")


@pytest.fixture(scope="module")
def demo_study(tmp_path_factory):
    """``skingrip demo`` on the pilot protocol, one participant (its study and export)."""
    out = tmp_path_factory.mktemp("demo") / "study"
    env = {k: v for k, v in os.environ.items() if k != "SKINGRIP_STUDY"}
    r = subprocess.run([sys.executable, "-m", "skingrip_cli", "demo", "--protocol", "pilot", "--participants", "1",
                        "--out", str(out)], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def _tamper(root, *sql):
    conn = sqlite3.connect(root / "study.sqlite")  # as the sqlite3 shell would: no tool, no checks
    for s in sql:
        conn.execute(s)
    conn.commit()
    conn.close()


def _verify(cli, root):
    r = cli("--study", root, "study", "verify", "--json")
    return r.code, json.loads(r.out)


# ---------------------------------------------------------------- operator


def test_a_write_without_an_operator_is_refused_and_writes_nothing(cli, study, monkeypatch):
    monkeypatch.delenv("SKINGRIP_OPERATOR")
    before = snapshot(study)
    r = cli("--study", study, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt")
    assert r.code == 2
    assert r.err.strip().splitlines() == [r.err.strip()]  # one line
    assert "--operator NAME" in r.err and "SKINGRIP_OPERATOR" in r.err and "Traceback" not in r.output
    assert snapshot(study) == before
    # reading needs nobody
    assert cli("--study", study, "study", "status").code == 0


def test_a_trial_without_an_operator_is_refused_before_it_starts(cli, tmp_path, monkeypatch):
    root = make_study(tmp_path / "study")
    before = snapshot(root)
    monkeypatch.delenv("SKINGRIP_OPERATOR")
    r = cli("--study", root, "run-trial", "--participant", "P01", "--next", "--auto")
    assert r.code == 2 and "--operator NAME" in r.err
    assert snapshot(root) == before and attempts(root) == []
    assert cli("--study", root, "run-trial", "--help").code == 0  # help needs nobody


def test_study_init_without_an_operator_leaves_nothing_behind(cli, tmp_path, monkeypatch):
    monkeypatch.delenv("SKINGRIP_OPERATOR")
    r = cli("study", "init", tmp_path / "new", "--protocol", PILOT_PROTOCOL)
    assert r.code == 2 and "--operator" in r.err
    assert not (tmp_path / "new").exists()


def test_the_operator_is_asked_once_at_a_terminal(cli, study, monkeypatch):
    monkeypatch.delenv("SKINGRIP_OPERATOR")
    monkeypatch.setattr(sys, "stdin", io.StringIO("  Alice B  \n"))
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    r = cli("--study", study, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt")
    assert r.code == 0, r.output
    assert r.out.count("Operator") == 1
    rows = db_rows(study, "SELECT kind, operator FROM audit WHERE command='participant add'")
    assert rows == [("begin", "Alice B"), ("end", "Alice B")]


def test_operator_option_before_or_after_the_command_the_later_wins(cli, study):
    assert cli("--study", study, "--operator", "bob", "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt").code == 0
    assert cli("--operator", "bob", "--study", study, "participant", "add", "P02", *GOOD_ENROLLMENT, "--no-prompt",
               "--operator", "carol").code == 0
    rows = db_rows(study, "SELECT operator, arguments FROM audit WHERE kind='begin' AND command='participant add' ORDER BY seq")
    assert [r[0] for r in rows] == ["bob", "carol"]
    assert "P02" in json.loads(rows[1][1])
    # the environment names the operator when no option does
    assert db_rows(study, "SELECT operator FROM audit WHERE command='study init'")[0][0] == TEST_OPERATOR
    r = cli("--study", study, "participant", "add", "P03", *GOOD_ENROLLMENT, "--no-prompt", "--operator", " ")
    assert r.code == 2 and "--operator" in r.err


def test_every_row_a_person_is_responsible_for_names_its_operator(demo_study):
    for table in OPERATOR_TABLES:
        rows = db_rows(demo_study, f"SELECT DISTINCT operator FROM {table}")
        assert rows == [("demo (simulated)",)], table
    kinds = db_rows(demo_study, "SELECT kind, operator, command FROM audit ORDER BY seq")
    assert kinds[0] == ("begin", "demo (simulated)", "demo")
    assert all(op == "demo (simulated)" for _, op, _ in kinds)


# ---------------------------------------------------------------- the log


def test_every_write_leaves_an_audit_row_with_its_changes(cli, study):
    assert cli("--study", study, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt").code == 0
    [(changes, n)] = db_rows(study, "SELECT changes, n_changes FROM audit WHERE kind='end' AND command='participant add'")
    assert json.loads(changes) == {"participants": {"inserted": 1, "updated": 0, "deleted": 0},
                                   "limb_measurements": {"inserted": 2, "updated": 0, "deleted": 0}}
    assert n == 3
    keys = db_rows(study, "SELECT tbl, key, op FROM audit_changes WHERE tbl='participants'")
    assert keys == [("participants", '["P01"]', "insert")]
    assert db_rows(study, "SELECT COUNT(*) FROM audit_journal") == [(0,)]
    # a read leaves no row
    n_rows = db_rows(study, "SELECT COUNT(*) FROM audit")
    assert cli("--study", study, "study", "status").code == 0
    assert db_rows(study, "SELECT COUNT(*) FROM audit") == n_rows


def test_the_audit_log_refuses_update_and_delete(study):
    conn = sqlite3.connect(study / "study.sqlite")
    try:
        for sql in ("UPDATE audit SET operator='x'", "DELETE FROM audit", "DELETE FROM audit_changes"):
            with pytest.raises(sqlite3.IntegrityError, match="append-only"):
                conn.execute(sql)
    finally:
        conn.close()


def test_a_command_killed_mid_write_is_recorded_as_interrupted(cli, study):
    code = ("import os, sys; from skingrip_cli.study.study import open_study; from skingrip_cli.study import attempts as A;"
            "s = open_study(sys.argv[1]); A.record_event(s, None, None, 'note', 'half done'); os._exit(9)")
    p = subprocess.run([sys.executable, "-c", code, str(study)], timeout=60)
    assert p.returncode == 9
    [(seq,)] = db_rows(study, "SELECT seq FROM audit a WHERE kind='begin' AND NOT EXISTS (SELECT 1 FROM audit e WHERE e.begin_seq=a.seq)")
    assert db_rows(study, "SELECT COUNT(*) FROM audit_journal") == [(1,)]
    code, doc = _verify(cli, study)  # still open: pending, not a finding
    assert code == 0 and doc["pending_changes"] == 1
    assert cli("--study", study, "study", "status").code == 0  # the next open closes it
    [(kind, op, changes)] = db_rows(study, "SELECT kind, operator, changes FROM audit WHERE begin_seq=?", (seq,))
    assert kind == "interrupted" and op == TEST_OPERATOR
    assert json.loads(changes) == {"events": {"inserted": 1, "updated": 0, "deleted": 0}}
    code, doc = _verify(cli, study)
    assert code == 0 and doc["interrupted"] == 1 and doc["pending_changes"] == 0


# ---------------------------------------------------------------- verify


def test_verify_passes_on_the_demo_study(cli, demo_study):
    r = cli("--study", demo_study, "study", "verify")
    assert r.code == 0, r.output
    assert "verifies" in r.out
    code, doc = _verify(cli, demo_study)
    assert code == 0 and doc["ok"] and doc["integrity"] == "ok" and doc["findings"] == []
    assert doc["rows_checked"]["samples"] > 100 and doc["files_checked"] > 0
    assert doc["audit_rows"] >= 4 and doc["operators"] == ["demo (simulated)"]


TAMPERS = {
    "a samples row changed": (["UPDATE samples SET raw_1 = raw_1 + 1 WHERE tick = 5"], "samples", '"tick"', "changed outside the tool"),
    "a likert row changed": (["UPDATE likert SET response = 1 WHERE item = 'safety' AND slot = 1"], "likert", '["P01",1,1,"safety"]',
                             "changed outside the tool"),
    "an attempts row deleted": (["DELETE FROM attempts WHERE slot = 2"], "attempts", None, "outside the tool"),
    "a row inserted": (["INSERT INTO events (at, kind) VALUES ('2026-01-01', 'forged')"], "events", None, "inserted outside the tool"),
    "an audit row changed": (["DROP TRIGGER audit_no_update", "UPDATE audit SET operator = 'mallory' WHERE seq = 2"], "audit", "2",
                             "chain broken at audit row 2"),
    "an audit row deleted": (["DROP TRIGGER audit_no_delete", "DELETE FROM audit WHERE seq = 3"], "audit", "3",
                             "chain broken at audit row 3"),
    "triggers dropped, then a likert row changed": (
        ["DROP TRIGGER audit_j_likert_update", "UPDATE likert SET response = 2 WHERE item = 'comfort' AND slot = 1"],
        "likert", '["P01",1,1,"comfort"]', "changed outside the tool"),
}


@pytest.mark.parametrize("case", list(TAMPERS))
def test_verify_names_the_row_changed_outside_the_tool(cli, demo_study, tmp_path, case):
    sql, table, row, what = TAMPERS[case]
    root = _copy(demo_study, tmp_path / "copy")
    _tamper(root, *sql)
    code, doc = _verify(cli, root)
    assert code == 1
    hits = [f for f in doc["findings"] if f["table"] == table and what in f["what"]]
    assert hits, doc["findings"]
    if row == '"tick"':
        assert json.loads(hits[0]["row"])[1] == 5  # (attempt_id, tick)
    elif row is not None:
        assert hits[0]["row"] == row
    r = cli("--study", root, "study", "verify")
    assert r.code == 1 and table in r.err and what in r.err
    # the tool's next open records the change as made outside it, and verify keeps saying so
    assert cli("--study", root, "study", "status").code == 0
    code, doc = _verify(cli, root)
    assert code == 1 and any(f["table"] == table for f in doc["findings"])


def test_verify_checks_the_protocol_and_the_stored_files(cli, demo_study, tmp_path):
    root = _copy(demo_study, tmp_path / "copy")
    [(rel,)] = db_rows(root, "SELECT path FROM images ORDER BY id LIMIT 1")
    (root / rel).write_bytes((root / rel).read_bytes() + b"x")
    text = (root / "study.yaml").read_text()
    (root / "study.yaml").write_text(text.replace("repetitions:", "repetitions:  ", 1))
    code, doc = _verify(cli, root)
    assert code == 1
    messages = " | ".join(f["message"] for f in doc["findings"])
    assert f"{rel} no longer matches its sha256" in messages
    assert "study.yaml: the frozen protocol no longer matches its sha256" in messages


def test_the_export_carries_the_audit_summary(demo_study):
    doc = json.loads((demo_study / "export" / "summary" / "audit.json").read_text())
    assert doc["verified"] is True and doc["findings"] == []
    assert doc["operators"] == ["demo (simulated)"] and doc["audit_rows"] >= 3 and len(doc["head_hash"]) == 64


# ---------------------------------------------------------------- backup


def test_backup_copies_verifies_and_is_logged(cli, demo_study, tmp_path):
    src = _copy(demo_study, tmp_path / "src")
    dest = tmp_path / "bk"
    r = cli("--study", src, "study", "backup", dest)
    assert r.code == 0, r.output
    assert "the copy verifies" in r.out
    assert _verify(cli, dest)[0] == 0 and _verify(cli, src)[0] == 0
    [(detail,)] = db_rows(src, "SELECT detail FROM audit WHERE kind='end' AND command='study backup'")
    assert json.loads(detail)["backup"]["verified"] is True
    assert db_rows(dest, "SELECT COUNT(*) FROM samples") == db_rows(src, "SELECT COUNT(*) FROM samples")
    # restoring: the copy is a study the tool opens
    assert cli("--study", dest, "study", "status").code == 0
    # refused: an existing non-empty directory, nothing written
    r = cli("--study", src, "study", "backup", dest)
    assert r.code == 2 and "not an empty directory" in r.err


@pytest.mark.slow  # a whole trial in real time (about 35 s), the backup taken while it runs
def test_backup_during_a_real_time_trial(cli, tmp_path):
    root = make_study(tmp_path / "study")
    p = spawn("--study", root, "run-trial", "--participant", "P01", "--next", "--realtime")
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and p.poll() is None:
            rows = attempts(root)
            if rows and db_rows(root, "SELECT COUNT(*) FROM samples")[0][0] >= 10:
                break
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()
        r = cli("--study", root, "study", "backup", tmp_path / "bk")
        assert r.code == 0, r.output
        assert p.poll() is None  # the trial ran on through the backup
        code, doc = _verify(cli, tmp_path / "bk")
        assert code == 0 and doc["pending_changes"] >= 10 and doc["open_commands"]
        copied = db_rows(tmp_path / "bk", "SELECT COUNT(*) FROM samples")[0][0]
        out, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    [att] = attempts(root)
    assert att["status"] == "completed"
    ticks = [t for (t,) in db_rows(root, "SELECT tick FROM samples WHERE attempt_id=? ORDER BY tick", (att["id"],))]
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) > copied  # nothing lost, the trial went on
    code, doc = _verify(cli, root)
    assert code == 0, doc["findings"]


def test_a_study_from_before_the_audit_log_is_upgraded_with_a_baseline(cli, study):
    assert cli("--study", study, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt").code == 0
    raw = sqlite3.connect(study / "study.sqlite")  # back to the schema before the audit log, as an older skingrip left it
    for (name,) in raw.execute("SELECT name FROM sqlite_master WHERE type='trigger'").fetchall():
        raw.execute(f'DROP TRIGGER "{name}"')
    for table in ("audit_changes", "audit_journal", "audit"):
        raw.execute(f"DROP TABLE {table}")
    for table in (*OPERATOR_TABLES, "registrations"):
        raw.execute(f"ALTER TABLE {table} DROP COLUMN operator")
    for table in ("attempts", "registrations", "calibrations"):  # and what schema 9 added
        raw.execute(f"ALTER TABLE {table} DROP COLUMN emulated")
    raw.execute("DROP TABLE robot_devices")  # and schema 10
    for column in ("confidence", "doubts"):  # and schema 11
        raw.execute(f"ALTER TABLE masks DROP COLUMN {column}")
    raw.execute(f"PRAGMA user_version={AUDIT_VERSION - 1}")
    raw.commit()
    raw.close()
    code, doc = _verify(cli, study)
    assert code == 1 and "no audit log yet" in doc["findings"][0]["what"]
    assert cli("--study", study, "study", "status").code == 0  # upgraded in place
    [(kind, n, changes)] = db_rows(study, "SELECT kind, n_changes, changes FROM audit")
    assert kind == "baseline" and json.loads(changes)["participants"]["inserted"] == 1
    assert n == sum(db_rows(study, f"SELECT COUNT(*) FROM {t}")[0][0] for t in ("participants", "limb_measurements", "schedule"))
    code, doc = _verify(cli, study)
    assert code == 0, doc["findings"]


def test_a_later_migration_that_changes_rows_restates_them(cli, study, monkeypatch):
    from skingrip_cli.study import schema, store

    assert cli("--study", study, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt").code == 0
    later = [*schema.MIGRATIONS, "ALTER TABLE participants ADD COLUMN site TEXT NOT NULL DEFAULT 'A';\n"
                                 "UPDATE limb_measurements SET length_cm = length_cm;\n"]
    monkeypatch.setattr(store, "MIGRATIONS", later)
    monkeypatch.setattr(store, "SCHEMA_VERSION", len(later))
    assert cli("--study", study, "study", "status").code == 0  # upgraded in place
    assert db_rows(study, "PRAGMA user_version") == [(len(later),)]
    [(kind, changes)] = db_rows(study, "SELECT kind, changes FROM audit WHERE seq = (SELECT MAX(seq) FROM audit)")
    assert kind == "migration" and json.loads(changes) == {"participants": {"inserted": 0, "updated": 1, "deleted": 0}}
    code, doc = _verify(cli, study)
    assert code == 0, doc["findings"]
    assert db_rows(study, "SELECT COUNT(*) FROM sqlite_master WHERE type='trigger' AND name LIKE 'audit_j_%'")[0][0] > 0


def test_a_command_that_fails_after_writing_records_its_outcome_and_changes(study):
    from skingrip_cli.study import attempts as A
    from skingrip_cli.study.study import open_study

    with pytest.raises(RuntimeError):
        with open_study(study) as s:
            A.record_event(s, None, None, "note", "before the failure")
            raise RuntimeError("boom")
    [(outcome, changes, op)] = db_rows(study, "SELECT outcome, changes, operator FROM audit WHERE kind='end' ORDER BY seq DESC LIMIT 1")
    assert outcome == "failed: RuntimeError: boom" and op == TEST_OPERATOR
    assert json.loads(changes) == {"events": {"inserted": 1, "updated": 0, "deleted": 0}}


def test_the_log_keeps_the_command_and_identifiers_but_no_participant_values():
    from skingrip_cli.study.audit import REDACTED, redact_arguments

    words = frozenset({"participant", "add", "incident"})
    args = ["--study", "/data/s1", "participant", "add", "P07", *GOOD_ENROLLMENT, "--no-prompt", "--note=Mrs Smith's arm"]
    kept = redact_arguments(args, words)
    assert kept[:5] == ["--study", "/data/s1", "participant", "add", "P07"]
    assert "--age" in kept and "27" not in kept and "6.2,7.0,7.8,8.6,9.4" not in kept and "--no-prompt" in kept
    assert kept[-1] == f"--note={REDACTED}"
    assert redact_arguments(["incident", "add", "--participant", "P07", "--severity", "mild", "cold washcloth"], words)[-3:] == [
        "--severity", "mild", REDACTED]


def test_the_export_says_who_ran_recorded_and_scored_each_row(demo_study):
    import csv

    def rows(name):
        with open(demo_study / "export" / f"{name}.csv", newline="") as f:
            return list(csv.DictReader(f))

    for name in ("trials", "likert", "preferences", "calibrations", "cleaning_scores"):
        got = rows(name)
        assert got and {r["operator"] for r in got} == {"demo (simulated)"}, name
    sidecar = json.loads((demo_study / "export" / "trials.json").read_text())
    assert "operator" in sidecar["Columns"] and "who ran the trial" in sidecar["operator"]["Description"]
