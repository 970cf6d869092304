"""Enrollment: pseudonymous participants, their consent and their limb measurements (paper
Section IV)."""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.protocol import ID_SAFE
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

SEXES = ("female", "male", "other", "undisclosed")

# Plausible ranges for adult participants; outside them a value is refused as a typo.
RANGES = {
    "age_years": (18.0, 110.0),
    "weight_kg": (30.0, 250.0),
    "height_cm": (120.0, 230.0),
    "arm_length_cm": (20.0, 100.0),
    "leg_length_cm": (15.0, 80.0),
    "diameter_cm": (3.0, 30.0),
}


@dataclass(frozen=True)
class LimbMeasurement:
    limb: str
    length_cm: float
    diameters_cm: tuple[float, ...]  # one per section, from the limb's start (wrist/ankle) to its end


def check_number(name: str, value, unit: str) -> float:
    try:
        x = float(value)
    except OverflowError:  # an integer beyond any float: a number, and implausible
        x = math.inf
    except (TypeError, ValueError):
        raise UsageError(f"{name}: {_shown(value, True)} is not a number") from None
    lo, hi = RANGES[name if name in RANGES else "diameter_cm"]
    if not math.isfinite(x) or not lo <= x <= hi:
        raise UsageError(f"{name}: {_shown(value)} {unit} is implausible (expected {lo:g} to {hi:g} {unit})")
    return x


def _shown(value, as_repr: bool = False, limit: int = 40) -> str:
    """The value as given, for a message; cut short (an int of 5000 digits cannot even be shown)."""
    try:
        text = repr(value) if as_repr else str(value)
    except ValueError:
        text = f"a {type(value).__name__} too long to show"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def parse_diameters(text: str | list | tuple, limb: str, sections: int) -> tuple[float, ...]:
    """``sections`` diameters (cm) from a list or a text separated by commas or by spaces
    (``6,7,8,9,10``, ``6, 7, 8, 9, 10``, ``6 7 8 9 10``); with commas an empty value (a doubled
    or trailing comma) counts, and is refused."""
    if isinstance(text, (list, tuple)):
        parts = list(text)
    else:
        t = str(text).strip()
        parts = [p.strip() for p in t.split(",")] if "," in t else t.split()
    if len(parts) != sections:
        raise UsageError(f"{limb} diameters: give {sections} values (one per section, cm, separated by commas or spaces), got {len(parts)}")
    return tuple(check_number("diameter_cm", p, "cm") for p in parts)


def check_participant_id(study: Study, pid: str) -> str:
    if not ID_SAFE.match(pid or ""):
        raise UsageError(f"participant ID {pid!r} is not a pseudonym: use letters, digits, _ or - only (like P01)")
    ids = study.protocol.participants.ids()
    if pid not in ids:
        raise UsageError(
            f"participant ID {pid!r} is not in this study's allocation ({ids[0]}..{ids[-1]}, format "
            f"{study.protocol.participants.id_format!r})"
        )
    return pid


def validate_demographics(age=None, sex=None, weight=None, height=None) -> dict:
    out: dict[str, float | str | None] = {"age_years": None, "sex": None, "weight_kg": None, "height_cm": None}
    if age is not None:
        out["age_years"] = check_number("age_years", age, "years")
    if sex is not None:
        if not isinstance(sex, str):
            raise UsageError(f"sex: {_shown(sex, True)} is not one of {', '.join(SEXES)}")
        s = sex.strip().lower()
        s = {"f": "female", "m": "male"}.get(s, s)
        if s not in SEXES:
            raise UsageError(f"sex: {sex!r} is not one of {', '.join(SEXES)}")
        out["sex"] = s
    if weight is not None:
        out["weight_kg"] = check_number("weight_kg", weight, "kg")
    if height is not None:
        out["height_cm"] = check_number("height_cm", height, "cm")
    return out


def validate_limb(study: Study, limb: str, length, diameters) -> LimbMeasurement:
    if limb not in study.protocol.limbs:
        raise UsageError(f"limb {limb!r} is not in the protocol ({', '.join(study.protocol.limbs)})")
    length_cm = check_number(f"{limb}_length_cm", length, "cm")
    d = parse_diameters(diameters, limb, study.protocol.measurements.sections)
    return LimbMeasurement(limb, length_cm, d)


def is_enrolled(study: Study, pid: str) -> bool:
    return study.conn.execute("SELECT 1 FROM participants WHERE id=?", (pid,)).fetchone() is not None


def refuse_enrolled(study: Study, pid: str) -> None:
    """An ID is enrolled once: refused if enrolled, or if its participant withdrew (the ID was allocated)."""
    if is_enrolled(study, pid):
        raise StudyError(f"participant {pid} is already enrolled; nothing was changed")
    gone = withdrawal(study, pid)
    if gone is not None:
        raise StudyError(f"participant {pid} withdrew on {gone.withdrawn_at[:10]}; an allocated ID is never enrolled again")


def enroll(study: Study, pid: str, demographics: dict, limbs: list[LimbMeasurement], consent=None) -> None:
    """Store a participant, their measurements and their consent (a :class:`Consent`, if
    given) in one transaction (all or nothing)."""
    check_participant_id(study, pid)
    refuse_enrolled(study, pid)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        conn.execute(
            "INSERT INTO participants (id, age_years, sex, weight_kg, height_cm, enrolled_at) VALUES (?,?,?,?,?,?)",
            (pid, demographics["age_years"], demographics["sex"], demographics["weight_kg"], demographics["height_cm"], now()),
        )
        for m in limbs:
            _insert_limb(conn, pid, m)
        if consent is not None:
            record_consent(study, pid, consent, conn)


