"""The terminal side of the operator's calibration: keys in, a live view out, ticking at the
profile's control rate in real time (the sim advances one tick per tick).

The steps, their rules and what each screen says live in
:mod:`skingrip_cli.usecases.interactive_calibration`; this module only reads keys, renders views and
paces the loop.
"""

from __future__ import annotations

import math
import sys
import time

import typer
from rich.console import Console, Group, RenderableType
from rich.table import Table
from rich.text import Text

from skingrip_cli.usecases.interactive_calibration import STEPS, View

BAR = 16


def bar(fraction: float, width: int = BAR) -> str:
    if not math.isfinite(fraction):
        return "·" * width
    n = int(round(max(0.0, min(1.0, fraction)) * width))
    return "█" * n + "·" * (width - n)


def _num(v: float, fmt: str = "5.0f") -> str:
    return format(v, fmt) if math.isfinite(v) else " " * (len(format(0.0, fmt)) - 1) + "—"


def review(view: View) -> list[RenderableType]:
    """The review table: C_min, C_max, noise, drift and threshold per electrode, and what stops a save."""
    rv = view.review
    assert rv is not None, "the review exists once every step is recorded"
    t = Table(title="Calibration to save", box=None, pad_edge=False, padding=(0, 1), show_edge=False)
    for col in ("#", "electrode", "C_min", "C_max", "noise SD", "drift", "threshold"):
        t.add_column(col, justify="left" if col == "electrode" else "right", no_wrap=True)
    for r in rv["rows"]:
        t.add_row(str(r["electrode"]), r["name"], f"{r['c_min']:.0f}", f"{r['c_max']:.0f}", f"{r['noise']:.1f}",
                  f"{r['drift']:+.1f}", f"{r['symbol']} {r['threshold']:.3f}")
    out: list[RenderableType] = [t]
    if rv["problems"]:
        out.append(Text("Cannot be saved:", style="bold red"))
        out += [Text("  " + p, style="red") for p in rv["problems"]]
    else:
        out.append(Text("Every check passed: C_max above C_min by the margin, thresholds in (0, 1).", style="green"))
    return out


def thresholds_text(th: dict) -> str:
    return ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}=[{' '.join(f'{x:.2f}' for x in v)}]" for k, v in th.items())


NUMBERS = (("#", 2), ("electrode", 12), ("raw", 6), ("norm", 5), ("C_min", 6), ("C_max", 6), ("SD", 5))
"""The electrode table's columns the operator calibrates by, with their widths: always shown in
full, first; the two bars share whatever width is left."""


def electrode_table(view: View, width: int | None = None) -> Table:
    """Every electrode: the numbers first (never cut), then the raw and normalized bars, as wide as
    the terminal leaves room for (up to BAR; left out below 4 characters). One space between columns."""
    names = max([len(e.name) for e in view.electrodes] + [NUMBERS[1][1]])
    widths = [names if col == "electrode" else w for col, w in NUMBERS]
    fixed = sum(widths) + len(widths) + 1  # the columns, a space after each, and one before the bars' second
    room = ((width or 200) - 1 - fixed) // 2
    bars = min(BAR, room) if room >= 4 else 0
    t = Table(box=None, pad_edge=False, padding=(0, 1, 0, 0), show_edge=False)
    for (col, _), w in zip(NUMBERS, widths):
        t.add_column(col, justify="left" if col == "electrode" else "right", no_wrap=True, width=w)
    if bars:
        t.add_column("raw bar", justify="left", no_wrap=True, width=bars)
        t.add_column("normalized", justify="left", no_wrap=True, width=bars)
    for e in view.electrodes:
        cells = [str(e.index), e.name, _num(e.raw), _num(e.norm, "5.2f"), _num(e.c_min), _num(e.c_max), _num(e.noise, "4.1f")]
        if bars:
            cells += [bar(e.raw / e.scale if e.scale > 0 else math.nan, bars), bar(e.norm, bars)]
        t.add_row(*cells)
    return t


def render(view: View, header: str, width: int | None = None) -> Group:
    """One frame: the step, what to do, every electrode (numbers, then raw and normalized bars as
    wide as ``width`` leaves room for), motors, keys."""
    steps = "  ".join((f"[{n}] {name}" if n == view.step else f" {n}  {name}") for n, name in STEPS.items())
    parts: list[RenderableType] = [Text(header, style="bold"), Text(steps), Text("")]
    parts.append(Text(f"Step {view.step}/4 · {view.title}: {view.doing}", style="bold cyan"))
    for line in view.todo:
        parts.append(Text("→ " + line))
    if view.progress:
        got, need = view.progress
        parts.append(Text(f"  recording {got}/{need} [{bar(got / need, 30)}]"))
    if view.review is None:
        parts.append(electrode_table(view, width))
    else:
        parts += review(view)
    p = view.pose
    tool = f"tool z {p.z * 1000:6.1f} mm · x {p.x * 1000:+5.1f} mm"
    if view.theta is not None:
        motors = f"fingers θ L {view.theta[0]:.2f} R {view.theta[1]:.2f} rad"
        if view.motor_present is not None:
            motors += f" · motors L {view.motor_present[0]} R {view.motor_present[1]}"
        if view.motor_current is not None:
            motors += f" · current L {view.motor_current[0]:.0f} R {view.motor_current[1]:.0f} mA"
        tool += " · " + motors
    parts.append(Text(tool))
    if view.participant:
        parts.append(Text(f"Simulated participant says: \"{view.participant}\""))
    if view.step != 4:
        parts += [Text(pr, style="bold red") for pr in view.problems]
    if view.message:
        parts.append(Text(view.message, style="yellow"))
    parts.append(Text("Keys: " + " · ".join(f"{k} {what}" for k, what in view.keys) + " · Ctrl-C stop, save nothing", style="bold"))
    return Group(*parts)


