"""The study's audit log: who ran which command, and what it changed, in an append-only,
hash-chained table.

How it works (issue 13, the audit part):

- Journal triggers, generated for every table by :func:`ensure_triggers` (idempotent, run each
  time the tool opens a study, so tables added by later migrations get them too), write
  ``(table, key, op)`` into ``audit_journal`` on every INSERT, UPDATE and DELETE, whoever makes it
  (the tool or the sqlite3 shell). The key is the row's primary key as a JSON array.
- A command's first write (see :class:`AuditedConnection`) appends a ``begin`` row (time,
  operator, command and arguments, tool version, pid); closing the study appends an ``end`` row
  with what the journal collected: each changed row's key, op (insert, update, delete) and
  sha256 of its content go into ``audit_changes``, their digest into the end row, and the
  journal entries are cleared. A per-tick ``samples`` insert costs one journal insert in the
  trigger; all hashing happens when the command ends, off the trial's critical path.
- Every audit row's ``hash`` is sha256 over the previous row's hash and its own canonical content
  (:func:`chain_hash`), so changing or deleting a row breaks the chain from there on; triggers
  refuse UPDATE and DELETE on ``audit`` and ``audit_changes``.
- When the tool opens a study, a ``begin`` without ``end`` whose process is gone is closed by an
  ``interrupted`` row that takes the journal's entries; journal entries with no command open are
  changes made outside the tool: an ``outside`` row records them (and ``study verify`` reports
  them).

A scratch copy of a study (``Study.scratch``: the simulator's and the demo's throw-away copies in
a temporary directory) keeps no log: :func:`open_connection` drops its journal triggers and attaches
no session. What such a copy adds enters a real study only by :func:`~skingrip_cli.study.merge.merge_copy`,
as the merging command's own changes.

Known limit: the journal cannot tell apart two tool processes writing at the same time (say
``questionnaire`` in a second terminal during a trial); the first of them to end is credited with
both one's changes. Nothing is lost and ``study verify`` still holds; only the attribution blurs.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from skingrip_cli.errors import UsageError
from skingrip_cli.study.schema import AUDIT_VERSION

GENESIS = "0" * 64
LOG_TABLES = ("audit", "audit_changes", "audit_journal")  # the log's own tables are not journaled
TRIGGER_PREFIX = "audit_j_"
OPS = {"INSERT": "I", "UPDATE": "U", "DELETE": "D"}
APPEND_ONLY_TRIGGERS = ("audit_no_update", "audit_no_delete", "audit_changes_no_update", "audit_changes_no_delete")
OPERATOR_ENV = "SKINGRIP_OPERATOR"
OPERATOR_HELP = (f"who is running this command? Give --operator NAME (before or after the command) or set ${OPERATOR_ENV}; "
                 "nothing was written")
_WRITES = ("INSERT", "UPDATE", "DELETE", "REPLACE")


# ---------------------------------------------------------------- who runs the command


@dataclass
class Invocation:
    """The command being run, as the CLI parsed it; the library reads it through :func:`invocation`."""

    command: str
    arguments: list[str] = field(default_factory=list)
    operator: str | None = None  # --operator (the demo's own: "demo (simulated)")
    ask: Callable[[], str] | None = None  # asks at the terminal (None when stdin is no terminal)


_current: Invocation | None = None


def set_invocation(inv: Invocation | None) -> None:
    global _current
    _current = inv


def invocation() -> Invocation:
    """The command being run; called from a library user (not the CLI), its program and arguments."""
    global _current
    if _current is None:
        import sys

        _current = Invocation(command="(library) " + os.path.basename(sys.argv[0] or "python"), arguments=list(sys.argv[1:]))
    return _current


KEPT_OPTIONS = frozenset({
    "--study", "--participant", "--slot", "--attempt", "--effector", "--limb", "--view", "--when", "--out", "--format",
    "--protocol", "--rig", "--seed", "--participants", "--reviewer", "--operator", "--severity", "--category", "--port",
    "--label", "--inject", "--calibration", "--camera", "--capacitance-port", "--motor-port", "--robot", "--fleet",
})
"""Options whose values the log keeps: identifiers, places and settings. Every other value (a
participant's measurements, answers, scores, notes, reasons) stays in its own table only, so the
log never holds a copy of what a withdrawal with --delete-data deletes."""
REDACTED = "<given>"


def redact_arguments(args: list[str], commands: frozenset[str] = frozenset()) -> list[str]:
    """The command line as the log keeps it: the command's words (``commands``: the CLI's command
    and group names), option names, the values of :data:`KEPT_OPTIONS`, and positional arguments
    that look like an ID, a number or a path (``P01``, ``3``, ``out/x.png``); everything else is
    :data:`REDACTED`."""
    import re

    plain = re.compile(r"^[A-Za-z0-9_./:-]{1,100}$")
    out: list[str] = []
    value_of: str | None = None
    for a in args:
        if value_of is not None and a.startswith("-"):
            value_of = None  # the previous option was a flag
        if value_of is not None:
            out.append(a if value_of in KEPT_OPTIONS else REDACTED)
            value_of = None
        elif a.startswith("--") and "=" in a:
            name, _ = a.split("=", 1)
            out.append(a if name in KEPT_OPTIONS else f"{name}={REDACTED}")
        elif a.startswith("-") and len(a) > 1:
            out.append(a)
            value_of = a  # a flag's next word is taken as its value: at worst a positional is redacted
        elif a in commands:
            out.append(a)
        else:
            out.append(a if plain.match(a) and re.search(r"[0-9/.]", a) else REDACTED)
    return out


def check_operator(name: str) -> str:
    name = name.strip()
    if not name or len(name) > 80 or any(ch in name for ch in "\r\n\t"):
        raise UsageError("--operator takes a name or initials on one line (at most 80 characters)")
    return name


def given_operator() -> str | None:
    """--operator, else $SKINGRIP_OPERATOR; None if neither (never asks)."""
    name = invocation().operator or os.environ.get(OPERATOR_ENV)
    return check_operator(name) if name else None


def require_operator() -> str:
    """The operator, asked once at the terminal if nothing names one; refused (exit 2) otherwise."""
    name = given_operator()
    if name:
        return name
    inv = invocation()
    if inv.ask is not None:
        inv.operator = check_operator(inv.ask() or "")
        return inv.operator
    raise UsageError(OPERATOR_HELP)


# ---------------------------------------------------------------- rows and their hashes


def canonical(obj) -> str:
    return _CANONICAL.encode(obj)


def _bytes(v):
    if isinstance(v, (bytes, bytearray, memoryview)):
        return {"$bytes": bytes(v).hex()}
    raise TypeError(f"cannot hash a {type(v).__name__}")


# what json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_bytes) uses,
# made once: the end of a trial hashes every sample row
_CANONICAL = json.JSONEncoder(sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_bytes)


def row_hash(table: str, key: str, row: dict) -> str:
    """sha256 of a row's canonical content. NULL columns are left out, so a migration that adds a
    nullable column leaves existing rows' hashes as they were."""
    content = {k: v for k, v in row.items() if v is not None}
    return hashlib.sha256(canonical([table, key, content]).encode("utf-8")).hexdigest()


