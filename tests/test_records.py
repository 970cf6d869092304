"""The study's records (issue 13, records part): which attempt counts, protocol deviations with
reasons, amendments instead of overwrites, notes, consent and the pseudonymity check; through
the real command line and the export."""

from __future__ import annotations

import csv
import json

import pytest

from conftest import GOOD_ENROLLMENT, PILOT_PROTOCOL, db_rows, edit
from skingrip_cli.analysis.statistics import counted_attempts
from skingrip_cli.study.pseudonymity import identifying_hints
from terminal import Terminal


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def pilot(tmp_path, cli, monkeypatch):
    """A pilot study on the sim rig; P01 enrolled (with consent), calibrated, slot 1 run and answered."""
    monkeypatch.setenv("SKINGRIP_OPERATOR", "op-anna")
    _study_operator(monkeypatch)
    root = tmp_path / "pilot"
    assert cli("study", "init", root, "--protocol", PILOT_PROTOCOL, "--seed", "3").code == 0
    r = cli("--study", root, "participant", "add", "P01", *GOOD_ENROLLMENT, "--consent-date", "2026-01-05", "--no-prompt")
    assert r.code == 0, r.output
    for eff in ("skingrip", "baseline"):
        assert cli("--study", root, "calibrate", "--participant", "P01", "--effector", eff, "--auto").code == 0
    r = cli("--study", root, "run-trial", "--participant", "P01", "--slot", "1", "--auto", "--no-images", "--no-questionnaire")
    assert r.code == 0, r.output
    r = cli("--study", root, "questionnaire", "--participant", "P01", "--slot", "1", "--answers", "7,6,5,4")
    assert r.code == 0, r.output
    return root


def _export(cli, root, out):
    r = cli("--study", root, "export", "--out", out, "--no-plots")
    assert r.code == 0, r.output
    return out


def _study_operator(monkeypatch):
    """Study.operator is filled in by the audit work (--operator, $SKINGRIP_OPERATOR); until it
    lands on this branch, the tests set it where the commands open the study."""
    import skingrip_cli.study.study as S

    real = S.open_study

    def with_operator(root, **kwargs):
        s = real(root, **kwargs)
        s.operator = s.operator or "op-anna"
        return s

    monkeypatch.setattr(S, "open_study", with_operator)


# ---------------------------------------------------------------- which attempt counts (plain function)


def test_the_counting_rule():
    def t(slot, attempt, status="completed", answered=False, chosen=False, rig="sim"):
        return {"participant": "P01", "slot": slot, "attempt": attempt, "status": status, "answered": answered,
                "chosen": chosen, "rig": rig}

    # the first completed attempt with answers, not the latest
    assert counted_attempts([t(1, 1, answered=True), t(1, 2, answered=True)], "sim") == {("P01", 1, 1): "first completed with answers"}
    # an answered repeat wins over an unanswered first completion
    assert counted_attempts([t(1, 1), t(1, 2, answered=True)], "sim") == {("P01", 1, 2): "first completed with answers"}
    # nothing answered: the first completed; aborted attempts never count
    assert counted_attempts([t(1, 1, "aborted"), t(1, 2), t(1, 3)], "sim") == {("P01", 1, 2): "first completed"}
    # the operator's choice wins
    assert counted_attempts([t(1, 1, answered=True), t(1, 2, chosen=True)], "sim") == {("P01", 1, 2): "operator's choice"}
    # a hardware study leaves rehearsal attempts out, chosen or not
    assert counted_attempts([t(1, 1, rig="sim", chosen=True), t(1, 2, rig="hardware")], "hardware") == {("P01", 1, 2): "first completed"}
    assert counted_attempts([t(1, 1, "aborted")], "sim") == {}


# ---------------------------------------------------------------- deviations: a completed slot again


