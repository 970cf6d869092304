"""``skingrip capture``: the before and after images of a trial, one per camera view, and the
prompts ``session`` and ``run-trial`` use to take them (before: once the cream is on; after: once
the tool has backed away); and the reference views of the bare limb (``--when reference``: before
its first cream), which the automatic masks of that limb are then found against."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import ParticipantOpt, StudyOpt, study_dir


def report_lines(report) -> list[str]:
    out = []
    for t in report.taken:
        if t.automatic is None:
            out.append(f"  {t.view:<6} {t.image.width}x{t.image.height}  reference (the bare limb)  {t.image.path}")
            continue
        # against a reference the cream is what changed: the limb itself is not measured there
        limb = "" if t.against is not None else f" on a limb of {t.limb_px} px"
        out.append(f"  {t.view:<6} {t.image.width}x{t.image.height}  cream {t.automatic.cream_px} px{limb} "
                   f"(automatic mask) {t.how}  {t.image.path}")
    for view, why in report.failed.items():
        out.append(f"  {view:<6} NO IMAGE: {why}")
    for sc in report.scored:
        if sc.source == "automatic":
            out.append(f"  {sc.view} view: {sc.percent:.1f} % cleaned (automatic masks: {sc.before_px} -> {sc.after_px} px)")
    for u in report.unscored:
        out.append(f"  {u.view} view not scored: {u.reason}")
    return out


def heading(report) -> str:
    """What the images are: a trial's, or the bare limb's reference views."""
    if report.phase == "reference":
        return f"Reference images of {report.participant}'s bare {report.limb} (taken for slot {report.slot}):"
    return f"{report.phase.capitalize()} images of {report.participant} slot {report.slot} attempt {report.attempt}:"


def take_images(study, pid: str, slot: int, phase: str, interactive: bool, *, attempt: int | None = None,
                views: list[str] | None = None):
    """Take the images of one phase (``views``, default all three); at a terminal the operator sees
    what each camera gave and can retake, and a failed camera needs a confirmation to go on without
    its view (q stops: exit 130). Returns the last report, or None when the study has no cameras to take them with."""
    from skingrip_cli.cli.prompts import choose
    from skingrip_cli.errors import OperatorAbort, UsageError
    from skingrip_cli.usecases.capture import capture

    if not study.protocol.cream.sections:
        return None
    asked = views
    while True:
        try:
            report = capture(study, pid, slot, phase, attempt=attempt, views=views)
        except UsageError as exc:
            if phase == "after" and "no before images" in str(exc):
                typer.echo(f"No after images: {exc}", err=True)
                return None
            if "devices set --camera" not in str(exc):
                raise
            typer.echo(f"No {phase} images: {exc}; they are listed as outstanding.", err=True)
            return None
        attempt = report.attempt
        typer.echo(heading(report))
        for line in report_lines(report):
            typer.echo(line)
        if not interactive:
            return report
        if report.failed:
            gone = ", ".join(report.failed)
            a = choose(f"The {gone} camera gave no image.", {"r": f"retake {gone}", "y": f"go on without the {gone} view", "q": "stop"})
            if a == "r":
                views = list(report.failed)
                continue
            if a == "q":
                raise OperatorAbort(f"stopped at the {phase} images: the {gone} camera gave no image")
            return report
        if choose("Keep these images?", {"r": "retake them all", "k": "keep"}) == "r":
            views = asked
            continue
        return report


def capture_cmd(
    ctx: typer.Context,
    participant: ParticipantOpt,
    slot: Annotated[int, typer.Option("--slot", help="Slot of the trial the images belong to.")],
    when: Annotated[str, typer.Option("--when", help="before (cream on, before the trial), after (the tool backed away) "
                                      "or reference (the bare limb on its holder, before its first cream).")],
    attempt: Annotated[Optional[int], typer.Option("--attempt", help="Attempt (default: before, the next one; after, the latest).")] = None,
    view: Annotated[Optional[list[str]], typer.Option("--view", help="Only this view (repeatable; default all three).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print what was stored as JSON.")] = False,
    study: StudyOpt = None,
):
    """Take one image per camera view (after a few warm-up frames), store it losslessly with its
    camera settings and sha256, and compute its automatic cream mask (against the limb's
    reference views when they were taken); after images are scored against the before images of
    the same attempt. Exit 1 if a camera gave no image."""
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        from skingrip_cli.usecases.capture import capture

        report = capture(s, participant, slot, when, attempt=attempt, views=view)
    if as_json:
        typer.echo(json.dumps({
            "participant": report.participant, "slot": report.slot, "attempt": report.attempt, "when": report.phase,
            "images": [{"view": t.view, "path": t.image.path, "sha256": t.image.sha256, "width": t.image.width,
                        "height": t.image.height, "cream_px": t.automatic.cream_px if t.automatic else None,
                        "limb_px": t.limb_px if t.automatic else None,
                        "reference": t.against.path if t.against is not None else None} for t in report.taken],
            "failed": report.failed,
            "scores": [{"view": sc.view, "source": sc.source, "percent": sc.percent} for sc in report.scored],
            "unscored": [{"view": u.view, "reason": u.reason} for u in report.unscored],
        }, indent=2))
    else:
        typer.echo(heading(report))
        for line in report_lines(report):
            typer.echo(line)
    if report.failed:
        if not as_json:
            typer.echo(f"Retake with `skingrip capture --participant {participant} --slot {slot} --when {report.phase} "
                       + " ".join(f"--view {v}" for v in report.failed) + "`.", err=True)
        raise typer.Exit(1)
