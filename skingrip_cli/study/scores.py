"""Cleaning scores (paper Section V-A): the share of shaving cream a trial wiped off, per camera view.

``percent = (A_b - A_a) / A_b * 100`` with A_b, A_a the areas of shaving cream before and after
the trial, from manual labelling of the top, side and bottom camera images (any unit, the same
for both). Scores from the operator's labelling (source ``operator``) and from the simulator's
surface grid (source ``simulator``) are stored side by side, never mixed: each row names its
source. Nothing here prints.
"""

from __future__ import annotations

import math

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.protocol import VIEWS
from skingrip_cli.study.questionnaire import resolve_attempt
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

SOURCES = ("operator", "simulator")
"""operator: manual labelling of the camera images; simulator: the sim rig's surface grid."""

PREFERRED_SOURCE_ORDER = ("operator", "simulator")
"""When an attempt has scores from both sources, analysis and export use the operator's."""


def _area(name: str, value) -> float:
    if isinstance(value, bool):
        raise UsageError(f"{name}: {value!r} is not an area")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name}: {value!r} is not a number") from None
    if not math.isfinite(x):
        raise UsageError(f"{name}: {value!r} is not a finite number")
    return x


def percent_cleaned(before, after) -> float:
    """(A_b - A_a) / A_b * 100. Refuses A_b <= 0, A_a < 0 and A_a > A_b (cream cannot grow)."""
    a_b = _area("--before", before)
    a_a = _area("--after", after)
    if a_b <= 0:
        raise UsageError(f"--before must be a positive area of shaving cream (got {before}); a view without cream cannot be scored")
    if a_a < 0:
        raise UsageError(f"--after must not be negative (got {after})")
    if a_a > a_b:
        raise UsageError(f"--after ({after}) is larger than --before ({before}): the area of cream cannot grow during a trial")
    return (a_b - a_a) / a_b * 100.0


def check_view(view: str) -> str:
    v = str(view or "").strip().lower()
    if v not in VIEWS:
        raise UsageError(f"unknown view {view!r}: choose one of {', '.join(VIEWS)}")
    return v


def check_source(source: str) -> str:
    if source not in SOURCES:
        raise UsageError(f"unknown score source {source!r}: choose one of {', '.join(SOURCES)}")
    return source


def record_score(
    study: Study,
    pid: str,
    slot: int,
    attempt: int | None,
    view: str,
    before,
    after,
    source: str = "operator",
    *,
    replace: bool = False,
) -> dict:
    """Validate and commit one cleaning score; ``attempt=None`` means the slot's latest attempt.

    Refuses bad areas, an unknown view or source, a slot that was never run, and a second score
    of the same (attempt, view, source) unless ``replace``. Returns the stored row."""
    view = check_view(view)
    source = check_source(source)
    pct = percent_cleaned(before, after)
    attempt = resolve_attempt(study, pid, slot, attempt)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        old = conn.execute(
            "SELECT percent FROM cleaning_scores WHERE participant=? AND slot=? AND attempt=? AND view=? AND source=?",
            (pid, slot, attempt, view, source),
        ).fetchone()
        if old is not None and not replace:
            raise StudyError(
                f"{pid} slot {slot} attempt {attempt} already has {'an' if source == 'operator' else 'a'} {source} score for the {view} view "
                f"({old['percent']:.1f} %); nothing was changed (use --replace to replace it)"
            )
        conn.execute(
            "INSERT OR REPLACE INTO cleaning_scores (participant, slot, attempt, view, source, area_before, area_after, percent, scored_at) "
            "VALUES (?,?,?,?,?,?,?,?,?)",
            (pid, slot, attempt, view, source, float(before), float(after), pct, now()),
        )
    return {"participant": pid, "slot": slot, "attempt": attempt, "view": view, "source": source,
            "area_before": float(before), "area_after": float(after), "percent": pct}


def attempt_scores(study: Study, pid: str, slot: int, attempt: int) -> dict[str, dict[str, float]]:
    """{source: {view: percent}} for one attempt."""
    out: dict[str, dict[str, float]] = {}
    for r in study.conn.execute(
        "SELECT view, source, percent FROM cleaning_scores WHERE participant=? AND slot=? AND attempt=?", (pid, slot, attempt)
    ):
        out.setdefault(r["source"], {})[r["view"]] = r["percent"]
    return out


def choose_source(by_source: dict[str, dict[str, float]]) -> str | None:
    """The source an attempt's cleaning % is reported from: the operator's labelling whenever the
    operator scored any view of it, else the simulator's. Views are never mixed across sources
    (a view the chosen source did not score stays empty)."""
    for s in PREFERRED_SOURCE_ORDER:
        if by_source.get(s):
            return s
    return None


def all_scores_by_attempt(conn) -> dict[tuple[str, int, int], dict[str, dict[str, float]]]:
    """{(participant, slot, attempt): {source: {view: percent}}} for the whole study."""
    out: dict = {}
    for r in conn.execute("SELECT participant, slot, attempt, view, source, percent FROM cleaning_scores"):
        out.setdefault((r[0], r[1], r[2]), {}).setdefault(r[4], {})[r[3]] = r[5]
    return out
