"""Withdrawal (data kept, or deleted leaving a tombstone), incidents and the drafts of safety
stops, what is outstanding per participant, and the CONSORT-style participant flow (issue 13)."""

from __future__ import annotations

import json
import sqlite3
import struct

import pytest

from conftest import GOOD_ENROLLMENT, PILOT_PROTOCOL, db_rows
from helpers_fakestudy import make_fake_study, read_csv
from skingrip_cli.analysis.flow import flow_counts
from skingrip_cli.study.audit import LOG_TABLES
from skingrip_cli.study.completeness import open_items
from skingrip_cli.study.study import open_study
from terminal import Terminal, words


@pytest.fixture
def pilot(tmp_path, cli):
    """A pilot study (4 slots each) on the sim rig with P01 and P02 enrolled, both effectors of P01 calibrated."""
    root = tmp_path / "pilot"
    assert cli("study", "init", root, "--protocol", PILOT_PROTOCOL, "--seed", "3").code == 0
    for pid in ("P01", "P02"):
        r = cli("--study", root, "participant", "add", pid, *GOOD_ENROLLMENT, "--no-prompt")
        assert r.code == 0, r.output
    for eff in ("skingrip", "baseline"):
        r = cli("--study", root, "calibrate", "--participant", "P01", "--effector", eff, "--auto")
        assert r.code == 0, r.output
    return root


def _status(cli, root) -> dict:
    r = cli("--study", root, "study", "status", "--json")
    assert r.code == 0, r.output
    return json.loads(r.out)


def _p(doc, pid):
    return next(p for p in doc["participants"] if p["id"] == pid)


def test_withdrawal_keeps_the_data_cancels_the_rest_and_refuses_more(pilot, cli, tmp_path):
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--auto", "--no-images")
    assert r.code == 0, r.output
    r = cli("--study", pilot, "participant", "withdraw", "P01")
    assert r.code == 2 and "--reason" in r.output  # the reason is required
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "  ")
    assert r.code == 2 and db_rows(pilot, "SELECT COUNT(*) FROM withdrawals") == [(0,)]
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "back pain, unrelated to the study")
    assert r.code == 0, r.output
    assert "1 completed slots: 3 slots cancelled; their data is kept" in r.out
    doc = _status(cli, pilot)
    p01 = _p(doc, "P01")
    assert p01["withdrawn"]["reason"] == "back pain, unrelated to the study" and p01["withdrawn"]["data_deleted"] is False
    assert [s["state"] for s in p01["slots"]] == ["completed", "cancelled", "cancelled", "cancelled"]
    assert p01["next_slot"] is None and doc["withdrawn"] == 1 and doc["slot_counts"]["cancelled"] == 3
    assert p01["outstanding"] == []  # a withdrawn participant owes nothing (no final questionnaire)
    assert db_rows(pilot, "SELECT COUNT(*) FROM schedule WHERE participant='P01'") == [(4,)]  # the allocation stays
    text = cli("--study", pilot, "study", "status").out
    assert "withdrawn: P01 on " in text and "after 1 slots: back pain, unrelated to the study" in text
    p01_line = next(line for line in text.splitlines() if line.strip().startswith("P01"))
    assert p01_line.rstrip().endswith("withdrawn") and "–" in p01_line  # its cancelled slots are marked
    before = db_rows(pilot, "SELECT COUNT(*) FROM attempts")
    for args in (["run-trial", "--participant", "P01", "--auto"], ["run-trial", "--participant", "P01", "--slot", "2", "--auto"],
                 ["calibrate", "--participant", "P01", "--effector", "skingrip", "--auto"],
                 ["session", "--participant", "P01", "--auto"], ["register", "--participant", "P01", "--limb", "arm", "--auto"],
                 ["capture", "--participant", "P01", "--slot", "2", "--when", "before"]):
        r = cli("--study", pilot, *args)
        assert r.code == 2, (args, r.output)
        assert "P01 withdrew on" in r.err and len(r.err.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert db_rows(pilot, "SELECT COUNT(*) FROM attempts") == before
    assert db_rows(pilot, "SELECT COUNT(*) FROM images") == [(0,)] and db_rows(pilot, "SELECT COUNT(*) FROM registrations") == [(0,)]
    assert db_rows(pilot, "SELECT COUNT(*) FROM calibrations WHERE participant='P01'") == [(2,)]
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "again")
    assert r.code == 2 and "already withdrawn" in r.err
    # the export shows the withdrawal, keeps the trial, and leaves it out of the analysis
    out = tmp_path / "exp"
    r = cli("--study", pilot, "export", "--out", out, "--no-plots")
    assert r.code == 0, r.output
    parts = {row["participant"]: row for row in read_csv(out / "participants.csv")}
    assert parts["P01"]["withdrawn"] == "true" and parts["P01"]["withdrawal_reason"] == "back pain, unrelated to the study"
    assert parts["P02"]["withdrawn"] == "false"
    trials = read_csv(out / "trials.csv")
    assert [(t["participant"], t["status"], t["participant_withdrawn"], t["counted"]) for t in trials] == [
        ("P01", "completed", "true", "false")]
    w = read_csv(out / "withdrawals.csv")
    assert [(x["participant"], x["slots_completed"], x["slots_cancelled"], x["data_deleted"]) for x in w] == [("P01", "1", "3", "false")]
    summary = json.loads((out / "summary" / "summary.json").read_text())
    assert summary["selection"]["participants_withdrawn"] == 1 and summary["selection"]["slots_counted"] == 0


