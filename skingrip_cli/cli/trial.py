"""Commands that move the robot: ``calibrate`` and ``run-trial``, with their live views."""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer

from skingrip_cli.cli.options import (
    NoteOpt,
    ParticipantOpt,
    ReasonOpt,
    StudyOpt,
    YesOpt,
    confirm_free_text,
    reason_for,
    study_dir,
    with_reason,
)
from skingrip_cli.cli.prompts import say

if TYPE_CHECKING:
    from rich.live import Live


def _bar(v: float, width: int = 20) -> str:
    if v != v:  # NaN
        return " " * width
    n = int(round(max(0.0, min(1.2, v)) / 1.2 * width))
    return "█" * n + "·" * (width - n)


class LiveView:
    """The trial's live view: phase, trajectory, electrodes, motors, progress along the limb.

    Redraws at most 10 times a second, whatever the tick rate."""

    def __init__(self, title: str, enabled: bool, plain: bool):
        self.title = title
        self.enabled = enabled
        self.plain = plain
        self.live: Live | None = None
        self.last = 0.0
        self.last_phase = None
        self.latest = None  # the newest snapshot, drawn when the view closes

    def __enter__(self):
        if self.enabled and not self.plain:
            from rich.live import Live

            self.live = Live(refresh_per_second=10, transient=False)
            self.live.__enter__()
        return self

    def __exit__(self, *exc):
        if self.live is not None:
            if self.latest is not None:  # the last frame shows where the trial ended, not the last redraw
                self.live.update(self.render(self.latest))
            self.live.__exit__(*exc)

    def render(self, s):
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        head = Text.assemble(
            (self.title, "bold"), "\n", f"trajectory #{s.trajectory} · phase ", (s.phase, "bold cyan"), f" · t = {s.t_s:5.1f} s"
        )
        t = Table(box=None, padding=(0, 1))
        t.add_column("electrode", justify="right")
        t.add_column("raw", justify="right")
        t.add_column("normalized (0 … 1.2)")
        for i, (r, v) in enumerate(zip(s.raw, s.norm), start=1):
            t.add_row(str(i), f"{r:7.0f}", f"{_bar(v)} {v:5.2f}" if v == v else "(filling the 5-sample window)")
        motors = (
            f"motors: left {s.motor_present[0]}  right {s.motor_present[1]} (units)"
            if s.motor_present
            else "no tendon motors (baseline tool)"
        )
        theta = f" · θ left {s.theta[0]:.2f} right {s.theta[1]:.2f} rad" if s.theta else ""
        prog = int(s.progress * 30)
        foot = Text(
            f"{motors}{theta}\nalong the limb: {s.y_m * 100:5.1f} of {s.limb_length_m * 100:.1f} cm  "
            f"[{'=' * prog}{' ' * (30 - prog)}] {s.progress * 100:3.0f}%\n"
            "q, Esc or Ctrl-C: safe stop (robot stops, fingers open, tool backs away)"
        )
        return Group(head, t, foot)

    def __call__(self, s):
        if not self.enabled:
            return
        self.latest = s
        now = time.monotonic()
        if self.plain:
            if s.phase != self.last_phase or now - self.last > 2.0:
                typer.echo(f"  t={s.t_s:6.1f}s  trajectory #{s.trajectory}  {s.phase:<9} progress {s.progress * 100:3.0f}%")
                self.last, self.last_phase = now, s.phase
            return
        if now - self.last >= 0.1 and self.live is not None:
            self.live.update(self.render(s))
            self.last = now


def after_trial_questionnaire(study, result, auto: bool) -> None:
    """The Likert questionnaire after a completed trial: the simulated participant answers with
    --auto (sim and emulated), a person at the terminal is asked, otherwise it is left for later."""
    from skingrip_cli.cli.questionnaire_prompt import ask_likert

    later = f"skingrip questionnaire --participant {result.participant} --slot {result.slot}"
    from skingrip_cli.rig.registry import backend

    if auto and backend(study.rig).simulated_world:
        from skingrip_cli.usecases.simulated_participant import answer_likert

        answers = answer_likert(study, result.participant, result.slot, result.attempt, result.effector, result.cleaning)
        typer.echo("Questionnaire (simulated participant): " + ", ".join(f"{k} {v}" for k, v in answers.items()))
    elif sys.stdin.isatty() and not auto:
        typer.echo("Questionnaire: please ask the participant.")
        ask_likert(study, result.participant, result.slot, result.attempt, input=input, output=typer.echo)
    else:
        typer.echo(f"Questionnaire not asked (no terminal); ask it with: {later}")


