"""A real-time loop's commits leave the WAL's checkpoints to a thread of their own (issue 17:
a commit that crossed SQLite's autocheckpoint threshold synced the database inside a tick,
12-23 ms at 100 Hz): ``store.checkpoints_aside``."""

from __future__ import annotations

import sqlite3
import time

from skingrip_cli.study import store


def _db(path):
    conn = sqlite3.connect(str(path), isolation_level=None, check_same_thread=False)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("CREATE TABLE t (i INTEGER PRIMARY KEY, blob TEXT)")
    return conn


def _burst(conn, n=400):
    for _ in range(n):  # one commit per row, as the ticks are
        conn.execute("INSERT INTO t (blob) VALUES (?)", ("x" * 4000,))


def _autocheckpoint(conn) -> int:
    return conn.execute("PRAGMA wal_autocheckpoint").fetchone()[0]


def _wal_after_two_bursts(tmp_path, aside: bool) -> int:
    db = tmp_path / f"{aside}.sqlite"
    conn = _db(db)
    try:
        if aside:
            with store.checkpoints_aside(conn, db, every_s=0.05) as made:
                _burst(conn)
                deadline = time.monotonic() + 10
                while not made and time.monotonic() < deadline:
                    time.sleep(0.01)
                assert made and made[-1] == 0, made  # a checkpoint ran, and was not kept from its work
                time.sleep(0.1)
                _burst(conn)
                assert _autocheckpoint(conn) == 0
            assert _autocheckpoint(conn) == store.WAL_AUTOCHECKPOINT_PAGES
        else:
            conn.execute("PRAGMA wal_autocheckpoint=0")
            _burst(conn)
            _burst(conn)
        assert conn.execute("SELECT count(*) FROM t").fetchone()[0] == 800
        return (db.parent / (db.name + "-wal")).stat().st_size
    finally:
        conn.close()


def test_the_wal_is_checkpointed_aside_while_the_writer_never_checkpoints(tmp_path):
    # with nobody checkpointing the WAL grows by each burst; checkpointed aside, the second
    # burst reuses the WAL from its start
    grown = _wal_after_two_bursts(tmp_path, aside=False)
    kept = _wal_after_two_bursts(tmp_path, aside=True)
    assert kept < 0.75 * grown, (kept, grown)


def test_checkpoints_aside_gives_the_writer_back_its_autocheckpoint_when_the_loop_raises(tmp_path):
    db = tmp_path / "x.sqlite"
    conn = _db(db)
    try:
        try:
            with store.checkpoints_aside(conn, db, every_s=0.05):
                raise RuntimeError("a trial's fault")
        except RuntimeError:
            pass
        assert _autocheckpoint(conn) == store.WAL_AUTOCHECKPOINT_PAGES
    finally:
        conn.close()


def _trial_autocheckpoint(tmp_path, realtime_run: bool) -> tuple[set[int], int]:
    from safety_support import FIRST, make_study, slot_of
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.trial import run_trial

    root = make_study(tmp_path / "s")
    slot = slot_of(root, "skingrip")
    study = open_study(root)
    seen: set[int] = set()

    def trace(event, data):
        if event == "store":
            seen.add(_autocheckpoint(study.conn))

    def observer(snap):
        if snap.tick >= 5:
            raise OperatorAbort("enough")

    try:
        r = run_trial(study, FIRST["skingrip"], slot, realtime=realtime_run, observer=observer, trace=trace)
        after = _autocheckpoint(study.conn)
    finally:
        study.close()
    assert r.status == "aborted" and r.ticks == 5
    return seen, after


def test_a_real_time_trial_commits_its_ticks_without_checkpointing_and_gives_it_back(tmp_path):
    seen, after = _trial_autocheckpoint(tmp_path, True)
    assert seen == {0} and after == store.WAL_AUTOCHECKPOINT_PAGES


def test_a_fast_trial_checkpoints_as_sqlite_does(tmp_path):
    seen, after = _trial_autocheckpoint(tmp_path, False)
    assert seen == {store.WAL_AUTOCHECKPOINT_PAGES} and after == store.WAL_AUTOCHECKPOINT_PAGES
