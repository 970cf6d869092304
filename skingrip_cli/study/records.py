"""The study's records beyond the measurements (issue 13): notes, and protocol deviations with
their reasons, among them the operator's choice of which attempt of a slot counts.

Deviations are found before anything is written (``trial_deviations``,
``calibration_deviation``) and refused without a reason (``require_reason``, exit 2); the
caller writes them in the same transaction as what they explain (``insert_deviations``). Every
row names ``study.operator``. Nothing here prints or prompts.
"""

from __future__ import annotations

from dataclasses import dataclass

from skingrip_cli.errors import ReasonRequired, StudyError, UsageError
from skingrip_cli.study.participants import require_participant
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

DEVIATION_KINDS = {
    "repeat_completed_slot": "a slot that had already completed was run again",
    "out_of_order": "a slot was run before an earlier slot of the planned order had completed",
    "recalibration_in_block": "an effector was calibrated again after a trial of its block had run",
    "skipped_item": "a Likert item was skipped",
    "counted_attempt": "the operator chose which attempt of the slot counts (detail: the attempt)",
}
NOTE_TARGETS = ("participant", "trial", "score", "questionnaire", "session")
MAX_TEXT = 2000


@dataclass(frozen=True)
class Deviation:
    kind: str
    participant: str
    slot: int | None
    detail: str


def clean_text(text: str | None, what: str) -> str | None:
    """Free text as stored: stripped; None when empty. Refuses text beyond 2000 characters."""
    if text is None or not str(text).strip():
        return None
    t = str(text).strip()
    if len(t) > MAX_TEXT:
        raise UsageError(f"{what} is longer than {MAX_TEXT} characters")
    return t


def require_reason(deviations: list[Deviation], reason: str | None) -> str | None:
    """The reason the deviations need (None when there are none); refuses them without one."""
    reason = clean_text(reason, "the reason")
    if deviations and reason is None:
        raise ReasonRequired("this is a protocol deviation: " + "; ".join(d.detail for d in deviations)
                         + ". Give the reason with --reason TEXT (it is recorded); nothing was changed", deviations)
    return reason if deviations else None


def insert_deviations(conn, study: Study, deviations: list[Deviation], reason: str | None, attempt: int | None = None) -> None:
    """Write the deviations (inside the caller's transaction); ``reason`` is
    :func:`require_reason`'s, None only when there are none."""
    at = now()
    conn.executemany(
        "INSERT INTO deviations (kind, participant, slot, attempt, detail, reason, operator, recorded_at) VALUES (?,?,?,?,?,?,?,?)",
        [(d.kind, d.participant, d.slot, attempt, d.detail, reason, study.operator, at) for d in deviations],
    )


def trial_deviations(study: Study, pid: str, slot: int) -> list[Deviation]:
    """What running ``slot`` now would deviate from: a slot already completed, or an earlier
    slot of the planned order not yet completed."""
    from skingrip_cli.study.attempts import next_slot

    out = []
    done = study.conn.execute("SELECT MIN(attempt) FROM attempts WHERE participant=? AND slot=? AND status='completed'",
                              (pid, slot)).fetchone()[0]
    if done is not None:
        out.append(Deviation("repeat_completed_slot", pid, slot, f"{pid} slot {slot} already completed (attempt {done})"))
    first_open = next_slot(study, pid)
    if first_open is not None and first_open < slot:
        out.append(Deviation("out_of_order", pid, slot, f"slot {slot} runs before slot {first_open} of the planned order has completed"))
    return out