def operator_calibration(study, pid: str, effector: str, note, limb: str | None = None):
    """The operator's guided calibration at the terminal (also used by ``session``)."""
    from skingrip_cli.cli.calibrate_tui import run_calibration

    return run_calibration(study, pid, effector, note, limb=limb)


class AbortKeys:
    """The operator's abort key in the live view: ``q`` or ``Esc`` asks for a safe stop.

    A thread reads the terminal without blocking the trial (cbreak mode: keys arrive one by one,
    Ctrl-C still raises KeyboardInterrupt); the trial's observer calls :meth:`check` every tick,
    which raises OperatorAbort inside the loop, where the runner makes the safe stop. Only when
    stdin is a terminal; the terminal's mode is restored on exit."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stdin
        self.key: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._fd: int | None = None
        self._saved: list[Any] | None = None

    def __enter__(self):
        try:
            import termios
            import tty

            if not self.stream.isatty():
                return self
            self._fd = self.stream.fileno()
            if os.tcgetpgrp(self._fd) != os.getpgrp():  # in the background: touching the terminal would stop us
                self._fd = None
                return self
            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)
        except (ImportError, OSError, ValueError, AttributeError):
            self._fd = None
            return self
        self._thread = threading.Thread(target=self._read, args=(self._fd,), name="skingrip-abort-keys", daemon=True)
        self._thread.start()
        return self

    def _read(self, fd: int) -> None:
        import select

        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(fd, 64)
            except OSError:
                return
            if not data:
                return
            if b"q" in data.lower():
                self.key = "q"
            elif data == b"\x1b":  # Esc alone; arrow keys send Esc [ A and the like
                self.key = "Esc"
            if self.key:
                return

    def check(self) -> None:
        if self.key:
            from skingrip_cli.errors import OperatorAbort

            raise OperatorAbort(f"operator abort (key {self.key})")

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        if self._saved is not None and self._fd is not None:
            import termios

            try:
                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            except OSError:
                pass


def watched_trial(study, pid: str, slot: int, title: str, before=None, **run):
    """Run the slot with the live view and the operator's stop keys: q or Esc (AbortKeys), or
    Ctrl-C, make the safe stop; ``run`` goes to :func:`~skingrip_cli.usecases.trial.run_trial`.
    ``before()`` (the before images) runs once the rig is open and ready, before the attempt
    exists; the live view and the keys start after it. The one way ``run-trial`` and ``session``
    run a trial, so their footers' promise holds on both."""
    from contextlib import ExitStack

    from skingrip_cli.usecases.trial import run_trial

    plain = not sys.stdout.isatty()
    with ExitStack() as stack:
        shown: dict[str, Any] = {}

        def ready():
            if before is not None:
                before()
            if plain:
                typer.echo(title)
            shown["view"] = stack.enter_context(LiveView(title, enabled=True, plain=plain))
            shown["keys"] = stack.enter_context(AbortKeys())

        def observe(snapshot):
            shown["keys"].check()
            shown["view"](snapshot)

        return run_trial(study, pid, slot, observer=observe, on_ready=ready, **run)