def chain_hash(prev_hash: str, content: dict) -> str:
    """An audit row's hash: sha256 over the previous row's hash and the row's own content."""
    return hashlib.sha256((prev_hash + "\n" + canonical(content)).encode("utf-8")).hexdigest()


def changes_digest(changes: list[dict]) -> str:
    rows = sorted([c["tbl"], c["key"], c["op"], c["row_sha256"]] for c in changes)
    return hashlib.sha256(canonical(rows).encode("utf-8")).hexdigest()


AUDIT_COLUMNS = ("seq", "kind", "at", "operator", "command", "arguments", "tool_version", "pid", "hostname",
                 "begin_seq", "outcome", "detail", "changes", "n_changes", "changes_sha256", "prev_hash")


def audit_content(row) -> dict:
    """What an audit row's hash covers: every column but the hash itself."""
    return {c: row[c] for c in AUDIT_COLUMNS}


# ---------------------------------------------------------------- tables, keys and triggers


def data_tables(conn: sqlite3.Connection) -> list[str]:
    rows = conn.execute("SELECT name FROM sqlite_master WHERE type='table' AND name NOT LIKE 'sqlite_%' ORDER BY name")
    return [r[0] for r in rows if r[0] not in LOG_TABLES]


def key_columns(conn: sqlite3.Connection, table: str) -> list[str]:
    """The primary key's columns in order, else rowid."""
    info = conn.execute(f'PRAGMA table_info("{table}")').fetchall()
    pk = sorted((r[5], r[1]) for r in info if r[5])
    return [name for _, name in pk] or ["rowid"]