def _every_row_naming(root, pid: str) -> dict[str, int]:
    """Rows of every table but the audit log's with a value that mentions ``pid`` (a scan of the whole database)."""
    conn = sqlite3.connect(f"file:{root / 'study.sqlite'}?mode=ro", uri=True)
    try:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'") if r[0] not in LOG_TABLES]
        hits = {}
        for t in tables:
            n = sum(1 for row in conn.execute(f'SELECT * FROM "{t}"') if any(pid in str(v) for v in row if v is not None))
            if n:
                hits[t] = n
        return hits
    finally:
        conn.close()


def test_withdrawal_with_delete_data_leaves_only_the_tombstone(pilot, cli):
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--auto")  # with the three cameras' images
    assert r.code == 0, r.output
    r = cli("--study", pilot, "incident", "add", "--participant", "P01", "--slot", "1", "--severity", "mild",
            "--category", "discomfort", "cold washcloth")
    assert r.code == 0, r.output
    images = db_rows(pilot, "SELECT path FROM images WHERE participant='P01'")
    assert images and all((pilot / p).is_file() for (p,) in images)
    assert set(_every_row_naming(pilot, "P01")) >= {"participants", "limb_measurements", "calibrations", "attempts", "events",
                                                   "likert", "cleaning_scores", "images", "masks", "incidents", "schedule"}
    assert db_rows(pilot, "SELECT COUNT(*) FROM samples s JOIN attempts a ON a.id = s.attempt_id WHERE a.participant='P01'")[0][0] > 0
    # without a terminal --delete-data needs --yes: refused, nothing changed
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "asked for the data to be deleted", "--delete-data")
    assert r.code == 2 and "--yes" in r.err
    assert db_rows(pilot, "SELECT COUNT(*) FROM participants WHERE id='P01'") == [(1,)]
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "asked for the data to be deleted", "--delete-data", "--yes")
    assert r.code == 0, r.output
    # every table scanned: only the tombstone and the (cancelled) allocation name P01 (the audit log
    # keeps the pseudonym with its commands and row hashes, never the deleted values: below)
    assert _every_row_naming(pilot, "P01") == {"withdrawals": 1, "schedule": 4}
    log = " ".join(str(v) for t in ("audit", "audit_changes") for row in db_rows(pilot, f"SELECT * FROM {t}") for v in row)
    assert "P01" in log and "cold washcloth" not in log and "6.2,7.0,7.8,8.6,9.4" not in log
    assert db_rows(pilot, "SELECT COUNT(*) FROM schedule WHERE participant='P01' AND cancelled_at IS NULL") == [(0,)]
    assert db_rows(pilot, "SELECT COUNT(*) FROM samples") == [(0,)]  # P01's samples went with their attempt
    (deleted,) = db_rows(pilot, "SELECT data_deleted, deleted, slots_completed FROM withdrawals WHERE participant='P01'")
    counts = json.loads(deleted[1])
    assert deleted[0] == 1 and deleted[2] == 1
    assert counts["files"] >= len(images) and counts["images"] == len(images) and counts["participants"] == 1 and counts["samples"] > 0
    # no file of the study names P01, and the deleted rows' bytes are gone from the database files
    assert [p for p in pilot.rglob("*") if "P01" in p.name] == []
    raw = b"".join(p.read_bytes() for p in pilot.glob("study.sqlite*"))
    assert b"images/P01/" not in raw and b"cold washcloth" not in raw
    # P02 is untouched; P01 can never be enrolled again; status and the refusals say why
    assert db_rows(pilot, "SELECT COUNT(*) FROM participants WHERE id='P02'") == [(1,)]
    r = cli("--study", pilot, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt")
    assert r.code == 2 and "never enrolled again" in r.err
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--auto")
    assert r.code == 2 and "data was deleted" in r.err
    p01 = _p(_status(cli, pilot), "P01")
    assert p01["withdrawn"]["data_deleted"] is True and {s["state"] for s in p01["slots"]} == {"cancelled"}


def test_a_safety_stop_opens_a_draft_incident_the_operator_completes_or_dismisses(pilot, cli):
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--auto", "--no-images", "--inject", "electrode-saturated@3")
    assert r.code == 1, r.output
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--auto", "--no-images", "--inject", "operator-abort@3")
    assert r.code == 130, r.output
    assert db_rows(pilot, "SELECT attempt, abort_kind FROM attempts ORDER BY attempt") == [(1, "safety"), (2, "operator")]
    r = cli("--study", pilot, "incident", "list", "--json")
    drafts = json.loads(r.out)["incidents"]
    assert len(drafts) == 1  # the operator's own abort opens none
    d = drafts[0]
    assert (d["status"], d["source"], d["participant"], d["slot"], d["attempt"]) == ("draft", "safety_stop", "P01", 1, 1)
    assert d["description"].startswith("safety stop: ") and d["severity"] is None
    assert any(o["kind"] == "incident" and o["incident"] == d["id"] for o in _p(_status(cli, pilot), "P01")["outstanding"])
    text = cli("--study", pilot, "study", "status").out
    assert f"draft incident {d['id']} (slot 1): safety stop: " in text and "incidents: 0 recorded (none), 1 open drafts" in text
    assert json.loads(cli("--study", pilot, "incident", "list", "--open", "--json").out)["incidents"][0]["id"] == d["id"]
    # refusals: no reason, a bad severity or category; nothing changes
    assert cli("--study", pilot, "incident", "dismiss", str(d["id"]), "--reason", "").code == 2
    r = cli("--study", pilot, "incident", "complete", str(d["id"]), "--severity", "fatal", "--category", "pain")
    assert r.code == 2 and "mild, moderate, severe" in r.err
    assert cli("--study", pilot, "incident", "complete", str(d["id"]), "--severity", "mild", "--category", "bruise").code == 2
    assert cli("--study", pilot, "incident", "complete", "99", "--severity", "mild", "--category", "pain").code == 2
    assert db_rows(pilot, "SELECT status FROM incidents") == [("draft",)]
    r = cli("--study", pilot, "incident", "complete", str(d["id"]), "--severity", "mild", "--category", "pinch", "a red mark on the wrist")
    assert r.code == 0, r.output
    (row,) = db_rows(pilot, "SELECT status, severity, category, description, closed_at IS NOT NULL FROM incidents")
    assert row[:3] == ("recorded", "mild", "pinch") and row[3].endswith("— a red mark on the wrist") and row[4] == 1
    r = cli("--study", pilot, "incident", "dismiss", str(d["id"]), "--reason", "drill")
    assert r.code == 2 and "already recorded" in r.err  # a closed draft is never changed
    assert not any(o["kind"] == "incident" for o in _p(_status(cli, pilot), "P01")["outstanding"])
    assert "incidents: 1 recorded (mild 1), 0 open drafts" in cli("--study", pilot, "study", "status").out
    doc = _status(cli, pilot)
    assert doc["incidents"]["recorded"] == 1 and doc["incidents"]["by_category"] == {"pinch": 1} and doc["incidents"]["open_drafts"] == 0


def test_incident_add_and_dismiss(pilot, cli):
    for bad in (["--severity", "mild", "--category", "pain", "--participant", "P07", "x"],  # not enrolled
                ["--severity", "grave", "--category", "pain", "--participant", "P01", "x"],
                ["--severity", "mild", "--category", "pain", "--participant", "P01", " "],
                ["--severity", "mild", "--category", "pain", "--participant", "P01", "--slot", "9", "x"]):
        r = cli("--study", pilot, "incident", "add", *bad)
        assert r.code == 2 and "Traceback" not in r.output, (bad, r.output)
    assert db_rows(pilot, "SELECT COUNT(*) FROM incidents") == [(0,)]
    r = cli("--study", pilot, "incident", "add", "--participant", "P02", "--severity", "moderate", "--category", "skin-irritation",
            "redness on the forearm")
    assert r.code == 0 and "Recorded incident 1: P02, moderate skin-irritation" in r.out
    r = cli("--study", pilot, "incident", "list")
    assert r.code == 0 and "#1 P02 · recorded · moderate skin-irritation" in r.out and "redness on the forearm" in r.out
    r = cli("--study", pilot, "incident", "dismiss", "1", "--reason", "typo")
    assert r.code == 2 and "already recorded" in r.err


def test_open_items_list_what_is_outstanding(tmp_path):
    from skingrip_cli.cli.session import session_end_text
    from skingrip_cli.study.incidents import open_safety_draft

    fake = make_fake_study(tmp_path / "s", ticks=20, n_participants=4, preferences=False)
    with open_study(fake.root) as s:
        items = open_items(s, "P03")
        kinds = [i.kind for i in items]
        # the fake study's skip (slot 2, comfort); no images at all (8 slots x 3 views); no final questionnaire
        assert kinds == ["likert_skipped"] + ["image"] * 24 + ["final"]
        assert items[1].what == "slot 1 attempt 1 top view: before and after images" and items[1].view == "top"
        assert items[0].slot == 2 and items[0].items == ("comfort",) and "--slot 2" in items[0].command
        s.conn.execute("DELETE FROM likert WHERE participant='P04' AND slot=1 AND item='safety'")
        open_safety_draft(s, "P04", 1, 1, "robot runstop pressed")
        items = open_items(s, "P04")
        assert [i.kind for i in items if i.kind != "image"] == ["likert_missing", "final", "incident"]
        assert items[0].items == ("safety",)
        text = session_end_text(s, "P04")
        assert "1 questionnaire item not asked" in text and "the final questionnaire" in text and "1 draft incident" in text


def test_flow_counts_from_the_plain_rows():
    allocation = [{"participant": f"P0{i}", "effector_order": ["skingrip", "baseline"] if i % 2 else ["baseline", "skingrip"],
                   "slots": 2, "slots_cancelled": 0} for i in range(1, 7)]
    participants = [{"participant": p} for p in ("P01", "P02", "P03", "P04")]  # P05 withdrew with data deleted; P06 never enrolled
    withdrawals = [{"participant": "P04", "reason": "scheduling", "data_deleted": False, "rows_deleted": None},
                   {"participant": "P05", "reason": "discomfort", "data_deleted": True,
                    "rows_deleted": json.dumps({"attempts": 3, "files": 9})}]

    def t(p, slot, att, status, kind=None):
        return {"participant": p, "slot": slot, "attempt": att, "status": status, "abort_kind": kind}

    trials = [t("P01", 1, 1, "completed"), t("P01", 2, 1, "aborted", "safety"), t("P01", 2, 2, "completed"),
              t("P02", 1, 1, "completed"), t("P02", 2, 1, "completed"), t("P03", 1, 1, "completed"),
              t("P03", 2, 1, "interrupted", "interrupted"),
              t("P04", 1, 1, "completed"), t("P04", 2, 1, "aborted", "operator")]
    counted = {("P01", 1, 1), ("P01", 2, 2), ("P02", 1, 1), ("P02", 2, 1), ("P03", 1, 1)}
    f = flow_counts(allocation, participants, withdrawals, trials, counted)
    assert (f["allocated_ids"], f["enrolled"], f["not_enrolled"], f["analysed"]) == (6, 5, 1, 3)
    sb, bs = f["orders"]["skingrip → baseline"], f["orders"]["baseline → skingrip"]
    assert (sb["allocated"], sb["withdrawn"], sb["data_deleted"], sb["completed"], sb["in_progress"], sb["analysed"]) == (3, 1, 1, 1, 1, 2)
    assert sb["withdrawal_reasons"] == {"discomfort": 1}
    assert (bs["allocated"], bs["withdrawn"], bs["completed"], bs["in_progress"], bs["analysed"]) == (2, 1, 1, 0, 1)
    assert f["withdrawn"] == {"n": 2, "data_deleted": 1, "reasons": {"discomfort": 1, "scheduling": 1}}
    assert f["trials"] == {"attempts": 9, "completed": 6, "aborted": 2, "interrupted": 1, "running": 0,
                           "stopped_by_kind": {"interrupted": 1, "operator": 1, "safety": 1}, "deleted_with_withdrawn_data": 3}


def test_export_writes_withdrawals_incidents_and_the_flow_figure(tmp_path):
    from skingrip_cli.export import export_study
    from skingrip_cli.study import incidents as I
    from skingrip_cli.study.withdrawal import withdraw

    fake = make_fake_study(tmp_path / "s", ticks=20)
    with open_study(fake.root) as s:
        s.operator = "op-a"
        withdraw(s, "P03", "felt uncomfortable", delete_data=True)
        withdraw(s, "P08", "moved away")
        I.add_incident(s, "P02", "redness", severity="mild", category="skin-irritation", slot=3)
        I.open_safety_draft(s, "P05", 2, 1, "robot runstop pressed")
        r = export_study(s, tmp_path / "exp")
    out = tmp_path / "exp"
    assert r.tables["withdrawals"] == 2 and r.tables["incidents"] == 2
    w = {x["participant"]: x for x in read_csv(out / "withdrawals.csv")}
    assert w["P03"]["data_deleted"] == "true" and w["P03"]["operator"] == "op-a" and json.loads(w["P03"]["rows_deleted"])["attempts"] == 8
    assert w["P08"]["data_deleted"] == "false" and w["P08"]["rows_deleted"] == ""
    inc = read_csv(out / "incidents.csv")
    assert [(i["participant"], i["status"], i["source"]) for i in inc] == [("P02", "recorded", "operator"), ("P05", "draft", "safety_stop")]
    sidecar = json.loads((out / "incidents.json").read_text())
    assert "pinch" in json.dumps(sidecar) and "severe" in json.dumps(sidecar)
    assert "P03" not in {p["participant"] for p in read_csv(out / "participants.csv")}
    summary = json.loads((out / "summary" / "summary.json").read_text())
    f = summary["flow"]
    assert (f["enrolled"], f["withdrawn"]["n"], f["withdrawn"]["data_deleted"], f["analysed"]) == (12, 2, 1, 10)
    assert sum(o["allocated"] for o in f["orders"].values()) == 12 and sum(o["completed"] for o in f["orders"].values()) == 10
    assert summary["incidents"]["recorded"] == 1 and summary["incidents"]["open_drafts"] == 1
    assert summary["selection"]["participants_counted"] == 10
    md = (out / "summary" / "summary.md").read_text()
    assert "## Participant flow" in md and "felt uncomfortable (1)" in md and "## Incidents and adverse events" in md
    png = (out / "summary" / "figures" / "flow.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert width > 800 and height > 800
    assert "figures/flow.png" in [x["file"] for x in summary["figures"]]


def test_the_end_of_a_session_offers_the_skipped_items_the_images_and_the_draft_incidents(tmp_path):
    import sys

    import pexpect

    from skingrip_cli.study.incidents import open_safety_draft

    fake = make_fake_study(tmp_path / "s", ticks=20, n_participants=4)  # every slot done, P03 skipped slot 2's comfort
    with open_study(fake.root) as s:
        open_safety_draft(s, "P03", 4, 1, "robot runstop pressed")
        open_safety_draft(s, "P03", 5, 1, "sensor data stale for 3 ticks")
    child = Terminal(sys.executable, ["-m", "skingrip_cli", "--study", str(fake.root), "session", "--participant", "P03"],
                          encoding="utf-8", timeout=60, dimensions=(40, 200))
    child.expect(words(r"skipped before\.\s+Answer it now, as an amendment\? \[y = yes, n = no\] "))
    child.sendline("y")
    child.expect(r"Answer \(1-7\): ")
    child.sendline("5")
    child.expect(r"Reason for the amendment: ")
    child.sendline("the participant answered it after the break")
    offers = []
    while child.expect([words(r"Slot (\d) attempt 1: no (before|after) image of the top, side, bottom views\. "
                              r"Take them now\? \[y = yes, n = no\] "),
                        words(r"Draft incident 1: safety stop: robot runstop pressed\. "
                              r"\[c = complete it, d = dismiss it, l = later\] ")]) == 0:
        offers.append((int(child.match.group(1)), child.match.group(2)))
        child.sendline("n")  # later
    assert offers == [(slot, phase) for slot in range(1, 9) for phase in ("before", "after")]  # before images first
    child.sendline("c")
    child.expect(r"severity \(mild, moderate, severe\)")
    child.sendline("grave")
    child.expect("try again")
    child.sendline("moderate")
    child.expect(r"category \(discomfort, ")
    child.sendline("pinch")
    child.expect(r"what happened")
    child.sendline("a red mark on the wrist")
    child.expect("incident 1 recorded: moderate pinch")
    child.expect(words(r"Draft incident 2: .*\[c = complete it, d = dismiss it, l = later\] "))
    child.sendline("d")
    child.expect("why was it no incident")
    child.sendline("a loose cable, found before the trial touched the participant")
    child.expect(r"P03: every slot completed; still open: 24 views without images or a score \(skingrip study status\)\.")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert db_rows(fake.root, "SELECT id, status, severity, category, dismiss_reason FROM incidents ORDER BY id") == [
        (1, "recorded", "moderate", "pinch", None),
        (2, "dismissed", None, None, "a loose cable, found before the trial touched the participant")]
    assert db_rows(fake.root, "SELECT response, skipped FROM likert WHERE participant='P03' AND slot=2 AND item='comfort'") == [(5, 0)]


def test_a_study_of_schema_4_is_upgraded_in_place(tmp_path):
    """Migration 7 (withdrawals, incidents, schedule.cancelled_at, attempts.abort_kind) on a study
    written before it: its rows stay, old aborts get their kind from their reason."""
    from skingrip_cli.study import store
    from skingrip_cli.study.attempts import abort_kind_of
    from skingrip_cli.study.schema import MIGRATIONS, SCHEMA_VERSION

    path = tmp_path / "old.sqlite"
    conn = sqlite3.connect(path)
    for script in MIGRATIONS[:4]:
        conn.executescript(script)
    conn.execute("PRAGMA user_version=4")
    conn.execute("INSERT INTO schedule VALUES ('P01', 1, 'skingrip', 'arm', 1, '[1, 2]', 1)")
    conn.execute("INSERT INTO attempts (participant, slot, attempt, rig, status, abort_reason, started_at) VALUES"
                 " ('P01', 1, 1, 'sim', 'aborted', 'operator abort (Ctrl-C)', 'x'),"
                 " ('P01', 1, 2, 'sim', 'aborted', 'robot runstop pressed', 'y')")
    conn.commit()
    conn.close()
    new = store.connect(path)
    new.row_factory = None  # plain tuples
    try:
        assert new.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert new.execute("SELECT participant, cancelled_at FROM schedule").fetchall() == [("P01", None)]
        rows = new.execute("SELECT status, abort_kind, abort_reason FROM attempts ORDER BY attempt").fetchall()
        assert [abort_kind_of(*r) for r in rows] == ["operator", "safety"]
        assert new.execute("SELECT COUNT(*) FROM withdrawals").fetchone()[0] == 0
        assert new.execute("SELECT COUNT(*) FROM incidents").fetchone()[0] == 0
    finally:
        new.close()


def test_delete_data_at_a_terminal_asks_for_the_id(pilot):
    import sys

    import pexpect

    def withdraw(answer):
        child = Terminal(sys.executable, ["-m", "skingrip_cli", "--study", str(pilot), "participant", "withdraw", "P02",
                                               "--reason", "asked for it", "--delete-data"], encoding="utf-8", timeout=60)
        child.expect(r"Delete every record of P02 \(.*participants 1.*\) and their image files, for good\? "
                     r"Type the participant ID to confirm: ")
        child.sendline(answer)
        child.expect(pexpect.EOF)
        child.close()
        return child.exitstatus, child.before

    code, out = withdraw("yes")
    assert code == 2 and "not confirmed" in out
    assert db_rows(pilot, "SELECT COUNT(*) FROM participants WHERE id='P02'") == [(1,)]
    assert db_rows(pilot, "SELECT COUNT(*) FROM withdrawals") == [(0,)]
    code, out = withdraw("P02")
    assert code == 0 and "the withdrawal is kept as a tombstone" in out
    assert db_rows(pilot, "SELECT COUNT(*) FROM participants WHERE id='P02'") == [(0,)]
    assert db_rows(pilot, "SELECT participant, data_deleted FROM withdrawals") == [("P02", 1)]


def test_the_end_of_a_session_takes_the_missing_images(pilot, cli):
    import sys

    import pexpect

    for _ in range(4):
        r = cli("--study", pilot, "run-trial", "--participant", "P01", "--auto", "--no-images")
        assert r.code == 0, r.output
    assert cli("--study", pilot, "questionnaire", "--participant", "P01", "--final", "--prefer", "skingrip", "--reasons", "1").code == 0
    assert db_rows(pilot, "SELECT COUNT(*) FROM images") == [(0,)]
    # the bare limb's views, that the masks are found against whatever the simulated room
    assert cli("--study", pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference").code == 0
    child = Terminal(sys.executable, ["-m", "skingrip_cli", "--study", str(pilot), "session", "--participant", "P01"],
                          encoding="utf-8", timeout=90, dimensions=(40, 200))
    taken = []
    while True:
        i = child.expect([words(r"Slot (\d) attempt 1: no (before|after) image of the top, side, bottom views\. "
                                r"Take them now\? \[y = yes, n = no\] "),
                          words(r"Keep these images\? \[r = retake them all, k = keep\] "),
                          r"P01: every slot completed; still open: 9 views without images or a score"])
        if i == 0:
            slot, phase = int(child.match.group(1)), child.match.group(2)
            child.sendline("y" if slot == 1 else "n")
            if slot == 1:
                taken.append(phase)
        elif i == 1:
            child.sendline("k")
        else:
            break
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0 and taken == ["before", "after"]
    assert db_rows(pilot, "SELECT phase, COUNT(*) FROM images WHERE slot=1 GROUP BY phase ORDER BY phase") == [
        ("after", 3), ("before", 3), ("reference", 3)]
    assert db_rows(pilot, "SELECT COUNT(*) FROM cleaning_scores WHERE slot=1 AND source='automatic'") == [(3,)]
    assert not any(o["slot"] == 1 for o in _p(_status(cli, pilot), "P01")["outstanding"])


def test_the_data_of_a_participant_who_withdrew_can_be_deleted_later(pilot, cli, tmp_path):
    assert cli("--study", pilot, "run-trial", "--participant", "P01", "--auto", "--no-images").code == 0
    assert cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "moved away").code == 0
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "asked by e-mail to delete it", "--delete-data", "--yes")
    assert r.code == 0 and "Deleted the data of P01" in r.out, r.output
    assert _every_row_naming(pilot, "P01") == {"withdrawals": 1, "schedule": 4}
    (w,) = db_rows(pilot, "SELECT reason, slots_completed, slots_cancelled, data_deleted, deletion_reason, data_deleted_at > withdrawn_at"
                          " FROM withdrawals")
    assert w == ("moved away", 1, 4, 1, "asked by e-mail to delete it", 1)
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "again", "--delete-data", "--yes")
    assert r.code == 2 and "data was deleted" in r.err
    out = tmp_path / "exp"
    assert cli("--study", pilot, "export", "--out", out, "--no-plots").code == 0
    (row,) = read_csv(out / "withdrawals.csv")
    assert (row["reason"], row["data_deleted"], row["deletion_reason"]) == ("moved away", "true", "asked by e-mail to delete it")
    assert read_csv(out / "trials.csv") == []


