"""The export: every table with its sidecar, samples per attempt, dataset_description, the
refusals, atomicity, and the parquet path (with and without pyarrow)."""

from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from helpers_fakestudy import make_fake_study, read_csv, shared_export
from skingrip_cli.cli.app import main
from skingrip_cli.errors import UsageError
from skingrip_cli.export import export_study
from skingrip_cli.study.study import open_study

TABLES = ["participants", "trials", "likert", "preferences", "calibrations", "registrations", "events", "cleaning_scores", "images",
          "masks", "withdrawals", "incidents", "amendments", "deviations", "notes"]


@pytest.fixture(scope="module")
def shared():
    return shared_export(plots=True)


def db(fake, sql, *args):
    conn = sqlite3.connect(fake.root / "study.sqlite")
    try:
        return conn.execute(sql, args).fetchall()
    finally:
        conn.close()


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_every_table_has_a_sidecar_describing_every_column(shared):
    fake, out = shared
    for name in TABLES:
        rows = read_csv(out / f"{name}.csv")
        side = json.loads((out / f"{name}.json").read_text())
        header = list(rows[0].keys()) if rows else (out / f"{name}.csv").read_text().splitlines()[0].split(",")
        assert side["Columns"] == header, name
        for col in header:
            assert side[col]["Description"], (name, col)
    lk = json.loads((out / "likert.json").read_text())
    assert lk["response"]["Levels"]["1"] == "Strongly Disagree" and lk["response"]["Levels"]["7"] == "Strongly Agree"
    assert "I felt safe" in lk["item"]["Levels"]["safety"]
    tr = json.loads((out / "trials.json").read_text())
    assert tr["cleaning_top"]["Units"] == "%" and tr["duration_s"]["Units"] == "s"
    assert json.loads((out / "participants.json").read_text())["arm_diameter_mean_cm"]["Units"] == "cm"


def test_dataset_description(shared):
    fake, out = shared
    d = json.loads((out / "dataset_description.json").read_text())
    with open_study(fake.root) as s:
        assert d["Protocol"]["SHA256"] == s.protocol_sha256 and d["Protocol"]["Name"] == s.protocol.name
        assert d["Seed"] == s.seed and d["Rig"] == "sim" and d["Rehearsal"] is True
    from skingrip_cli import __version__

    assert d["ToolVersion"] == __version__ and d["ExportedAt"]
    assert set(d["Tables"]) == set(TABLES)


def test_participants_with_limbs(shared):
    fake, out = shared
    rows = read_csv(out / "participants.csv")
    assert [r["participant"] for r in rows] == [f"P{n:02d}" for n in range(1, 13)]
    for r in rows:
        d = [float(r[f"arm_diameter_{i}_cm"]) for i in range(1, 6)]
        assert math.isclose(float(r["arm_diameter_mean_cm"]), sum(d) / 5)
        assert float(r["leg_length_cm"]) > 0 and r["sex"] in ("female", "male")


def test_trials_one_row_per_attempt(shared):
    fake, out = shared
    trials = read_csv(out / "trials.csv")
    assert len(trials) == len(fake.attempts) == db(fake, "SELECT COUNT(*) FROM attempts")[0][0]
    assert {t["rehearsal"] for t in trials} == {"true"} and {t["rig"] for t in trials} == {"sim"}
    by = {(t["participant"], int(t["slot"]), int(t["attempt"])): t for t in trials}
    assert by[("P02", 3, 1)]["status"] == "aborted" and "tight_contact" in by[("P02", 3, 1)]["abort_reason"]
    assert by[("P02", 3, 1)]["counted"] == "false" and by[("P02", 3, 2)]["counted"] == "true"
    # repeated: the first completed attempt with answers counts, not the latest
    assert by[("P11", 8, 1)]["counted"] == "true" and by[("P11", 8, 2)]["counted"] == "false"
    assert by[("P11", 8, 1)]["counted_why"] == "first completed with answers" and by[("P11", 8, 2)]["counted_why"] == ""
    assert by[("P04", 1, 1)]["calibration_version"] in ("1", "2")
    for t in trials:
        assert int(t["n_samples"]) == next(a["ticks"] for a in fake.attempts
                                           if (a["participant"], a["slot"], a["attempt"])
                                           == (t["participant"], int(t["slot"]), int(t["attempt"])))