def test_a_completed_slot_again_needs_a_reason_and_the_first_answers_still_count(pilot, cli, tmp_path):
    before = db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0], db_rows(pilot, "SELECT COUNT(*) FROM samples")[0][0]
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "1", "--auto", "--no-images", "--no-questionnaire")
    assert r.code == 2 and "protocol deviation" in r.err and "--reason" in r.err and "Traceback" not in r.output
    assert (db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0], db_rows(pilot, "SELECT COUNT(*) FROM samples")[0][0]) == before
    assert db_rows(pilot, "SELECT COUNT(*) FROM deviations")[0][0] == 0

    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "1", "--auto", "--no-images", "--no-questionnaire",
            "--reason", "washcloth slipped off the tool", "--note", "second run after reattaching")
    assert r.code == 0, r.output
    cli("--study", pilot, "questionnaire", "--participant", "P01", "--slot", "1", "--attempt", "2", "--answers", "1,1,1,1")
    dev = db_rows(pilot, "SELECT kind, participant, slot, attempt, reason, operator FROM deviations")
    assert dev == [("repeat_completed_slot", "P01", 1, 2, "washcloth slipped off the tool", "op-anna")]

    out = _export(cli, pilot, tmp_path / "e1")
    trials = {(t["slot"], t["attempt"]): t for t in read_csv(out / "trials.csv")}
    assert trials[("1", "1")]["counted"] == "true" and trials[("1", "2")]["counted"] == "false"
    assert trials[("1", "1")]["counted_why"] == "first completed with answers"
    likert = [r for r in read_csv(out / "likert.csv") if r["counted"] == "true"]
    assert [int(r["response"]) for r in likert] == [7, 6, 5, 4]  # the first attempt's answers, not the repeat's 1s
    summary = json.loads((out / "summary" / "summary.json").read_text())
    assert summary["selection"]["slots_counted"] == 1
    deviations = read_csv(out / "deviations.csv")
    assert [(d["kind"], d["attempt"], d["reason"]) for d in deviations] == [
        ("repeat_completed_slot", "2", "washcloth slipped off the tool")]
    assert json.loads((out / "deviations.json").read_text())["kind"]["Levels"]["repeat_completed_slot"]
    notes = read_csv(out / "notes.csv")
    assert [(n["slot"], n["attempt"], n["attached_to"], n["text"]) for n in notes] == [("1", "2", "trial", "second run after reattaching")]

    # the operator chooses the repeat: it counts from then on, recorded as a deviation with its reason
    assert cli("--study", pilot, "attempt", "count", "--participant", "P01", "--slot", "1", "--attempt", "2").code == 2
    r = cli("--study", pilot, "attempt", "count", "--participant", "P01", "--slot", "1", "--attempt", "2",
            "--reason", "first run's cloth was dry")
    assert r.code == 0, r.output
    out = _export(cli, pilot, tmp_path / "e2")
    trials = {(t["slot"], t["attempt"]): t for t in read_csv(out / "trials.csv")}
    assert trials[("1", "2")]["counted"] == "true" and trials[("1", "1")]["counted"] == "false"
    assert trials[("1", "2")]["counted_why"] == "operator's choice"
    likert = [r for r in read_csv(out / "likert.csv") if r["counted"] == "true"]
    assert [int(r["response"]) for r in likert] == [1, 1, 1, 1]
    # study status shows which attempt counts
    status = json.loads(cli("--study", pilot, "study", "status", "--json").out)
    slot1 = next(s for s in status["participants"][0]["slots"] if s["slot"] == 1)
    assert slot1["counted_attempt"] == 2


def test_run_trial_counts_makes_the_repeat_count(pilot, cli, tmp_path):
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "1", "--auto", "--no-images", "--no-questionnaire",
            "--reason", "participant moved", "--counts")
    assert r.code == 0, r.output
    assert [k for (k,) in db_rows(pilot, "SELECT kind FROM deviations ORDER BY id")] == ["repeat_completed_slot", "counted_attempt"]
    trials = {(t["slot"], t["attempt"]): t for t in read_csv(_export(cli, pilot, tmp_path / "e") / "trials.csv")}
    assert trials[("1", "2")]["counted"] == "true" and trials[("1", "1")]["counted"] == "false"
    # --counts on a slot that has not completed is refused, nothing runs
    n = db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0]
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "2", "--auto", "--no-images", "--counts")
    assert r.code == 2 and db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0] == n