def calibration_deviation(study: Study, pid: str, effector: str, limb: str | None = None) -> Deviation | None:
    """A new calibration of ``effector`` once a trial of its block has run: a deviation. Under the
    protocol's ``calibration: per_effector_and_limb`` only trials on the calibration's ``limb``
    count (each limb's first calibration is planned)."""
    per_limb = study.protocol.calibrates_per_limb and limb is not None
    r = study.conn.execute(
        "SELECT MIN(s.block), GROUP_CONCAT(DISTINCT a.slot) FROM attempts a"
        " JOIN schedule s ON s.participant=a.participant AND s.slot=a.slot"
        " WHERE a.participant=? AND s.effector=?" + (" AND s.limb=?" if per_limb else ""),
        (pid, effector, limb) if per_limb else (pid, effector)).fetchone()
    if r[0] is None:
        return None
    return Deviation("recalibration_in_block", pid, None,
                     f"{pid} {effector} calibrated again after trials of its block {r[0]} ran (slots {r[1]})")


def record_deviation(study: Study, deviation: Deviation, reason: str | None, attempt: int | None = None) -> None:
    """Record one deviation on its own (refused without a reason)."""
    reason = require_reason([deviation], reason)
    with study.conn as conn:
        conn.execute("BEGIN IMMEDIATE")
        insert_deviations(conn, study, [deviation], reason, attempt)


# ---------------------------------------------------------------- which attempt counts


def attempt_facts(conn) -> list[dict]:
    """Every attempt with what the counting rule needs (``analysis_keys``): status, rig, whether
    it has Likert answers, and whether the operator's latest choice for its slot names it."""
    chosen = {(r[0], r[1]): r[2] for r in conn.execute(
        "SELECT participant, slot, attempt FROM deviations d WHERE kind='counted_attempt' AND id = ("
        " SELECT MAX(id) FROM deviations e WHERE e.kind='counted_attempt' AND e.participant=d.participant AND e.slot=d.slot)")}
    answered = {(r[0], r[1], r[2]) for r in conn.execute("SELECT DISTINCT participant, slot, attempt FROM likert WHERE skipped=0")}
    return [{"participant": r[0], "slot": r[1], "attempt": r[2], "status": r[3], "rig": r[4],
             "answered": (r[0], r[1], r[2]) in answered, "chosen": chosen.get((r[0], r[1])) == r[2]}
            for r in conn.execute("SELECT participant, slot, attempt, status, rig FROM attempts ORDER BY participant, slot, attempt")]


def choose_counted_attempt(study: Study, pid: str, slot: int, attempt: int, reason: str | None) -> None:
    """The operator's choice: ``attempt`` (completed) is the one of the slot that counts."""
    require_participant(study, pid)
    r = study.conn.execute("SELECT status FROM attempts WHERE participant=? AND slot=? AND attempt=?", (pid, slot, attempt)).fetchone()
    if r is None:
        raise StudyError(f"{pid} slot {slot} has no attempt {attempt}; nothing was changed")
    if r[0] != "completed":
        raise StudyError(f"{pid} slot {slot} attempt {attempt} is {r[0]}: only a completed attempt can count; nothing was changed")
    record_deviation(study, Deviation("counted_attempt", pid, slot, f"attempt {attempt} of slot {slot} counts (operator's choice)"),
                     reason, attempt)


# ---------------------------------------------------------------- notes


def add_note(study: Study, pid: str, text: str, *, slot: int | None = None, attempt: int | None = None,
             attached_to: str = "participant", conn=None) -> None:
    """Store a note about the participant (and a slot or attempt); ``conn`` inside a caller's transaction."""
    from skingrip_cli.study.attempts import slot_row

    if attached_to not in NOTE_TARGETS:
        raise UsageError(f"a note attaches to one of {', '.join(NOTE_TARGETS)}, not {attached_to!r}")
    t = clean_text(text, "the note")
    if t is None:
        raise UsageError("the note is empty; nothing was stored")
    require_participant(study, pid)
    if slot is not None:
        slot_row(study, pid, slot)
    (conn or study.conn).execute(
        "INSERT INTO notes (participant, slot, attempt, attached_to, text, operator, created_at) VALUES (?,?,?,?,?,?,?)",
        (pid, slot, attempt, attached_to, t, study.operator, now()))
