"""Scratch studies (issue 16, speed): the throw-away copies the simulator and the demo run
participants in keep no audit log and write their samples in batches; a study that is kept still
commits every tick as it happens and logs every write."""

from __future__ import annotations

import shutil

import pytest

from conftest import db_rows
from safety_support import make_study, ro
from skingrip_cli.interfaces import Pose
from skingrip_cli.study import attempts as A
from skingrip_cli.study import audit
from skingrip_cli.study.study import TICK_BATCH, open_study
from skingrip_cli.study.verify import verify_study
from skingrip_cli.usecases.trial import run_trial, sample_row

POSE = Pose(0.2, 0.01, 0.0, 0.0, 0.0, 0.0)


def _row(tick: int) -> dict:
    return sample_row(tick, 0.1 * (tick - 1), 1, "cleaning", (500.0,) * 6, (0.5,) * 6, None, None, None, POSE)


def _samples(root, attempt_id: int) -> int:
    with ro(root) as c:
        return c.execute("SELECT COUNT(*) FROM samples WHERE attempt_id=?", (attempt_id,)).fetchone()[0]


def _journal_triggers(root) -> list[str]:
    with ro(root) as c:
        return [r[0] for r in c.execute("SELECT name FROM sqlite_master WHERE type='trigger'")
                if r[0].startswith(audit.TRIGGER_PREFIX)]


def test_a_kept_study_commits_every_tick_as_it_is_recorded(tmp_path):
    root = make_study(tmp_path / "study", calibrate=False)
    with open_study(root) as study:
        assert not study.scratch
        attempt_id, _ = A.start_attempt(study, "P01", 1, None)
        for tick in range(1, 4):
            A.record_sample(study, attempt_id, _row(tick))
            assert _samples(root, attempt_id) == tick  # another connection sees it at once
            assert study.conn.execute("PRAGMA synchronous").fetchone()[0] != 0  # not OFF
        journaled = study.conn.execute("SELECT COUNT(*) FROM audit_journal WHERE tbl='samples'").fetchone()[0]
        assert journaled == 3
    [(changes,)] = db_rows(root, "SELECT n_changes FROM audit WHERE kind='end' ORDER BY seq DESC LIMIT 1")
    assert changes == 4  # the attempt and its three samples
    assert verify_study(root).ok


def test_a_scratch_copy_keeps_no_log_and_writes_every_sample_in_batches(tmp_path):
    root = make_study(tmp_path / "study", calibrate=False)
    shutil.copytree(root, tmp_path / "copy")
    copy = tmp_path / "copy"
    log_before = db_rows(copy, "SELECT * FROM audit ORDER BY seq")
    with open_study(copy, scratch=True) as study:
        assert study.conn.execute("PRAGMA synchronous").fetchone()[0] == 0  # OFF: nobody waits for the disk
        assert _journal_triggers(copy) == []
        attempt_id, _ = A.start_attempt(study, "P01", 1, None)
        n = TICK_BATCH + 5
        for tick in range(1, n + 1):
            A.record_sample(study, attempt_id, _row(tick))
        assert _samples(copy, attempt_id) == TICK_BATCH  # one batch written, the rest held back
        A.finish_attempt(study, attempt_id, "completed", 0.1 * n)
        assert _samples(copy, attempt_id) == n  # all there by the attempt's end
        attempt_id2, _ = A.start_attempt(study, "P01", 2, None)
        A.record_sample(study, attempt_id2, _row(1))
    assert _samples(copy, attempt_id2) == 1  # and by the study's close
    assert [r[0] for r in db_rows(copy, f"SELECT tick FROM samples WHERE attempt_id={attempt_id} ORDER BY tick")] \
        == list(range(1, n + 1))
    assert db_rows(copy, "SELECT * FROM audit ORDER BY seq") == log_before  # no begin, no end
    assert db_rows(copy, "SELECT COUNT(*) FROM audit_journal") == [(0,)]
    # a copy opened as scratch cannot pass for a study: verify finds its log's triggers gone
    assert any("journal trigger" in f.what for f in verify_study(copy).findings)
    # the study it was copied from is untouched and still whole
    assert len(_journal_triggers(root)) > 0 and verify_study(root).ok


@pytest.mark.parametrize("effector", ["skingrip", "baseline"])
def test_a_trial_in_a_scratch_copy_records_what_it_records_in_the_study(tmp_path, effector):
    root = make_study(tmp_path / "study")
    shutil.copytree(root, tmp_path / "copy")
    slot = next(r[0] for r in db_rows(root, f"SELECT slot FROM schedule WHERE effector='{effector}' ORDER BY slot"))
    got = {}
    for name, scratch in (("study", False), ("copy", True)):
        with open_study(tmp_path / name, scratch=scratch) as study:
            study.operator = "tester"
            r = run_trial(study, "P01", slot, realtime=False)
            assert r.status == "completed"
            got[name] = (r.cleaning, r.duration_s, [tuple(s.values()) for s in A.read_samples(study, r.attempt_id)])
    assert got["copy"][2] and got["copy"] == got["study"]


@pytest.mark.sim_study
def test_the_demo_in_parallel_copies_gives_a_study_that_verifies_and_logs_the_merge(tmp_path):
    import json
    import os

    from skingrip_cli.usecases.demo import run_demo

    out = tmp_path / "demo"
    events = list(run_demo(out=out, participants=2, protocol="pilot", seed=5, workers=2))
    assert sum(1 for e in events if e.kind == "trial") == 8
    report = verify_study(out)
    assert report.ok, [f.message() for f in report.findings]
    assert report.rows_checked["samples"] == db_rows(out, "SELECT COUNT(*) FROM samples")[0][0] > 0
    # the demo's own command records what the copies added, samples and all, as its changes
    ends = db_rows(out, "SELECT changes FROM audit WHERE kind='end' AND changes IS NOT NULL ORDER BY seq")
    inserted = {}
    for (changes,) in ends:
        for table, n in json.loads(changes).items():
            inserted[table] = inserted.get(table, 0) + n["inserted"]
    for table in ("samples", "attempts", "participants", "calibrations", "likert"):
        assert inserted.get(table) == db_rows(out, f"SELECT COUNT(*) FROM {table}")[0][0] > 0, table
    # and only this process wrote the study's log: the copies' workers left none in it
    assert db_rows(out, "SELECT DISTINCT pid FROM audit") == [(os.getpid(),)]