def test_cleaning_recomputed_from_scores_and_source_rule(shared):
    fake, out = shared
    scores = read_csv(out / "cleaning_scores.csv")
    assert {s["source"] for s in scores} == {"typed", "simulator"}
    for s in scores:  # percent = (A_b - A_a) / A_b * 100
        ab, aa = float(s["area_before"]), float(s["area_after"])
        assert math.isclose(float(s["percent"]), (ab - aa) / ab * 100, rel_tol=1e-9)
    by_attempt = {}
    for s in scores:
        by_attempt.setdefault((s["participant"], s["slot"], s["attempt"]), {}).setdefault(s["source"], {})[s["view"]] = float(s["percent"])
    for t in read_csv(out / "trials.csv"):  # per view: typed over simulator
        srcs = by_attempt.get((t["participant"], t["slot"], t["attempt"]), {})
        vals, used = [], []
        for v in ("top", "side", "bottom"):
            expected = "typed" if v in srcs.get("typed", {}) else ("simulator" if v in srcs.get("simulator", {}) else "")
            assert t[f"cleaning_{v}_source"] == expected, (t, v)
            got = t[f"cleaning_{v}"]
            want = srcs.get(expected, {}).get(v)
            assert (got == "" and want is None) or math.isclose(float(got), want), (t, v)
            if want is not None:
                vals.append(want)
                used.append(expected)
        assert t["cleaning_source"] == " ".join(x for x in ("typed", "simulator") if x in used)
        if len(vals) == 3:  # the all-views mean needs every view
            assert math.isclose(float(t["cleaning_mean"]), sum(vals) / len(vals)) and t["cleaning_complete"] == "true"
        else:
            assert t["cleaning_mean"] == "" and t["cleaning_complete"] == "false"
    p06 = next(t for t in read_csv(out / "trials.csv") if t["participant"] == "P06" and t["slot"] == "1")
    assert p06["cleaning_top_source"] == "typed" and p06["cleaning_side_source"] == "simulator"
    assert p06["cleaning_source"] == "typed simulator" and p06["cleaning_sources_available"] == "typed simulator"


def test_likert_long_with_explicit_skips(shared):
    fake, out = shared
    rows = read_csv(out / "likert.csv")
    assert len(rows) == db(fake, "SELECT COUNT(*) FROM likert")[0][0]
    skipped = [r for r in rows if r["skipped"] == "true"]
    assert {(r["participant"], r["slot"], r["item"]) for r in skipped} == {("P03", "2", "comfort"), ("P07", "5", "reasonable_time")}
    assert all(r["response"] == "" for r in skipped)
    assert all(r["response"] in list("1234567") for r in rows if r["skipped"] == "false")
    assert {r["effector"] for r in rows} == {"skingrip", "baseline"} and {r["limb"] for r in rows} == {"arm", "leg"}


def test_preferences_one_column_per_reason(shared):
    fake, out = shared
    rows = read_csv(out / "preferences.csv")
    assert len(rows) == 12 and {r["preferred"] for r in rows} == {"skingrip"}
    assert sum(int(r["reason_larger_area"]) for r in rows) == 12
    assert sum(int(r["reason_more_comfortable"]) for r in rows) == 7
    assert sum(int(r["reason_safer"]) for r in rows) == 5
    assert next(r for r in rows if r["participant"] == "P03")["free_text"] == "the fingers hugged my arm"
    assert {k for k in rows[0] if k.startswith("reason_")} == {f"reason_{k}" for k in
            ("safer", "more_comfortable", "larger_area", "less_time", "durable", "fits_well", "pain_free", "looks_good")}


def test_calibrations_and_events(shared):
    fake, out = shared
    cal = read_csv(out / "calibrations.csv")
    assert len(cal) == 25
    sg = next(c for c in cal if c["effector"] == "skingrip")
    bl = next(c for c in cal if c["effector"] == "baseline")
    assert sg["threshold_s2"] == "0.7" and sg["threshold_s1_6"] != "" and sg["c_min_8"] != ""
    assert bl["threshold_r_6"] != "" and bl["c_min_7"] == "" and bl["threshold_s2"] == ""
    ev = read_csv(out / "events.csv")
    assert len(ev) == 3 * len(fake.attempts) and {e["kind"] for e in ev} == {"trial_start", "phase", "trial_end", "safety_stop"}
    assert all(e["slot"] and e["attempt"] for e in ev)
    # rehearsal is labelled everywhere
    assert {e["rehearsal"] for e in ev} == {"true"} and {c["rehearsal"] for c in cal} == {"true"}
    assert {c["rehearsal"] for c in read_csv(out / "cleaning_scores.csv")} == {"true"}
    assert {c["rehearsal"] for c in read_csv(out / "likert.csv")} == {"true"}