def test_a_slot_out_of_order_needs_a_reason(pilot, cli):
    n = db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0]
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "3", "--auto", "--no-images", "--no-questionnaire")
    assert r.code == 2 and "before slot 2" in r.err
    assert db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0] == n
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "3", "--auto", "--no-images", "--no-questionnaire",
            "--reason", "leg first: the participant's arm was tired")
    assert r.code == 0, r.output
    assert db_rows(pilot, "SELECT kind, slot, attempt FROM deviations") == [("out_of_order", 3, 1)]


def test_a_calibration_redone_inside_a_block_needs_a_reason(pilot, cli):
    eff = db_rows(pilot, "SELECT effector FROM schedule WHERE participant='P01' AND slot=1")[0][0]
    other = "baseline" if eff == "skingrip" else "skingrip"
    versions = db_rows(pilot, "SELECT COUNT(*) FROM calibrations")[0][0]
    r = cli("--study", pilot, "calibrate", "--participant", "P01", "--effector", eff, "--auto")
    assert r.code == 2 and "calibrated again" in r.err and db_rows(pilot, "SELECT COUNT(*) FROM calibrations")[0][0] == versions
    r = cli("--study", pilot, "calibrate", "--participant", "P01", "--effector", eff, "--auto", "--reason", "sensor drifted")
    assert r.code == 0, r.output
    assert db_rows(pilot, "SELECT kind, reason FROM deviations") == [("recalibration_in_block", "sensor drifted")]
    # the other effector's block has not begun: recalibrating it is no deviation
    assert cli("--study", pilot, "calibrate", "--participant", "P01", "--effector", other, "--auto").code == 0
    assert db_rows(pilot, "SELECT COUNT(*) FROM deviations")[0][0] == 1


def test_a_skipped_item_needs_a_reason_and_answers_are_never_overwritten(pilot, cli):
    cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "2", "--auto", "--no-images", "--no-questionnaire")
    r = cli("--study", pilot, "questionnaire", "--participant", "P01", "--slot", "2", "--answers", "7,s,6,5")
    assert r.code == 2 and "--reason" in r.err and db_rows(pilot, "SELECT COUNT(*) FROM likert WHERE slot=2")[0][0] == 0
    r = cli("--study", pilot, "questionnaire", "--participant", "P01", "--slot", "2", "--answers", "7,s,6,5",
            "--reason", "participant preferred not to say", "--note", "asked twice, slowly")
    assert r.code == 0, r.output
    assert db_rows(pilot, "SELECT slot, attempt, attached_to, text FROM notes") == [(2, 1, "questionnaire", "asked twice, slowly")]
    assert db_rows(pilot, "SELECT kind, slot, detail FROM deviations") == [
        ("skipped_item", 2, "P01 slot 2 attempt 1: Likert item comfort skipped")]
    # answering again is refused and points to the amend command; --replace is gone
    r = cli("--study", pilot, "questionnaire", "--participant", "P01", "--slot", "1", "--answers", "1,1,1,1")
    assert r.code == 2 and "questionnaire amend" in r.err
    assert cli("--study", pilot, "questionnaire", "--participant", "P01", "--slot", "1", "--answers", "1,1,1,1", "--replace").code == 2
    assert db_rows(pilot, "SELECT response FROM likert WHERE slot=1 ORDER BY rowid") == [(7,), (6,), (5,), (4,)]
    # the skipped item becomes an answer through an amendment
    r = cli("--study", pilot, "questionnaire", "amend", "--participant", "P01", "--slot", "2", "--item", "comfort", "--answer", "6",
            "--reason", "participant answered after a pause")
    assert r.code == 0, r.output
    assert db_rows(pilot, "SELECT response, skipped FROM likert WHERE slot=2 AND item='comfort'") == [(6, 0)]
    assert db_rows(pilot, "SELECT target, key, old_value, new_value FROM amendments") == [("likert", "comfort", "null", "6")]


# ---------------------------------------------------------------- amendments


