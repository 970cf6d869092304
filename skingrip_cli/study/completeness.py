"""What is still outstanding per participant: the study's record is complete when none is.

``open_items`` lists, per participant, the Likert items neither answered nor skipped and those
skipped, the views of completed attempts missing an image or a score
(:func:`skingrip_cli.study.scoring.outstanding`), the final questionnaire once every slot is
done, and the draft incidents of safety stops. ``study status`` and the end of ``session`` show
them; ``session`` offers each. A withdrawn participant owes nothing but their open incidents.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from skingrip_cli.study.study import Study

KINDS = {
    "likert_missing": "Likert items of a completed trial neither answered nor skipped",
    "likert_skipped": "Likert items the participant skipped (they may answer them later)",
    "image": "a view of a completed trial without its before or after image",
    "score": "a view with both images but no cleaning score",
    "review": "a view whose automatic mask is doubtful: its score waits for a reviewer's mask",
    "final": "the final preference questionnaire, once every slot is done",
    "incident": "a draft incident opened by a safety stop: complete or dismiss it",
}


@dataclass(frozen=True)
class OpenItem:
    participant: str
    kind: str  # one of KINDS
    what: str  # what is missing, for a person
    command: str  # the command that does it
    slot: int | None = None
    attempt: int | None = None
    view: str | None = None
    items: tuple[str, ...] = ()  # the Likert items (likert_*), or the phases missing (image: before, after)
    incident: int | None = None

    def as_dict(self) -> dict:
        return asdict(self) | {"items": list(self.items)}


def _likert(study: Study, pid: str) -> list[OpenItem]:
    from skingrip_cli.study import questionnaire as Q

    out = []
    rows = study.conn.execute("SELECT slot, attempt FROM attempts WHERE participant=? AND status='completed' ORDER BY slot, attempt",
                              (pid,)).fetchall()
    for slot, att in rows:
        ask = f"skingrip questionnaire --participant {pid} --slot {slot}"
        missing = tuple(Q.missing_items(study, pid, slot, att))
        if missing:
            out.append(OpenItem(pid, "likert_missing", f"slot {slot} attempt {att}: {len(missing)} Likert item"
                                f"{'s' if len(missing) > 1 else ''} not asked ({', '.join(missing)})", ask, slot, att, items=missing))
        skipped = tuple(k for k, a in Q.likert_answers(study, pid, slot, att).items() if a.skipped)
        if skipped:
            out.append(OpenItem(pid, "likert_skipped", f"slot {slot} attempt {att}: Likert item{'s' if len(skipped) > 1 else ''} "
                                f"skipped ({', '.join(skipped)})", ask, slot, att, items=skipped))
    return out


def _views(study: Study, pid: str) -> list[OpenItem]:
    from skingrip_cli.study.scoring import outstanding

    out = []
    for o in outstanding(study, pid):
        cmd = {"score": f"skingrip score --participant {pid} --slot {o.slot} --view {o.view} --before A --after A",
               "review": "skingrip label --reviewer NAME"}.get(o.kind) or (
            f"skingrip capture --participant {pid} --slot {o.slot} --attempt {o.attempt} --view {o.view} --when {o.phases[0]}")
        out.append(OpenItem(pid, o.kind, f"slot {o.slot} attempt {o.attempt} {o.view} view: {o.what}", cmd,
                            o.slot, o.attempt, o.view, o.phases))
    return out


def _final(study: Study, pid: str) -> list[OpenItem]:
    from skingrip_cli.study.attempts import next_slot
    from skingrip_cli.study.questionnaire import preference

    if next_slot(study, pid) is not None or preference(study, pid) is not None:
        return []
    return [OpenItem(pid, "final", "the final questionnaire (preference and reasons)",
                     f"skingrip questionnaire --participant {pid} --final")]


def _incidents(study: Study, pid: str) -> list[OpenItem]:
    from skingrip_cli.study.incidents import list_incidents

    return [OpenItem(pid, "incident", f"draft incident {i.id} (slot {i.slot}): {i.description}",
                     f"skingrip incident complete {i.id} --severity .. --category .. | skingrip incident dismiss {i.id} --reason ..",
                     i.slot, i.attempt, incident=i.id)
            for i in list_incidents(study, pid, open_only=True)]


def open_items(study: Study, pid: str) -> list[OpenItem]:
    """Everything still outstanding for ``pid``, in the order a session offers it."""
    from skingrip_cli.study.participants import is_enrolled, withdrawal

    if withdrawal(study, pid) is not None:
        return _incidents(study, pid)
    if not is_enrolled(study, pid):
        return []
    return _likert(study, pid) + _views(study, pid) + _final(study, pid) + _incidents(study, pid)


def summary_text(items: list[OpenItem]) -> str:
    """One line of what is open, by kind, with where to do it; empty when nothing is."""
    parts = []
    skipped = sum(len(i.items) for i in items if i.kind == "likert_skipped")
    if skipped:
        pid = items[0].participant
        parts.append(f"{skipped} questionnaire item{'s' if skipped > 1 else ''} skipped "
                     f"(ask again with skingrip questionnaire --participant {pid} --slot N)")
    missing = sum(len(i.items) for i in items if i.kind == "likert_missing")
    if missing:
        parts.append(f"{missing} questionnaire item{'s' if missing > 1 else ''} not asked")
    views = sum(1 for i in items if i.kind in ("image", "score"))
    if views:
        parts.append(f"{views} view{'s' if views > 1 else ''} without images or a score (skingrip study status)")
    doubtful = sum(1 for i in items if i.kind == "review")
    if doubtful:
        parts.append(f"{doubtful} view{'s' if doubtful > 1 else ''} whose automatic mask is doubtful, to review (skingrip label)")
    if any(i.kind == "final" for i in items):
        parts.append("the final questionnaire")
    drafts = sum(1 for i in items if i.kind == "incident")
    if drafts:
        parts.append(f"{drafts} draft incident{'s' if drafts > 1 else ''} to complete or dismiss (skingrip incident list --open)")
    return "; ".join(parts)