def test_samples_per_attempt_with_effector_columns(shared):
    fake, out = shared
    files = sorted((out / "samples").rglob("*_samples.csv"))
    assert len(files) == len(fake.attempts)
    with open_study(fake.root) as s:
        sha = s.protocol_sha256
    for a in fake.attempts:
        p = out / "samples" / a["participant"] / f"{a['participant']}_slot-{a['slot']}_attempt-{a['attempt']}_samples.csv"
        side = json.loads(p.with_suffix(".json").read_text())
        rows = read_csv(p)
        n = 8 if a["effector"] == "skingrip" else 6
        header = list(rows[0])
        assert [c for c in header if c.startswith("raw_")] == [f"raw_{i}" for i in range(1, n + 1)]
        assert [c for c in header if c.startswith("norm_")] == [f"norm_{i}" for i in range(1, n + 1)]
        assert ("motor_goal_left" in header) == (a["effector"] == "skingrip")
        assert len(rows) == a["ticks"] == side["RowCount"]
        assert all(r[f"norm_{n}"] != "" for r in rows)
        assert side["SamplingFrequency"] == 10.0 and side["ProtocolSHA256"] == sha and side["ElectrodeCount"] == n
        assert side["Columns"] == header and side["t_s"]["Units"] == "s" and side["norm_1"]["Units"].startswith("1")
        assert side["Rehearsal"] is True and side["Status"] == a["status"]
    # values are the database's, exactly
    a = fake.attempts[0]
    first = read_csv(out / "samples" / "P01" / f"P01_slot-{a['slot']}_attempt-{a['attempt']}_samples.csv")[5]
    (raw3, t_s), = db(fake, "SELECT raw_3, t_s FROM samples WHERE attempt_id=? AND tick=5", a["id"])
    assert float(first["raw_3"]) == raw3 and float(first["t_s"]) == t_s


def test_cli_export_and_refusals(tmp_path, capsys):
    fake = make_fake_study(tmp_path / "s", n_participants=2, ticks=10, slots_run=2)
    out = tmp_path / "exp"
    code, o, err = run(capsys, "--study", str(fake.root), "export", "--out", str(out), "--no-plots")
    assert code == 0, err
    assert "Exported to" in o and "rehearsal data" in o
    assert not (out / "summary" / "figures").exists()
    first = (out / "dataset_description.json").read_text()
    # a previous export of the same study is replaced whole
    (out / "stray.txt").write_text("x")
    code, o, err = run(capsys, "--study", str(fake.root), "export", "--out", str(out), "--no-plots")
    assert code == 0 and "replacing the previous export" in o and not (out / "stray.txt").exists()
    assert json.loads((out / "dataset_description.json").read_text())["Study"] == json.loads(first)["Study"]
    # anything else that is not empty is refused, untouched
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    code, o, err = run(capsys, "--study", str(fake.root), "export", "--out", str(other))
    assert code == 2 and "not empty" in err and (other / "notes.txt").read_text() == "keep me" and len(list(other.iterdir())) == 1
    # an export of another study is refused too
    fake2 = make_fake_study(tmp_path / "s2", n_participants=1, ticks=5, slots_run=1, seed=99)
    code, o, err = run(capsys, "--study", str(fake2.root), "export", "--out", str(out))
    assert code == 2 and "not a previous export of this study" in err
    # an empty directory is fine; a file is not
    empty = tmp_path / "empty"
    empty.mkdir()
    code, o, err = run(capsys, "--study", str(fake.root), "export", "--out", str(empty), "--no-plots")
    assert code == 0 and (empty / "trials.csv").exists()
    code, o, err = run(capsys, "--study", str(fake.root), "export", "--out", str(other / "notes.txt"))
    assert code == 2 and "not a directory" in err
    code, o, err = run(capsys, "--study", str(fake.root), "export", "--out", str(tmp_path / "x"), "--format", "xlsx")
    assert code == 2 and "csv or parquet" in err and not (tmp_path / "x").exists()


def test_export_is_atomic(tmp_path, monkeypatch):
    fake = make_fake_study(tmp_path / "s", n_participants=2, ticks=10, slots_run=2)
    import skingrip_cli.analysis.figures as F

    def boom(*a, **k):
        raise RuntimeError("disk full while drawing")

    monkeypatch.setattr(F, "render_all", boom)
    out = tmp_path / "deep" / "exp"
    with open_study(fake.root) as s:
        with pytest.raises(RuntimeError, match="disk full"):
            export_study(s, out, "csv", True)
    assert not out.exists() and not (tmp_path / "deep").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]
    # a previous export survives a failed re-export intact
    with open_study(fake.root) as s:
        export_study(s, out, "csv", False)
        before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
        with pytest.raises(RuntimeError):
            export_study(s, out, "csv", True)
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before
    assert sorted(p.name for p in out.parent.iterdir()) == ["exp"]