def test_amending_a_diameter_an_answer_and_a_score_shows_in_the_export(pilot, cli, tmp_path):
    r = cli("--study", pilot, "score", "--participant", "P01", "--slot", "1", "--view", "top", "--before", "800", "--after", "200")
    assert r.code == 0, r.output
    # without a reason: refused, nothing changed
    snap = db_rows(pilot, "SELECT diameters_cm FROM limb_measurements WHERE limb='arm'")
    r = cli("--study", pilot, "participant", "amend", "P01", "--arm-diameters", "6.2,7.0,7.8,8.6,9.9")
    assert r.code == 2 and db_rows(pilot, "SELECT diameters_cm FROM limb_measurements WHERE limb='arm'") == snap
    # validated exactly as participant add validates
    r = cli("--study", pilot, "participant", "amend", "P01", "--arm-diameters", "6.2,7.0,7.8,8.6", "--reason", "typo")
    assert r.code == 2 and "give 5 values" in r.err
    r = cli("--study", pilot, "participant", "amend", "P01", "--arm-diameters", "6.2,7.0,7.8,8.6,99", "--reason", "typo")
    assert r.code == 2 and "implausible" in r.err
    assert cli("--study", pilot, "participant", "amend", "P01", "--arm-diameters", "6.2,7.0,7.8,8.6,9.9",
               "--reason", "typo in the fifth diameter").code == 0
    assert cli("--study", pilot, "questionnaire", "amend", "--participant", "P01", "--slot", "1", "--item", "safety",
               "--answer", "5", "--reason", "participant corrected their answer").code == 0
    assert cli("--study", pilot, "score", "amend", "--participant", "P01", "--slot", "1", "--view", "top", "--before", "800",
               "--after", "100", "--reason", "area after mis-measured").code == 0
    # a second typed score is refused: amended, never overwritten
    r = cli("--study", pilot, "score", "--participant", "P01", "--slot", "1", "--view", "top", "--before", "1", "--after", "1")
    assert r.code == 2 and "score amend" in r.err

    out = _export(cli, pilot, tmp_path / "e")
    p = read_csv(out / "participants.csv")[0]
    assert float(p["arm_diameter_5_cm"]) == 9.9 and p["consent_date"] == "2026-01-05" and p["consent_form"] == "v1.0"
    assert next(r for r in read_csv(out / "likert.csv") if r["slot"] == "1" and r["item"] == "safety")["response"] == "5"
    score = next(r for r in read_csv(out / "cleaning_scores.csv") if r["source"] == "typed")
    assert float(score["percent"]) == pytest.approx(87.5)
    amendments = {(a["target"], a["field"]): a for a in read_csv(out / "amendments.csv")}
    d = amendments[("limb_measurements", "diameters_cm")]
    assert json.loads(d["old_value"])[4] == 9.4 and json.loads(d["new_value"])[4] == 9.9
    assert d["reason"] == "typo in the fifth diameter" and d["operator"] == "op-anna" and d["key"] == "arm" and d["amended_at"]
    assert ("limb_measurements", "length_cm") not in amendments  # unchanged values are not amendments
    a = amendments[("likert", "response")]
    assert (a["old_value"], a["new_value"], a["reason"], a["operator"]) == ("7", "5", "participant corrected their answer", "op-anna")
    s = amendments[("cleaning_scores", "percent")]
    assert float(s["old_value"]) == pytest.approx(75.0) and float(s["new_value"]) == pytest.approx(87.5)
    assert amendments[("cleaning_scores", "area_after")]["old_value"] == "200.0"
    assert json.loads((out / "amendments.json").read_text())["old_value"]["Description"]


def test_amend_demographics_and_preference(pilot, cli):
    r = cli("--study", pilot, "participant", "amend", "P01", "--age", "28", "--sex", "m", "--reason", "birth year misread")
    assert r.code == 0, r.output
    assert db_rows(pilot, "SELECT age_years, sex FROM participants") == [(28.0, "male")]
    assert cli("--study", pilot, "participant", "amend", "P01", "--age", "28", "--reason", "again").code == 2  # nothing changes
    r = cli("--study", pilot, "questionnaire", "--participant", "P01", "--final", "--prefer", "skingrip", "--reasons", "1,2")
    assert r.code == 0, r.output
    r = cli("--study", pilot, "questionnaire", "--participant", "P01", "--final", "--prefer", "baseline")
    assert r.code == 2 and "questionnaire amend" in r.err
    r = cli("--study", pilot, "questionnaire", "amend", "--participant", "P01", "--final", "--prefer", "baseline",
            "--reason", "participant changed their mind before leaving")
    assert r.code == 0, r.output
    assert db_rows(pilot, "SELECT preferred, reasons FROM preferences") == [("baseline", '["safer", "more_comfortable"]')]
    assert db_rows(pilot, "SELECT target, field, old_value, new_value FROM amendments WHERE target='preferences'") == [
        ("preferences", "preferred", '"skingrip"', '"baseline"')]