def calibrate(
    ctx: typer.Context,
    participant: ParticipantOpt,
    effector: Annotated[str, typer.Option("--effector", help="skingrip or baseline.")],
    auto: Annotated[bool, typer.Option("--auto", help="Let the simulated participant answer (sim and emulated rigs).")] = False,
    note: Annotated[Optional[str], typer.Option(help="Operator note stored with this calibration version.")] = None,
    limb: Annotated[
        Optional[str], typer.Option("--limb", help="The limb to calibrate on (default: the protocol's first measured limb).")
    ] = None,
    reason: ReasonOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Calibrate C_min, C_max and the thresholds of one effector for a participant.

    Without --auto the operator is guided step by step at the terminal (open air, tight contact,
    thresholds at comfortable full contact, review and save). Calibrating again once a trial of
    the effector's block ran is a protocol deviation: it needs --reason (asked at a terminal)."""
    from skingrip_cli.cli.calibrate_tui import thresholds_text
    from skingrip_cli.study.study import open_study

    confirm_free_text(note, yes=yes)
    with open_study(study_dir(ctx, study)) as s:
        cal = calibrate_recorded(s, participant, effector, note, limb, reason, auto=auto, ask=sys.stdin.isatty() and not auto, yes=yes)
    if auto:
        typer.echo(
            f"Calibrated {participant} {effector} on the {cal.limb}: version {cal.version} ({cal.method}, rig {cal.rig}); "
            f"thresholds {thresholds_text(cal.thresholds)}"
        )


def calibrate_recorded(study, pid: str, effector: str, note, limb, reason, *, auto: bool, ask: bool, yes: bool):
    """One calibration under the study's trial lock (the robot moves: one at a time): the refusals
    first, then the reason a recalibration inside a block needs (asked when ``ask``; refused
    without one), the calibration itself (``auto``: the simulated participant), and the deviation
    recorded once it is saved. Returns the stored calibration, None if the operator discarded it."""
    from skingrip_cli.study import records
    from skingrip_cli.study.lock import trial_lock
    from skingrip_cli.usecases.calibration import calibrate_auto, prepare_calibration

    with trial_lock(study.root, f"calibrate --participant {pid} --effector {effector}" + (f" --limb {limb}" if limb else "")):
        setup = prepare_calibration(study, pid, effector, limb)  # refusals first (participant, consent, effector, limb)
        if ask:
            free_the_limb_first(study)
        found = records.calibration_deviation(study, pid, effector, setup.limb)
        deviations = [found] if found else []
        reason = records.require_reason(deviations, reason_for(deviations, reason, ask, yes))
        saved = calibrate_auto(study, pid, effector, note, limb) if auto else operator_calibration(study, pid, effector, note, limb)
        if found and saved is not None:
            records.record_deviation(study, found, reason)
    return saved


def prepare_with_reason(study, pid: str, slot, reason, counts: bool, faults, *, ask: bool, yes: bool):
    """The trial's checks before anything moves (the drill's too); the reason for a deviation,
    if one is needed, asked at a terminal (``ask``) once every other check has passed."""
    from skingrip_cli.profiles import load_profile
    from skingrip_cli.rig import registry
    from skingrip_cli.study.attempts import resolve_slot, slot_row
    from skingrip_cli.study.participants import require_active
    from skingrip_cli.usecases.trial import prepare

    require_active(study, pid)  # a withdrawn participant's refusal says so, before which slot is next
    target = resolve_slot(study, pid, slot)
    if faults is not None:
        effector = slot_row(study, pid, target)["effector"]
        profile = load_profile(study.protocol.effectors[effector].profile)
        faults.check(registry.backend(study.rig), effector, profile.motors is not None)
    return with_reason(lambda why: prepare(study, pid, target, why, counts), reason, ask, yes)


def run_trial_cmd(
    ctx: typer.Context,
    participant: ParticipantOpt,
    next_slot: Annotated[bool, typer.Option("--next", help="Run the next slot in the planned order (default).")] = False,
    slot: Annotated[Optional[int], typer.Option("--slot", help="Run this slot (a new attempt if it ran before).")] = None,
    auto: Annotated[bool, typer.Option("--auto", help="Unattended: no prompts; plain progress without a terminal.")] = False,
    realtime: Annotated[
        Optional[bool],
        typer.Option(
            "--realtime/--fast",
            help="Pace ticks to the wall clock (default on hardware, and at a terminal) or run as fast as possible "
            "(default on sim and emulated without a terminal or with --auto).",
        ),
    ] = None,
    inject: Annotated[
        Optional[list[str]],
        typer.Option(
            "--inject",
            help="Fault drill FAULT@SECONDS of trial time (sim and emulated rigs; repeatable). "
            "Faults: sensor-disconnect, sensor-stale, sensor-garbage, electrode-saturated, motor-no-reply, "
            "motor-crc, motor-overload, runstop, operator-abort, ctrl-c.",
        ),
    ] = None,
    questionnaire: Annotated[
        bool, typer.Option("--questionnaire/--no-questionnaire", help="Ask the Likert questionnaire when the trial completes.")
    ] = True,
    images: Annotated[
        bool,
        typer.Option(
            "--images/--no-images", help="Take the before and after images of the three cameras (when the protocol applies cream)."
        ),
    ] = True,
    reason: ReasonOpt = None,
    counts: Annotated[
        bool,
        typer.Option(
            "--counts",
            help="With a repeat of a completed slot: this new attempt counts for the slot "
            "(by default the first completed attempt with its answers does).",
        ),
    ] = False,
    note: NoteOpt = None,
    yes: YesOpt = False,
    study: StudyOpt = None,
):
    """Run one slot of the participant's schedule as a new attempt, with a live view; the cameras
    take the before images first (at a terminal: once the cream is on) and the after images once
    the tool has backed away. Running a completed slot again, or a slot out of the planned order,
    is a protocol deviation: it needs --reason (asked at a terminal), else nothing runs (exit 2)."""
    from skingrip_cli.cli.capture import take_images
    from skingrip_cli.errors import UsageError
    from skingrip_cli.rig import registry
    from skingrip_cli.safety.faults import parse_specs
    from skingrip_cli.safety.stop import describe
    from skingrip_cli.study.lock import trial_lock
    from skingrip_cli.study.study import open_study

    if next_slot and slot is not None:
        raise UsageError("give --next or --slot N, not both")
    confirm_free_text(note, yes=yes)  # the reason is checked where it is used (with_reason)
    faults = parse_specs(inject) if inject else None
    with open_study(study_dir(ctx, study)) as s:
        if faults is not None:
            faults.check_rig(registry.backend(s.rig))
        if realtime is None and not auto and sys.stdin.isatty() and sys.stdout.isatty() and not registry.backend(s.rig).realtime:
            realtime = True  # an operator at a terminal watches the trial as it would run on the robot
            typer.echo("Running in real time, as on the robot (--fast runs it at full speed).")
        with trial_lock(s.root, f"run-trial --participant {participant}"):
            prep = prepare_with_reason(s, participant, slot, reason, counts, faults, ask=sys.stdin.isatty() and not auto, yes=yes)
            chosen, row, cal, reason = prep.slot, prep.row, prep.calibration, prep.reason
            say(prep.room.sentence())
            free_the_limb_first(s)
            if registry.backend(s.rig).needs_registration and sys.stdin.isatty():
                from skingrip_cli.cli.register import still_registered
                from skingrip_cli.usecases.study_rig import rig_setup

                rig_setup(s, row["effector"], participant, row["limb"])  # refuses a limb with no registration first
                still_registered(s, participant, row["limb"], row["effector"])
            title = f"{participant} slot {chosen}: {row['effector']} on the {row['limb']} (rig {s.rig}, calibration v{cal.version})"
            if faults is not None:
                title += f" — DRILL {faults}"
            ask = sys.stdin.isatty() and not auto  # the operator at a terminal sees the images and may retake
            before = (lambda: take_images(s, participant, chosen, "before", ask)) if images else None
            result = watched_trial(s, participant, chosen, title, before, realtime=realtime, faults=faults, reason=reason,
                                   counts=counts, note=note)
        clean = ", ".join(f"{k} {v:.1f}%" for k, v in result.cleaning.items())
        if faults is not None and faults.pending:
            say(
                f"Note: the drill {', '.join(str(i) for i in faults.pending)} never fired: the trial ended at {result.duration_s:.1f} s.",
                err=True,
            )
        if result.status == "completed":
            say(
                f"Slot {result.slot} attempt {result.attempt} completed: {result.duration_s:.1f} s of trial in {result.wall_s:.1f} s"
                + (f"; simulated cleaning {clean}" if clean else "")
            )
            after_trial(s, result, ask=ask, images=images)
            if questionnaire:
                after_trial_questionnaire(s, result, auto)
            return
        say(
            f"Slot {result.slot} attempt {result.attempt} ABORTED after {result.duration_s:.1f} s: {result.reason}. "
            f"{describe(result.safe_stop)}; every sample is kept. "
            f"Run the slot again with `skingrip run-trial --participant {participant} --slot {result.slot}`.",
            err=True,
        )
        after_trial(s, result, ask=ask, images=images)
    # SystemExit, not typer.Exit: typer turns Ctrl-C into Exit(130), which main() follows with
    # "interrupted"; this stop has already said why, in the ABORTED line
    raise SystemExit(130 if result.by_operator else 1)


def after_trial(study, result, *, ask: bool, images: bool = True) -> None:
    """What follows a trial, in one order for ``run-trial`` and ``session``: a completed trial's
    after images; after a stop, the back-away offer (where the tool may still be on the limb),
    then the after images (when the trial ran at all: the cream as the stop left it), then the
    offer to recalibrate (a stop that a threshold may have caused)."""
    from skingrip_cli.cli.capture import take_images

    if result.status == "completed":
        if images:
            take_images(study, result.participant, result.slot, "after", ask, attempt=result.attempt)
        return
    offer_back_away(study, result)
    if images and result.ticks > 0:
        take_images(study, result.participant, result.slot, "after", ask, attempt=result.attempt)
    offer_recalibration(study, result, ask)


def offer_recalibration(study, result, ask: bool) -> None:
    """After a stop by the grip (tight contact, motor current): say what to do and, with an
    operator at the terminal, offer to calibrate on the trial's limb now."""
    from skingrip_cli.cli.prompts import yes_no
    from skingrip_cli.errors import ReasonRequired
    from skingrip_cli.usecases.calibration import recalibration_advice

    advice = recalibration_advice(study, result.participant, result.effector, result.limb, result.reason, result.calibration_version)
    if advice is None:
        return
    say(advice, err=True)
    if not ask or not yes_no(
        f"Calibrate the {result.effector} on the {result.limb} now (the robot moves: the calibration screen guides it)?"
    ):
        return
    try:
        calibrate_recorded(study, result.participant, result.effector, None, result.limb, None, auto=False, ask=True, yes=False)
    except ReasonRequired as exc:  # the trial's own exit code stands
        say(f"Not calibrated: {'; '.join(d.detail for d in exc.deviations)}, a protocol deviation that needs its reason.", err=True)


def offer_back_away(study, result) -> None:
    """After a safe stop that left the tool possibly on the limb (a pressed runstop, a robot that
    did not move or answer): the tool holds where it is; it backs away when the operator asks."""
    from skingrip_cli.rig import registry
    from skingrip_cli.safety.stop import RUNSTOP_SKIP, tool_may_be_on_limb

    report = result.safe_stop or {}
    if not tool_may_be_on_limb(report) or registry.backend(study.rig).simulated_world:
        return
    runstop = report.get("back_away") == RUNSTOP_SKIP
    if runstop:
        say("The runstop is pressed: the robot holds where it is"
                   + (" and the fingers are open." if report.get("open_fingers") == "ok" else "."), err=True)
    offer_to_free_the_limb(study, "Release the runstop first. " if runstop else "",
                           f"skingrip back-away --participant {result.participant} --slot {result.slot}",
                           pid=result.participant, slot=result.slot)


def offer_to_free_the_limb(study, first: str, later: str, *, pid: str | None = None, slot: int | None = None) -> None:
    """Ask the operator (at a terminal) to back the tool away now: the safe stop on a rig opened
    again (:func:`~skingrip_cli.usecases.trial.back_away`), until it works or they leave it;
    without a terminal, say which command does it."""
    from skingrip_cli.cli.prompts import yes_no
    from skingrip_cli.errors import SkingripError, UsageError
    from skingrip_cli.safety.stop import describe, tool_may_be_on_limb
    from skingrip_cli.usecases.trial import back_away

    if not sys.stdin.isatty():
        say(f"Back the tool away with `{later}`.", err=True)
        return
    while True:
        if not yes_no(f"{first}Back the tool away from the limb now (the fingers open, the tool rises; the robot moves)?",
                      no="leave it where it is"):
            say(f"  left where it is; `{later}` backs it away.", err=True)
            return
        try:
            report = back_away(study, pid, slot)
        except UsageError as exc:
            say(f"  {exc}", err=True)
            continue
        except SkingripError as exc:
            say(f"  the tool could not back away: {exc}", err=True)
            return
        say("  " + describe(report) + ".")
        if not tool_may_be_on_limb(report):
            return


def free_the_limb_first(study) -> None:
    """At the start of a command that moves the robot: if the last one that moved it to a limb
    did not end with the tool measured away (killed, or a stop that could not back away), say so
    and offer the back-away first."""
    from skingrip_cli.rig import registry
    from skingrip_cli.study.toolstate import left_near_limb

    if registry.backend(study.rig).simulated_world:
        return
    near = left_near_limb(study.root)
    if near is None:
        return
    say(f"Careful: {near.text()}.", err=True)
    offer_to_free_the_limb(study, "", "skingrip back-away")


def back_away_cmd(
    ctx: typer.Context,
    participant: Annotated[
        Optional[str], typer.Option("--participant", help="The participant (default: the one the interrupted command left).")
    ] = None,
    slot: Annotated[
        Optional[int], typer.Option("--slot", help="The slot whose tool is mounted (default: what the interrupted command left).")
    ] = None,
    study: StudyOpt = None,
):
    """Free the limb: the fingers open and the tool rises away from it (the safe stop, measured),
    after a stop under the runstop once it is released, or after any interrupted command that
    left the tool near a limb (no --slot needed)."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.safety.stop import describe, tool_may_be_on_limb
    from skingrip_cli.study.lock import trial_lock
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.trial import back_away

    if slot is not None and participant is None:
        raise UsageError("--slot needs --participant")
    with open_study(study_dir(ctx, study)) as s, trial_lock(s.root, "back-away" + (f" --participant {participant}" if participant else "")):
        report = back_away(s, participant, slot)
    say(describe(report) + ".")
    if tool_may_be_on_limb(report):
        raise SystemExit(1)
