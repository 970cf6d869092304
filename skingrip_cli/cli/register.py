"""``skingrip register``: the operator's limb registration.

Thin: parse, call the library (:mod:`skingrip_cli.usecases.registration`), render.
"""

from __future__ import annotations

import enum
import sys
import time
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import ParticipantOpt, StudyOpt, study_dir


class Limb(str, enum.Enum):
    arm = "arm"
    leg = "leg"


def _render(r, header: str, radius_m: float):
    """The screen: the robot's own joint readings, and the tool's offset from the limb's start
    only where something knows it (a :class:`~skingrip_cli.usecases.registration.Reading`)."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    from skingrip_cli.usecases.registration import Jog

    t = Table.grid(padding=(0, 2))  # short labels and values: one line each at 80 columns
    t.add_row("robot's joints", f"base {r.base_x_m:+.3f} m   lift {r.lift_m:.3f} m   arm {r.arm_m:.3f} m")
    if r.to_start_mm is not None:
        base, lift, arm = r.to_start_mm
        t.add_row("to the start", f"base {base:+.1f} mm   lift {lift:+.1f} mm   arm {arm:+.1f} mm")
        t.add_row("", f"(by {r.known_by}; lift 0: the face on the top line)")
    else:
        t.add_row("over the limb", r.problem or "height not known until you confirm the tool's face is on the top line "
                  f"at the wrist/ankle (start radius {radius_m * 1000:.0f} mm)")
    keys = Table.grid(padding=(0, 2))
    for k, what in Jog.GUIDE:
        keys.add_row(Text(k, style="bold"), what)
    return Group(Text(header, style="bold"), Text("Jog the tool over the wrist/ankle, its face on the top line of the limb."),
                 t, Text(""), keys)


def register_cmd(
    ctx: typer.Context,
    participant: ParticipantOpt,
    limb: Annotated[Limb, typer.Option("--limb", help="Which limb.")],
    effector: Annotated[Optional[str], typer.Option("--effector", help="The tool on the robot (default: the protocol's first).")] = None,
    auto: Annotated[bool, typer.Option("--auto", help="The simulated operator registers (sim and emulated rigs).")] = False,
    note: Annotated[Optional[str], typer.Option("--note", help="A note stored with this version.")] = None,
    study: StudyOpt = None,
):
    """Register where the limb is: jog the tool over its start (wrist, ankle) and confirm.

    Stored as a new version; every later trial of the limb uses the newest one. On the sim and
    emulated rigs the error against the simulated limb is shown and stored, for practice."""
    from skingrip_cli.study.lock import trial_lock
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.registration import register_auto

    with open_study(study_dir(ctx, study)) as s, trial_lock(s.root, f"register --participant {participant}"):
        if auto:
            typer.echo(registered_text(register_auto(s, participant, limb.value, effector, note)))
        else:
            typer.echo(registered_text(*run_registration(s, participant, limb.value, effector, note)))


def registered_text(reg, stopped: str | None = None) -> str:
    """The saved registration in one line; ``stopped``: what the safe stop after it did (a phrase)."""
    err = f"; error against the simulated limb {reg.error_mm:.1f} mm, {reg.error_deg:.1f} deg" if reg.error_mm is not None else ""
    then = f"; then {stopped}" if stopped else ""
    return (f"Registered {reg.participant}'s {reg.limb}: version {reg.version} (base {reg.base_x_m:+.3f} m, lift "
            f"{reg.lift_m:.3f} m, arm {reg.arm_m:.3f} m{err}){then}")


def still_registered(study, pid: str, limb: str, effector: str | None) -> bool:
    """One key before a trial on the robot: has the participant kept the limb where it was
    registered? y: yes (True); r: register it again now (False); q: stop (exit 130)."""
    from skingrip_cli.cli.prompts import choose
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.registrations import latest_registration

    reg = latest_registration(study, pid, limb)
    assert reg is not None, "a trial on the robot runs only after its limb is registered"
    answer = choose(f"Is {pid}'s {limb} still where it was registered (v{reg.version}, {reg.created_at[11:16]})?",
                    {"y": "yes", "r": "register again (the robot moves)", "q": "stop"})
    if answer == "y":
        return True
    if answer == "r":
        typer.echo("  " + registered_text(*run_registration(study, pid, limb, effector, None)))
        return False
    raise OperatorAbort("session stopped before the trial: register the limb again when the participant is settled")


def run_registration(s, participant: str, limb: str, effector: str | None, note: str | None):
    """The operator's registration screen at this terminal; returns the stored registration and
    what the safe stop after it measured (a phrase: :func:`~skingrip_cli.safety.stop.what_stopped`).
    Raises OperatorAbort (exit 130) on q or Ctrl-C, with nothing saved."""
    from rich.console import Console
    from rich.live import Live

    from skingrip_cli.cli.keys import KeyReader
    from skingrip_cli.errors import OperatorAbort, UsageError
    from skingrip_cli.safety.stop import what_stopped
    from skingrip_cli.usecases.registration import end_registration, reading, save, start_registration, tick

    if not sys.stdin.isatty():
        raise UsageError("registration needs the operator at a terminal (stdin is not one); on sim or emulated use --auto")
    session = start_registration(s, participant, limb, effector)
    header = f"Register {participant} · {limb} · rig {s.rig}" + (" (emulated devices: a rehearsal)" if session.emulated else "")
    ended: list[dict] = []

    def stopped() -> str:
        """The safe stop, once; what it did, as a phrase."""
        if not ended:
            ended.append(end_registration(session))
        return what_stopped(ended[0])

    try:
        with KeyReader(sys.stdin.fileno()) as keys, Live(console=Console(highlight=False), auto_refresh=False,
                                                        screen=True) as live:
            pressed: list[str] = []
            while session.jog.outcome is None:
                due = time.monotonic() + session.rig.dt
                tick(session, pressed)
                live.update(_render(reading(session), header, session.radius_m), refresh=True)
                pressed = keys.read(0.0)  # typed during the tick (on hardware advance waits for the wall clock)
                while (left := due - time.monotonic()) > 0:
                    pressed += keys.read(left)
        if session.jog.outcome != "confirm":
            raise OperatorAbort(f"registration quit: nothing was saved; {stopped()}")
        return save(session, note), stopped()
    except KeyboardInterrupt:
        raise OperatorAbort(f"registration interrupted (Ctrl-C): nothing was saved; {stopped()}") from None
    finally:
        stopped()
