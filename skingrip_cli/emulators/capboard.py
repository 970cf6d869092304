"""Capacitance board emulator on a pseudo-terminal: prints the firmware's lines at the board rate.

The readings come from a callable supplied by the caller (``counts() -> sequence of floats``,
one per electrode; NaN or None prints as -2), so the emulated rig can feed it the simulator's
capacitance physics. The bytes are exactly what the firmware prints
(:func:`skingrip_cli.rig.capboard.format_line` for ``skingrip-v1``), so the real
:class:`~skingrip_cli.rig.capboard.CapBoardReader` reads it over pyserial unchanged.

With ``paced=False`` nothing is printed until :meth:`CapBoardEmulator.emit` is called (a
simulation running faster than real time emits one line per simulated 100 ms).

Fault hooks (thread-safe, take effect from the next line): :meth:`set_stale` (stop printing,
port stays open), :meth:`send_garbage`, :meth:`timeout_reading` (-2 for an electrode),
:meth:`reset_board` (banner again, sequence from 0), :meth:`unplug` (hang the pty up).

Identity: the banner names the board, its electrodes and rate, and the firmware and version
(``firmware``: by default what :data:`~skingrip_cli.rig.capboard.FIRMWARE` says the board runs);
``?`` from the client has it printed again between two lines, as the sketches in ``firmware/``
do (``identifies=False``: a firmware from before that query, which ignores it).
"""

from __future__ import annotations

import math
import random
import threading
import time
from typing import Callable, Sequence

from skingrip_cli.emulators.pty import PtyDevice
from skingrip_cli.rig.capboard import FIRMWARE, IDENTITY_QUERY, LINE_FORMATS, format_line

GARBAGE_KINDS = ("noise", "partial", "checksum", "fields")