def key_sql(columns: list[str], alias: str | None = None) -> str:
    pre = f"{alias}." if alias else ""
    return "json_array(" + ", ".join(f'{pre}"{c}"' if c != "rowid" else f"{pre}rowid" for c in columns) + ")"


def _trigger_sql(table: str, op: str, cols: list[str]) -> str:
    name = f"{TRIGGER_PREFIX}{table}_{op.lower()}"
    code = OPS[op]
    if op == "INSERT":
        body = f"INSERT INTO audit_journal (tbl, key, op) VALUES ('{table}', {key_sql(cols, 'NEW')}, '{code}');"
    elif op == "DELETE":
        body = f"INSERT INTO audit_journal (tbl, key, op) VALUES ('{table}', {key_sql(cols, 'OLD')}, '{code}');"
    else:  # an update may change the key: journal the old and the new one
        body = (f"INSERT INTO audit_journal (tbl, key, op) SELECT '{table}', k, '{code}' FROM "
                f"(SELECT {key_sql(cols, 'OLD')} AS k UNION SELECT {key_sql(cols, 'NEW')});")
    return f'CREATE TRIGGER IF NOT EXISTS "{name}" AFTER {op} ON "{table}" BEGIN {body} END'


def journal_triggers(conn: sqlite3.Connection) -> dict[str, list[str]]:
    """Trigger name -> [table, op] of every journal trigger the schema should have."""
    out = {}
    for table in data_tables(conn):
        for op in OPS:
            out[f"{TRIGGER_PREFIX}{table}_{op.lower()}"] = [table, op]
    return out


def ensure_triggers(conn: sqlite3.Connection) -> list[str]:
    """Create the journal triggers that are missing (every table, every op); returns their names."""
    if conn.execute("PRAGMA user_version").fetchone()[0] < AUDIT_VERSION:
        return []
    have = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='trigger'")}
    missing = {n: v for n, v in journal_triggers(conn).items() if n not in have}
    if not missing:
        return []
    conn.execute("BEGIN IMMEDIATE")
    try:
        for table, op in missing.values():
            conn.execute(_trigger_sql(table, op, key_columns(conn, table)))
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return sorted(missing)


def table_rows(conn: sqlite3.Connection, table: str, where: str = "", params=()):
    """(key, row dict) of a table's rows; ``where`` narrows them."""
    cols = key_columns(conn, table)
    cur = conn.cursor()
    cur.row_factory = None  # plain tuples: no sqlite3.Row per row
    cur.execute(f'SELECT {key_sql(cols)} AS "__key", * FROM "{table}" {where}', params)
    names = [d[0] for d in cur.description][1:]
    for r in cur:
        yield r[0], dict(zip(names, r[1:]))


# ---------------------------------------------------------------- appending to the chain


def _append(conn: sqlite3.Connection, kind: str, *, operator: str | None, command: str | None = None,
            arguments: list | None = None, begin_seq: int | None = None, outcome: str | None = None,
            detail: dict | None = None, changes: list[dict] | None = None, pid: int | None = None,
            hostname: str | None = None) -> int:
    """Append one row (and its changes) to the chain. The caller holds the write lock."""
    from skingrip_cli import __version__
    from skingrip_cli.study.store import now

    execute = sqlite3.Connection.execute  # the log's own writes are not the command's (see AuditedConnection)
    last = execute(conn, "SELECT seq, hash FROM audit ORDER BY seq DESC LIMIT 1").fetchone()
    seq, prev = (last[0] + 1, last[1]) if last else (1, GENESIS)
    changes = changes or []
    summary: dict = {}
    for c in changes:
        summary.setdefault(c["tbl"], {"inserted": 0, "updated": 0, "deleted": 0})[_VERB[c["op"]]] += 1
    row = {
        "seq": seq, "kind": kind, "at": now(), "operator": operator, "command": command,
        "arguments": canonical(arguments) if arguments is not None else None, "tool_version": __version__,
        "pid": os.getpid() if pid is None else pid, "hostname": hostname or socket.gethostname(),
        "begin_seq": begin_seq, "outcome": outcome, "detail": canonical(detail) if detail else None,
        "changes": canonical(summary) if changes else None, "n_changes": len(changes),
        "changes_sha256": changes_digest(changes) if changes else None, "prev_hash": prev,
    }
    execute(conn, f"INSERT INTO audit ({', '.join(AUDIT_COLUMNS)}, hash) VALUES ({', '.join('?' * (len(AUDIT_COLUMNS) + 1))})",
            (*row.values(), chain_hash(prev, row)))
    sqlite3.Connection.executemany(conn, "INSERT INTO audit_changes (audit_seq, tbl, key, op, row_sha256) VALUES (?,?,?,?,?)",
                                   [(seq, c["tbl"], c["key"], c["op"], c["row_sha256"]) for c in changes])
    return seq