def _insert_limb(conn, pid: str, m: LimbMeasurement) -> None:
    conn.execute(
        "INSERT INTO limb_measurements VALUES (?,?,?,?,?)",
        (pid, m.limb, m.length_cm, json.dumps(list(m.diameters_cm)), now()),
    )


def record_measurement(study: Study, pid: str, m: LimbMeasurement) -> None:
    """Add one limb's measurements of an enrolled participant; stored ones are amended, never
    replaced (``skingrip participant amend``)."""
    if not is_enrolled(study, pid):
        raise StudyError(f"participant {pid} is not enrolled; add them with `skingrip participant add {pid}`")
    if m.limb in limb_measurements(study, pid):
        raise StudyError(f"{pid}'s {m.limb} is already measured; nothing was changed. Correct it with "
                         f"`skingrip participant amend {pid} --{m.limb}-length CM --{m.limb}-diameters D1,..,D5 --reason TEXT`")
    _insert_limb(study.conn, pid, m)


def limb_measurements(study: Study, pid: str) -> dict[str, LimbMeasurement]:
    rows = study.conn.execute("SELECT * FROM limb_measurements WHERE participant=?", (pid,)).fetchall()
    return {r["limb"]: LimbMeasurement(r["limb"], r["length_cm"], tuple(json.loads(r["diameters_cm"]))) for r in rows}


def require_participant(study: Study, pid: str) -> None:
    check_participant_id(study, pid)
    if not is_enrolled(study, pid):
        gone = withdrawal(study, pid)
        if gone is not None:
            raise StudyError(f"participant {pid} withdrew on {gone.withdrawn_at[:10]} and their data was deleted")
        raise StudyError(f"participant {pid} is not enrolled; add them with `skingrip participant add {pid}`")


@dataclass(frozen=True)
class Withdrawal:
    """A participant's withdrawal: the tombstone that stays when their data is deleted."""

    participant: str
    withdrawn_at: str
    reason: str
    operator: str | None
    slots_completed: int
    slots_cancelled: int
    data_deleted: bool
    deleted: dict  # rows deleted per table, and "files" (with --delete-data), else {}
    data_deleted_at: str | None = None  # when, by whom and why (at the withdrawal, or later)
    data_deleted_by: str | None = None
    deletion_reason: str | None = None

    @classmethod
    def from_row(cls, r) -> Withdrawal:
        """From a ``withdrawals`` row."""
        return cls(r["participant"], r["withdrawn_at"], r["reason"], r["operator"], r["slots_completed"], r["slots_cancelled"],
                   bool(r["data_deleted"]), json.loads(r["deleted"]) if r["deleted"] else {},
                   r["data_deleted_at"], r["data_deleted_by"], r["deletion_reason"])


def withdrawal(study: Study, pid: str) -> Withdrawal | None:
    r = study.conn.execute("SELECT * FROM withdrawals WHERE participant=?", (pid,)).fetchone()
    return None if r is None else Withdrawal.from_row(r)


def require_active(study: Study, pid: str) -> None:
    """An enrolled participant who has not withdrawn: trials, calibrations, registrations and
    sessions refuse a withdrawn one (exit 2, one line)."""
    require_participant(study, pid)
    gone = withdrawal(study, pid)
    if gone is not None:
        raise StudyError(f"participant {pid} withdrew on {gone.withdrawn_at[:10]} ({gone.reason}): "
                         "their remaining slots are cancelled; nothing was run")


# ---------------------------------------------------------------- consent


@dataclass(frozen=True)
class Consent:
    date: str
    form: str | None


def check_consent(study: Study, date, form=None) -> Consent:
    """A consent date (YYYY-MM-DD, not in the future) and the form's version (the protocol's
    ``consent.form_version`` by default; another version is refused)."""
    try:
        d = _dt.date.fromisoformat(str(date or "").strip())
    except ValueError:
        raise UsageError(f"consent date {date!r} is not a date YYYY-MM-DD") from None
    if d > _dt.date.today():
        raise UsageError(f"consent date {d} is in the future")
    expected = study.protocol.consent.form_version
    form = str(form).strip() if form is not None and str(form).strip() else expected
    if expected is not None and form != expected:
        raise UsageError(f"consent form {form!r} is not this protocol's form version {expected!r}")
    return Consent(d.isoformat(), form)


def record_consent(study: Study, pid: str, consent: Consent, conn=None) -> None:
    """Store a participant's consent (``conn`` inside the enrollment's transaction)."""
    c = conn or study.conn
    c.execute("UPDATE participants SET consent_date=?, consent_form=?, consent_recorded_at=?, consent_operator=? WHERE id=?",
              (consent.date, consent.form, now(), study.operator, pid))


def consent_of(study: Study, pid: str) -> Consent | None:
    r = study.conn.execute("SELECT consent_date, consent_form FROM participants WHERE id=?", (pid,)).fetchone()
    return Consent(r[0], r[1]) if r is not None and r[0] else None


def require_consent(study: Study, pid: str) -> None:
    """When the protocol requires consent: refuse a participant without it (exit 2)."""
    if study.protocol.consent.required and consent_of(study, pid) is None:
        raise StudyError(f"{pid} has no recorded consent, which this protocol requires: record it with "
                         f"`skingrip participant consent {pid} --date YYYY-MM-DD`")
