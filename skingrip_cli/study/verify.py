"""``skingrip study verify``: prove the study was not changed behind the tool's back.

Read-only (the database is opened ``mode=ro``). Checks, in order: the frozen protocol's sha256
(study.yaml), SQLite's ``PRAGMA integrity_check``, that the log's triggers are all there, the
audit chain (each row's hash over the previous row's and its own content, no row missing), each
audit row's recorded changes against their digest, every row of every table against the state
the log says it should have (folded from ``audit_changes``), and the stored image and mask files
against their sha256. Each problem names the table and row.
"""

from __future__ import annotations

import sqlite3
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

from skingrip_cli.study import audit
from skingrip_cli.study.schema import AUDIT_VERSION

DELETED = None


@dataclass(frozen=True)
class Finding:
    table: str
    row: str | None  # the row's key (a JSON array), an audit seq, or a file
    what: str

    def message(self) -> str:
        return f"{self.table}" + (f" row {self.row}" if self.row is not None else "") + f": {self.what}"


@dataclass
class VerifyReport:
    study: str
    findings: list[Finding] = field(default_factory=list)
    audit_rows: int = 0
    head_hash: str = audit.GENESIS
    first_at: str | None = None
    last_at: str | None = None
    operators: list[str] = field(default_factory=list)
    rows_checked: dict[str, int] = field(default_factory=dict)
    files_checked: int = 0
    pending_changes: int = 0  # journal entries of a command still open (running, or to be closed as interrupted)
    open_commands: list[int] = field(default_factory=list)
    interrupted: int = 0
    integrity: str = "not checked"

    @property
    def ok(self) -> bool:
        return not self.findings

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ok"] = self.ok
        d["findings"] = [{**asdict(f), "message": f.message()} for f in self.findings]
        return d


def verify_study(root: str | Path) -> VerifyReport:
    """Everything :mod:`skingrip_cli.study.verify` describes; never writes."""
    from skingrip_cli.errors import StudyError
    from skingrip_cli.study.study import DB_FILE, STUDY_FILE

    root = Path(root)
    if not (root / STUDY_FILE).is_file():
        raise StudyError(f"no study in {root} (no {STUDY_FILE}); point to it with --study DIR or $SKINGRIP_STUDY")
    report = VerifyReport(study=str(root))
    _check_protocol(root / STUDY_FILE, report)
    db = root / DB_FILE
    if not db.is_file():
        report.findings.append(Finding(DB_FILE, None, "is missing"))
        return report
    conn = sqlite3.connect(db.absolute().as_uri() + "?mode=ro", uri=True, timeout=10.0)
    conn.row_factory = sqlite3.Row
    try:
        conn.execute("BEGIN")  # one snapshot for every check below
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version < AUDIT_VERSION:
            report.findings.append(Finding("audit", None, f"no audit log yet (schema {version}); any skingrip command "
                                                          "that opens the study starts it"))
            return report
        rows = [r[0] for r in conn.execute("PRAGMA integrity_check")]
        report.integrity = "ok" if rows == ["ok"] else "; ".join(rows)
        if report.integrity != "ok":
            report.findings.append(Finding("database", None, f"integrity check failed: {report.integrity}"))
        _check_triggers(conn, report)
        _check_chain(conn, report)
        _check_rows(conn, report)
        _check_files(conn, root, report)
    finally:
        conn.close()
    return report


def _check_protocol(path: Path, report: VerifyReport) -> None:
    from skingrip_cli.protocol import sha256_text

    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
        good = sha256_text(meta["protocol"]) == meta["protocol_sha256"]
    except (OSError, yaml.YAMLError, UnicodeDecodeError, TypeError, KeyError) as exc:
        report.findings.append(Finding(path.name, None, f"cannot be read: {exc}"))
        return
    if not good:
        report.findings.append(Finding(path.name, None, "the frozen protocol no longer matches its sha256"))


def _check_triggers(conn, report: VerifyReport) -> None:
    have = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='trigger'")}
    for name in audit.APPEND_ONLY_TRIGGERS:
        if name not in have:
            report.findings.append(Finding("audit", None, f"its append-only trigger {name} was dropped"))
    for name, (table, _op) in audit.journal_triggers(conn).items():
        if name not in have:
            report.findings.append(Finding(table, None, f"its journal trigger {name} was dropped"))