_VERB = {"insert": "inserted", "update": "updated", "delete": "deleted"}


def _collect(conn: sqlite3.Connection, upto: int) -> list[dict]:
    """What the journal's entries up to id ``upto`` changed: per row its op and content hash."""
    changes = []
    tables = [r[0] for r in conn.execute("SELECT DISTINCT tbl FROM audit_journal WHERE id<=?", (upto,))]
    for table in tables:
        cols = key_columns(conn, table)
        known = {r[0]: r[1] for r in conn.execute(
            "SELECT j.key, (SELECT c.op FROM audit_changes c WHERE c.tbl=j.tbl AND c.key=j.key ORDER BY c.audit_seq DESC LIMIT 1)"
            " FROM audit_journal j WHERE j.tbl=? AND j.id<=? GROUP BY j.key", (table, upto))}
        if not _table_exists(conn, table):
            current = {}
        else:
            lhs = "(" + ", ".join(f'"{c}"' if c != "rowid" else "rowid" for c in cols) + ")"
            extract = ", ".join(f"json_extract(key, '$[{i}]')" for i in range(len(cols)))
            current = dict(table_rows(conn, table, f"WHERE {lhs} IN (SELECT {extract} FROM audit_journal WHERE tbl=? AND id<=?)",
                                      (table, upto)))
        for key, last in known.items():
            existed = last is not None and last != "delete"
            if key in current:
                op = "update" if existed else "insert"
                changes.append({"tbl": table, "key": key, "op": op, "row_sha256": row_hash(table, key, current[key])})
            elif existed:
                changes.append({"tbl": table, "key": key, "op": "delete", "row_sha256": None})
    return changes


def _table_exists(conn, table) -> bool:
    return conn.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name=?", (table,)).fetchone() is not None


def _close_with_journal(conn: sqlite3.Connection, kind: str, **row) -> int:
    upto = conn.execute("SELECT COALESCE(MAX(id), 0) FROM audit_journal").fetchone()[0]
    seq = _append(conn, kind, changes=_collect(conn, upto), **row)
    sqlite3.Connection.execute(conn, "DELETE FROM audit_journal WHERE id<=?", (upto,))
    return seq


class _Immediate:
    """BEGIN IMMEDIATE ... COMMIT (or ROLLBACK), unless the connection is already in a transaction."""

    def __init__(self, conn):
        self.conn = conn

    def __enter__(self):
        self.own = not self.conn.in_transaction
        if self.own:
            sqlite3.Connection.execute(self.conn, "BEGIN IMMEDIATE")

    def __exit__(self, exc_type, *_):
        if self.own:
            sqlite3.Connection.execute(self.conn, "ROLLBACK" if exc_type else "COMMIT")


# ---------------------------------------------------------------- opening and tidying up


def open_commands(conn: sqlite3.Connection) -> list[sqlite3.Row]:
    """``begin`` rows nothing has closed yet."""
    return conn.execute("SELECT * FROM audit a WHERE kind='begin' AND NOT EXISTS "
                        "(SELECT 1 FROM audit e WHERE e.begin_seq=a.seq) ORDER BY seq").fetchall()


def command_alive(row) -> bool:
    from skingrip_cli.study.lock import process_alive

    if row["hostname"] != socket.gethostname():
        return True  # cannot tell from here: leave it to its own host
    return bool(row["pid"]) and (row["pid"] == os.getpid() or process_alive(row["pid"]))


def tidy(conn: sqlite3.Connection) -> None:
    """At open: close commands whose process died (``interrupted``, with the journal's entries),
    record journal entries no command made (``outside``), and give a study made before the log
    existed a ``baseline`` of its rows."""
    if conn.execute("PRAGMA user_version").fetchone()[0] < AUDIT_VERSION or not _untidy(conn):
        return  # the common case: no write lock taken (a trial in another process goes on undisturbed)
    try:
        with _Immediate(conn):
            _tidy(conn)
    except sqlite3.OperationalError as exc:
        if "readonly" not in str(exc) and "read-only" not in str(exc):
            raise


