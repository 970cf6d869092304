"""Incidents and adverse events: what happened to a participant, how bad, of what kind.

The operator records one at any time (``skingrip incident add``); every safety stop the operator
did not ask for opens a *draft* with the abort's reason, which the operator completes (severity,
category, what happened) or dismisses with a reason. Nothing is overwritten: a draft becomes
``recorded`` or ``dismissed`` once, keeping who opened and who closed it. Nothing here prints.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.study.store import inserted_id, now

if TYPE_CHECKING:  # light to import: the command line's help lists the categories from here
    from skingrip_cli.study.study import Study

SEVERITIES = ("mild", "moderate", "severe")
CATEGORIES = {
    "discomfort": "discomfort reported by the participant",
    "skin-irritation": "redness or irritation of the skin",
    "pain": "pain",
    "pinch": "skin or hair pinched by the fingers or the tool",
    "collision": "the robot or the tool hit the participant or the bed",
    "equipment": "a device failed or behaved unexpectedly",
    "other": "anything else (say what in the text)",
}
"""The incident categories: the one list the CLI, the export and the summary use."""
STATUSES = {
    "draft": "opened by a safety stop; the operator still has to complete or dismiss it",
    "recorded": "a recorded incident or adverse event",
    "dismissed": "a draft the operator dismissed (dismiss_reason says why)",
}
SOURCES = {"operator": "recorded by the operator (skingrip incident add)", "safety_stop": "opened by a safety stop of a trial"}
INCIDENT_KINDS = ("safety", "equipment")
"""Abort kinds (attempts.ABORT_KINDS) that open a draft incident: the safe stops nobody asked for."""


@dataclass(frozen=True)
class Incident:
    id: int
    participant: str
    slot: int | None
    attempt: int | None
    status: str
    severity: str | None
    category: str | None
    description: str
    source: str
    opened_at: str
    opened_by: str | None
    closed_at: str | None
    closed_by: str | None
    dismiss_reason: str | None

    def as_dict(self) -> dict:
        return asdict(self)


def check_severity(value) -> str:
    s = str(value or "").strip().lower()
    if s not in SEVERITIES:
        raise UsageError(f"--severity must be one of {', '.join(SEVERITIES)} (got {value!r})")
    return s


def check_category(value) -> str:
    c = str(value or "").strip().lower()
    if c not in CATEGORIES:
        raise UsageError(f"--category must be one of {', '.join(CATEGORIES)} (got {value!r})")
    return c


def check_text(value, what: str = "the incident's text") -> str:
    """Free text on one line, as stored (the records' length limit); refuses it empty."""
    from skingrip_cli.study.records import clean_text

    t = clean_text(" ".join(str(value or "").split()), what)
    if t is None:
        raise UsageError(f"{what} is empty: say what happened")
    return t


_COLUMNS = ("id, participant, slot, attempt, status, severity, category, description, source, opened_at, opened_by,"
            " closed_at, closed_by, dismiss_reason")


def _row(r) -> Incident:
    return Incident(*tuple(r))


def get_incident(study: Study, incident_id: int) -> Incident:
    r = study.conn.execute(f"SELECT {_COLUMNS} FROM incidents WHERE id=?", (incident_id,)).fetchone()
    if r is None:
        raise StudyError(f"no incident {incident_id} in this study (skingrip incident list)")
    return _row(r)


def list_incidents(study: Study, pid: str | None = None, *, open_only: bool = False) -> list[Incident]:
    sql = f"SELECT {_COLUMNS} FROM incidents WHERE 1=1" + (" AND participant=?" if pid else "") + (
        " AND status='draft'" if open_only else "") + " ORDER BY id"
    return [_row(r) for r in study.conn.execute(sql, (pid,) if pid else ())]


def add_incident(study: Study, pid: str, text, *, severity, category, slot: int | None = None) -> Incident:
    """Record an incident or adverse event of an enrolled (or withdrawn, data kept) participant."""
    from skingrip_cli.study.attempts import latest_attempt, slot_row
    from skingrip_cli.study.participants import require_participant

    require_participant(study, pid)
    severity, category, text = check_severity(severity), check_category(category), check_text(text)
    attempt = None
    if slot is not None:
        slot_row(study, pid, slot)
        last = latest_attempt(study, pid, slot)
        attempt = last["attempt"] if last else None
    cur = study.conn.execute(
        "INSERT INTO incidents (participant, slot, attempt, status, severity, category, description, source, opened_at, opened_by)"
        " VALUES (?,?,?, 'recorded', ?,?,?, 'operator', ?,?)",
        (pid, slot, attempt, severity, category, text, now(), study.operator),
    )
    return get_incident(study, inserted_id(cur))


def open_safety_draft(study: Study, pid: str, slot: int, attempt: int, reason: str | None) -> Incident:
    """The draft incident of a safety stop: the abort's reason, for the operator to complete or dismiss."""
    cur = study.conn.execute(
        "INSERT INTO incidents (participant, slot, attempt, status, description, source, opened_at, opened_by)"
        " VALUES (?,?,?, 'draft', ?, 'safety_stop', ?,?)",
        (pid, slot, attempt, f"safety stop: {reason or 'no reason recorded'}", now(), study.operator),
    )
    return get_incident(study, inserted_id(cur))


def draft_interrupted(study: Study, pid: str | None = None) -> list[Incident]:
    """A draft incident for each interrupted attempt (a process that died during the trial:
    kill -9, a power cut) that has none yet: nobody saw how it ended, and the tool may have been
    left on the participant. Idempotent; returns the drafts it opened."""
    rows = study.conn.execute(
        "SELECT a.participant, a.slot, a.attempt, a.abort_reason FROM attempts a WHERE a.status='interrupted'"
        + (" AND a.participant=?" if pid else "")
        + " AND NOT EXISTS (SELECT 1 FROM incidents i WHERE i.participant=a.participant AND i.slot=a.slot"
          " AND i.attempt=a.attempt AND i.source='interrupted') ORDER BY a.id", (pid,) if pid else ()).fetchall()
    opened = []
    for r in rows:
        cur = study.conn.execute(
            "INSERT INTO incidents (participant, slot, attempt, status, description, source, opened_at, opened_by)"
            " VALUES (?,?,?, 'draft', ?, 'interrupted', ?,?)",
            (r["participant"], r["slot"], r["attempt"],
             f"interrupted: {r['abort_reason'] or 'the process ended during the trial'}; nobody saw how it ended, "
             "and the tool may have been left on the participant", now(), study.operator))
        opened.append(get_incident(study, inserted_id(cur)))
    return opened


def _open_draft(study: Study, incident_id: int) -> Incident:
    inc = get_incident(study, incident_id)
    if inc.status != "draft":
        raise StudyError(f"incident {incident_id} is already {inc.status} (by {inc.closed_by or 'an unnamed operator'} at "
                         f"{inc.closed_at or inc.opened_at}); nothing was changed")
    return inc


def complete_incident(study: Study, incident_id: int, *, severity, category, text=None) -> Incident:
    """A draft becomes a recorded incident: its severity and category, and what happened (the
    abort's reason is kept, the operator's text follows it)."""
    severity, category = check_severity(severity), check_category(category)
    extra = check_text(text) if text is not None and str(text).strip() else None
    inc = _open_draft(study, incident_id)
    description = inc.description + (f" — {extra}" if extra else "")
    study.conn.execute(
        "UPDATE incidents SET status='recorded', severity=?, category=?, description=?, closed_at=?, closed_by=?"
        " WHERE id=? AND status='draft'",
        (severity, category, description, now(), study.operator, incident_id),
    )
    return get_incident(study, incident_id)


def dismiss_incident(study: Study, incident_id: int, reason) -> Incident:
    """A draft that was no incident (e.g. a drill, a loose cable found before any harm): dismissed, with why."""
    reason = check_text(reason, "--reason")
    _open_draft(study, incident_id)
    study.conn.execute(
        "UPDATE incidents SET status='dismissed', dismiss_reason=?, closed_at=?, closed_by=? WHERE id=? AND status='draft'",
        (reason, now(), study.operator, incident_id),
    )
    return get_incident(study, incident_id)


def incident_counts(incidents: list[dict]) -> dict:
    """Recorded incidents by severity and by category, open drafts and dismissed ones (plain rows,
    e.g. the export's ``incidents`` table)."""
    recorded = [i for i in incidents if i["status"] == "recorded"]
    return {
        "recorded": len(recorded),
        "by_severity": {s: sum(1 for i in recorded if i["severity"] == s) for s in SEVERITIES},
        "by_category": {c: n for c in CATEGORIES if (n := sum(1 for i in recorded if i["category"] == c))},
        "participants_with_incidents": len({i["participant"] for i in recorded}),
        "open_drafts": sum(1 for i in incidents if i["status"] == "draft"),
        "dismissed": sum(1 for i in incidents if i["status"] == "dismissed"),
    }
