"""Amendments, never overwrites (issue 13): a corrected value replaces the current one in its
table, and the ``amendments`` table keeps the old value, the new one, who (``study.operator``),
when and why, in the same transaction. Every new value is validated exactly as when it was
first recorded. Nothing here prints or prompts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.study import participants as P
from skingrip_cli.study import questionnaire as Q
from skingrip_cli.study.records import clean_text
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

DEMOGRAPHIC_FIELDS = {"age": "age_years", "sex": "sex", "weight": "weight_kg", "height": "height_cm"}


@dataclass(frozen=True)
class Amendment:
    target: str
    participant: str
    field: str
    old: object
    new: object
    key: str | None = None
    slot: int | None = None
    attempt: int | None = None


def _reason(reason) -> str:
    r = clean_text(reason, "the reason")
    if r is None:
        raise UsageError("an amendment needs its reason: give --reason TEXT; nothing was changed")
    return r


def _insert(conn, study: Study, amendments: list[Amendment], reason: str) -> None:
    at = now()
    conn.executemany(
        "INSERT INTO amendments (target, participant, slot, attempt, key, field, old_value, new_value, reason, operator, amended_at)"
        " VALUES (?,?,?,?,?,?,?,?,?,?,?)",
        [(a.target, a.participant, a.slot, a.attempt, a.key, a.field, json.dumps(a.old), json.dumps(a.new), reason, study.operator, at)
         for a in amendments])


def _commit(study: Study, amendments: list[Amendment], reason: str, write) -> list[Amendment]:
    """The amendments that change something, applied by ``write(conn, changes)`` and recorded,
    in one transaction. Refuses when nothing would change."""
    changes = [a for a in amendments if a.old != a.new]
    if not changes:
        raise UsageError("nothing to amend: the values given are the ones stored; nothing was changed")
    with study.conn as conn:
        conn.execute("BEGIN IMMEDIATE")
        write(conn, changes)
        _insert(conn, study, changes, reason)
    return changes


def amend_participant(study: Study, pid: str, demographics: dict, limbs: dict, reason) -> list[Amendment]:
    """Amend demographics (``{"age": "28", ...}``, raw as given) and limb measurements
    (``{"arm": (length or None, diameters or None)}``), validated as ``participant add`` does."""
    reason = _reason(reason)
    P.require_participant(study, pid)
    given = {k: v for k, v in demographics.items() if v is not None}
    valid = P.validate_demographics(**given)
    row = study.conn.execute("SELECT * FROM participants WHERE id=?", (pid,)).fetchone()
    changes = [Amendment("participants", pid, DEMOGRAPHIC_FIELDS[k], row[DEMOGRAPHIC_FIELDS[k]], valid[DEMOGRAPHIC_FIELDS[k]])
               for k in given]
    stored = P.limb_measurements(study, pid)
    new_limbs = []
    for limb, (length, diameters) in limbs.items():
        if length is None and diameters is None:
            continue
        old = stored.get(limb)
        if old is None:
            raise StudyError(f"{pid} has no {limb} measurements to amend; nothing was changed")
        m = P.validate_limb(study, limb, old.length_cm if length is None else length,
                            list(old.diameters_cm) if diameters is None else diameters)
        new_limbs.append(m)
        changes.append(Amendment("limb_measurements", pid, "length_cm", old.length_cm, m.length_cm, key=limb))
        changes.append(Amendment("limb_measurements", pid, "diameters_cm", list(old.diameters_cm), list(m.diameters_cm), key=limb))
    if not changes:
        raise UsageError("give at least one value to amend (--age, --sex, --weight, --height, --arm-length, ...)")

    def write(conn, changed):
        for a in changed:
            if a.target == "participants":
                conn.execute(f"UPDATE participants SET {a.field}=? WHERE id=?", (a.new, pid))
        for m in new_limbs:
            conn.execute("UPDATE limb_measurements SET length_cm=?, diameters_cm=? WHERE participant=? AND limb=?",
                         (m.length_cm, json.dumps(list(m.diameters_cm)), pid, m.limb))
    return _commit(study, changes, reason, write)


def amend_likert(study: Study, pid: str, slot: int, attempt: int | None, item: str, answer, reason) -> Amendment:
    """Amend one Likert answer, or answer an item that was skipped."""
    reason = _reason(reason)
    spec = Q.likert_spec(study)
    Q.check_item(spec, item)
    value = Q.validate_response(spec, answer, item)
    attempt = Q.resolve_attempt(study, pid, slot, attempt)
    old = Q.likert_answers(study, pid, slot, attempt).get(item)
    if old is None:
        raise StudyError(f"{pid} slot {slot} attempt {attempt} has no answer for {item} to amend: record it with "
                         f"`skingrip questionnaire --participant {pid} --slot {slot}`; nothing was changed")
    a = Amendment("likert", pid, "response", None if old.skipped else old.response, value, item, slot, attempt)
    return _commit(study, [a], reason, lambda conn, _: conn.execute(
        "UPDATE likert SET response=?, skipped=0 WHERE participant=? AND slot=? AND attempt=? AND item=?",
        (value, pid, slot, attempt, item)))[0]


def amend_preference(study: Study, pid: str, reason, *, preferred=None, reasons=None, free_text=None) -> list[Amendment]:
    """Amend the final preference: the preferred effector ('none' for none named), the reasons, the free text."""
    reason = _reason(reason)
    P.require_participant(study, pid)
    old = Q.preference(study, pid)
    if old is None:
        raise StudyError(f"{pid} has not answered the preference questionnaire; record it with "
                         f"`skingrip questionnaire --participant {pid} --final`; nothing was changed")
    spec = Q.preference_spec(study)
    changes = []
    if preferred is not None:
        none = str(preferred).strip().lower() in ("none", "s", "skip")
        changes.append(Amendment("preferences", pid, "preferred", old.preferred, None if none else Q.parse_preferred(spec, preferred)))
    if reasons is not None:
        changes.append(Amendment("preferences", pid, "reasons", list(old.reasons), Q.parse_reasons(spec, reasons)))
    if free_text is not None:
        changes.append(Amendment("preferences", pid, "free_text", old.free_text, Q.check_free_text(spec, free_text)))
    if not changes:
        raise UsageError("give --prefer, --reasons or --free-text to amend")

    def write(conn, changed):
        for a in changed:
            conn.execute(f"UPDATE preferences SET {a.field}=? WHERE participant=?",
                         (json.dumps(a.new) if a.field == "reasons" else a.new, pid))
    return _commit(study, changes, reason, write)


def amend_score(study: Study, pid: str, slot: int, attempt: int | None, view: str, before, after, reason) -> list[Amendment]:
    """Amend a typed cleaning score's areas (the percent follows); the old areas and percent stay in ``amendments``."""
    from skingrip_cli.study.scores import check_view, percent_cleaned

    reason = _reason(reason)
    view = check_view(view)
    pct = percent_cleaned(before, after)
    attempt = Q.resolve_attempt(study, pid, slot, attempt)
    old = study.conn.execute(
        "SELECT area_before, area_after, percent FROM cleaning_scores WHERE participant=? AND slot=? AND attempt=? AND view=?"
        " AND source='typed' AND reviewer=''", (pid, slot, attempt, view)).fetchone()
    if old is None:
        raise StudyError(f"{pid} slot {slot} attempt {attempt} has no typed score of the {view} view to amend; record it with "
                         f"`skingrip score`; nothing was changed")
    changes = [Amendment("cleaning_scores", pid, name, was, new, key=view, slot=slot, attempt=attempt)
               for name, was, new in (("area_before", old[0], float(before)), ("area_after", old[1], float(after)),
                                      ("percent", old[2], pct))]
    return _commit(study, changes, reason, lambda conn, _: conn.execute(
        "UPDATE cleaning_scores SET area_before=?, area_after=?, percent=? WHERE participant=? AND slot=? AND attempt=?"
        " AND view=? AND source='typed' AND reviewer=''", (float(before), float(after), pct, pid, slot, attempt, view)))
