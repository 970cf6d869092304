"""The SQLite study store (WAL): open, migrate, and commit each write as it happens."""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TypeVar, overload

from skingrip_cli.errors import StudyError, disk_trouble
from skingrip_cli.study.schema import MIGRATIONS, SCHEMA_VERSION


def now() -> str:
    """UTC timestamp, ISO 8601 with milliseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def inserted_id(cur: sqlite3.Cursor) -> int:
    """The rowid of the row ``cur``'s INSERT made (sqlite3's ``lastrowid``, None only for a
    cursor that has inserted nothing)."""
    row_id = cur.lastrowid
    assert row_id is not None, "inserted_id of a cursor that inserted no row"
    return row_id


_Connection = TypeVar("_Connection", bound=sqlite3.Connection)


@overload
def connect(path: str | Path, *, durable: bool = True, scratch: bool = False) -> sqlite3.Connection: ...
@overload
def connect(path: str | Path, *, durable: bool = True, scratch: bool = False, factory: type[_Connection]) -> _Connection: ...
def connect(path: str | Path, *, durable: bool = True, scratch: bool = False, factory: Any = sqlite3.Connection) -> Any:
    """Open the study database in WAL mode and bring its schema up to date.

    Every statement runs in autocommit unless wrapped in ``with conn:`` (one transaction).
    ``durable`` uses synchronous=FULL (each commit survives power loss, for hardware studies);
    otherwise NORMAL, which in WAL mode still survives a killed process. ``scratch`` (a
    throw-away copy, see :class:`~skingrip_cli.study.study.Study`) uses OFF: no commit waits for
    the disk, and a crash may leave the database damaged, which nobody minds of a copy.
    """
    conn = sqlite3.connect(str(path), timeout=10.0, isolation_level=None, check_same_thread=False,
                           factory=factory)
    conn.row_factory = sqlite3.Row
    try:
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute(f"PRAGMA synchronous={'OFF' if scratch else 'FULL' if durable else 'NORMAL'}")
        conn.execute("PRAGMA foreign_keys=ON")
        migrate(conn)
    except sqlite3.DatabaseError as exc:  # not a database, or damaged
        conn.close()
        raise StudyError(f"{path}: cannot open the study database: {exc}") from None
    except BaseException:
        conn.close()
        raise
    return conn


def migrate(conn: sqlite3.Connection) -> int:
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > SCHEMA_VERSION:
        raise StudyError(
            f"this study was written by a newer skingrip (schema {version}, this tool knows {SCHEMA_VERSION}); upgrade skingrip"
        )
    for v in range(version, SCHEMA_VERSION):
        conn.execute("BEGIN IMMEDIATE")
        try:
            for statement in _statements(MIGRATIONS[v]):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version={v + 1}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
    return SCHEMA_VERSION


def _statements(script: str) -> list[str]:
    out, buf = [], []
    for line in script.splitlines(keepends=True):
        buf.append(line)
        chunk = "".join(buf)
        if sqlite3.complete_statement(chunk):
            if chunk.strip():
                out.append(chunk)
            buf = []
    return out


WAL_AUTOCHECKPOINT_PAGES = 1000
"""SQLite's default: a commit that leaves the WAL this many pages long checkpoints it."""

CHECKPOINT_EVERY_S = 1.0
"""How often :func:`checkpoints_aside` checkpoints the WAL while a real-time loop writes."""


@contextmanager
def checkpoints_aside(conn: sqlite3.Connection, path: str | Path, every_s: float = CHECKPOINT_EVERY_S) -> Iterator[list[int]]:
    """While a real-time loop commits a tick at a time on ``conn``: ``conn`` never checkpoints
    the WAL itself, a thread of its own does, on a connection of its own, every ``every_s``.

    A commit that crosses SQLite's autocheckpoint threshold copies the WAL into the database and
    syncs it before it returns (measured on the emulated rig: 12-23 ms, once every ~1000 ticks,
    longer than a 100 Hz period). A ``PASSIVE`` checkpoint from another connection does the same
    work without holding up the writer (sqlite3 releases the interpreter while it runs). What is
    committed, and when, is unchanged: each tick is on disk in the WAL when its commit returns,
    and a killed process's WAL is recovered by the next connection. Yields the list of the
    checkpoints' busy flags (one per checkpoint made). Afterwards ``conn`` checkpoints as
    before."""
    conn.execute("PRAGMA wal_autocheckpoint=0")
    done = threading.Event()
    made: list[int] = []

    def checkpoint() -> None:
        aside = sqlite3.connect(str(path), timeout=every_s, isolation_level=None, check_same_thread=False)
        try:
            while not done.wait(every_s):
                try:
                    made.append(aside.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()[0])
                except sqlite3.OperationalError as exc:  # a full disk: the ticks stay in the WAL; try again later
                    if disk_trouble(exc) is None:
                        raise
        finally:
            aside.close()

    thread = threading.Thread(target=checkpoint, name="wal-checkpoint", daemon=True)
    thread.start()
    try:
        yield made
    finally:
        done.set()
        thread.join()
        conn.execute(f"PRAGMA wal_autocheckpoint={WAL_AUTOCHECKPOINT_PAGES}")
