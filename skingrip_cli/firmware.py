"""The SkinGrip board's firmware: built, simulated and flashed with Debian's packages.

- **Build**: ``firmware/Makefile`` compiles ``firmware/skingrip_nano`` for the Arduino Nano's
  ATmega328P over the Arduino AVR core (``gcc-avr``, ``avr-libc``, ``arduino-core-avr``) and
  checks flash and RAM against the Nano's limits (:func:`build`).
- **Simulate**: ``firmware/sim/nano_sim.c`` runs that ELF on libsimavr (``simavr``,
  ``libsimavr-dev``) with each electrode modelled at the pin level, its UART's bytes out
  (:func:`build_simulator`, :func:`simulate`).
- **Flash**: ``avrdude`` (Debian's) with the Nano's bootloader settings from the core's
  ``boards.txt``: programmer ``arduino`` (STK500v1), 115200 baud for the new (Optiboot)
  bootloader and 57600 for the old one (:func:`avrdude_command`, :func:`flash`).

What the simulator runs is what ``make`` builds and what ``flash`` writes: one build.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.errors import FaultError, UsageError
from skingrip_cli.resources import data_dir

ARDUINO_CORE = Path("/usr/share/arduino/hardware/arduino/avr")  # Debian's arduino-core-avr
SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")  # Debian's libsimavr-dev

# what each step needs, and the Debian package that has it
BUILD_TOOLS = {"make": "make", "avr-gcc": "gcc-avr", "avr-g++": "gcc-avr", "avr-gcc-ar": "gcc-avr",
               "avr-objcopy": "binutils-avr", "avr-size": "binutils-avr"}
SIM_TOOLS = {"make": "make", "cc": "gcc"}
FLASH_TOOLS = {"avrdude": "avrdude"}
BUILD_FILES = {ARDUINO_CORE / "cores" / "arduino" / "Arduino.h": "arduino-core-avr"}
SIM_FILES = {SIMAVR_HEADER: "libsimavr-dev"}
INSTALL_HINT = "sudo apt-get install gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev avrdude"


@dataclass(frozen=True)
class Board:
    """A board the tool builds and flashes firmware for (the Arduino AVR core's boards.txt)."""

    name: str
    mcu: str  # avr-gcc's -mmcu and avrdude's -p
    programmer: str  # avrdude's -c: the bootloader's protocol
    bauds: dict[str, int]  # bootloader -> upload speed
    flash_max: int  # bytes, the bootloader's share taken off
    ram_max: int


NANO = Board("arduino-nano", "atmega328p", "arduino", {"new": 115200, "old": 57600}, 30720, 2048)
BOARDS = {NANO.name: NANO}


class FirmwareError(UsageError):
    """The firmware could not be built or simulated here: a missing tool or a failed build (exit 2)."""


class FlashFailed(FaultError):
    """avrdude ran and the board did not take the firmware (exit 1)."""


@dataclass(frozen=True)
class Built:
    elf: Path
    hex: Path
    flash_bytes: int
    ram_bytes: int
    board: Board = NANO

    def line(self) -> str:
        b = self.board
        return (f"{self.hex}: flash {self.flash_bytes} of {b.flash_max} bytes "
                f"({100 * self.flash_bytes / b.flash_max:.0f} %), RAM {self.ram_bytes} of {b.ram_max} bytes "
                f"({100 * self.ram_bytes / b.ram_max:.0f} %, static)")


def source_dir() -> Path:
    """``firmware/``: the installed copy, else the checkout's."""
    return data_dir("firmware")


def default_build_dir() -> Path:
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "skingrip" / "firmware"


def missing(tools: dict[str, str], files: dict[Path, str] | None = None) -> list[str]:
    """The tools (by name on the PATH) and files that are not here, each with the Debian package
    that has it."""
    out = [f"{tool} (package {package})" for tool, package in tools.items() if shutil.which(tool) is None]
    out += [f"{path} (package {package})" for path, package in (files or {}).items() if not path.is_file()]
    return sorted(set(out))


def _require(what: str, tools: dict[str, str], files: dict[Path, str] | None = None) -> None:
    gone = missing(tools, files)
    if gone:
        raise FirmwareError(f"cannot {what}: not installed: {', '.join(gone)} ({INSTALL_HINT})")


def _make(args: list[str], what: str) -> str:
    r = subprocess.run(["make", "--no-print-directory", "-C", str(source_dir()), *args],
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        tail = [ln for ln in (r.stderr or r.stdout).strip().splitlines() if ln.strip()][-1:] or ["make failed"]
        raise FirmwareError(f"cannot {what}: {tail[0]}")
    return r.stdout


_SIZE = re.compile(r"flash (\d+) of (\d+) bytes, RAM (\d+) of (\d+) bytes")


def build(out: Path | None = None) -> Built:
    """The Nano's firmware built into ``out`` (the user's cache by default), as it is flashed.
    Fails past the Nano's flash or RAM."""
    _require("build the firmware", BUILD_TOOLS, BUILD_FILES)
    out = Path(out or default_build_dir()).resolve()
    out.mkdir(parents=True, exist_ok=True)
    # the size check make runs takes the board's limits from its record here
    text = _make([f"BUILD={out}", f"ARDUINO_DIR={ARDUINO_CORE}", f"FLASH_MAX={NANO.flash_max}", f"RAM_MAX={NANO.ram_max}", "all"],
                 "build the firmware")
    m = _SIZE.search(text)
    if m is None:
        raise FirmwareError(f"cannot build the firmware: no size report from make ({text.strip()[-200:]!r})")
    return Built(out / "skingrip_nano.elf", out / "skingrip_nano.hex", int(m.group(1)), int(m.group(3)))


def build_simulator(out: Path | None = None) -> Path:
    """The simulator harness (``nano_sim``) built into ``out``."""
    _require("build the simulator", SIM_TOOLS, SIM_FILES)
    out = Path(out or default_build_dir()).resolve()
    out.mkdir(parents=True, exist_ok=True)
    _make([f"BUILD={out}", "sim"], "build the simulator")
    return out / "nano_sim"


@dataclass(frozen=True)
class Simulated:
    output: bytes  # what the board's UART sent
    line_times_s: list[float]  # simulated time at each line's '\n'


def simulate(simulator: Path, elf: Path, *, seconds: float, pf: float | list[float], r_ohm: float = 5e6) -> Simulated:
    """``seconds`` of simulated time of the firmware with each electrode at ``pf`` picofarads
    (one value for all, or one per electrode) through ``r_ohm``."""
    values = [pf] if isinstance(pf, (int, float)) else list(pf)
    cmd = [str(simulator), str(elf), "--seconds", f"{seconds}", "--r-ohm", f"{r_ohm}",
           "--pf", ",".join(f"{v:g}" for v in values), "--stamps"]
    r = subprocess.run(cmd, capture_output=True, timeout=60 + 20 * seconds)
    if r.returncode != 0:
        raise FirmwareError(f"the simulator failed: {r.stderr.decode(errors='replace').strip()[-300:]}")
    times = [float(ln.split()[0]) / 1e6 for ln in r.stderr.decode().splitlines() if ln[:1].isdigit()]
    return Simulated(r.stdout, times)


def avrdude_command(hex_path: Path, port: str, *, board: Board = NANO, bootloader: str = "new", attempts: int = 3) -> list[str]:
    """avrdude's command for one bootloader: the core's upload pattern (platform.txt:
    ``-p{mcu} -c{protocol} -P{port} -b{speed} -D -Uflash:w:{hex}:i``), and how many times the
    STK500 handshake is tried (avrdude 7's ``-x attempts``; its default, 10, waits a minute
    on a port where nothing answers)."""
    return ["avrdude", "-p", board.mcu, "-c", board.programmer, "-P", port, "-b", str(board.bauds[bootloader]),
            "-x", f"attempts={int(attempts)}", "-D", "-U", f"flash:w:{hex_path}:i"]


@dataclass(frozen=True)
class Flashed:
    port: str
    bootloader: str  # the one that answered (auto, on a dry run)
    commands: list[list[str]]
    hex: Path


def _answer_of(stderr: str) -> str:
    """avrdude's own reason, in one line."""
    lines = [ln.strip().removeprefix("avrdude error: ") for ln in stderr.splitlines() if ln.startswith("avrdude error: ")]
    return lines[0] if lines else (stderr.strip().splitlines() or ["no output"])[-1]


def flash(hex_path: Path | None, port: str, *, board: Board = NANO, bootloader: str = "auto", attempts: int = 3,
          dry_run: bool = False) -> Flashed:
    """``hex_path`` (None: the firmware built first, into the user's cache) written to the board
    on ``port`` with avrdude: the new bootloader's baud rate, then the old one's (``auto``), or
    only the one named. ``dry_run``: the commands, nothing run or built."""
    if bootloader not in ("auto", *board.bauds):
        raise UsageError(f"--bootloader {bootloader!r}: give one of auto, {', '.join(board.bauds)}")
    order = list(board.bauds) if bootloader == "auto" else [bootloader]
    if dry_run:
        hex_path = Path(hex_path or default_build_dir() / "skingrip_nano.hex")
        return Flashed(port, bootloader, [avrdude_command(hex_path, port, board=board, bootloader=b, attempts=attempts)
                                          for b in order], hex_path)
    if not os.path.exists(port):
        raise UsageError(f"{port}: no such port: is the board plugged in? (ls /dev/serial/by-id/)")
    if hex_path is not None and not Path(hex_path).is_file():
        raise UsageError(f"{hex_path}: no such firmware file (skingrip firmware build makes one)")
    _require("flash the board", FLASH_TOOLS)
    hex_path = Path(hex_path) if hex_path is not None else build().hex
    reasons = []
    for b in order:
        cmd = avrdude_command(hex_path, port, board=board, bootloader=b, attempts=attempts)
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120 + 10 * attempts)
        if r.returncode == 0:
            return Flashed(port, b, [cmd], hex_path)
        reasons.append(f"{b} bootloader ({board.bauds[b]} baud): {_answer_of(r.stderr)}")
    raise FlashFailed(f"{port}: the {board.name} did not take the firmware: " + "; ".join(reasons)
                      + " (check the board and cable; press reset as the upload starts on a board without auto-reset)")
