"""``skingrip participant withdraw`` and ``skingrip incident add|list|complete|dismiss``."""

from __future__ import annotations

import sys
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import JsonOpt, ParticipantOpt, StudyOpt, YesOpt, confirm_free_text, study_dir
from skingrip_cli.study.incidents import CATEGORIES, SEVERITIES

SeverityOpt = Annotated[str, typer.Option("--severity", help=", ".join(SEVERITIES[:-1]) + " or " + SEVERITIES[-1] + ".")]
CategoryOpt = Annotated[str, typer.Option("--category", help=", ".join(CATEGORIES) + ".")]
IncidentId = Annotated[int, typer.Argument(metavar="ID", help="The incident's number (incident list).")]


def _open(ctx, study):
    from skingrip_cli.study.study import open_study

    return open_study(study_dir(ctx, study))


def participant_withdraw(
    ctx: typer.Context,
    participant_id: Annotated[str, typer.Argument(metavar="ID", help="The participant who withdraws.")],
    reason: Annotated[str, typer.Option("--reason", help="Why (as the participant or the investigator said it; no names).")],
    delete_data: Annotated[bool, typer.Option("--delete-data", help="Delete every record and file of the participant; "
                                                                    "only the withdrawal itself stays.")] = False,
    yes: Annotated[bool, typer.Option("--yes", help="Do not ask for confirmation of --delete-data (needed without a terminal).")] = False,
    study: StudyOpt = None,
):
    """Withdraw a participant: their remaining slots are cancelled; their data is kept unless
    --delete-data (which also deletes the data of one who withdrew before)."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study import participants as P
    from skingrip_cli.study.incidents import check_text
    from skingrip_cli.study.withdrawal import participant_rows, withdraw

    confirm_free_text(reason, yes=yes)
    with _open(ctx, study) as s:
        P.require_participant(s, participant_id)
        check_text(reason, "--reason")
        if delete_data and not yes:
            if not sys.stdin.isatty():
                raise UsageError("--delete-data deletes the participant's data for good: confirm at a terminal, or add --yes")
            rows = participant_rows(s.conn, participant_id)
            what = ", ".join(f"{t} {n}" for t, n in rows.items()) or "no rows"
            answer = input(f"Delete every record of {participant_id} ({what}) and their image files, for good? "
                           "Type the participant ID to confirm: ").strip()
            if answer != participant_id:
                raise UsageError(f"not confirmed (typed {answer!r}, not {participant_id}); nothing was changed")
        earlier = P.withdrawal(s, participant_id)
        w = withdraw(s, participant_id, reason, delete_data=delete_data)
    if earlier is not None:
        typer.echo(f"Deleted the data of {participant_id} (withdrew {earlier.withdrawn_at[:10]}): "
                   f"{sum(v for k, v in w.deleted.items() if k != 'files')} rows and {w.deleted.get('files', 0)} files; "
                   "the withdrawal is kept as a tombstone.")
        return
    kept = (f"deleted {sum(v for k, v in w.deleted.items() if k != 'files')} rows and {w.deleted.get('files', 0)} files; "
            "the withdrawal is kept as a tombstone") if w.data_deleted else "their data is kept"
    typer.echo(f"Withdrew {participant_id} after {w.slots_completed} completed slots: {w.slots_cancelled} slots cancelled; {kept}.")


def incident_add(
    ctx: typer.Context,
    text: Annotated[str, typer.Argument(metavar="TEXT", help="What happened.")],
    participant: ParticipantOpt,
    severity: SeverityOpt,
    category: CategoryOpt,
    slot: Annotated[Optional[int], typer.Option("--slot", help="The slot it happened in, if any.")] = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Record an incident or adverse event."""
    from skingrip_cli.study.incidents import add_incident

    confirm_free_text(text, yes=yes)
    with _open(ctx, study) as s:
        inc = add_incident(s, participant, text, severity=severity, category=category, slot=slot)
    typer.echo(f"Recorded incident {inc.id}: {inc.participant}" + (f" slot {inc.slot}" if inc.slot else "")
               + f", {inc.severity} {inc.category}.")


def incident_list(
    ctx: typer.Context,
    open_only: Annotated[bool, typer.Option("--open", help="Only the drafts still to complete or dismiss.")] = False,
    participant: Annotated[Optional[str], typer.Option("--participant", help="Only this participant's.")] = None,
    json_out: JsonOpt = False,
    study: StudyOpt = None,
):
    """Every incident, drafts of safety stops included."""
    from skingrip_cli.cli import render
    from skingrip_cli.study.incidents import list_incidents

    with _open(ctx, study) as s:
        rows = [i.as_dict() for i in list_incidents(s, participant, open_only=open_only)]
    if json_out:
        render.print_json({"incidents": rows})
    else:
        render.incidents(rows)


def incident_complete(
    ctx: typer.Context,
    incident_id: IncidentId,
    severity: SeverityOpt,
    category: CategoryOpt,
    text: Annotated[Optional[str], typer.Argument(metavar="[TEXT]", help="What happened (added to the safety stop's reason).")] = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Complete a draft incident: it becomes a recorded incident."""
    from skingrip_cli.study.incidents import complete_incident

    confirm_free_text(text, yes=yes)
    with _open(ctx, study) as s:
        inc = complete_incident(s, incident_id, severity=severity, category=category, text=text)
    typer.echo(f"Incident {inc.id} recorded: {inc.severity} {inc.category}.")


def incident_dismiss(
    ctx: typer.Context,
    incident_id: IncidentId,
    reason: Annotated[str, typer.Option("--reason", help="Why it was no incident.")],
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Dismiss a draft incident that was none, saying why (the draft is kept, marked dismissed)."""
    from skingrip_cli.study.incidents import dismiss_incident

    confirm_free_text(reason, yes=yes)
    with _open(ctx, study) as s:
        inc = dismiss_incident(s, incident_id, reason)
    typer.echo(f"Incident {inc.id} dismissed: {inc.dismiss_reason}")
