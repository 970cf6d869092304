"""``skingrip session``: walks the operator through everything for one participant, in order."""

from __future__ import annotations

import sys
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import ParticipantOpt, StudyOpt, study_dir


def say(text: str, err: bool = False) -> None:
    """A line for the operator, wrapped at word boundaries to the terminal (cli.prompts.say)."""
    from skingrip_cli.cli import prompts

    prompts.say(text, err)


def _confirm(text: str, auto: bool) -> bool:
    """y goes on, n stops the session; nothing else counts. Always yes when unattended."""
    from skingrip_cli.cli.prompts import yes_no

    return True if auto else yes_no(text, no="stop the session")


def ask_note(study, pid: str, slot: int, attempt: int) -> None:
    """The session's step note: the operator may write one after a trial (Enter: none)."""
    from skingrip_cli.cli.options import confirm_free_text
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.records import add_note

    while True:
        text = input(f"Note for slot {slot} (Enter for none): ").strip()
        if not text:
            return
        try:
            confirm_free_text(text, yes=False)
        except UsageError as exc:
            say(f"  {exc}")
            continue
        add_note(study, pid, text, slot=slot, attempt=attempt, attached_to="session")
        say("  noted.")
        return


def session_end_text(study, pid: str) -> str:
    """How the participant's session ended: every slot done (or withdrawn), and what is still open
    (study.completeness: skipped or missing Likert items, images or scores, the final
    questionnaire, draft incidents) with where it is listed."""
    from skingrip_cli.study.completeness import open_items, summary_text
    from skingrip_cli.study.participants import withdrawal

    still = summary_text(open_items(study, pid))
    withdrawn = withdrawal(study, pid) is not None
    done = f"{pid} withdrew" if withdrawn else f"{pid}: every slot completed"
    if still:
        return f"{done}; still open: {still}."
    return f"{done}; nothing is open." if withdrawn else f"{done}, every questionnaire answered and every view scored."


def offer_open_items(study, pid: str, auto: bool) -> None:
    """At the end of a session: offer what is still open, one by one (n or l leaves it for later):
    Likert items not asked or skipped asked again, missing images taken (before images first, per
    attempt and phase), typed scores for views the images did not score, draft incidents completed
    or dismissed."""
    from skingrip_cli.study.completeness import open_items
    from skingrip_cli.usecases.session import missing_images, unscored_attempts

    if auto:
        return
    items = open_items(study, pid)
    for item in items:
        if item.kind in ("likert_skipped", "likert_missing"):
            _offer_likert(study, item)
    for m in missing_images(items):
        _offer_images(study, pid, m.slot, m.attempt, m.phase, m.views)
    for slot, attempt in unscored_attempts(items):
        _typed_scores(study, pid, slot, attempt)
    for item in items:
        if item.kind == "incident":
            _offer_incident(study, item)


def _offer_images(study, pid: str, slot: int, attempt: int, phase: str, views: list[str]) -> None:
    from skingrip_cli.cli.capture import take_images
    from skingrip_cli.cli.prompts import yes_no

    if yes_no(f"Slot {slot} attempt {attempt}: no {phase} image of the {', '.join(views)} view{'s' if len(views) > 1 else ''}. "
              f"Take {'it' if len(views) == 1 else 'them'} now?"):
        take_images(study, pid, slot, phase, True, attempt=attempt, views=views)


def _offer_incident(study, item) -> None:
    from skingrip_cli.cli.prompts import ask_valid, choose
    from skingrip_cli.study import incidents as I

    answer = choose(f"Draft incident {item.incident}: {I.get_incident(study, item.incident).description}.",
                    {"c": "complete it", "d": "dismiss it", "l": "later"})
    if answer == "c":
        severity = ask_valid(f"  severity ({', '.join(I.SEVERITIES)})", I.check_severity)
        category = ask_valid(f"  category ({', '.join(I.CATEGORIES)})", I.check_category)
        text = input("  what happened (Enter: the stop's reason says it): ").strip() or None
        inc = I.complete_incident(study, item.incident, severity=severity, category=category, text=text)
        say(f"  incident {inc.id} recorded: {inc.severity} {inc.category}")
    elif answer == "d":
        reason = ask_valid("  why was it no incident", lambda t: I.check_text(t, "the reason"))
        I.dismiss_incident(study, item.incident, reason)
        say(f"  incident {item.incident} dismissed")
    else:
        say("  later: skingrip incident list --open")


