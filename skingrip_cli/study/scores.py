"""Cleaning scores (paper Section V-A): the share of shaving cream a trial wiped off, per camera view.

``percent = (A_b - A_a) / A_b * 100`` with A_b, A_a the areas of shaving cream before and after
the trial in the top, side and bottom camera images. Every row names its source:

* ``reviewed``  - masks corrected and saved on the review page (per reviewer)
* ``imported``  - masks labelled elsewhere (labelme, COCO) and imported (per reviewer)
* ``automatic`` - the automatic masks computed at capture
* ``typed``     - areas the operator typed from their own labelling (any unit, the same for both)
* ``simulator`` - the sim rig's surface grid (rehearsals: what the simulated cameras should see)

Mask-based rows name the two masks they came from. The analysis takes, per slot and view, the
first source of :data:`PREFERRED_SOURCE_ORDER` that scored it (for reviewed and imported, the
primary reviewer's: the first who reviewed in this study). Nothing here prints.
"""

from __future__ import annotations

import math

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.protocol import VIEWS
from skingrip_cli.study.questionnaire import resolve_attempt
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

PREFERRED_SOURCE_ORDER = ("reviewed", "imported", "automatic", "typed", "simulator")
"""Per slot and view, the analysis uses the first of these that scored it."""
SOURCES = PREFERRED_SOURCE_ORDER
MASK_SOURCES = ("reviewed", "imported", "automatic")
SOURCE_LEVELS = {
    "reviewed": "masks corrected on the review page (skingrip label)",
    "imported": "masks labelled elsewhere and imported (labelme, COCO)",
    "automatic": "the automatic cream masks computed at capture",
    "typed": "areas typed by the operator from their own labelling",
    "simulator": "the simulator's surface grid (rehearsal)",
}


def _area(name: str, value) -> float:
    if isinstance(value, bool):
        raise UsageError(f"the area {name}: {value!r} is not an area")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"the area {name}: {value!r} is not a number") from None
    if not math.isfinite(x):
        raise UsageError(f"the area {name}: {value!r} is not a finite number")
    return x


def percent_cleaned(before, after) -> float:
    """(A_b - A_a) / A_b * 100. Refuses A_b <= 0, A_a < 0 and A_a > A_b (cream cannot grow).
    The messages name the areas, not the command's flags: the session's prompt asks for them too."""
    a_b = _area("before", before)
    a_a = _area("after", after)
    if a_b <= 0:
        raise UsageError(f"the area before must be a positive area of shaving cream (got {before}); a view without cream cannot be scored")
    if a_a < 0:
        raise UsageError(f"the area after must not be negative (got {after})")
    if a_a > a_b:
        raise UsageError(f"the area after ({after}) is larger than the area before ({before}): the area of cream cannot grow "
                         "during a trial (before comes first)")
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
    source: str = "typed",
) -> dict:
    """Validate and commit one cleaning score; ``attempt=None`` means the slot's latest attempt.

    Refuses bad areas, an unknown view or source, a slot that was never run, and a second score
    of the same (attempt, view, source): a score is amended (``amendments.amend_score``), never
    overwritten. Returns the stored row."""
    view = check_view(view)
    source = check_source(source)
    pct = percent_cleaned(before, after)
    attempt = resolve_attempt(study, pid, slot, attempt)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        old = conn.execute(
            "SELECT percent FROM cleaning_scores WHERE participant=? AND slot=? AND attempt=? AND view=? AND source=? AND reviewer=''",
            (pid, slot, attempt, view, source),
        ).fetchone()
        if old is not None:
            raise StudyError(
                f"{pid} slot {slot} attempt {attempt} already has a {source} score for the {view} view "
                f"({old['percent']:.1f} %); nothing was changed. Amend it with `skingrip score amend --participant {pid} "
                f"--slot {slot} --attempt {attempt} --view {view} --before A --after A --reason TEXT`"
            )
        conn.execute(
            "INSERT INTO cleaning_scores (participant, slot, attempt, view, source, area_before, area_after, percent, scored_at,"
            " operator) VALUES (?,?,?,?,?,?,?,?,?,?)",
            (pid, slot, attempt, view, source, float(before), float(after), pct, now(), study.operator),
        )
    return {"participant": pid, "slot": slot, "attempt": attempt, "view": view, "source": source,
            "area_before": float(before), "area_after": float(after), "percent": pct}


def record_mask_score(study: Study, pid: str, slot: int, attempt: int, score) -> None:
    """Store (or update, after a mask changed) a mask-based score: a
    :class:`~skingrip_cli.study.scoring.ViewScore`. The masks themselves keep every version."""
    if score.source not in MASK_SOURCES:
        raise UsageError(f"{score.source!r} is not a mask source")
    with study.conn as conn:
        conn.execute(
            "INSERT OR REPLACE INTO cleaning_scores (participant, slot, attempt, view, source, reviewer, area_before, area_after,"
            " percent, scored_at, mask_before, mask_after, operator) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (pid, slot, attempt, score.view, score.source, score.reviewer, float(score.before_px), float(score.after_px),
             score.percent, now(), score.mask_before, score.mask_after, study.operator),
        )


REVIEWERS_SQL = "SELECT reviewer FROM masks WHERE reviewer IS NOT NULL GROUP BY reviewer ORDER BY MIN(id)"
"""Everyone who reviewed or imported masks, in the order they first did."""
PRIMARY_REVIEWER_SQL = f"({REVIEWERS_SQL} LIMIT 1)"
"""The study's primary reviewer: whoever reviewed or imported masks first. Other reviewers'
scores are kept (agreement) but not analysed."""


def attempt_scores(study: Study, pid: str, slot: int, attempt: int) -> dict[str, dict[str, float]]:
    """{source: {view: percent}} for one attempt (reviewed and imported: the primary reviewer's)."""
    return all_scores_by_attempt(study.conn, (pid, slot, attempt)).get((pid, slot, attempt), {})


def choose_by_view(by_source: dict[str, dict[str, float]], views) -> dict[str, tuple[str, float]]:
    """{view: (source, percent)}: per view the first source of PREFERRED_SOURCE_ORDER that scored
    it. A view no source scored is absent."""
    out = {}
    for v in views:
        for s in PREFERRED_SOURCE_ORDER:
            if v in by_source.get(s, {}):
                out[v] = (s, by_source[s][v])
                break
    return out


def all_scores_by_attempt(conn, only: tuple[str, int, int] | None = None) -> dict[tuple[str, int, int], dict[str, dict[str, float]]]:
    """{(participant, slot, attempt): {source: {view: percent}}} for the whole study (or one
    attempt); reviewed and imported scores are the primary reviewer's."""
    q = ("SELECT participant, slot, attempt, view, source, percent FROM cleaning_scores"
         f" WHERE (reviewer = '' OR reviewer = {PRIMARY_REVIEWER_SQL})")
    args: tuple = ()
    if only is not None:
        q += " AND participant=? AND slot=? AND attempt=?"
        args = only
    out: dict = {}
    for r in conn.execute(q, args):
        out.setdefault((r[0], r[1], r[2]), {}).setdefault(r[4], {})[r[3]] = r[5]
    return out
