"""Questionnaires (paper Section V-B): the 4-item 7-point Likert questionnaire after every trial
and the preference questionnaire at the end of a participant's session.

Answers belong to one trial attempt: (participant, slot, attempt); the latest attempt of the slot
unless another is named. Every answer and every skip is committed the moment it is given; an
answer is never overwritten (``amendments.amend_likert`` corrects it, keeping the old value). A
skipped item is stored as ``response = NULL, skipped = 1`` — never as an empty value that could be
mistaken for a missing row. Nothing here prints or prompts; the interactive asking lives in
``skingrip_cli.cli.questionnaire_prompt``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.study.participants import require_participant
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

SKIP_WORDS = ("s", "skip")
"""What a participant or operator types to skip an item (``--answers 7,s,6,5`` too)."""


# ---------------------------------------------------------------- the protocol's questions


@dataclass(frozen=True)
class LikertItemSpec:
    key: str
    label: str
    text: str


@dataclass(frozen=True)
class LikertSpec:
    points: int
    labels: tuple[str, ...]  # labels[0] is response 1
    items: tuple[LikertItemSpec, ...]

    def label_of(self, response: int) -> str:
        return self.labels[response - 1]


def likert_spec(study: Study) -> LikertSpec:
    lk = study.protocol.likert
    return LikertSpec(
        points=lk.scale.points,
        labels=tuple(lk.scale.labels),
        items=tuple(LikertItemSpec(i.key, i.label, i.text) for i in lk.items),
    )


@dataclass(frozen=True)
class PreferenceSpec:
    question: str
    effectors: tuple[tuple[str, str], ...]  # (key, label)
    reasons: tuple[tuple[str, str], ...]  # (key, text), numbered from 1 in this order
    free_text: bool


def preference_spec(study: Study) -> PreferenceSpec:
    p = study.protocol.preference
    return PreferenceSpec(
        question=p.question,
        effectors=tuple((k, e.label) for k, e in study.protocol.effectors.items()),
        reasons=tuple((r.key, r.text) for r in p.reasons),
        free_text=p.free_text,
    )


# ---------------------------------------------------------------- validation (pure)


def is_skip(text) -> bool:
    return isinstance(text, str) and text.strip().lower() in SKIP_WORDS


def validate_response(spec: LikertSpec, value, item: str | None = None) -> int:
    """A Likert answer: a whole number from 1 to ``spec.points``. Refuses anything else."""
    where = f"{item}: " if item else ""
    if isinstance(value, bool):
        raise UsageError(f"{where}{value!r} is not an answer")
    if isinstance(value, int):
        n = value
    else:
        text = str(value).strip()
        if not (text.lstrip("+").isascii() and text.lstrip("+").isdigit()):  # "²" is a digit to str.isdigit, not to int()
            raise UsageError(f"{where}{value!r} is not a whole number from 1 to {spec.points}")
        n = int(text)
    if not 1 <= n <= spec.points:
        raise UsageError(f"{where}{n} is outside the scale (1 to {spec.points})")
    return n


def parse_answers(spec: LikertSpec, text: str | list) -> list[int | None]:
    """``7,7,6,5`` (one per item, in the protocol's order; ``s`` skips an item) -> [7, 7, 6, 5].

    None stands for a skip. Refuses a wrong count or any bad value (nothing is stored then)."""
    parts = text if isinstance(text, list) else [p.strip() for p in str(text).split(",")]
    if len(parts) != len(spec.items):
        keys = ", ".join(i.key for i in spec.items)
        raise UsageError(f"--answers: give {len(spec.items)} answers ({keys}), comma separated; got {len(parts)}")
    out: list[int | None] = []
    for item, p in zip(spec.items, parts):
        out.append(None if p is None or is_skip(p) else validate_response(spec, p, item.key))
    return out


def check_item(spec: LikertSpec, item: str) -> str:
    if item not in {i.key for i in spec.items}:
        raise UsageError(f"unknown Likert item {item!r} (items: {', '.join(i.key for i in spec.items)})")
    return item


# ---------------------------------------------------------------- which attempt


def schedule_slot(study: Study, pid: str, slot: int) -> dict:
    row = study.conn.execute("SELECT * FROM schedule WHERE participant=? AND slot=?", (pid, slot)).fetchone()
    if row is None:
        n = study.conn.execute("SELECT COUNT(*) FROM schedule WHERE participant=?", (pid,)).fetchone()[0]
        raise UsageError(f"{pid} has no slot {slot} (slots 1 to {n})")
    return dict(row)


def resolve_attempt(study: Study, pid: str, slot: int, attempt: int | None = None) -> int:
    """The attempt answers or scores belong to: ``attempt`` if given (it must exist), else the
    latest attempt of the slot. Refuses a slot that has not been run."""
    require_participant(study, pid)
    schedule_slot(study, pid, slot)
    rows = study.conn.execute(
        "SELECT attempt, status FROM attempts WHERE participant=? AND slot=? ORDER BY attempt", (pid, slot)
    ).fetchall()
    if not rows:
        raise StudyError(f"{pid} slot {slot} has no trial attempt yet; run it first "
                         f"(`skingrip run-trial --participant {pid} --slot {slot}`)")
    if attempt is None:
        return rows[-1]["attempt"]
    if attempt not in {r["attempt"] for r in rows}:
        raise StudyError(f"{pid} slot {slot} has no attempt {attempt} (attempts: {', '.join(str(r['attempt']) for r in rows)})")
    return attempt


# ---------------------------------------------------------------- Likert answers


@dataclass(frozen=True)
class Answer:
    item: str
    response: int | None
    skipped: bool
    answered_at: str


def likert_answers(study: Study, pid: str, slot: int, attempt: int) -> dict[str, Answer]:
    """What is stored for one attempt, by item key (items never asked are absent)."""
    rows = study.conn.execute(
        "SELECT item, response, skipped, answered_at FROM likert WHERE participant=? AND slot=? AND attempt=?",
        (pid, slot, attempt),
    ).fetchall()
    return {r["item"]: Answer(r["item"], r["response"], bool(r["skipped"]), r["answered_at"]) for r in rows}


def _already(pid, slot, attempt, item, old) -> StudyError:
    what = "a skip" if old["skipped"] else f"an answer ({old['response']})"
    return StudyError(
        f"{pid} slot {slot} attempt {attempt} already has {what} for {item}; nothing was changed. Answers are amended, never "
        f"overwritten: `skingrip questionnaire amend --participant {pid} --slot {slot} --item {item} --answer K --reason TEXT`"
    )


def _skip_deviations(pid: str, slot: int, attempt: int, items: list[str]) -> list:
    from skingrip_cli.study.records import Deviation

    return [Deviation("skipped_item", pid, slot, f"{pid} slot {slot} attempt {attempt}: Likert item {item} skipped") for item in items]


def _write(study: Study, pid, slot, attempt, item, response, reason: str | None = None) -> None:
    from skingrip_cli.study.records import insert_deviations, require_reason

    deviations = _skip_deviations(pid, slot, attempt, [item]) if response is None else []
    reason = require_reason(deviations, reason)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        old = conn.execute(
            "SELECT response, skipped FROM likert WHERE participant=? AND slot=? AND attempt=? AND item=?", (pid, slot, attempt, item)
        ).fetchone()
        if old is not None:
            raise _already(pid, slot, attempt, item, old)
        conn.execute(
            "INSERT INTO likert (participant, slot, attempt, item, response, skipped, answered_at, operator) VALUES (?,?,?,?,?,?,?,?)",
            (pid, slot, attempt, item, response, 0 if response is not None else 1, now(), study.operator),
        )
        insert_deviations(conn, study, deviations, reason, attempt)


def record_answer(study: Study, pid: str, slot: int, attempt: int, item: str, response) -> int:
    """Validate and commit one item's answer at once. An item already answered or skipped is
    refused (amend it instead: ``skingrip_cli.study.amendments.amend_likert``). Returns the stored response."""
    spec = likert_spec(study)
    check_item(spec, item)
    value = validate_response(spec, response, item)
    attempt = resolve_attempt(study, pid, slot, attempt)
    _write(study, pid, slot, attempt, item, value)
    return value


def record_skip(study: Study, pid: str, slot: int, attempt: int, item: str, reason: str | None) -> None:
    """Commit that the participant skipped an item (response NULL, skipped = 1), a protocol
    deviation recorded with its ``reason`` (refused without one)."""
    check_item(likert_spec(study), item)
    attempt = resolve_attempt(study, pid, slot, attempt)
    _write(study, pid, slot, attempt, item, None, reason)


def record_answers(study: Study, pid: str, slot: int, answers, *, attempt: int | None = None, reason: str | None = None) -> dict:
    """Store a whole questionnaire given at once (``--answers 7,7,6,5``; ``s`` or None = skip,
    a deviation that needs ``reason``).

    Everything is validated first and written in one transaction: a bad answer stores nothing,
    nor does an item already answered or skipped (amend it instead). Returns {item: response or None}."""
    from skingrip_cli.study.records import insert_deviations, require_reason

    spec = likert_spec(study)
    values = parse_answers(spec, answers)
    attempt = resolve_attempt(study, pid, slot, attempt)
    existing = likert_answers(study, pid, slot, attempt)
    stored = [i.key for i in spec.items if i.key in existing]
    if stored:
        raise StudyError(
            f"{pid} slot {slot} attempt {attempt} already has answers or skips for {', '.join(stored)}; nothing was changed. "
            f"Amend one with `skingrip questionnaire amend --participant {pid} --slot {slot} --item ITEM --answer K --reason TEXT`"
        )
    deviations = _skip_deviations(pid, slot, attempt, [i.key for i, v in zip(spec.items, values) if v is None])
    reason = require_reason(deviations, reason)
    conn = study.conn
    at = now()
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        for item, value in zip(spec.items, values):
            conn.execute(
                "INSERT INTO likert (participant, slot, attempt, item, response, skipped, answered_at, operator) VALUES (?,?,?,?,?,?,?,?)",
                (pid, slot, attempt, item.key, value, 0 if value is not None else 1, at, study.operator),
            )
        insert_deviations(conn, study, deviations, reason, attempt)
    return {item.key: value for item, value in zip(spec.items, values)}


def missing_items(study: Study, pid: str, slot: int, attempt: int) -> list[str]:
    """Items with neither an answer nor a skip for this attempt."""
    have = likert_answers(study, pid, slot, attempt)
    return [i.key for i in likert_spec(study).items if i.key not in have]


# ---------------------------------------------------------------- the final preference questionnaire


@dataclass(frozen=True)
class PreferenceAnswer:
    participant: str
    preferred: str | None
    reasons: tuple[str, ...]
    free_text: str | None
    answered_at: str


def parse_preferred(spec: PreferenceSpec, value) -> str:
    """An effector by key (``skingrip``) or by its number in the protocol (1, 2)."""
    text = str(value or "").strip().lower()
    keys = [k for k, _ in spec.effectors]
    if text.isascii() and text.isdigit() and 1 <= int(text) <= len(keys):
        return keys[int(text) - 1]
    if text in keys:
        return text
    choices = ", ".join(f"{n} {k}" for n, k in enumerate(keys, 1))
    raise UsageError(f"preferred effector {value!r} is not one of: {choices}")


def parse_reasons(spec: PreferenceSpec, value) -> list[str]:
    """Reasons by key (``larger_area``) or number (3), comma separated; in the protocol's order,
    each once. An empty value means no listed reason."""
    parts = value if isinstance(value, list) else [p.strip() for p in str(value or "").split(",")]
    keys = [k for k, _ in spec.reasons]
    chosen: set[str] = set()
    for p in parts:
        t = str(p).strip().lower()
        if not t:
            continue
        if t.isascii() and t.isdigit() and 1 <= int(t) <= len(keys):
            chosen.add(keys[int(t) - 1])
        elif t in keys:
            chosen.add(t)
        else:
            listing = ", ".join(f"{n} {k}" for n, k in enumerate(keys, 1))
            raise UsageError(f"reason {p!r} is not one of the protocol's reasons: {listing}")
    return [k for k in keys if k in chosen]


def check_free_text(spec: PreferenceSpec, text) -> str | None:
    if text is None or not str(text).strip():
        return None
    if not spec.free_text:
        raise UsageError("this protocol has no free-text reason")
    t = str(text).strip()
    if len(t) > 2000:
        raise UsageError("the free-text reason is longer than 2000 characters")
    return t


def preference(study: Study, pid: str) -> PreferenceAnswer | None:
    r = study.conn.execute("SELECT * FROM preferences WHERE participant=?", (pid,)).fetchone()
    if r is None:
        return None
    return PreferenceAnswer(r["participant"], r["preferred"], tuple(json.loads(r["reasons"])), r["free_text"], r["answered_at"])


def preference_answered(pid: str) -> StudyError:
    return StudyError(f"{pid} already answered the preference questionnaire; nothing was changed. Amend it with "
                      f"`skingrip questionnaire amend --participant {pid} --final "
                      "--prefer ...|--reasons ...|--free-text ... --reason TEXT`")


def record_preference(
    study: Study, pid: str, preferred, reasons=(), free_text=None, *, skipped: bool = False
) -> PreferenceAnswer:
    """Validate and commit a participant's final preference: the preferred effector (key or
    number; ``skipped=True`` stores that they named none), the reasons (keys or numbers) and an
    optional free-text reason. Refuses a second answer (amend it instead)."""
    require_participant(study, pid)
    spec = preference_spec(study)
    pref = None if skipped else parse_preferred(spec, preferred)
    keys = parse_reasons(spec, list(reasons) if not isinstance(reasons, str) else reasons)
    text = check_free_text(spec, free_text)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        if conn.execute("SELECT 1 FROM preferences WHERE participant=?", (pid,)).fetchone():
            raise preference_answered(pid)
        conn.execute(
            "INSERT INTO preferences (participant, preferred, reasons, free_text, answered_at, operator) VALUES (?,?,?,?,?,?)",
            (pid, pref, json.dumps(keys), text, now(), study.operator),
        )
    answer = preference(study, pid)
    assert answer is not None  # written above
    return answer