def _offer_likert(study, item) -> None:
    """ask_likert asks the items not asked, and offers the skipped ones again (y) or leaves them (Enter)."""
    from skingrip_cli.cli.questionnaire_prompt import ask_likert

    ask_likert(study, item.participant, item.slot, item.attempt, input=input, output=typer.echo)


def _typed_scores(study, pid: str, slot: int, attempt: int) -> None:
    """Typed cleaning scores from the operator's own labelling, for the views the cameras did not
    score (a camera that failed, or no cameras set), if they have them now."""
    from skingrip_cli.cli.prompts import ask_valid, yes_no
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.scores import record_score
    from skingrip_cli.usecases.session import views_without_image_score

    views = views_without_image_score(study, pid, slot, attempt)
    if not views:
        return
    if not yes_no(f"The {', '.join(views)} view{'s' if len(views) > 1 else ''} have no score from the images: "
                  "typed cleaning scores from your own labelling now?"):
        say(f"  later: skingrip score --participant {pid} --slot {slot} --view top|side|bottom --before A --after A")
        return
    for view in views:
        def check(text, view=view):
            if not text.strip():
                return None
            parts = text.replace(",", " ").split()
            if len(parts) != 2:
                raise UsageError("give two areas: before after")
            return record_score(study, pid, slot, attempt, view, parts[0], parts[1], source="typed")
        ask_valid(f"  {view} view: shaving-cream area before and after (e.g. 812 95)", check, optional=True)


# ---------------------------------------------------------------- the steps: each returns False when the session stops


def _hands_on(s, run, step) -> bool:
    """Before a step that moves the robot with another tool or limb than the last: what to do by
    hand first, and nothing moves until the operator's y (n stops the session)."""
    from skingrip_cli.usecases.session import MOVING_STEPS, hands_on, robot_limb, setup_done

    if step.kind not in MOVING_STEPS:
        return True
    limb = robot_limb(s, run.participant, step)
    todo = hands_on(run, step.effector, limb, {name: spec.label for name, spec in s.protocol.limbs.items()})
    if todo and not run.auto:
        say(f"Next: {step.kind} with the {step.effector} on the {limb}" + (f" (slot {step.slot})" if step.slot else "")
                   + ". First, by hand:")
        for line in todo:
            say(f"  - {line}")
        if not _confirm("Done, and the robot may move?", False):
            say("Session stopped; run `skingrip session` again to resume.")
            return False
    setup_done(run, step.effector, limb)
    return True


def _enroll(s, run, step) -> bool:
    from skingrip_cli.cli import prompts
    from skingrip_cli.study import participants as P

    pid = run.participant
    say(f"{pid} is not enrolled yet: demographics and limb measurements first.")
    demographics, limbs = prompts.enrollment(s, {"age": None, "sex": None, "weight": None, "height": None}, {}, True)
    consent = prompts.consent(s, None, None, True)
    if not prompts.review_enrollment(pid, demographics, limbs, consent):
        say("Nothing was saved; the session asks again.")
        return True
    P.enroll(s, pid, demographics, limbs, consent)
    return True