def test_record_tables_are_append_only(pilot, cli):
    import sqlite3

    cli("--study", pilot, "note", "--participant", "P01", "participant asked for a break")
    conn = sqlite3.connect(pilot / "study.sqlite")
    with pytest.raises(sqlite3.IntegrityError, match="append-only"):
        conn.execute("UPDATE notes SET text='x'")
    conn.close()


# ---------------------------------------------------------------- notes, consent, pseudonymity


def test_notes(pilot, cli, tmp_path):
    assert cli("--study", pilot, "note", "--participant", "P01", "participant asked for a break").code == 0
    assert cli("--study", pilot, "note", "--participant", "P01", "--slot", "1", "the cloth was replaced").code == 0
    assert cli("--study", pilot, "note", "--participant", "P01", "--slot", "9", "x").code == 2
    assert cli("--study", pilot, "note", "--participant", "P02", "x").code == 2  # not enrolled
    assert cli("--study", pilot, "note", "--participant", "P01", "  ").code == 2
    notes = read_csv(_export(cli, pilot, tmp_path / "e") / "notes.csv")
    assert [(n["slot"], n["text"]) for n in notes] == [("", "participant asked for a break"), ("1", "the cloth was replaced")]


@pytest.fixture
def consent_study(tmp_path, cli):
    """A pilot study whose protocol requires consent; P01 enrolled without it."""
    proto = tmp_path / "consent.yaml"
    proto.write_text(edit(PILOT_PROTOCOL.read_text(), "required: false", "required: true"))
    root = tmp_path / "s"
    assert cli("study", "init", root, "--protocol", proto, "--seed", "1").code == 0
    assert cli("--study", root, "participant", "add", "P01", *GOOD_ENROLLMENT, "--no-prompt").code == 0
    return root


def test_consent_required_refuses_trials_until_recorded(consent_study, cli):
    root = consent_study
    r = cli("--study", root, "calibrate", "--participant", "P01", "--effector", "skingrip", "--auto")
    assert r.code == 2 and "participant consent P01" in r.err and db_rows(root, "SELECT COUNT(*) FROM calibrations")[0][0] == 0
    r = cli("--study", root, "run-trial", "--participant", "P01", "--auto", "--no-images")
    assert r.code == 2 and "consent" in r.err and db_rows(root, "SELECT COUNT(*) FROM attempts")[0][0] == 0
    assert cli("--study", root, "participant", "consent", "P01", "--date", "2026-13-01").code == 2
    # not the protocol's form
    assert cli("--study", root, "participant", "consent", "P01", "--date", "2026-01-02", "--form", "v0.9").code == 2
    assert cli("--study", root, "participant", "consent", "P01", "--date", "2999-01-01").code == 2  # in the future
    r = cli("--study", root, "participant", "consent", "P01", "--date", "2026-01-02")
    assert r.code == 0, r.output
    assert db_rows(root, "SELECT consent_date, consent_form FROM participants") == [("2026-01-02", "v1.0")]
    assert cli("--study", root, "participant", "consent", "P01", "--date", "2026-01-03").code == 2  # recorded once
    assert cli("--study", root, "calibrate", "--participant", "P01", "--effector", "skingrip", "--auto").code == 0


@pytest.mark.parametrize("text", [
    "Spoke with Mrs Jones about the cloth", "call 555-123-4567 if needed", "her e-mail is anna.b@example.org",
    "the participant, Anna Becker, asked for a break", "Dr Smith was present", "+44 20 7946 0958",
])
def test_identifying_text_is_flagged(text):
    assert identifying_hints(text)


@pytest.mark.parametrize("text", [
    "Participant asked for a break", "Cloth replaced at 10:42 after slot 3", "Washcloth slipped. Sensor 7 read high",
    "the SkinGrip felt warm", "consent form v2.1 signed on 2026-01-05", "diameters 6.2, 7.0, 7.8", "", None,
    "Slot 2 repeated. Operator reattached the tool",
])
def test_ordinary_text_is_not_flagged(text):
    assert identifying_hints(text) == []


