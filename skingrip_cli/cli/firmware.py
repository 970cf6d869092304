"""``skingrip firmware build|flash|sweep``: the SkinGrip board's firmware (Arduino Nano), built
with Debian's AVR toolchain, flashed with avrdude, swept in simavr.

Thin: parse, call one library function (:mod:`skingrip_cli.firmware`), render.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import JsonOpt

OutOpt = Annotated[Optional[Path], typer.Option("--out", help="Build here (default: the user's cache, ~/.cache/skingrip/firmware).",
                                                show_default=False)]


def firmware_build(out: OutOpt = None, as_json: JsonOpt = False):
    """Build the SkinGrip board's firmware for the Arduino Nano and report its flash and RAM use."""
    from skingrip_cli.firmware import build

    built = build(out)
    if as_json:
        typer.echo(json.dumps({"elf": str(built.elf), "hex": str(built.hex), "flash_bytes": built.flash_bytes,
                               "flash_max": built.board.flash_max, "ram_bytes": built.ram_bytes, "ram_max": built.board.ram_max}))
    else:
        typer.echo(built.line())


def firmware_sweep(
    pf: Annotated[Optional[str], typer.Option("--pf", help="Capacitances to try, pF, comma-separated.", show_default=False)] = None,
    r_ohm: Annotated[float, typer.Option("--r-ohm", help="Each electrode's resistor, ohm (the wiring guide's: 5 MOhm).")] = 5e6,
    as_json: JsonOpt = False,
):
    """Run the built firmware in the simulator at each capacitance and show its readings, timeouts and rate."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.firmware import build, build_simulator
    from skingrip_cli.rig.board_sweep import SWEEP_PF, sweep

    try:
        pfs = [float(v) for v in pf.split(",")] if pf else [float(v) for v in SWEEP_PF]
    except ValueError:
        raise UsageError(f"--pf {pf!r}: give capacitances in pF, comma-separated (e.g. 10,20,50)") from None
    if not pfs or min(pfs) <= 0 or r_ohm <= 0:
        raise UsageError("--pf and --r-ohm must be positive")
    rows = sweep(build_simulator(), build().elf, pfs, r_ohm=r_ohm)
    if as_json:
        typer.echo(json.dumps([row.__dict__ for row in rows]))
        return
    typer.echo(f"| C (pF), all 8, R = {r_ohm / 1e6:g} MOhm | counts (median) | timeouts | read 8 + send (ms, longest) "
               "| line to line (ms, longest) | rate (Hz) |")
    typer.echo("|---|---|---|---|---|---|")
    for row in rows:
        typer.echo(f"| {row.pf:g} | {row.counts:.0f} | {row.timeouts} of {row.readings} | {row.busy_ms:.1f} | {row.line_ms:.1f} "
                   f"| {row.rate_hz:.2f} |")


def firmware_flash(
    port: Annotated[str, typer.Option("--port", help="The board's serial port (e.g. /dev/ttyUSB0).", show_default=False)],
    board: Annotated[str, typer.Option("--board", help="The board: arduino-nano (the SkinGrip's).")] = "arduino-nano",
    bootloader: Annotated[str, typer.Option("--bootloader",
                                            help="new (Optiboot, 115200 baud), old (57600), or auto: new, then old.")] = "auto",
    hex_file: Annotated[Optional[Path], typer.Option("--hex", help="Flash this HEX (default: build it first).", show_default=False)] = None,
    attempts: Annotated[int, typer.Option("--attempts", min=1, max=99, help="Handshakes avrdude tries per bootloader.")] = 3,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print the avrdude commands; run nothing.")] = False,
):
    """Flash the SkinGrip board's firmware to an Arduino Nano with avrdude."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.firmware import BOARDS, flash

    if board not in BOARDS:
        raise UsageError(f"--board {board!r}: the firmware is built for {', '.join(BOARDS)} (the Teensy LC: see firmware/README.md)")
    done = flash(hex_file, port, board=BOARDS[board], bootloader=bootloader, attempts=attempts, dry_run=dry_run)
    if dry_run:
        for cmd in done.commands:
            typer.echo(shlex.join(cmd))
    else:
        typer.echo(f"{port}: flashed {done.hex} ({done.bootloader} bootloader, {BOARDS[board].bauds[done.bootloader]} baud)")
