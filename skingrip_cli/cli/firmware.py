"""``skingrip firmware build|flash``: the SkinGrip board's firmware (Arduino Nano), built with
Debian's AVR toolchain and flashed with avrdude.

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
