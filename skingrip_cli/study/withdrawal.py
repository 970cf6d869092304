"""A participant's withdrawal from the study (``skingrip participant withdraw``).

The remaining slots are cancelled (the schedule keeps them, marked ``cancelled_at``: the schedule
is the randomization record, and the ID was allocated), so nothing is "next" any more and trials,
calibrations, registrations and sessions of the participant are refused. Their data is kept by
default (export and status show the withdrawal; the analysis leaves them out of its pairs). With
``delete_data`` every row of the participant in every table but the schedule is deleted, with
their image, mask and simulator files, in one transaction with SQLite's ``secure_delete`` on
(the deleted rows' bytes are overwritten, and the WAL is checkpointed and truncated after), leaving
only the tombstone: the ``withdrawals`` row (who, when, why, how many slots were done, how many rows
and files were deleted). Nothing here prints.
"""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from pathlib import Path

from skingrip_cli.errors import StudyError
from skingrip_cli.study.participants import Withdrawal, require_participant, withdrawal
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

KEPT_TABLES = ("schedule", "withdrawals")
"""Tables a withdrawal with --delete-data keeps: the allocation (its slots marked cancelled) and
the tombstone. An append-only log of the study's writes belongs here too."""
ROW_LINKS = (("attempt_id", "attempts"), ("image_id", "images"))
"""Columns that tie a row to a participant through another table (samples and events through
their attempt, masks through their image)."""


def _tables(conn) -> list[tuple[str, set[str]]]:
    """Every table with its columns; the tables tied through another one (ROW_LINKS) first, so
    their rows are deleted while the rows they are tied through still exist."""
    names = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table' AND name NOT LIKE 'sqlite_%' ORDER BY name")]
    tables = [(n, {c[1] for c in conn.execute(f'PRAGMA table_info("{n}")')}) for n in names]
    return sorted(tables, key=lambda t: not any(col in t[1] for col, _ in ROW_LINKS))


def participant_where(table: str, columns: set[str]) -> str | None:
    """The WHERE clause (one ``?``: the participant) selecting a table's rows of one participant,
    or None for a table that holds none."""
    if table == "participants":
        return "id = ?"
    parts = ["participant = ?"] if "participant" in columns else []
    parts += [f"{col} IN (SELECT id FROM {parent} WHERE participant = ?)" for col, parent in ROW_LINKS if col in columns]
    if not parts:
        return None
    return " OR ".join(f"({p})" for p in parts)


def _participant_tables(conn, pid: str):
    """(table, WHERE clause, its parameters) of every table holding rows of ``pid``, but the kept ones."""
    for table, cols in _tables(conn):
        where = participant_where(table, cols)
        if where is not None and table not in KEPT_TABLES:
            yield table, where, (pid,) * where.count("?")


def participant_rows(conn, pid: str) -> dict[str, int]:
    """How many rows of each table (but the kept ones) belong to ``pid``: what --delete-data deletes."""
    counts = {t: conn.execute(f'SELECT COUNT(*) FROM "{t}" WHERE {where}', params).fetchone()[0]
              for t, where, params in _participant_tables(conn, pid)}
    return {t: n for t, n in counts.items() if n}


def participant_dirs(study: Study, pid: str) -> list[Path]:
    """The directories of the study holding only ``pid``'s files (images, masks, the simulator's cream)."""
    from skingrip_cli.study.images import IMAGES_DIR, MASKS_DIR, SIM_CREAM_DIR

    return [study.root / d / pid for d in (IMAGES_DIR, MASKS_DIR, SIM_CREAM_DIR)]


def _files(study: Study, pid: str) -> list[Path]:
    conn = study.conn
    rel = [r[0] for r in conn.execute("SELECT path FROM images WHERE participant=?", (pid,))]
    rel += [r[0] for r in conn.execute("SELECT m.path FROM masks m JOIN images i ON i.id = m.image_id WHERE i.participant=?", (pid,))]
    files = {study.root / r for r in rel}
    for d in participant_dirs(study, pid):
        if d.is_dir():
            files.update(p for p in d.rglob("*") if p.is_file())
    return sorted(files)