def _stopped(session) -> str:
    """The safe stop of a calibration left early, and what it did (measured), as a phrase."""
    from skingrip_cli.safety.stop import what_stopped

    return what_stopped(session.abort())


def run_calibration(study, pid: str, effector: str, note: str | None, settings=None, limb: str | None = None):
    """Run the operator's calibration at this terminal and save it if the operator accepts.

    Returns the stored calibration. Raises CalibrationRefused (exit 2) if the operator quits on a
    refusal, CalibrationDiscarded (exit 130) on a discard, OperatorAbort (exit 130) on Ctrl-C,
    FaultError (exit 1) on a safety stop or a lost device; in each case nothing is saved, and
    the safe stop has run first (robot stopped, fingers opened, tool backed away): the message
    says what it measured."""
    from rich.live import Live

    from skingrip_cli.calibration.checks import CalibrationDiscarded, CalibrationRefused
    from skingrip_cli.cli.keys import KeyReader
    from skingrip_cli.errors import FaultError, OperatorAbort, UsageError
    from skingrip_cli.safety.stop import describe
    from skingrip_cli.study import calibrations
    from skingrip_cli.usecases.calibration import end_operator_calibration, save_operator_calibration, start_operator_calibration

    if not sys.stdin.isatty():
        raise UsageError("the operator's calibration needs a terminal (stdin is not one); on the sim or emulated rig use --auto")
    session, setup = start_operator_calibration(study, pid, effector, settings, limb)
    rig, machine = session.rig, session.machine
    header = f"Calibrate {pid} · {effector} · {setup.where()} · rig {study.rig}"
    console = Console(highlight=False)
    saved = False
    try:
        try:
            with KeyReader(sys.stdin.fileno()) as keys, Live(console=console, auto_refresh=False, screen=True) as live:
                start = time.monotonic()
                while machine.outcome is None:
                    due = start + (session.ticks + 1) * rig.dt
                    # keys already typed, even when the tick itself took the whole period (on
                    # hardware the rig's advance waits for the wall clock)
                    pressed: list[str] = keys.read(0.0)
                    while (left := due - time.monotonic()) > 0:
                        pressed += keys.read(left)
                    live.update(render(session.tick(pressed), header, console.width), refresh=True)
        except KeyboardInterrupt:
            raise OperatorAbort(f"interrupted (Ctrl-C): {_stopped(session)}; nothing was saved") from None
        except FaultError as exc:
            raise FaultError(f"calibration stopped: {exc}; {_stopped(session)}; nothing was saved") from None
        except OSError as exc:  # a device lost the driver did not type
            raise FaultError(f"calibration stopped: {type(exc).__name__}: {exc}; {_stopped(session)}; nothing was saved") from None
        if machine.outcome == "discard":
            stopped = describe(session.abort())
            if machine.st.phase == "refused":
                raise CalibrationRefused(f"calibration of {pid} {effector} refused, nothing saved: " + "; ".join(machine.problems)
                                         + f". {stopped}")
            raise CalibrationDiscarded(f"calibration of {pid} {effector} discarded by the operator; nothing was saved. {stopped}")
        console.print(Group(Text(header, style="bold"), *review(machine.view())))
        if note is None:
            try:
                note = typer.prompt("Operator note for this version (Enter for none)", default="", show_default=False).strip() or None
            except (KeyboardInterrupt, EOFError, typer.Abort):
                raise OperatorAbort(f"interrupted at the note: nothing was saved; {_stopped(session)}") from None
        cal = save_operator_calibration(study, pid, session, note, setup.limb)
        saved = True
    finally:  # any other way out (an error of ours too): the safe stop first
        end_operator_calibration(study, session, saved)
    typer.echo(f"Saved {pid} {effector} calibration version {cal.version} (operator, rig {cal.rig}, {cal.created_at})"
               + (f", note: {cal.note}" if cal.note else "") + f"; thresholds {thresholds_text(cal.thresholds)}")
    typer.echo(f"Trials of this effector {calibrations.scope(study, setup.limb)} now use this version; `skingrip study status` shows it.")
    return cal