def _untidy(conn: sqlite3.Connection) -> bool:
    """Whether :func:`tidy` has work: a study without log rows, a dead open command, or journal
    entries while no command is open."""
    if conn.execute("SELECT 1 FROM audit LIMIT 1").fetchone() is None:
        return conn.execute("SELECT 1 FROM audit_journal LIMIT 1").fetchone() is not None or any(
            conn.execute(f'SELECT 1 FROM "{t}" LIMIT 1').fetchone() for t in data_tables(conn))
    opened = open_commands(conn)
    if opened:
        return not all(command_alive(r) for r in opened)
    return conn.execute("SELECT 1 FROM audit_journal LIMIT 1").fetchone() is not None


def _tidy(conn: sqlite3.Connection) -> None:
    if conn.execute("SELECT 1 FROM audit LIMIT 1").fetchone() is None:
        rows = [(t, k, r) for t in data_tables(conn) for k, r in table_rows(conn, t)]
        if rows:
            changes = [{"tbl": t, "key": k, "op": "insert", "row_sha256": row_hash(t, k, r)} for t, k, r in rows]
            _append(conn, "baseline", operator=None, outcome="rows present when the audit log was introduced",
                    changes=changes)
        conn.execute("DELETE FROM audit_journal")
        return
    opened = open_commands(conn)
    dead = [r for r in opened if not command_alive(r)]
    alive = len(opened) - len(dead)
    for i, r in enumerate(dead):
        row = dict(operator=r["operator"], command=r["command"], begin_seq=r["seq"], pid=r["pid"], hostname=r["hostname"],
                   outcome="interrupted: the process ended before the command finished")
        if i == len(dead) - 1 and not alive:
            _close_with_journal(conn, "interrupted", **row)
        else:
            _append(conn, "interrupted", **row)
    if not opened and conn.execute("SELECT 1 FROM audit_journal LIMIT 1").fetchone():
        _close_with_journal(conn, "outside", operator=None, pid=0, hostname="",
                            outcome="changes made outside the tool (found when the study was next opened)")


# ---------------------------------------------------------------- the command's session


class AuditedConnection(sqlite3.Connection):
    """A study connection that opens the command's ``begin`` row before its first write and
    appends the ``end`` row when it closes."""

    audit: "Session | None" = None

    def execute(self, sql, parameters=(), /):
        if self.audit is not None and not self.audit.wrote and sql.lstrip()[:7].upper().startswith(_WRITES):
            self.audit.begin(wrote=True)
        return super().execute(sql, parameters)

    def executemany(self, sql, parameters, /):
        if self.audit is not None and not self.audit.wrote and sql.lstrip()[:7].upper().startswith(_WRITES):
            self.audit.begin(wrote=True)
        return super().executemany(sql, parameters)

    def close(self):
        session, self.audit = self.audit, None
        try:
            if session is not None:
                session.end()
        finally:
            super().close()


@dataclass
class Session:
    conn: AuditedConnection
    operator: Callable[[], str]
    begun: bool = False
    wrote: bool = False  # the command wrote rows (not only a note): its end claims the journal's entries
    seq: int | None = None
    outcome: str = "ok"
    detail: dict = field(default_factory=dict)

    def begin(self, *, wrote: bool = False) -> None:
        """Append the ``begin`` row (asks for the operator, or refuses, first)."""
        self.wrote = self.wrote or wrote
        if self.begun:
            return
        who = self.operator()
        inv = invocation()
        with _Immediate(self.conn):
            self.seq = _append(self.conn, "begin", operator=who, command=inv.command, arguments=inv.arguments)
        self.begun = True

    def note(self, **detail) -> None:
        """Something the ``end`` row should say (a backup's destination); makes the command a writer."""
        self.detail.update(detail)
        self.begin()

    def end(self) -> None:
        if not self.begun:
            return
        inv = invocation()
        row: dict[str, Any] = dict(operator=self.operator(), command=inv.command, begin_seq=self.seq,
                                   outcome=self.outcome, detail=self.detail or None)
        with _Immediate(self.conn):
            _close_with_journal(self.conn, "end", **row) if self.wrote else _append(self.conn, "end", **row)
        self.begun = False