def _measure(s, run, step) -> bool:
    from skingrip_cli.cli import prompts
    from skingrip_cli.study import participants as P

    spec = s.protocol.limbs[step.limb]
    n = s.protocol.measurements.sections
    say(f"Measure the {spec.label.lower()}: length {spec.start} to {spec.end}, and {n} section diameters.")
    length = prompts.ask_valid(f"{spec.label} length (cm)", lambda a: P.check_number(f"{step.limb}_length_cm", a, "cm"))
    diameters = prompts.ask_valid(f"{spec.label}: {n} diameters, {spec.start} to {spec.end} (cm, comma separated)",
                                  lambda a: P.parse_diameters(a, step.limb, n))
    P.record_measurement(s, run.participant, P.LimbMeasurement(step.limb, length, diameters))
    return True


def _register(s, run, step) -> bool:
    from skingrip_cli.cli.register import registered_text, run_registration

    say(f"Register {run.participant}'s {step.limb} before its first use: jog the tool over its start.")
    say("  " + registered_text(*run_registration(s, run.participant, step.limb, step.effector, None)))
    run.registered.add(step.limb)  # just registered: not asked again in this session whether it moved
    return True


def _calibrate(s, run, step) -> bool:
    from skingrip_cli.calibration.checks import CalibrationDiscarded, CalibrationRefused
    from skingrip_cli.cli.trial import operator_calibration
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.session import calibration_site_limb

    site = calibration_site_limb(s, step.limb)
    say(f"Calibrate the {step.effector}" + (f" on the {site}" if site else "") + f" before its first trial (slot {step.slot}).")
    if run.calibration == "auto":
        cal = calibrate_auto(s, run.participant, step.effector, limb=site)
        say(f"  calibrated by the simulated participant on the {cal.limb}: version {cal.version}")
        return True
    try:
        operator_calibration(s, run.participant, step.effector, None, site)
    except (CalibrationDiscarded, CalibrationRefused) as exc:  # nothing saved; the session goes on if the operator says so
        say(str(exc), err=True)
        if not _confirm(f"Calibrate the {step.effector} again now (the robot moves)?", run.auto):
            say("Session stopped; run `skingrip session` again to resume.")
            return False
    return True


def _questionnaire(s, run, step) -> bool:
    from skingrip_cli.cli.questionnaire_prompt import ask_likert
    from skingrip_cli.study.attempts import slot_row
    from skingrip_cli.usecases.session import answer_simulated_questionnaire

    if run.auto:
        answer_simulated_questionnaire(s, run.participant, step.slot, step.attempt)
    else:
        say(f"Questionnaire for slot {step.slot} (attempt {step.attempt}): please ask the participant.")
        ask_likert(s, run.participant, step.slot, step.attempt, input=input, output=typer.echo)
        if slot_row(s, run.participant, step.slot) and s.protocol.cream:
            _typed_scores(s, run.participant, step.slot, step.attempt)
    run.leave_for_later(step)
    return True


def _trial(s, run, step) -> bool:
    from skingrip_cli.cli.capture import take_images
    from skingrip_cli.cli.register import still_registered
    from skingrip_cli.cli.trial import after_trial, watched_trial
    from skingrip_cli.safety.stop import describe

    pid, auto = run.participant, run.auto
    what = f"slot {step.slot}: {step.effector} on the {step.limb}" + (f" (attempt {step.attempt})" if step.attempt > 1 else "")
    if step.attempt > 1:
        say(f"Slot {step.slot} did not complete before; it runs again as attempt {step.attempt}.")
        if run.gives_up(step.slot):
            say(f"Slot {step.slot} failed three times; stopping the session.", err=True)
            raise typer.Exit(1)
    _reference_views(s, run, step)
    if not _confirm(f"Next: {what}. Apply the shaving cream and a fresh washcloth. Start it (the robot moves)?", auto):
        say("Session stopped; run `skingrip session` again to resume.")
        return False
    if not run.simulated and step.limb not in run.registered and not still_registered(s, pid, step.limb, step.effector):
        return True  # registered again: ask for the next step afresh
    result = watched_trial(s, pid, step.slot, f"{pid} {what} (rig {s.rig})",
                           lambda: take_images(s, pid, step.slot, "before", not auto), realtime=run.realtime)
    if result.status == "completed":
        say(f"Slot {result.slot} completed ({result.duration_s:.1f} s).")
        after_trial(s, result, ask=not auto)
        if not auto:
            ask_note(s, pid, result.slot, result.attempt)
        return True
    say(f"Slot {result.slot} ABORTED: {result.reason}. {describe(result.safe_stop)}.", err=True)
    after_trial(s, result, ask=not auto)
    if result.by_operator and not auto:
        return _confirm(f"Offer slot {result.slot} again as a new attempt?", auto)
    return True