class CapBoardEmulator(PtyDevice):
    """An emulated Arduino Nano / Teensy LC capacitance board on a pty.

    Args:
        counts: called once per line; returns one raw reading per electrode.
        n_electrodes: readings per line (8 SkinGrip, 6 baseline).
        rate_hz: lines per second (the profile's ``capacitance.rate_hz``).
        line_format: ``skingrip-v1`` or ``capsense-tsv``.
        board: named in the boot banner.
        firmware: ``(name, version)`` the banner names (default: the board's, ``FIRMWARE``;
            None: a banner from before firmware names were printed).
        identifies: answer the identity query ``?`` with the banner.
        tsv_elapsed: capsense-tsv only: print the elapsed-ms field first.
        seed: for the garbage bytes.
        paced: print on a timer at ``rate_hz`` (False: only when :meth:`emit` is called, so a
            simulation that runs faster than real time decides when a line goes out).
    """

    thread_name = "capboard-emulator"

    def __init__(
        self,
        counts: Callable[[], Sequence[float]],
        *,
        n_electrodes: int = 8,
        rate_hz: float = 10.0,
        line_format: str = "skingrip-v1",
        board: str = "arduino-nano",
        tsv_elapsed: bool = True,
        seed: int = 0,
        banner: bool = True,
        paced: bool = True,
        firmware: tuple[str, str] | None | str = "default",
        identifies: bool = True,
    ):
        if line_format not in LINE_FORMATS:
            raise ValueError(f"unknown line format {line_format!r}")
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        super().__init__()
        self.counts = counts
        self.n_electrodes = int(n_electrodes)
        self.rate_hz = float(rate_hz)
        self.line_format = line_format
        self.board = board
        self.tsv_elapsed = tsv_elapsed
        self.banner = banner
        self.paced = paced
        self.firmware = FIRMWARE.get(board) if firmware == "default" else firmware
        self.identifies = identifies
        self._emit_lock = threading.Lock()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._stale = False
        self._garbage: list[str] = []
        self._timeouts: dict[int, int] = {}
        self._reset = True
        self._seq = 0
        self._t0 = time.monotonic()
        self.lines_sent = 0
        self.error: BaseException | None = None
        """Set if ``counts()`` raised; the board then goes silent (stale)."""

    @staticmethod
    def profile_kwargs(profile) -> dict:
        """The keyword arguments for the board a tool's profile describes (plain values, to hand
        to another process)."""
        board = profile.capacitance
        return {"n_electrodes": profile.n_electrodes, "rate_hz": board.rate_hz, "line_format": board.line_format,
                "board": board.board}

    @classmethod
    def from_profile(cls, profile, counts: Callable[[], Sequence[float]], **kwargs) -> "CapBoardEmulator":
        return cls(counts, **{**cls.profile_kwargs(profile), **kwargs})

    # -------------------------------------------------------------- fault hooks

    def set_stale(self, stale: bool = True) -> None:
        """Stop printing lines (the board hangs) while the port stays open; False resumes."""
        with self._lock:
            self._stale = stale

    def send_garbage(self, n: int = 1, kind: str | None = None) -> None:
        """Print ``n`` invalid lines before the next data line (kinds cycle if not given)."""
        if kind is not None and kind not in GARBAGE_KINDS:
            raise ValueError(f"garbage kind must be one of {GARBAGE_KINDS}")
        with self._lock:
            for i in range(n):
                self._garbage.append(kind or GARBAGE_KINDS[i % len(GARBAGE_KINDS)])

    def timeout_reading(self, electrode: int, n: int = 1) -> None:
        """The next ``n`` lines report -2 (CapacitiveSensor timeout) for ``electrode`` (1-based)."""
        if not 1 <= electrode <= self.n_electrodes:
            raise ValueError(f"electrode must be 1..{self.n_electrodes}")
        with self._lock:
            self._timeouts[electrode] = self._timeouts.get(electrode, 0) + n

    def reset_board(self) -> None:
        """The board restarts: prints its banner again and counts lines from 0."""
        with self._lock:
            self._reset = True

    # -------------------------------------------------------------- output

    def _values(self) -> list[float]:
        values = list(self.counts())
        if len(values) != self.n_electrodes:
            raise ValueError(f"counts() returned {len(values)} values, expected {self.n_electrodes}")
        with self._lock:
            for e in list(self._timeouts):
                values[e - 1] = -2
                self._timeouts[e] -= 1
                if self._timeouts[e] <= 0:
                    del self._timeouts[e]
        return values

    def _data_line(self, values: list[float]) -> bytes:
        ms = int((time.monotonic() - self._t0) * 1000)
        if self.line_format == "skingrip-v1":
            return format_line(self._seq, ms, values)
        fields = ["-2" if (v is None or (isinstance(v, float) and math.isnan(v))) else str(int(round(v))) for v in values]
        if self.tsv_elapsed:
            fields.insert(0, str(self._rng.randint(5, 40)))
        return ("\t".join(fields) + "\r\n").encode("ascii")

    def _garbage_line(self, kind: str) -> bytes:
        if kind == "noise":
            raw = bytes(self._rng.randrange(256) for _ in range(self._rng.randint(5, 60)))
            return raw.replace(b"\n", b"?") + b"\r\n"
        good = format_line(self._seq, 0, [100] * self.n_electrodes)
        if kind == "partial":
            if self.line_format == "capsense-tsv":
                return b"\t".join([b"100"] * max(1, self.n_electrodes // 2)) + b"\r\n"
            return good[len(good) // 2:]
        if kind == "checksum":
            if self.line_format == "capsense-tsv":
                return b"12\tabc\t" + b"\t".join([b"100"] * self.n_electrodes) + b"\r\n"
            star = good.rfind(b"*")
            bad = (int(good[star + 1:star + 3], 16) ^ 0x5A)
            return good[: star + 1] + b"%02X\r\n" % bad
        # "fields": one reading too many
        if self.line_format == "capsense-tsv":
            return b"\t".join([b"100"] * (self.n_electrodes + 3)) + b"\r\n"
        return format_line(self._seq, 0, [100] * (self.n_electrodes + 1))

    def _banner(self) -> bytes:
        fw = f" firmware={self.firmware[0]} version={self.firmware[1]}" if self.firmware else ""
        return (f"# {self.line_format} board={self.board} electrodes={self.n_electrodes} "
                f"rate_hz={self.rate_hz:g}{fw}\r\n").encode("ascii")

    def _answer(self, received: bytes) -> None:
        """What the client wrote: the identity query has the banner printed (between two lines)."""
        if not (self.identifies and IDENTITY_QUERY in received):
            return
        with self._emit_lock:
            with self._lock:
                quiet = self._stale or self.error is not None
            if not quiet and not self._pty.closed:
                self._pty.write(self._banner())

    def emit(self) -> bool:
        """Print one line now (what the timer does each period). False if stale, failed or unplugged."""
        with self._emit_lock:
            with self._lock:
                stale = self._stale or self.error is not None
                garbage, self._garbage = self._garbage, []
                reset, self._reset = self._reset, False
            if reset:
                self._seq = 0
                self._t0 = time.monotonic()
                if self.banner:
                    self._pty.write(self._banner())
            if stale or self._pty.closed:
                return False
            try:
                values = self._values()
            except BaseException as exc:  # the caller's source failed: go silent, keep it
                self.error = exc
                return False
            out = b"".join(self._garbage_line(k) for k in garbage) + self._data_line(values)
            self._pty.write(out)
            self._seq += 1
            self.lines_sent += 1
            return True

    def serve(self) -> None:
        from skingrip_cli.realtime import priority

        with priority():  # a board's timer is its own microcontroller's: it fires on time
            self._serve_lines()

    def _serve_lines(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while self.serving:
            self._answer(self._pty.read(0))
            if not self.paced:
                self._stop.wait(0.05)
                continue
            self.emit()
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell far behind (machine busy): don't burst, restart the schedule
                next_t = time.monotonic()
                delay = 0
            self._stop.wait(max(0.0, delay))


class SharedCounts:
    """What a board's electrodes read, in memory shared between processes: the physics writes
    each step, the board's timer (in a process of its own) reads at each line, neither waits for
    the other. A sequence number around each write (odd while writing) lets a read that
    overlapped a write try again, so a line never mixes two steps.

    ``path``: a file of ``8 * (n + 1)`` bytes (:meth:`create` makes one in ``/dev/shm`` where there
    is one), mapped by both sides."""

    def __init__(self, path: str, n_electrodes: int):
        import mmap

        self.path = path
        self.n_electrodes = int(n_electrodes)
        self._fmt = f"<{self.n_electrodes}d"
        with open(path, "r+b") as f:
            self._map = mmap.mmap(f.fileno(), 8 * (self.n_electrodes + 1))
        # The sequence number is one aligned 8-byte word, stored and loaded whole through a
        # memoryview. Not struct.pack_into: CPython's packer zeroes its target before it writes
        # (_struct.c, s_pack_internal's memset), so a reader could load 0 (even) both before and
        # after a write and take a half-written line as whole.
        self._seq = memoryview(self._map)[:8].cast("Q")

    @property
    def sequence(self) -> int:
        """How many writes have begun and ended (odd while one is under way)."""
        return int(self._seq[0])

    @classmethod
    def create(cls, n_electrodes: int) -> "SharedCounts":
        import os
        import tempfile

        where = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, path = tempfile.mkstemp(prefix="skingrip-counts-", dir=where)
        with os.fdopen(fd, "wb") as f:
            f.write(bytes(8 * (int(n_electrodes) + 1)))
        return cls(path, n_electrodes)

    def write(self, counts: Sequence[float]) -> None:
        import struct

        values = struct.pack(self._fmt, *counts)
        seq = self._seq[0]
        self._seq[0] = seq + 1
        self._map[8:] = values
        self._seq[0] = seq + 2

    def read(self) -> list[float]:
        import struct

        while True:
            before = self.sequence
            values = struct.unpack_from(self._fmt, self._map, 8)
            if before % 2 == 0 and self.sequence == before:
                return list(values)
            time.sleep(0)

    def close(self, unlink: bool = False) -> None:
        import os

        self._seq.release()
        self._map.close()
        if unlink:
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass


def slow_counts(n_electrodes: int, *, base: float = 300.0, swing: float = 120.0, period_s: float = 12.0,
                seed: int = 0) -> Callable[[], list[float]]:
    """A built-in source for ``skingrip emulate``: each electrode drifts slowly around ``base``."""
    rng = random.Random(seed)
    phases = [rng.uniform(0, 2 * math.pi) for _ in range(n_electrodes)]
    t0 = time.monotonic()

    def counts() -> list[float]:
        t = time.monotonic() - t0
        return [max(0.0, base + swing * math.sin(2 * math.pi * t / period_s + p) + rng.gauss(0, 4)) for p in phases]

    return counts