def open_connection(path, *, durable: bool, operator: Callable[[], str], scratch: bool = False) -> AuditedConnection:
    """The tool's connection to a study database: schema up to date, triggers in place, the log
    tidied (see :func:`tidy`), rows a migration changed restated, and the command's session attached.

    ``scratch``: a throw-away copy of a study (:class:`~skingrip_cli.study.study.Study`'s
    ``scratch``), which keeps no log: its journal triggers are dropped and no session is attached,
    so its writes cost no journal insert and its close hashes nothing. What the copy adds reaches
    the study through :func:`~skingrip_cli.study.merge.merge_copy`, whose inserts the study's own
    triggers journal and its command's ``end`` row records."""
    from skingrip_cli.study import store

    if scratch:
        conn = store.connect(path, durable=False, scratch=True, factory=AuditedConnection)
        try:
            _drop_journal_triggers(conn)
        except BaseException:
            conn.close()
            raise
        return conn
    upgrading = _quiet_for_upgrade(path, store.SCHEMA_VERSION)
    conn = store.connect(path, durable=durable, factory=AuditedConnection)
    try:
        ensure_triggers(conn)
        tidy(conn)
        if upgrading is not None:
            restate(conn, upgrading)
    except BaseException:
        conn.close()
        raise
    conn.audit = Session(conn, operator)
    return conn


def _quiet_for_upgrade(path, target: int) -> int | None:
    """Before a study with a log is migrated: drop the journal triggers (made again once the
    schema is up to date), so a migration's own UPDATEs are not taken for changes made outside
    the tool. Returns the schema version being upgraded from, or None when nothing is."""
    try:
        raw = sqlite3.connect(Path(path).absolute().as_uri() + "?mode=rw", uri=True, timeout=10.0)
    except sqlite3.Error:
        return None  # a new database, or one store.connect will refuse with its own message
    try:
        version = raw.execute("PRAGMA user_version").fetchone()[0]
        if not AUDIT_VERSION <= version < target:
            return None
        _drop_journal_triggers(raw)
        return version
    except sqlite3.DatabaseError:
        return None
    finally:
        raw.close()


def _drop_journal_triggers(conn: sqlite3.Connection) -> None:
    """Drop every journal trigger (:func:`ensure_triggers` makes them again), in one transaction."""
    names = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='trigger'") if r[0].startswith(TRIGGER_PREFIX)]
    if not names:
        return
    execute = sqlite3.Connection.execute  # not the command's write (see AuditedConnection)
    execute(conn, "BEGIN IMMEDIATE")
    try:
        for name in names:
            execute(conn, f'DROP TRIGGER IF EXISTS "{name}"')
        execute(conn, "COMMIT")
    except BaseException:
        execute(conn, "ROLLBACK")
        raise


def expected_state(conn) -> dict[tuple[str, str], tuple[str | None, int]]:
    """What the log says each row holds: (table, key) -> (its sha256 or None if deleted, audit seq)."""
    state = {}
    for c in conn.execute("SELECT audit_seq, tbl, key, op, row_sha256 FROM audit_changes ORDER BY audit_seq"):
        state[(c[1], c[2])] = (c[4] if c[3] != "delete" else None, c[0])
    return state


def restate(conn: sqlite3.Connection, from_version: int) -> None:
    """After a migration: a ``migration`` row restating every row whose content it changed (a
    column with a default, a table rebuilt), so verify compares with the upgraded rows."""
    from skingrip_cli.study.store import SCHEMA_VERSION

    with _Immediate(conn):
        state = expected_state(conn)
        changes = []
        for table in data_tables(conn):
            for key, row in table_rows(conn, table):
                h = row_hash(table, key, row)
                old = state.pop((table, key), (None, 0))[0]
                if old != h:
                    changes.append({"tbl": table, "key": key, "op": "update" if old else "insert", "row_sha256": h})
        changes += [{"tbl": t, "key": k, "op": "delete", "row_sha256": None} for (t, k), (h, _) in state.items() if h]
        if changes:
            _append(conn, "migration", operator=None, changes=changes,
                    outcome=f"schema {from_version} -> {SCHEMA_VERSION}: rows the migration changed, restated")


def session(conn) -> Session | None:
    return getattr(conn, "audit", None)


def failed(conn, exc: BaseException) -> None:
    """Mark the command's outcome before the connection closes."""
    s = session(conn)
    if s is not None:
        s.outcome = ("interrupted" if isinstance(exc, KeyboardInterrupt) else "failed") + f": {type(exc).__name__}: {exc}"[:300]
