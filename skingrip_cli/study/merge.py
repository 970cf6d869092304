"""Merging a copy of a study, in which more was recorded, back into the study (issue 16: the
demo's participants in parallel processes).

The copy was taken from the study at a moment (the *template*); since then the study and the copy
have each gained rows of their own (other participants in the study, one participant in the
copy). :func:`merge_copy` inserts the copy's new rows into the study, table by table in
foreign-key order, giving rows with an integer ``id`` the next ids the study would have given
them (and every reference to them the same shift), updates rows both have whose content the copy
changed, and moves over the files it added (images, masks, ...). Merging participant copies in
participant order reproduces the study a serial run would have built, id for id. The study's own
audit log records the merge as the running command's changes; the copy's log is not merged.
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

from skingrip_cli.study import audit
from skingrip_cli.study.study import DB_FILE, STUDY_FILE

STUDY_FILES = (STUDY_FILE, DB_FILE, f"{DB_FILE}-wal", f"{DB_FILE}-shm")  # the study's own, not moved over


def _id_tables(conn: sqlite3.Connection) -> set[str]:
    out = set()
    for t in audit.data_tables(conn):
        info = conn.execute(f'PRAGMA table_info("{t}")').fetchall()
        pk = [r for r in info if r[5]]
        if len(pk) == 1 and pk[0][1] == "id" and pk[0][2].upper() == "INTEGER":
            out.add(t)
    return out


def _references(conn: sqlite3.Connection, table: str) -> dict[str, str]:
    """column -> the id table it references (single-column references to ``id`` only)."""
    return {r[3]: r[2] for r in conn.execute(f'PRAGMA foreign_key_list("{table}")') if r[4] in ("id", None)}


def _order(conn: sqlite3.Connection, tables: list[str]) -> list[str]:
    """Tables with the ones they reference first."""
    done: list[str] = []

    def visit(t, seen=()):
        if t in done or t in seen:
            return
        for ref in _references(conn, t).values():
            if ref in tables and ref != t:
                visit(ref, (*seen, t))
        done.append(t)

    for t in tables:
        visit(t)
    return done


def max_ids(conn: sqlite3.Connection) -> dict[str, int]:
    """The highest ``id`` of every id table (0 when empty)."""
    return {t: conn.execute(f'SELECT COALESCE(MAX(id), 0) FROM "{t}"').fetchone()[0] for t in sorted(_id_tables(conn))}


def _open_ro(root: Path) -> sqlite3.Connection:
    c = sqlite3.connect(f"file:{root / 'study.sqlite'}?mode=ro", uri=True)
    c.row_factory = sqlite3.Row
    return c


def merge_copy(conn: sqlite3.Connection, root: Path, copy_root: Path, template_root: Path) -> None:
    """Merge the study copy at ``copy_root``, taken from ``template_root``, into the study at
    ``root`` open on ``conn``."""
    src, base = _open_ro(copy_root), _open_ro(template_root)
    try:
        template_ids, now = max_ids(base), max_ids(conn)
        shift = {t: now[t] - template_ids.get(t, 0) for t in now}
        with conn:
            for table in _order(conn, audit.data_tables(conn)):
                _merge_table(conn, src, base, table, template_ids, shift)
    finally:
        src.close()
        base.close()
    _copy_files(root, copy_root)


def _merge_table(conn, src, base, table: str, template_ids: dict[str, int], shift: dict[str, int]) -> None:
    keys = audit.key_columns(conn, table)
    if keys == ["rowid"]:
        raise ValueError(f"cannot merge {table}: it has no primary key")
    refs = {c: t for c, t in _references(conn, table).items() if t in shift}
    cols = [r[1] for r in conn.execute(f'PRAGMA table_info("{table}")')]
    order = ", ".join(f'"{k}"' for k in keys)
    before = {tuple(r[k] for k in keys): tuple(r) for r in base.execute(f'SELECT * FROM "{table}"')}
    where = " AND ".join(f'"{k}" IS ?' for k in keys)
    inserts, updates = [], []
    for row in src.execute(f'SELECT * FROM "{table}" ORDER BY {order}'):
        key = tuple(row[k] for k in keys)
        if key in before:  # a row of the template: changed in the copy?
            if tuple(row) != before[key]:
                updates.append([row[c] for c in cols if c not in keys] + list(key))
            continue
        values = dict(row)
        for c, t in refs.items():
            if values.get(c) is not None and values[c] > template_ids.get(t, 0):
                values[c] += shift[t]
        if table in shift:
            values["id"] += shift[table]
        inserts.append([values[c] for c in cols])
    quoted = ", ".join(f'"{c}"' for c in cols)
    conn.executemany(f'INSERT INTO "{table}" ({quoted}) VALUES ({", ".join("?" * len(cols))})', inserts)
    if updates:
        sets = ", ".join(f'"{c}"=?' for c in cols if c not in keys)
        conn.executemany(f'UPDATE "{table}" SET {sets} WHERE {where}', updates)


def _copy_files(root: Path, copy_root: Path) -> None:
    for path in sorted(copy_root.rglob("*")):
        rel = path.relative_to(copy_root)
        if path.is_dir() or rel.as_posix() in STUDY_FILES or (root / rel).exists():
            continue
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.move(path, root / rel)  # the copy is thrown away after the merge