def test_the_kind_of_an_abort_comes_from_what_ended_the_trial():
    from skingrip_cli.errors import FaultError, MotorCommError, ProcessStopped, SafetyStop, SensorDisconnected
    from skingrip_cli.study.attempts import abort_kind
    from skingrip_cli.study.incidents import INCIDENT_KINDS

    cases = [(None, True, "operator"), (SafetyStop("robot runstop pressed"), False, "safety"),
             (SensorDisconnected("board gone"), False, "equipment"), (MotorCommError("no status packet"), False, "equipment"),
             (OSError("port vanished"), False, "equipment"), (FaultError("robot did not reach the start"), False, "equipment"),
             (ProcessStopped("SIGTERM"), False, "process"), (SystemExit(3), False, "process"),
             (ZeroDivisionError("bug"), False, "internal")]
    assert [abort_kind(exc, by_op) for exc, by_op, _ in cases] == [kind for _, _, kind in cases]
    assert set(INCIDENT_KINDS) == {"safety", "equipment"}  # the stops nobody asked for open a draft; a bug or a signal does not


def test_incident_and_withdrawal_text_that_names_a_person_is_refused_without_a_terminal(pilot, cli):
    r = cli("--study", pilot, "incident", "add", "--participant", "P01", "--severity", "mild", "--category", "other",
            "Mrs Jones saw a red mark")
    assert r.code == 2 and "identifies a person" in r.err and "--yes" in r.err
    assert db_rows(pilot, "SELECT COUNT(*) FROM incidents") == [(0,)]
    r = cli("--study", pilot, "participant", "withdraw", "P01", "--reason", "call back on 0161 496 0123")
    assert r.code == 2 and "identifies a person" in r.err
    assert db_rows(pilot, "SELECT COUNT(*) FROM withdrawals") == [(0,)]