def test_identifying_free_text_is_refused_without_a_terminal_unless_confirmed(pilot, cli):
    r = cli("--study", pilot, "note", "--participant", "P01", "Spoke with Mrs Jones, her daughter")
    assert r.code == 2 and "a name (Mrs Jones)" in r.err and "--yes" in r.err
    assert db_rows(pilot, "SELECT COUNT(*) FROM notes")[0][0] == 0
    r = cli("--study", pilot, "run-trial", "--participant", "P01", "--slot", "1", "--auto", "--no-images",
            "--reason", "asked by jane.doe@example.org")
    assert r.code == 2 and "e-mail" in r.err and db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0] == 1
    r = cli("--study", pilot, "note", "--participant", "P01", "Spoke with Mrs Jones, her daughter", "--yes")
    assert r.code == 0 and "warning" in r.err
    assert db_rows(pilot, "SELECT COUNT(*) FROM notes")[0][0] == 1


def test_session_refuses_a_participant_without_the_consent_the_protocol_requires(consent_study, cli):
    root = consent_study
    r = cli("--study", root, "session", "--participant", "P01", "--auto")
    assert r.code == 2 and "no recorded consent" in r.err and "participant consent P01 --date" in r.err
    assert db_rows(root, "SELECT COUNT(*) FROM calibrations")[0][0] == 0 and db_rows(root, "SELECT COUNT(*) FROM attempts")[0][0] == 0


def _spawn_trial(root, *args):
    import os
    import sys


    return Terminal(sys.executable, ["-m", "skingrip_cli", "--study", str(root), "run-trial", "--participant", "P01", *args],
                         encoding="utf-8", timeout=60, dimensions=(40, 120), env=os.environ | {"COLUMNS": "120"})


def test_the_reason_for_a_deviation_is_asked_at_a_terminal(pilot):
    import pexpect

    child = _spawn_trial(pilot, "--slot", "1", "--fast", "--no-images", "--no-questionnaire")
    child.expect_exact("Protocol deviation: P01 slot 1 already completed (attempt 1).")
    child.expect_exact("Reason (recorded; Enter gives none and stops): ")
    child.sendline("")  # no reason: nothing runs
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2 and db_rows(pilot, "SELECT COUNT(*) FROM attempts")[0][0] == 1
    child = _spawn_trial(pilot, "--slot", "1", "--fast", "--no-images", "--no-questionnaire")
    child.expect_exact("Reason (recorded; Enter gives none and stops): ")
    child.sendline("the washcloth slipped off")
    child.expect("Slot 1 attempt 2 completed")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert db_rows(pilot, "SELECT kind, attempt, reason FROM deviations") == [("repeat_completed_slot", 2, "the washcloth slipped off")]


def test_stored_measurements_are_amended_never_replaced(pilot):
    from skingrip_cli.errors import StudyError
    from skingrip_cli.study import participants as P
    from skingrip_cli.study.study import open_study

    with open_study(pilot) as s:
        with pytest.raises(StudyError, match="already measured.*participant amend P01 --arm-length"):
            P.record_measurement(s, "P01", P.LimbMeasurement("arm", 40.0, (6.0, 7.0, 8.0, 9.0, 10.0)))
    assert db_rows(pilot, "SELECT length_cm FROM limb_measurements WHERE limb='arm'") == [(49.4,)]


def test_a_study_of_the_previous_schema_is_upgraded_in_place(tmp_path):
    import sqlite3

    from skingrip_cli.study.schema import MIGRATIONS
    from skingrip_cli.study.store import _statements, connect

    path = tmp_path / "old.sqlite"
    old = sqlite3.connect(path, isolation_level=None)
    for script in MIGRATIONS[:4]:  # the schema before the records
        for statement in _statements(script):
            old.execute(statement)
    old.execute("PRAGMA user_version=4")
    old.execute("INSERT INTO participants (id, enrolled_at) VALUES ('P01', '2026-01-01')")
    old.close()
    conn = connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS)
    assert tuple(conn.execute("SELECT id, consent_date FROM participants").fetchone()) == ("P01", None)
    for table in ("notes", "amendments", "deviations"):
        assert conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0] == 0
    conn.close()