def _reference_views(s, run, step) -> None:
    """Before a limb's first cream (no reference of it yet, and not skipped in this session): the
    bare limb's views, that the masks of every later image of that limb are found against."""
    from skingrip_cli.cli.capture import take_images
    from skingrip_cli.cli.prompts import choose
    from skingrip_cli.usecases.capture import needs_reference

    pid, limb = run.participant, step.limb
    if limb in run.no_reference or not needs_reference(s, pid, step.slot):
        return
    if not run.auto:
        a = choose(f"First the reference views of {pid}'s bare {limb}: on its holder, no cream on it yet.",
                   {"y": "take them", "s": "skip them (the masks come from the images alone)"})
        if a == "s":
            run.no_reference.add(limb)
            return
    take_images(s, pid, step.slot, "reference", not run.auto)


def _final(s, run, step) -> bool:
    from skingrip_cli.cli.questionnaire_prompt import ask_preference

    if run.auto:
        from skingrip_cli.usecases.simulated_participant import answer_preference

        pref = answer_preference(s, run.participant)
        say(f"Final questionnaire (simulated participant): prefers {pref.preferred}")
    else:
        ask_preference(s, run.participant, input=input, output=typer.echo)
    return True


STEPS = {"enroll": _enroll, "measure": _measure, "register": _register, "calibrate": _calibrate,
         "questionnaire": _questionnaire, "trial": _trial, "final": _final}


def session(
    ctx: typer.Context,
    participant: ParticipantOpt,
    auto: Annotated[
        bool, typer.Option("--auto", help="Unattended (sim and emulated): the simulated participant calibrates and answers.")
    ] = False,
    calibration: Annotated[
        Optional[str], typer.Option("--calibration", help="auto (simulated participant; sim/emulated) or operator (default at a terminal).")
    ] = None,
    realtime: Annotated[
        Optional[bool], typer.Option("--realtime/--fast", help="Pace trials to the wall clock (default on hardware).")
    ] = None,
    study: StudyOpt = None,
):
    """Everything for one participant in the planned order: measurements if missing, calibration of
    each effector before its first trial, every slot with its questionnaire, cleaning scores, the
    final questionnaire. Resumes where the participant left off; an aborted slot is offered again."""
    from skingrip_cli.cli.trial import free_the_limb_first
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.lock import trial_lock
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.session import session_step, start_session

    if calibration not in (None, "auto", "operator"):
        raise UsageError("--calibration must be auto or operator")
    if not auto and not sys.stdin.isatty():
        raise UsageError("the guided session needs a person at a terminal; use --auto for an unattended simulated session")
    with open_study(study_dir(ctx, study)) as s, trial_lock(s.root, f"session --participant {participant}"):
        run = start_session(s, participant, auto=auto, calibration=calibration, realtime=realtime)
        say(f"Session for {participant} — study {s.root} (rig {s.rig}). "
                   "q, Esc or Ctrl-C during a trial makes a safe stop.")
        if run.room is not None:
            say(run.room.sentence())
        for inc in run.interrupted:
            say(f"Slot {inc.slot} attempt {inc.attempt} was interrupted: the process ended during the trial; "
                       f"draft incident {inc.id} is open for it (the tool may have been left on the participant).", err=True)
        free_the_limb_first(s)
        while (step := session_step(s, run)).kind != "done":
            if not _hands_on(s, run, step) or not STEPS[step.kind](s, run, step):
                return
        offer_open_items(s, participant, auto)
        say(session_end_text(s, participant))