def _check_chain(conn, report: VerifyReport) -> None:
    prev, expected = audit.GENESIS, 1
    operators: set[str] = set()
    for row in conn.execute("SELECT * FROM audit ORDER BY seq"):
        seq = row["seq"]
        if seq != expected:
            gone = f"row {expected} was deleted" if seq == expected + 1 else f"rows {expected}..{seq - 1} were deleted"
            report.findings.append(Finding("audit", str(expected), f"chain broken at audit row {expected}: "
                                           + (gone if seq > expected else "out of order")))
        elif row["prev_hash"] != prev:
            report.findings.append(Finding("audit", str(seq), f"chain broken at audit row {seq}: it does not follow "
                                                              f"row {seq - 1} (that row was changed or replaced)"))
        elif audit.chain_hash(row["prev_hash"], audit.audit_content(row)) != row["hash"]:
            report.findings.append(Finding("audit", str(seq), f"chain broken at audit row {seq}: its content was changed"))
        prev, expected = row["hash"], seq + 1
        report.audit_rows += 1
        report.first_at = report.first_at or row["at"]
        report.last_at = row["at"]
        if row["operator"]:
            operators.add(row["operator"])
        if row["kind"] == "interrupted":
            report.interrupted += 1
    report.head_hash = prev
    report.operators = sorted(operators)
    digests = {r["seq"]: (r["n_changes"], r["changes_sha256"]) for r in conn.execute("SELECT seq, n_changes, changes_sha256 FROM audit")}
    recorded: dict[int, list[dict]] = {}
    for c in conn.execute("SELECT audit_seq, tbl, key, op, row_sha256 FROM audit_changes"):
        recorded.setdefault(c["audit_seq"], []).append(dict(c))
    for seq in sorted(set(digests) | set(recorded)):
        n, digest = digests.get(seq, (None, None))
        changes = recorded.get(seq, [])
        if n != len(changes) or (changes and audit.changes_digest(changes) != digest):
            report.findings.append(Finding("audit_changes", str(seq), f"the changes recorded for audit row {seq} were altered"))


def _expected_state(conn, report: VerifyReport) -> dict[tuple[str, str], str | None]:
    """What the log says each row should hold (its sha256, or DELETED); changes the log recorded
    as made outside the tool are findings too."""
    for c in conn.execute("SELECT c.audit_seq, c.tbl, c.key, c.op FROM audit_changes c JOIN audit a ON a.seq = c.audit_seq"
                          " WHERE a.kind = 'outside' ORDER BY c.audit_seq"):
        report.findings.append(Finding(c["tbl"], c["key"], f"{_PAST[c['op']]} outside the tool "
                                                           f"(recorded at audit row {c['audit_seq']})"))
    return {key: h for key, (h, _seq) in audit.expected_state(conn).items()}


_PAST = {"insert": "inserted", "update": "changed", "delete": "deleted"}


def _check_rows(conn, report: VerifyReport) -> None:
    state = _expected_state(conn, report)
    named = {(f.table, f.row) for f in report.findings}
    journal = {(r[0], r[1]) for r in conn.execute("SELECT tbl, key FROM audit_journal")}
    opened = audit.open_commands(conn)
    report.open_commands = [r["seq"] for r in opened]
    pending = journal if opened else set()  # a command still open will claim them
    report.pending_changes = len(pending)

    def find(table, key, what):
        if (table, key) not in named and (table, key) not in pending:
            suffix = " (not yet recorded in the log)" if (table, key) in journal else ""
            report.findings.append(Finding(table, key, what + suffix))
            named.add((table, key))

    for table in audit.data_tables(conn):
        n = 0
        for key, row in audit.table_rows(conn, table):
            n += 1
            expected = state.pop((table, key), DELETED)
            if expected is DELETED:
                find(table, key, "inserted outside the tool")
            elif expected != audit.row_hash(table, key, row):
                find(table, key, "changed outside the tool")
        report.rows_checked[table] = n
    for (table, key), expected in sorted(state.items()):
        if expected is not DELETED:
            find(table, key, "deleted outside the tool")
    for table, key in sorted(journal - pending):  # journaled, yet back as the log has it
        find(table, key, "changed outside the tool and changed back")


def _check_files(conn, root: Path, report: VerifyReport) -> None:
    from skingrip_cli.study.images import sha256_file

    for table in ("images", "masks"):
        for r in conn.execute(f"SELECT id, path, sha256 FROM {table} ORDER BY id"):
            path = root / r["path"]
            report.files_checked += 1
            if not path.is_file():
                report.findings.append(Finding(table, f"[{r['id']}]", f"its file {r['path']} is missing"))
            elif sha256_file(path) != r["sha256"]:
                report.findings.append(Finding(table, f"[{r['id']}]", f"its file {r['path']} no longer matches its sha256"))


def audit_summary(root: str | Path) -> dict:
    """The export's ``summary/audit.json``: the log at a glance and what verify found."""
    r = verify_study(root)
    return {
        "audit_rows": r.audit_rows, "first_at": r.first_at, "last_at": r.last_at, "operators": r.operators,
        "head_hash": r.head_hash, "verified": r.ok, "findings": [f.message() for f in r.findings],
        "integrity": r.integrity, "rows_checked": r.rows_checked, "files_checked": r.files_checked,
        "interrupted_commands": r.interrupted, "open_commands": r.open_commands, "pending_changes": r.pending_changes,
    }
