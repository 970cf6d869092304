"""The results commands: ``questionnaire``, ``score`` and ``export``.

Nothing heavy is imported at module import
time (the library modules are imported inside each command), so ``skingrip --help`` stays fast.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import NoteOpt, ParticipantOpt, ReasonOpt, StudyOpt, YesOpt, confirm_free_text, study_dir

GivenParticipantOpt = Annotated[Optional[str], typer.Option("--participant", help="Participant pseudonym (P01...).", show_default=False)]
AttemptOpt = Annotated[Optional[int], typer.Option("--attempt", help="Attempt of the slot (default: its latest).", show_default=False)]
PreferOpt = Annotated[Optional[str], typer.Option("--prefer", help="With --final: preferred effector (key or number; 'none' if none).",
                                                  show_default=False)]
ReasonsOpt = Annotated[
    Optional[str], typer.Option("--reasons", help="With --final: reasons, keys or numbers, comma separated.", show_default=False)
]
FreeTextOpt = Annotated[Optional[str], typer.Option("--free-text", help="With --final: the participant's own reason.", show_default=False)]
ScoredSlotOpt = Annotated[Optional[int], typer.Option("--slot", help="Slot of the trial scored.", show_default=False)]
ViewOpt = Annotated[Optional[str], typer.Option("--view", help="Camera view: top, side or bottom.", show_default=False)]


def questionnaire(
    ctx: typer.Context,
    participant: GivenParticipantOpt = None,
    slot: Annotated[
        Optional[int], typer.Option("--slot", help="Slot whose trial the Likert answers are about.", show_default=False)
    ] = None,
    attempt: AttemptOpt = None,
    answers: Annotated[
        Optional[str], typer.Option("--answers", help="All items at once, in order: 7,7,6,5 (s skips an item).", show_default=False)
    ] = None,
    final: Annotated[bool, typer.Option("--final", help="The final preference questionnaire instead.")] = False,
    prefer: PreferOpt = None,
    reasons: ReasonsOpt = None,
    free_text: FreeTextOpt = None,
    reason: ReasonOpt = None,
    note: NoteOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Record the Likert questionnaire after a trial (--slot N) or the final preference
    questionnaire (--final). Without --answers/--prefer it asks at the terminal: a number answers,
    s skips (a deviation: its reason is asked; with --answers give --reason), Ctrl-C skips an item
    (twice in a row stops). Bad answers are refused, nothing stored. Stored answers are never
    replaced: `skingrip questionnaire amend` corrects them."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study import questionnaire as Q
    from skingrip_cli.study.study import open_study

    if ctx.invoked_subcommand is not None:
        return
    if participant is None:
        raise UsageError("give --participant ID")
    confirm_free_text(free_text, reason, note, yes=yes)
    if final and slot is not None:
        raise UsageError("give either --slot N (the Likert questionnaire of a trial) or --final, not both")
    if not final and slot is None:
        raise UsageError("give --slot N for the Likert questionnaire of a trial, or --final for the preference questionnaire")
    if final and (answers is not None or attempt is not None):
        raise UsageError("--answers and --attempt belong to the Likert questionnaire (--slot N), not to --final")
    if not final and (prefer is not None or reasons is not None or free_text is not None):
        raise UsageError("--prefer, --reasons and --free-text belong to the preference questionnaire: add --final")
    with open_study(study_dir(ctx, study)) as s:
        if final:
            _final(s, participant, prefer, reasons, free_text)
        else:
            _likert(s, participant, slot, attempt, answers, reason)
        if note:
            from skingrip_cli.study.records import add_note

            att = None if slot is None else Q.resolve_attempt(s, participant, slot, attempt)  # no slot: --final
            add_note(s, participant, note, slot=slot, attempt=att, attached_to="questionnaire")


def _likert(s, pid, slot, attempt, answers, reason):
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study import questionnaire as Q

    spec = Q.likert_spec(s)
    if answers is not None:
        stored = Q.record_answers(s, pid, slot, answers, attempt=attempt, reason=reason)
        att = Q.resolve_attempt(s, pid, slot, attempt)
        shown = ", ".join(f"{k} {'skipped' if v is None else v}" for k, v in stored.items())
        typer.echo(f"Recorded {pid} slot {slot} attempt {att}: {shown}.")
        return
    Q.resolve_attempt(s, pid, slot, attempt)  # refuse a bad slot before asking anything
    if not sys.stdin.isatty():
        raise UsageError("no terminal to ask at: give --answers " + ",".join(["7"] * len(spec.items)) + " (s skips an item)")
    from skingrip_cli.cli.questionnaire_prompt import ask_likert

    out = ask_likert(s, pid, slot, attempt, input=input, output=typer.echo)
    if out.recorded:
        shown = ", ".join(f"{k} {'skipped' if v is None else v}" for k, v in out.recorded.items())
        typer.echo(f"Recorded {pid} slot {slot} attempt {out.attempt}: {shown}.")


def _final(s, pid, prefer, reasons, free_text):
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study import questionnaire as Q

    if prefer is None and (reasons is not None or free_text is not None):
        raise UsageError("give --prefer with --reasons/--free-text ('--prefer none' if the participant named none)")
    if prefer is not None:
        none = prefer.strip().lower() in ("none", "s", "skip")
        ans = Q.record_preference(s, pid, None if none else prefer, reasons or "", free_text, skipped=none)
    else:
        if not sys.stdin.isatty():
            raise UsageError("no terminal to ask at: give --prefer EFFECTOR [--reasons r1,r2] [--free-text TEXT]")
        from skingrip_cli.cli.questionnaire_prompt import ask_preference

        asked = ask_preference(s, pid, input=input, output=typer.echo).answer
        assert asked is not None, "ask_preference returns once the answer is stored"
        ans = asked
    typer.echo(
        f"Recorded {pid}'s preference: {ans.preferred or 'none named'}; reasons: {', '.join(ans.reasons) or 'none'}"
        + (f"; own reason: {ans.free_text}" if ans.free_text else "")
        + "."
    )


def score(
    ctx: typer.Context,
    participant: GivenParticipantOpt = None,
    slot: ScoredSlotOpt = None,
    view: ViewOpt = None,
    before: Annotated[
        Optional[str], typer.Option("--before", help="A_b: area of shaving cream before the trial (labelling units).", show_default=False)
    ] = None,
    after: Annotated[
        Optional[str], typer.Option("--after", help="A_a: area of shaving cream after the trial (same units).", show_default=False)
    ] = None,
    attempt: AttemptOpt = None,
    note: NoteOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Record the operator's cleaning score of one camera view: percent = (A_b - A_a) / A_b * 100.
    A stored score is never replaced: `skingrip score amend` corrects it."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.scores import record_score
    from skingrip_cli.study.study import open_study

    if ctx.invoked_subcommand is not None:
        return
    missing = [
        f"--{n}"
        for n, v in (("participant", participant), ("slot", slot), ("view", view), ("before", before), ("after", after))
        if v is None
    ]
    if participant is None or slot is None or view is None or before is None or after is None:
        raise UsageError(f"give {', '.join(missing)}")
    confirm_free_text(note, yes=yes)
    with open_study(study_dir(ctx, study)) as s:
        r = record_score(s, participant, slot, attempt, view, before, after, "typed")
        if note:
            from skingrip_cli.study.records import add_note

            add_note(s, participant, note, slot=slot, attempt=r["attempt"], attached_to="score")
    typer.echo(f"Recorded {participant} slot {slot} attempt {r['attempt']} {r['view']} view: {r['percent']:.1f} % cleaned (typed).")


def export(
    ctx: typer.Context,
    out: Annotated[
        Path, typer.Option("--out", help="Export directory (new, empty, or a previous export of this study).", show_default=False)
    ],
    fmt: Annotated[
        str, typer.Option("--format", help="csv or parquet (parquet needs pyarrow); redcap: REDCap's data dictionary and import files.")
    ] = "csv",
    plots: Annotated[
        Optional[bool],
        typer.Option(
            "--plots/--no-plots", help="Draw the paper's figures into summary/figures (csv and parquet; default on).", show_default=False
        ),
    ] = None,
    study: StudyOpt = None,
):
    """Write analysis-ready tables with JSON sidecars, per-trial samples, and the summary
    (statistics and figures); or, with --format redcap, the files REDCap imports. Written to a
    temporary directory and renamed at the end."""
    from skingrip_cli.study.study import open_study

    if fmt == "redcap":
        from skingrip_cli.errors import UsageError
        from skingrip_cli.export.redcap import export_redcap

        if plots:
            raise UsageError("--plots draws the figures of a csv or parquet export; --format redcap has none (leave --plots out)")
        with open_study(study_dir(ctx, study)) as s:
            rc = export_redcap(s, out)
        typer.echo(
            f"REDCap files in {out}{' replacing the previous REDCap export' if rc.replaced_previous else ''}: "
            f"data_dictionary.csv ({rc.fields} fields), records.csv ({rc.participants} records, "
            f"{rc.instances} trial instances), repeating_instruments.csv; how to import: {out / 'README.txt'}"
        )
        return
    from skingrip_cli.export import export_study

    with open_study(study_dir(ctx, study)) as s:
        r = export_study(s, out, fmt, True if plots is None else plots, progress=lambda m: typer.echo(f"  {m}", err=True))
    doc = r.summary
    typer.echo(
        f"Exported to {out} ({r.format}){' replacing the previous export' if r.replaced_previous else ''}: "
        + ", ".join(f"{k} {v}" for k, v in r.tables.items())
        + f"; samples of {r.samples_files} attempts"
        + (f"; {len(r.figures)} figures" if r.figures else "")
    )
    typer.echo(f"Summary: {out / 'summary' / 'summary.md'} — {doc['data']}.")


def questionnaire_amend(
    ctx: typer.Context,
    participant: ParticipantOpt,
    reason: ReasonOpt = None,
    slot: Annotated[Optional[int], typer.Option("--slot", help="Slot of the Likert answer.", show_default=False)] = None,
    attempt: AttemptOpt = None,
    item: Annotated[Optional[str], typer.Option("--item", help="Likert item key.", show_default=False)] = None,
    answer: Annotated[
        Optional[str], typer.Option("--answer", help="The corrected answer (also answers a skipped item).", show_default=False)
    ] = None,
    final: Annotated[bool, typer.Option("--final", help="Amend the final preference instead.")] = False,
    prefer: PreferOpt = None,
    reasons: ReasonsOpt = None,
    free_text: FreeTextOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Correct a Likert answer (or answer a skipped item), or the final preference: the current
    value changes and the amendments table keeps old, new, who, when and why."""
    from skingrip_cli.cli.records import amended_text
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study import amendments as AM
    from skingrip_cli.study.study import open_study

    if final == (slot is not None):
        raise UsageError("give either --slot N --item ITEM --answer K, or --final with --prefer/--reasons/--free-text")
    if not final and (item is None or answer is None):
        raise UsageError("give --item ITEM and --answer K")
    confirm_free_text(reason, free_text, yes=yes)
    with open_study(study_dir(ctx, study)) as s:
        if final:
            done = AM.amend_preference(s, participant, reason, preferred=prefer, reasons=reasons, free_text=free_text)
        else:
            assert slot is not None and item is not None, "both checked above"
            done = [AM.amend_likert(s, participant, slot, attempt, item, answer, reason)]
    typer.echo(f"Amended {participant}: " + "; ".join(amended_text(a) for a in done) + ".")


def score_amend(
    ctx: typer.Context,
    participant: ParticipantOpt,
    slot: Annotated[int, typer.Option("--slot", help="Slot of the trial scored.", show_default=False)],
    view: Annotated[str, typer.Option("--view", help="Camera view: top, side or bottom.", show_default=False)],
    before: Annotated[str, typer.Option("--before", help="The corrected A_b.", show_default=False)],
    after: Annotated[str, typer.Option("--after", help="The corrected A_a.", show_default=False)],
    reason: ReasonOpt = None,
    attempt: AttemptOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Correct a typed cleaning score's areas: the score changes and the amendments table keeps
    the old areas and percent, who, when and why."""
    from skingrip_cli.cli.records import amended_text
    from skingrip_cli.study.amendments import amend_score
    from skingrip_cli.study.study import open_study

    confirm_free_text(reason, yes=yes)
    with open_study(study_dir(ctx, study)) as s:
        done = amend_score(s, participant, slot, attempt, view, before, after, reason)
    typer.echo(f"Amended {participant} slot {slot} {view} view: " + "; ".join(amended_text(a) for a in done) + ".")
