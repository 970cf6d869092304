"""The record commands (issue 13): ``note``, ``participant amend``, ``participant consent``,
``attempt count``."""

from __future__ import annotations

import sys
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import (
    AgeOpt,
    ArmDiametersOpt,
    ArmLengthOpt,
    HeightOpt,
    LegDiametersOpt,
    LegLengthOpt,
    ParticipantOpt,
    ReasonOpt,
    SexOpt,
    StudyOpt,
    WeightOpt,
    YesOpt,
    confirm_free_text,
    study_dir,
    with_reason,
)


def participant_amend(
    ctx: typer.Context,
    participant_id: Annotated[str, typer.Argument(metavar="ID", help="Participant pseudonym.")],
    reason: ReasonOpt = None,
    age: AgeOpt = None,
    sex: SexOpt = None,
    weight: WeightOpt = None,
    height: HeightOpt = None,
    arm_length: ArmLengthOpt = None,
    arm_diameters: ArmDiametersOpt = None,
    leg_length: LegLengthOpt = None,
    leg_diameters: LegDiametersOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Correct demographics or limb measurements: the new values replace the current ones and
    the amendments table keeps old, new, who, when and why. Validated as `participant add` does."""
    from skingrip_cli.study.amendments import amend_participant
    from skingrip_cli.study.study import open_study

    confirm_free_text(reason, yes=yes)
    with open_study(study_dir(ctx, study)) as s:
        done = amend_participant(s, participant_id, {"age": age, "sex": sex, "weight": weight, "height": height},
                                 {"arm": (arm_length, arm_diameters), "leg": (leg_length, leg_diameters)}, reason)
    typer.echo(f"Amended {participant_id}: " + "; ".join(amended_text(a) for a in done) + ".")


def amended_text(a) -> str:
    where = f"{a.key} " if a.key else ""
    return f"{where}{a.field} {a.old} -> {a.new}"


def participant_consent(
    ctx: typer.Context,
    participant_id: Annotated[str, typer.Argument(metavar="ID", help="Participant pseudonym.")],
    date: Annotated[str, typer.Option("--date", help="The date consent was given, YYYY-MM-DD.", show_default=False)],
    form: Annotated[
        Optional[str], typer.Option("--form", help="The consent form's version (default: the protocol's).", show_default=False)
    ] = None,
    study: StudyOpt = None,
):
    """Record a participant's informed consent after enrollment (refused once recorded)."""
    from skingrip_cli.errors import StudyError
    from skingrip_cli.study.participants import check_consent, consent_of, record_consent, require_participant
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        require_participant(s, participant_id)
        consent = check_consent(s, date, form)
        if consent_of(s, participant_id) is not None:
            raise StudyError(f"{participant_id}'s consent is already recorded; nothing was changed")
        record_consent(s, participant_id, consent)
    typer.echo(f"Recorded {participant_id}'s consent of {consent.date}" + (f" (form {consent.form})" if consent.form else "") + ".")


def note_cmd(
    ctx: typer.Context,
    text: Annotated[str, typer.Argument(metavar="TEXT", help="The note (no names: participants are pseudonyms).")],
    participant: ParticipantOpt,
    slot: Annotated[Optional[int], typer.Option("--slot", help="The slot the note is about.", show_default=False)] = None,
    attempt: Annotated[Optional[int], typer.Option("--attempt", help="The attempt the note is about.", show_default=False)] = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Write a note about a participant (or one of their slots) at any time; exported in `notes`."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.records import add_note
    from skingrip_cli.study.study import open_study

    if attempt is not None and slot is None:
        raise UsageError("--attempt needs --slot")
    confirm_free_text(text, yes=yes)
    with open_study(study_dir(ctx, study)) as s:
        add_note(s, participant, text, slot=slot, attempt=attempt, attached_to="trial" if slot is not None else "participant")
    typer.echo(f"Noted for {participant}" + (f" slot {slot}" if slot is not None else "") + ".")


def attempt_count(
    ctx: typer.Context,
    participant: ParticipantOpt,
    slot: Annotated[int, typer.Option("--slot", help="The slot.", show_default=False)],
    attempt: Annotated[int, typer.Option("--attempt", help="The completed attempt that counts for the slot.", show_default=False)],
    reason: ReasonOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Choose which completed attempt of a slot counts (by default the first completed one with its
    answers); recorded as a deviation with its reason. Status and the export show it."""
    from skingrip_cli.study.records import choose_counted_attempt
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        with_reason(lambda why: choose_counted_attempt(s, participant, slot, attempt, why), reason, sys.stdin.isatty(), yes)
    typer.echo(f"{participant} slot {slot}: attempt {attempt} counts from now on.")
