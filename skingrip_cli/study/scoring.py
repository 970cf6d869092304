"""Cleaning scores from masks: (A_b - A_a) / A_b per view, from the before and after masks of
one attempt (paper Section V-A), recorded with the masks they came from.

A score of a source (automatic, reviewed, imported) needs the newest take of both images of the
view and a mask of that source on each (for reviewed and imported: the same reviewer's). An
automatic mask the segmentation doubts (its confidence below
:data:`~skingrip_cli.quality.REVIEW_BELOW`) gives no score: the view waits for a
reviewer's mask, and :func:`rescore` says why. A view
whose before mask has no cream (A_b = 0) is not scored; :func:`rescore` says why, so the
caller can list it as outstanding ("check the image"). A view where the trial wiped nothing
can measure a little more cream after than before (the masks' own noise): it is recorded as
measured, a small negative percentage, not refused (typed areas are refused, as a typo is likelier
there). Nothing here prints.
"""

from __future__ import annotations

from dataclasses import dataclass

from skingrip_cli.protocol import VIEWS
from skingrip_cli.study import images as IS
from skingrip_cli.study.study import Study


@dataclass(frozen=True)
class ViewScore:
    view: str
    source: str
    reviewer: str
    before_px: int
    after_px: int
    percent: float
    mask_before: int
    mask_after: int


@dataclass(frozen=True)
class Unscored:
    view: str
    source: str
    reviewer: str
    reason: str
    doubtful: bool = False  # an automatic mask the segmentation doubts: a reviewer's mask is wanted


def pair(study: Study, pid: str, slot: int, attempt: int, view: str) -> tuple[IS.ImageRow | None, IS.ImageRow | None]:
    """The newest before and after takes of one view of an attempt (None where missing)."""
    found = {i.phase: i for i in IS.current_images(study, pid, slot, attempt) if i.view == view}
    return found.get("before"), found.get("after")


def view_score(study: Study, pid: str, slot: int, attempt: int, view: str, source: str,
               reviewer: str | None = None) -> ViewScore | Unscored | None:
    """The score of one view from ``source``'s masks; None when a mask or an image is missing."""
    before, after = pair(study, pid, slot, attempt, view)
    if before is None or after is None:
        return None
    mb = IS.latest_mask(study, before.id, source, reviewer)
    ma = IS.latest_mask(study, after.id, source, reviewer)
    if mb is None or ma is None:
        return None
    who = (reviewer or "").strip() if source in IS.REVIEWER_SOURCES else ""
    doubted = [(phase, m) for phase, m in (("before", mb), ("after", ma)) if m.doubtful]
    if doubted:  # not counted until a reviewer saves a mask
        said = "; ".join(f"{phase}: {', '.join(m.doubts) or f'confidence {m.confidence:.2f}'}" for phase, m in doubted)
        return Unscored(view, source, who, f"the automatic mask of the {view} view is doubtful ({said}): "
                                           "review it (skingrip label) before its score counts", doubtful=True)
    if mb.cream_px <= 0:
        return Unscored(view, source, who, f"no cream seen in the {view} view before the trial ({before.path}): "
                                           "check the image (cream on? camera aimed?) and review its mask")
    pct = (mb.cream_px - ma.cream_px) / mb.cream_px * 100.0
    return ViewScore(view, source, who, mb.cream_px, ma.cream_px, pct, mb.id, ma.id)


def rescore(study: Study, pid: str, slot: int, attempt: int, views=None) -> tuple[list[ViewScore], list[Unscored]]:
    """(Re)compute and store every mask-based score the attempt's masks allow: automatic, and
    reviewed/imported per reviewer. Returns what was scored and what could not be."""
    from skingrip_cli.study.scores import record_mask_score

    scored: list[ViewScore] = []
    unscored: list[Unscored] = []
    who = IS.reviewers(study)
    for view in views or VIEWS:
        for source, reviewer in [("automatic", None)] + [(s, r) for s in IS.REVIEWER_SOURCES for r in who]:
            got = view_score(study, pid, slot, attempt, view, source, reviewer)
            if isinstance(got, ViewScore):
                record_mask_score(study, pid, slot, attempt, got)
                scored.append(got)
            elif isinstance(got, Unscored):
                unscored.append(got)
    return scored, unscored


def rescore_image(study: Study, image_id: int) -> tuple[list[ViewScore], list[Unscored]]:
    """After a new mask of an image: rescore that image's view of its attempt."""
    img = IS.get_image(study, image_id)
    return rescore(study, img.participant, img.slot, img.attempt, views=(img.view,))


# ---------------------------------------------------------------- what is outstanding


@dataclass(frozen=True)
class Outstanding:
    participant: str
    slot: int
    attempt: int
    view: str
    what: str
    kind: str = "image"  # image (phases missing), score (no mask gave one) or review (the automatic mask is doubtful)
    phases: tuple[str, ...] = ()  # the images missing (kind image)


def outstanding(study: Study, pid: str | None = None) -> list[Outstanding]:
    """Images and scores still missing for completed attempts: a view without a before or an
    after image, or with both but no score from any mask source (e.g. no cream seen before)."""
    from skingrip_cli.study.scores import MASK_SOURCES, all_scores_by_attempt

    if not study.protocol.cream.sections:
        return []
    q = "SELECT participant, slot, attempt FROM attempts WHERE status='completed'"
    rows = study.conn.execute(q + (" AND participant=?" if pid else "") + " ORDER BY participant, slot, attempt",
                              (pid,) if pid else ()).fetchall()
    scores = all_scores_by_attempt(study.conn)
    out = []
    for p, slot, att in rows:
        have = {(i.view, i.phase) for i in IS.current_images(study, p, slot, att)}
        by_source = scores.get((p, slot, att), {})
        for view in VIEWS:
            missing = [ph for ph in IS.PHASES if (view, ph) not in have]
            if missing:
                out.append(Outstanding(p, slot, att, view, " and ".join(missing) + " image" + ("s" if len(missing) > 1 else ""),
                                       "image", tuple(missing)))
            elif not any(view in by_source.get(s, {}) for s in (*MASK_SOURCES, "typed")):
                auto = view_score(study, p, slot, att, view, "automatic")
                if isinstance(auto, Unscored) and auto.doubtful:
                    out.append(Outstanding(p, slot, att, view, "a reviewed mask (the automatic one is doubtful: skingrip label)",
                                           "review"))
                else:
                    out.append(Outstanding(p, slot, att, view, "a score (no cream seen before the trial? review the masks)", "score"))
    return out
