"""Crash-safe recording: a real-time trial killed with SIGKILL loses at most the tick in flight,
the database stays intact, the next command sees the attempt as interrupted, and the slot runs
again as a new attempt."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import time

from safety_support import attempts, make_study, ro, skingrip_cmd, spawn, status_json
from skingrip_cli.study import lock

KILL_AFTER = 15  # samples (1.5 s of a 10 Hz trial)


def _count(root, attempt_id):
    try:
        with ro(root) as c:
            return c.execute("SELECT COUNT(*) FROM samples WHERE attempt_id=?", (attempt_id,)).fetchone()[0]
    except sqlite3.OperationalError:  # the writer is checkpointing; look again
        return 0


def test_sigkill_mid_trial_loses_at_most_the_tick_in_flight(tmp_path):
    root = make_study(tmp_path / "study")
    p = spawn("--study", root, "run-trial", "--participant", "P01", "--next", "--realtime")
    seen = 0
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and p.poll() is None:
            rows = attempts(root)
            if rows:
                seen = _count(root, rows[0]["id"])
                if seen >= KILL_AFTER:
                    break
            time.sleep(0.02)
        else:
            raise AssertionError(f"the trial never reached {KILL_AFTER} samples: {p.communicate(timeout=5)}")
        p.send_signal(signal.SIGKILL)  # no handler, no finally, no safe stop: the process is gone
    finally:
        p.wait(timeout=30)
    assert p.returncode == -signal.SIGKILL

    with ro(root) as c:
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        [att] = [dict(r) for r in c.execute("SELECT * FROM attempts")]
        ticks = [r[0] for r in c.execute("SELECT tick FROM samples WHERE attempt_id=? ORDER BY tick", (att["id"],))]
        times = [r[0] for r in c.execute("SELECT t_s FROM samples WHERE attempt_id=? ORDER BY tick", (att["id"],))]
    assert att["status"] == "running" and att["pid"] == p.pid  # nobody could record the end
    k = len(ticks)
    assert ticks == list(range(1, k + 1))  # contiguous: nothing lost in the middle
    assert k >= seen >= KILL_AFTER  # every tick committed before the kill survived it
    assert [round(t, 6) for t in times] == [round(0.1 * i, 6) for i in range(k)]  # and in step with trial time
    assert lock.is_free(root) is True  # the kernel released the dead process's lock

    # the next command sees the interrupted trial
    doc = status_json(root)
    slot = next(s for s in doc["participants"][0]["slots"] if s["slot"] == att["slot"])
    assert slot["state"] == "interrupted" and slot["attempts"] == 1
    assert slot["last_abort_reason"] == "process ended during the trial"
    assert doc["slot_counts"]["interrupted"] == 1
    # and the slot runs again as attempt 2, which completes
    r = subprocess.run(skingrip_cmd("--study", root, "run-trial", "--participant", "P01", "--next"), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"Slot {att['slot']} attempt 2 completed" in r.stdout
    assert [(a["attempt"], a["status"]) for a in attempts(root, att["slot"])] == [(1, "interrupted"), (2, "completed")]
    with ro(root) as c:
        assert c.execute("SELECT COUNT(*) FROM samples WHERE attempt_id=?", (att["id"],)).fetchone()[0] == k  # kept


def test_a_dead_trial_whose_pid_was_reused_is_still_seen_as_interrupted(tmp_path):
    """The lock, not the pid, tells whether a trial runs: a 'running' attempt of a pid that is
    alive again (reused) is interrupted when nobody holds the study's trial lock."""
    import os

    from skingrip_cli.study import attempts as A
    from skingrip_cli.study.study import open_study

    root = make_study(tmp_path / "study")
    with open_study(root) as study:
        aid, _ = A.start_attempt(study, "P01", 1, None)
        study.conn.execute("UPDATE attempts SET pid=? WHERE id=?", (os.getppid(), aid))  # a live pid on this host
        with lock.trial_lock(root):
            assert A.mark_interrupted(study) == []  # a trial runs (we hold the lock): leave live pids alone
        assert [r["id"] for r in A.mark_interrupted(study)] == [aid]
        assert A.attempt(study, aid)["status"] == "interrupted"