def test_export_interrupted_by_ctrl_c_leaves_nothing(tmp_path, monkeypatch):
    fake = make_fake_study(tmp_path / "s", n_participants=1, ticks=10, slots_run=3)
    import skingrip_cli.export.samples as SM

    calls = {"n": 0}
    real = SM.write_attempt_samples

    def interrupt(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    import skingrip_cli.export as E

    monkeypatch.setattr(E, "write_attempt_samples", interrupt)
    with open_study(fake.root) as s:
        with pytest.raises(KeyboardInterrupt):
            export_study(s, tmp_path / "exp", "csv", False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]


def test_parquet(tmp_path):
    """Round trip through pyarrow when it is installed; without it, the clear refusal."""
    fake = make_fake_study(tmp_path / "s", n_participants=2, ticks=12, slots_run=3)
    out = tmp_path / "pq"
    try:
        import pyarrow.parquet as pq
    except ImportError:
        with open_study(fake.root) as s, pytest.raises(UsageError, match=r"pip install skingrip-cli\[parquet\]"):
            export_study(s, out, "parquet", False)
        assert not out.exists()
        return
    with open_study(fake.root) as s:
        export_study(s, out, "parquet", False)
        csv_out = tmp_path / "csv"
        export_study(s, csv_out, "csv", False)
    for name in TABLES:
        t = pq.read_table(out / f"{name}.parquet")
        rows = read_csv(csv_out / f"{name}.csv")
        assert t.num_rows == len(rows) and t.column_names == (list(rows[0]) if rows else t.column_names)
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert trials[0]["rehearsal"] is True and isinstance(trials[0]["slot"], int)
    assert str(pq.read_table(out / "likert.parquet").schema.field("response").type) == "int64"
    a = fake.attempts[0]
    st = pq.read_table(out / "samples" / "P01" / f"P01_slot-{a['slot']}_attempt-{a['attempt']}_samples.parquet")
    (raw1,), = db(fake, "SELECT raw_1 FROM samples WHERE attempt_id=? AND tick=3", a["id"])
    assert st.num_rows == a["ticks"] and st.column("raw_1")[3].as_py() == raw1
    assert json.loads((out / "dataset_description.json").read_text())["Format"] == "parquet"


BLOCK_PYARROW = r"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "pyarrow" or name.startswith("pyarrow."):
            raise ImportError("No module named 'pyarrow' (blocked by the test)")
        return None
sys.meta_path.insert(0, Block())
from skingrip_cli.cli.app import main
main(sys.argv[1:])
"""


def test_parquet_without_pyarrow_says_how_to_install(tmp_path):
    fake = make_fake_study(tmp_path / "s", n_participants=1, ticks=5, slots_run=1)
    out = tmp_path / "pq"
    p = subprocess.run([sys.executable, "-c", BLOCK_PYARROW, "--study", str(fake.root), "export", "--out", str(out), "--format", "parquet"],
                       capture_output=True, text=True, timeout=60, env=os.environ | {"PYTHONPATH": str(Path(__file__).parents[1])})
    assert p.returncode == 2, p.stderr
    assert "pip install skingrip-cli[parquet]" in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.count("\n") == 1
    assert not out.exists() and sorted(x.name for x in tmp_path.iterdir()) == ["s"]


def test_a_partly_scored_trial_is_incomplete_and_left_out_of_the_all_views_mean(tmp_path):
    """Issue: a slot typed on top and side only got a 2-view mean beside 3-view ones."""
    from skingrip_cli.study.scores import record_score

    fake = make_fake_study(tmp_path / "fake", n_participants=1, ticks=5, slots_run=2)
    with open_study(fake.root) as s:
        s.conn.execute("DELETE FROM cleaning_scores WHERE participant='P01' AND slot=1")
        s.conn.commit()
        record_score(s, "P01", 1, None, "top", 1000, 100)
        record_score(s, "P01", 1, None, "side", 1000, 120)
        export_study(s, tmp_path / "out", plots=False)
    t = next(r for r in read_csv(tmp_path / "out" / "trials.csv")
             if r["participant"] == "P01" and r["slot"] == "1" and r["counted"] == "true")
    assert (t["cleaning_top"], t["cleaning_side"], t["cleaning_bottom"]) == ("90.0", "88.0", "")
    assert t["cleaning_mean"] == "" and t["cleaning_complete"] == "false"
    summary = json.loads((tmp_path / "out" / "summary" / "summary.json").read_text())
    assert summary["cleaning"]["by_view"][t["effector"]][t["limb"]]["incomplete_trials"] >= 1
    assert "without a score for every view" in (tmp_path / "out" / "summary" / "summary.md").read_text()
