"""The options the commands share (``--study``, ``--json``, ``--participant``, the pseudonymity
confirmation ``--yes``, a deviation's or an amendment's ``--reason``, an operator's ``--note``,
the enrollment's measurements) and the checks of the free text they take."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

StudyOpt = Annotated[
    Optional[Path],
    typer.Option("--study", help="Study directory (else $SKINGRIP_STUDY, else the current directory).", show_default=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON (stable; see docs/data.md, 'JSON output').")]
ParticipantOpt = Annotated[str, typer.Option("--participant", help="Participant pseudonym (P01...).", show_default=False)]
YesOpt = Annotated[bool, typer.Option("--yes", help="Store free text even if it looks like a name, e-mail or phone number "
                                                    "(without a terminal such text is refused otherwise).")]
ReasonOpt = Annotated[Optional[str], typer.Option("--reason", help="Why (recorded with the amendment or deviation).", show_default=False)]
NoteOpt = Annotated[Optional[str], typer.Option("--note", help="An operator's note stored with this record.", show_default=False)]

# demographics and limb measurements (participant add, participant amend)
AgeOpt = Annotated[Optional[str], typer.Option(help="Age, years.")]
SexOpt = Annotated[Optional[str], typer.Option(help="female, male, other or undisclosed.")]
WeightOpt = Annotated[Optional[str], typer.Option(help="Weight, kg.")]
HeightOpt = Annotated[Optional[str], typer.Option(help="Height, cm.")]
ArmLengthOpt = Annotated[Optional[str], typer.Option(help="Arm length wrist to shoulder, cm.")]
ArmDiametersOpt = Annotated[Optional[str], typer.Option(help="Five section diameters wrist to shoulder, cm: d1,..,d5.")]
LegLengthOpt = Annotated[Optional[str], typer.Option(help="Lower-leg length ankle to knee, cm.")]
LegDiametersOpt = Annotated[Optional[str], typer.Option(help="Five section diameters ankle to knee, cm: d1,..,d5.")]


def study_dir(ctx: typer.Context, study: Optional[Path]) -> Optional[Path]:
    """--study given after the subcommand wins over one given before it (the root's, in ``ctx.obj``)."""
    if study is not None:
        return study
    root = ctx.find_root()
    return (root.obj or {}).get("study")


def confirm_free_text(*texts: str | None, yes: bool) -> None:
    """Free text that looks like it identifies a person (a name, an e-mail address, a phone
    number): a warning, then a confirmation at a terminal; refused without one unless ``--yes``."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.pseudonymity import identifying_hints

    hints = [h for t in texts for h in identifying_hints(t)]
    if not hints:
        return
    what = "the text looks like it identifies a person: " + ", ".join(hints) + " (participants are known by pseudonyms only)"
    if yes:
        typer.echo(f"warning: {what}; stored as confirmed with --yes", err=True)
        return
    if sys.stdin.isatty():
        typer.echo(f"warning: {what}")
        from skingrip_cli.cli.prompts import yes_no

        if yes_no("Store it anyway?"):
            return
        raise UsageError("nothing was stored; rephrase the text without identifying details")
    raise UsageError(f"{what}; nothing was stored. Rephrase it, or confirm with --yes")


def with_reason(call, reason: str | None, ask: bool, yes: bool):
    """``call(reason)``; if it needs a reason for protocol deviations (``ReasonRequired``) and
    none was given, the reason is asked at a terminal (``ask``) and the call made again."""
    from skingrip_cli.errors import ReasonRequired

    confirm_free_text(reason, yes=yes)
    try:
        return call(reason)
    except ReasonRequired as exc:
        if not ask or reason is not None:
            raise
        return call(reason_for(exc.deviations, None, True, yes))


def reason_for(deviations: list, reason: str | None, ask: bool, yes: bool) -> str | None:
    """The reason for protocol deviations: given, else asked at a terminal (``ask``); the library
    refuses them without one."""
    if deviations and reason is None and ask:
        typer.echo("Protocol deviation: " + "; ".join(d.detail for d in deviations) + ".")
        reason = input("Reason (recorded; Enter gives none and stops): ").strip() or None
    confirm_free_text(reason, yes=yes)
    return reason


def parse_roi(text: str) -> tuple[int, int, int, int] | None:
    """A region of interest as the options take it, ``x,y,w,h``: four whole numbers of pixels
    (None when it is not); whether it fits an image is for its user to check."""
    parts = text.split(",")
    if len(parts) != 4 or not all(p.strip().isdigit() for p in parts):
        return None
    x, y, w, h = (int(p) for p in parts)
    return x, y, w, h