def withdraw(study: Study, pid: str, reason: str, *, delete_data: bool = False) -> Withdrawal:
    """Withdraw ``pid`` (see module doc), or delete the data of a participant who withdrew before
    with their data kept (``delete_data``; ``reason`` is then why it is deleted). Refuses a
    participant not enrolled, withdrawn already (without ``delete_data``) and an empty reason
    (exit 2, nothing written). Holds the study's trial lock: no trial of the study runs meanwhile."""
    from skingrip_cli.study.incidents import check_text
    from skingrip_cli.study.lock import trial_lock

    require_participant(study, pid)  # one whose data was deleted is no longer enrolled: refused here
    reason = check_text(reason, "--reason")
    earlier = withdrawal(study, pid)
    if earlier is not None and not delete_data:
        raise StudyError(f"participant {pid} has already withdrawn; nothing was changed (--delete-data deletes their data)")
    with trial_lock(study.root, f"participant withdraw {pid}"):
        return _withdraw_locked(study, pid, reason, delete_data, first=earlier is None)


@contextmanager
def _secure_delete(conn, on: bool):
    """SQLite's secure_delete for the deleting transaction: deleted content is overwritten with zeros."""
    if on:
        conn.execute("PRAGMA secure_delete=ON")
    try:
        yield
    finally:
        if on:
            conn.execute("PRAGMA secure_delete=OFF")


def _withdraw_locked(study: Study, pid: str, reason: str, delete_data: bool, *, first: bool) -> Withdrawal:
    import json

    conn = study.conn
    at = now()
    files = _files(study, pid) if delete_data else []
    with _secure_delete(conn, delete_data), conn:
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("PRAGMA defer_foreign_keys=ON")  # rows go table by table; the references hold again at commit
        if first:
            done = conn.execute("SELECT COUNT(DISTINCT slot) FROM attempts WHERE participant=? AND status='completed'",
                                (pid,)).fetchone()[0]
            cancelled = conn.execute("UPDATE schedule SET cancelled_at=? WHERE participant=? AND cancelled_at IS NULL AND slot NOT IN ("
                                     " SELECT slot FROM attempts WHERE participant=? AND status='completed')", (at, pid, pid)).rowcount
            conn.execute("INSERT INTO withdrawals (participant, withdrawn_at, reason, operator, slots_completed, slots_cancelled)"
                         " VALUES (?,?,?,?,?,?)", (pid, at, reason, study.operator, done, cancelled))
        if delete_data:  # the completed slots' data goes too: every slot is cancelled
            more = conn.execute("UPDATE schedule SET cancelled_at=? WHERE participant=? AND cancelled_at IS NULL", (at, pid)).rowcount
            deleted = _delete_rows(conn, pid) | {"files": len(files)}
            conn.execute("UPDATE withdrawals SET data_deleted=1, deleted=?, data_deleted_at=?, data_deleted_by=?, deletion_reason=?,"
                         " slots_cancelled=slots_cancelled+? WHERE participant=?",
                         (json.dumps(deleted, sort_keys=True), at, study.operator, reason, more, pid))
    if delete_data:
        _delete_files(study, pid, files)
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # the deleted rows' old pages leave the WAL too
    out = withdrawal(study, pid)
    assert out is not None  # written above
    return out


def _delete_rows(conn, pid: str) -> dict[str, int]:
    """Inside the caller's transaction: every row of ``pid`` in every table but the kept ones."""
    counts = {t: conn.execute(f'DELETE FROM "{t}" WHERE {where}', params).rowcount for t, where, params in _participant_tables(conn, pid)}
    return {t: n for t, n in counts.items() if n}


def _delete_files(study: Study, pid: str, files: list[Path]) -> None:
    """After the rows are gone: the files they named and the participant's directories."""
    for f in files:
        f.unlink(missing_ok=True)
    for d in participant_dirs(study, pid):
        shutil.rmtree(d, ignore_errors=True)


def withdrawals(study: Study) -> list[Withdrawal]:
    return [Withdrawal.from_row(r) for r in study.conn.execute("SELECT * FROM withdrawals ORDER BY participant")]
