"""Capacitance board: the firmware's line format, a pure parser, and the pyserial reader.

Line formats
============

``skingrip-v1`` (this module is its one definition; the sketches in ``firmware/`` and the
board emulator print it)::

    $SG,<seq>,<ms>,<v1>,...,<vN>*<HH>\\r\\n

* ``$SG,`` starts every data line.
* ``seq``: line counter, decimal, 0..4294967295, +1 per line (wraps); starts at 0 after a board
  reset. A jump means lines were lost; going back means the board reset.
* ``ms``: the board's ``millis()`` when the electrodes were read, decimal, 0..4294967295.
* ``v1..vN``: one raw reading per electrode, electrode 1 first, decimal integers (CapacitiveSensor
  ``capacitiveSensorRaw`` sums on the Nano, ``touchRead`` on the Teensy LC). Negative values are
  the library's error codes: ``-2`` timeout (``CS_Timeout_Millis`` exceeded), ``-1`` bad pin; both
  are invalid readings and arrive as NaN in ``CapSample.raw``. N is fixed per board (8 SkinGrip,
  6 baseline) and must match the profile's electrodes.
* ``HH``: checksum, two hex digits (upper case sent, either case accepted): the XOR of every byte
  strictly between ``$`` and ``*`` (the NMEA 0183 rule).
* ``\\r\\n`` ends the line (a bare ``\\n`` is accepted).
* A line starting with ``#`` is information, not data: the firmware's banner,
  ``# skingrip-v1 board=arduino-nano electrodes=8 rate_hz=10 firmware=skingrip-nano version=2.1.0``,
  printed at boot and again, between two lines, whenever the host sends ``?`` (the identity
  query, :data:`IDENTITY_QUERY`; :func:`board_identity` reads it, :func:`identity_problem` says
  whether it is the board and firmware a profile expects, :data:`FIRMWARE`). Anything else is
  garbage: it is skipped and counted.
* Lines are at most :data:`MAX_LINE` bytes.

Example (8 electrodes): ``$SG,42,4200,512,498,530,0,0,0,-2,77*1E``

``capsense-tsv``: what the CapacitiveSensor library's example sketch prints: the readings
separated by tabs (or spaces), optionally preceded by the elapsed milliseconds of the
measurement (``millis() - start``), one line per measurement, no sequence number and no
checksum. N fields are readings; N + 1 fields are elapsed ms then readings. The reader numbers
these lines itself.
"""

from __future__ import annotations

import math
import re
import select
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterable, Sequence

from skingrip_cli.errors import SensorDisconnected, SensorError, SensorNoData, SensorOpenError
from skingrip_cli.interfaces import CapSample

LINE_FORMATS = ("skingrip-v1", "capsense-tsv")
MAX_LINE = 256
"""Longest accepted line, bytes (terminator included)."""
UINT32 = 1 << 32
INVALID_CODES = {-2: "timeout", -1: "bad pin"}

_UINT = re.compile(rb"^[0-9]{1,10}$")
_INT = re.compile(rb"^-?[0-9]{1,10}$")
_NUM = re.compile(rb"^-?[0-9]{1,10}(\.[0-9]{1,6})?$")
_HEX2 = re.compile(rb"^[0-9A-Fa-f]{2}$")


# ---------------------------------------------------------------- errors


class LineError(ValueError):
    """One line that is not a valid line of the format (skipped and counted by the reader)."""

    def __init__(self, reason: str, line: bytes = b""):
        self.reason = reason
        self.line = bytes(line[:MAX_LINE])
        super().__init__(f"{reason}: {self.line!r}")


# ---------------------------------------------------------------- parsing


@dataclass(frozen=True)
class CapLine:
    """One parsed data line."""

    line_format: str
    values: tuple[float, ...]
    """Reading per electrode, electrode 1 first; NaN where the board reported an error code."""
    codes: tuple[int, ...]
    """Electrode indices (1-based) whose reading was an error code (-2 timeout, -1 bad pin)."""
    seq: int | None = None
    board_ms: int | None = None
    elapsed_ms: float | None = None
    """capsense-tsv only: the optional leading ``millis() - start`` field."""


@dataclass(frozen=True)
class InfoLine:
    """A ``#`` line: the firmware's banner or a note. Not data."""

    text: str


FIRMWARE = {"arduino-nano": ("skingrip-nano", "2.1.0"), "teensy-lc": ("skingrip-teensylc", "1.2.0")}
"""What each board runs, as this tool expects it: the firmware in ``firmware/`` (its name and
version, which its banner prints; a test reads them from the sketches)."""
IDENTITY_QUERY = b"?"
"""The byte that has the firmware print its banner again (firmware/README.md, "Identity")."""


@dataclass(frozen=True)
class BoardIdentity:
    """What a board says it is, in its banner: ``# skingrip-v1 board=arduino-nano electrodes=8
    rate_hz=10 firmware=skingrip-nano version=2.1.0`` (firmware and version None in a banner from
    before they were printed)."""

    board: str
    electrodes: int | None
    rate_hz: float | None
    firmware: str | None
    version: str | None


def board_identity(text: str) -> BoardIdentity | None:
    """A banner's identity from an :class:`InfoLine`'s text; None if the line is not a banner."""
    words = text.split()
    if not words or words[0] not in LINE_FORMATS:
        return None
    fields = dict(w.split("=", 1) for w in words[1:] if "=" in w)
    if "board" not in fields:
        return None

    def number(key, kind):
        try:
            return kind(fields[key])
        except (KeyError, ValueError):
            return None

    return BoardIdentity(fields["board"], number("electrodes", int), number("rate_hz", float),
                         fields.get("firmware"), fields.get("version"))


def _version(text: str | None) -> tuple[int, ...] | None:
    try:
        return tuple(int(p) for p in str(text).split("."))
    except ValueError:
        return None


def identity_problem(identity: BoardIdentity | None, *, board: str, n_electrodes: int, effector: str,
                     heard: str = "readings") -> str | None:
    """Why the board that answered is not the one ``effector``'s profile expects (``board``
    running :data:`FIRMWARE`'s firmware, ``n_electrodes``), in one sentence; None if it is.
    ``identity`` None: no banner came when asked; ``heard`` says what did come meanwhile:
    ``"nothing"`` (no firmware running, no board, the wrong port), ``"garbage"`` (bytes, no valid
    line: another baud rate or format) or ``"readings"`` (a firmware from before the query)."""
    want_fw, want_version = FIRMWARE[board]
    flash = ("flash it: skingrip firmware flash --board arduino-nano --port PORT" if board == "arduino-nano" else
             f"flash firmware/ for the {board} with Teensyduino or PlatformIO (firmware/README.md)")
    if identity is None and heard == "nothing":
        return ("nothing arrived, not even an answer to the identity query: no firmware running, the board "
                "not powered, or the wrong port?")
    if identity is None and heard == "garbage":
        return ("bytes arrive but neither a banner nor a valid line: another baud rate than the profile's, "
                f"or a firmware that is not the tool's; {flash}")
    if identity is None:
        return (f"the board sends readings but does not say what it is when asked (firmware older than "
                f"{want_fw} {want_version}, which answers '?' with its banner); {flash}")
    if identity.board != board:
        running = f", running {identity.firmware} {identity.version}" if identity.firmware else ""
        article = "an" if identity.board[:1] in "aeiou" else "a"
        return (f"this is {article} {identity.board} board{running}, not the {board} the {effector} tool's profile names "
                f"(the other tool's board on this port?): swap the ports with skingrip devices set")
    if identity.firmware is None or identity.version is None:
        return (f"the {board}'s banner names no firmware or version (a firmware older than {want_fw} "
                f"{want_version}): {flash}")
    if identity.firmware != want_fw:
        return f"the {board} runs {identity.firmware} {identity.version}, not {want_fw}: {flash}"
    have, want = _version(identity.version), _version(want_version) or (0,)
    if have is None or have < want:
        return f"the {board} runs {want_fw} {identity.version}, older than the {want_version} this tool expects: {flash}"
    if have[0] > want[0]:
        return (f"the {board} runs {want_fw} {identity.version}, newer than this tool knows ({want_version}): "
                "update skingrip, or flash the firmware this tool ships")
    if identity.electrodes is not None and identity.electrodes != n_electrodes:
        return (f"the {board} reads {identity.electrodes} electrodes, the {effector} tool's profile has "
                f"{n_electrodes}: check the profile, or flash the firmware for this tool")
    return None


def checksum(body: bytes) -> int:
    """XOR of the bytes of ``body`` (what sits between ``$`` and ``*``)."""
    c = 0
    for b in body:
        c ^= b
    return c


def format_line(seq: int, board_ms: int, values: Iterable[float | int]) -> bytes:
    """One skingrip-v1 line. NaN or None values are sent as -2 (timeout), as the firmware would."""
    fields = [str(int(seq) % UINT32), str(int(board_ms) % UINT32)]
    for v in values:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            fields.append("-2")
        else:
            fields.append(str(int(round(v))))
    body = ("SG," + ",".join(fields)).encode("ascii")
    return b"$" + body + b"*%02X\r\n" % checksum(body)


def _strip(raw: bytes) -> bytes:
    if raw.endswith(b"\n"):
        raw = raw[:-1]
    if raw.endswith(b"\r"):
        raw = raw[:-1]
    return raw


def _readings(fields: Sequence[bytes], line: bytes, counts_max: int | None, pattern=_INT):
    values: list[float] = []
    codes: list[int] = []
    for i, f in enumerate(fields, start=1):
        if not pattern.match(f):
            raise LineError(f"electrode {i}: not a number", line)
        v = float(f) if b"." in f else int(f)
        if v < 0:
            codes.append(i)
            values.append(math.nan)
            continue
        if counts_max is not None and v > counts_max:
            raise LineError(f"electrode {i}: {v} is above the board's maximum {counts_max}", line)
        values.append(float(v))
    return tuple(values), tuple(codes)


def parse_line(
    raw: bytes,
    *,
    n_electrodes: int | None = None,
    line_format: str = "skingrip-v1",
    counts_max: int | None = None,
) -> CapLine | InfoLine:
    """Parse one line (with or without its terminator). Raises :class:`LineError` if invalid.

    ``n_electrodes`` (when given) is enforced; ``counts_max`` rejects impossible readings.
    """
    if line_format not in LINE_FORMATS:
        raise ValueError(f"unknown line format {line_format!r}; expected one of {LINE_FORMATS}")
    if len(raw) > MAX_LINE:
        raise LineError("line too long", raw)
    line = _strip(bytes(raw))
    if not line:
        raise LineError("empty line", raw)
    if line.startswith(b"#"):
        try:
            return InfoLine(line[1:].decode("ascii").strip())
        except UnicodeDecodeError:
            raise LineError("information line is not ASCII", raw) from None
    if line_format == "skingrip-v1":
        return _parse_v1(line, raw, n_electrodes, counts_max)
    return _parse_tsv(line, raw, n_electrodes, counts_max)


def _parse_v1(line: bytes, raw: bytes, n: int | None, counts_max: int | None) -> CapLine:
    if not line.startswith(b"$SG,"):
        raise LineError("does not start with $SG,", raw)
    star = line.rfind(b"*")
    if star < 0:
        raise LineError("no checksum (*HH)", raw)
    hh = line[star + 1:]
    if not _HEX2.match(hh):
        raise LineError("checksum is not two hex digits", raw)
    body = line[1:star]
    if checksum(body) != int(hh, 16):
        raise LineError(f"checksum mismatch (computed {checksum(body):02X}, line says {hh.decode().upper()})", raw)
    fields = body.split(b",")[1:]
    if len(fields) < 3:
        raise LineError("too few fields", raw)
    if n is not None and len(fields) != 2 + n:
        raise LineError(f"{len(fields) - 2} readings, expected {n}", raw)
    seq_f, ms_f = fields[0], fields[1]
    if not _UINT.match(seq_f) or int(seq_f) >= UINT32:
        raise LineError("sequence number is not a 32-bit unsigned integer", raw)
    if not _UINT.match(ms_f) or int(ms_f) >= UINT32:
        raise LineError("board milliseconds is not a 32-bit unsigned integer", raw)
    values, codes = _readings(fields[2:], raw, counts_max)
    return CapLine("skingrip-v1", values, codes, seq=int(seq_f), board_ms=int(ms_f))


def _parse_tsv(line: bytes, raw: bytes, n: int | None, counts_max: int | None) -> CapLine:
    fields = line.split()
    if not fields:
        raise LineError("no fields", raw)
    elapsed = None
    if n is not None:
        if len(fields) == n + 1:
            if not _NUM.match(fields[0]) or fields[0].startswith(b"-"):
                raise LineError("elapsed milliseconds is not a number", raw)
            elapsed = float(fields[0])
            fields = fields[1:]
        elif len(fields) != n:
            raise LineError(f"{len(fields)} fields, expected {n} readings (or elapsed ms + {n})", raw)
    values, codes = _readings(fields, raw, counts_max, pattern=_NUM)
    return CapLine("capsense-tsv", values, codes, elapsed_ms=elapsed)


# ---------------------------------------------------------------- reader


class CapBoardReader:
    """:class:`~skingrip_cli.interfaces.CapacitanceSource` over a serial port (pyserial).

    Opening the port resets an Arduino Nano (DTR), so the constructor flushes what was buffered
    and waits up to ``first_line_timeout_s`` for the first valid line (else
    :class:`SensorNoData`; None: do not wait, for an unpaced emulator that prints on demand). A
    background thread then reads lines; :meth:`read` returns the newest
    sample not yet returned (``CapSample.t`` = ``time.monotonic()`` when its line arrived).
    Garbage and partial lines are skipped and counted (:attr:`garbage_lines`); error codes
    (-2 timeout) arrive as NaN. If the port goes away, :meth:`read` raises
    :class:`SensorDisconnected`.
    """

    def __init__(
        self,
        port: str,
        n_electrodes: int,
        *,
        baud: int = 115200,
        line_format: str = "skingrip-v1",
        counts_max: int | None = None,
        first_line_timeout_s: float | None = 4.0,
        rate_window: int = 20,
    ):
        if line_format not in LINE_FORMATS:
            raise ValueError(f"unknown line format {line_format!r}")
        import termios

        import serial  # pyserial

        self.port = port
        self.n_electrodes = int(n_electrodes)
        self.baud = baud
        self.line_format = line_format
        self.counts_max = counts_max
        self._serial_exc = (serial.SerialException, OSError, termios.error)
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # notified on each new sample, and on an error
        self._first = threading.Event()
        self._stop = threading.Event()
        self._caller_reads = False  # read_in_caller(): the background thread rests
        self._buf = bytearray()  # a line's bytes so far
        # read_in_caller(): the caller waits for the port in poll (select.select refuses
        # descriptors past 1024); made once, not at every wait of a tick
        self._poller = select.poll()
        self._newest: CapSample | None = None
        self._newest_n = 0
        self._returned_n = 0
        self._error: SensorError | None = None
        self._arrivals: deque[float] = deque(maxlen=max(2, rate_window))
        self._host_seq = 0
        self._last_board_seq: int | None = None
        self.garbage_lines = 0
        """Lines skipped as not valid (partial, corrupted, wrong format)."""
        self.info_lines = 0
        self.invalid_readings = 0
        """Electrode readings that were error codes (-2 timeout, -1 bad pin), NaN in the sample."""
        self.samples = 0
        self.samples_unread = 0
        """Samples replaced by a newer one before anyone read them."""
        self.lines_lost = 0
        """Lines missing according to the skingrip-v1 sequence numbers."""
        self.board_resets = 0
        self.last_info: str | None = None
        self.banners = 0
        """Banners received (at the board's reset, or answering :meth:`identify`)."""
        self.identity: BoardIdentity | None = None
        """What the last banner said."""
        self.last_garbage: LineError | None = None
        self.bytes_received = 0
        try:
            self._ser = serial.serial_for_url(port, baudrate=baud, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SensorOpenError(f"capacitance board: cannot open {port}: {exc}") from None
        try:
            self._ser.reset_input_buffer()
        except self._serial_exc:
            pass
        self._thread = threading.Thread(target=self._run, name=f"capboard {port}", daemon=True)
        self._thread.start()
        if first_line_timeout_s is not None:
            self.wait_first(first_line_timeout_s)

    def wait_first(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the first valid line; else close the port and raise
        :class:`SensorNoData` saying what did arrive (what the constructor does unless told not to)."""
        if not self._first.wait(timeout_s):
            got = self.bytes_received
            self.close()
            if self.garbage_lines or (got and not self.info_lines):
                hint = (f"{got} bytes arrived but no valid {self.line_format} line with {self.n_electrodes} readings "
                        f"(wrong baud rate {self.baud}, line format or electrode count?)")
            elif self.info_lines:
                hint = f"the board is alive ({self.last_info!r}) but sends no readings"
            else:
                hint = "nothing arrived (firmware not flashed, board not powered, or wrong port?)"
            raise SensorNoData(f"capacitance board on {self.port}: no data within {timeout_s:g} s: {hint}")
        with self._lock:
            if self._error is not None and self._newest is None:
                err = self._error
                self._close_port()
                raise err

    @classmethod
    def from_profile(cls, profile, port: str | None = None, **kwargs) -> "CapBoardReader":
        """A reader for a tool profile (``profiles.Profile``); ``port`` overrides the profile's."""
        board = profile.capacitance
        return cls(
            port or board.port,
            profile.n_electrodes,
            baud=board.baud,
            line_format=board.line_format,
            counts_max=board.counts_max,
            **kwargs,
        )

    # -------------------------------------------------------------- thread

    def _run(self) -> None:
        while not self._stop.is_set() and not self._caller_reads and self._receive(None):
            pass

    def _receive(self, wait_s: float | None) -> bool:
        """One read of the port, its complete lines handled: what is waiting, else the first
        bytes to come within ``wait_s`` (None: the port's own read timeout, the background
        thread's). False once the port has failed (the error is set for :meth:`read`)."""
        ser = self._ser
        try:
            waiting = ser.in_waiting
            if not waiting and wait_s is not None:
                if wait_s <= 0.0:
                    return True
                if not self._poller.poll(wait_s * 1000.0):
                    return True
            chunk = ser.read(waiting if waiting > 0 else 1)
        except self._serial_exc as exc:
            return self._failed(f"{exc}")
        except Exception as exc:  # closed under us (TypeError/AttributeError from pyserial)
            return self._failed(f"{exc!r}")
        if not chunk:
            return True
        t = time.monotonic()
        self.bytes_received += len(chunk)
        buf = self._buf
        buf += chunk
        while True:
            nl = buf.find(b"\n")
            if nl < 0:
                break
            line = bytes(buf[: nl + 1])
            del buf[: nl + 1]
            self._handle(line, t)
        if len(buf) > MAX_LINE:
            self._garbage(LineError("line too long", bytes(buf)))
            buf.clear()
        return True

    def _failed(self, why: str) -> bool:
        if not self._stop.is_set():
            with self._lock:
                self._error = SensorDisconnected(f"capacitance board on {self.port} disconnected: {why}")
                self._arrived.notify_all()
            self._first.set()
        return False

    @contextmanager
    def read_in_caller(self) -> Iterator[bool]:
        """While inside, the caller's thread reads the port (in :meth:`wait_new` and :meth:`read`)
        and the background thread rests: a loop that waits for each line is the thread the line
        wakes, instead of the background thread, which then wakes the loop's (two waits for a
        core; at real-time priority, :meth:`~skingrip_cli.rig.hardware.HardwareRig.ticking`,
        the loop's thread takes one at once). A line
        that arrives while the caller is busy is stamped when the caller next reads, at most a
        tick's work later. Yields whether the caller reads (not for a port without a file
        descriptor to wait on); the background thread reads again afterwards. Not nested."""
        try:
            fd = self._ser.fileno()
        except Exception:  # a URL handler (loop://, socket://...) without one: the thread reads on
            yield False
            return
        self._poller.register(fd, select.POLLIN)  # again in a later read_in_caller: it modifies
        self._caller_reads = True
        self._thread.join(timeout=1.0)  # within the port's read timeout (0.05 s)
        try:
            yield True
        finally:
            self._caller_reads = False
            if not self._stop.is_set() and self._error is None:
                self._thread = threading.Thread(target=self._run, name=f"capboard {self.port}", daemon=True)
                self._thread.start()

    def _garbage(self, err: LineError) -> None:
        self.garbage_lines += 1
        self.last_garbage = err

    def _handle(self, line: bytes, t: float) -> None:
        try:
            parsed = parse_line(line, n_electrodes=self.n_electrodes, line_format=self.line_format,
                                counts_max=self.counts_max)
        except LineError as err:
            self._garbage(err)
            return
        if isinstance(parsed, InfoLine):
            identity = board_identity(parsed.text)
            with self._lock:
                self.info_lines += 1
                self.last_info = parsed.text
                if identity is not None:
                    self.identity = identity
                    self.banners += 1
                    self._arrived.notify_all()
            return
        if parsed.seq is not None:
            seq = parsed.seq
            last = self._last_board_seq
            if last is not None:
                step = (seq - last) % UINT32  # modulo: the counter wraps at 2**32
                if step >= UINT32 // 2:  # went back: the board reset (it counts from 0 again)
                    self.board_resets += 1
                elif step > 1:
                    self.lines_lost += step - 1
            self._last_board_seq = seq
        else:
            seq = self._host_seq
        self._host_seq += 1
        sample = CapSample(t=t, seq=seq, raw=parsed.values)
        with self._lock:
            self.samples += 1
            self.invalid_readings += len(parsed.codes)
            if self._newest_n > self._returned_n:
                self.samples_unread += 1
            self._newest = sample
            self._newest_n += 1
            self._arrivals.append(t)
            self._arrived.notify_all()
        self._first.set()

    def identify(self, timeout_s: float = 2.0) -> BoardIdentity | None:
        """Ask the board what it is (:data:`IDENTITY_QUERY`) and wait up to ``timeout_s`` for its
        banner (a Nano that the port's opening reset prints one as it boots anyway). None: no
        banner came (the board's firmware does not answer the query)."""
        with self._lock:
            before = self.banners
        try:
            self._ser.write(IDENTITY_QUERY)
            self._ser.flush()
        except self._serial_exc as exc:
            raise SensorDisconnected(f"capacitance board: {self.port} went away: {exc}") from None
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self.banners == before and self._error is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._arrived.wait(left)
            return self.identity if self.banners > before else None

    def heard(self) -> str:
        """What has come so far, for :func:`identity_problem`: ``"nothing"``, ``"garbage"`` or ``"readings"``."""
        return "readings" if self.samples else "garbage" if self.bytes_received else "nothing"

    # -------------------------------------------------------------- CapacitanceSource

    def wait_new(self, timeout_s: float) -> bool:
        """Wait at most ``timeout_s`` for a sample :meth:`read` has not returned yet (at once if one
        is waiting); whether there is one. An error ends the wait too (the next read raises it)."""
        if self._caller_reads:
            deadline = time.monotonic() + timeout_s
            while self._newest_n == self._returned_n and self._error is None:
                left = deadline - time.monotonic()
                if left <= 0.0 or not self._receive(left):
                    break
            return self._newest_n > self._returned_n or self._error is not None
        with self._arrived:
            return self._arrived.wait_for(lambda: self._newest_n > self._returned_n or self._error is not None,
                                          max(0.0, timeout_s))

    def read(self) -> CapSample | None:
        """The newest sample not yet returned, or None. Raises :class:`SensorDisconnected`."""
        if self._caller_reads and self._error is None:
            self._receive(0.0)
        with self._lock:
            if self._error is not None:
                raise self._error
            if self._newest_n > self._returned_n:
                self._returned_n = self._newest_n
                return self._newest
            return None

    @property
    def rate_hz(self) -> float | None:
        """Measured line rate over the last few samples (None before two samples)."""
        with self._lock:
            if len(self._arrivals) < 2:
                return None
            span = self._arrivals[-1] - self._arrivals[0]
            return (len(self._arrivals) - 1) / span if span > 0 else None

    @property
    def last_arrival(self) -> float | None:
        """``time.monotonic()`` of the newest sample (returned or not)."""
        with self._lock:
            return self._newest.t if self._newest else None

    @property
    def connected(self) -> bool:
        return self._error is None and not self._stop.is_set()

    def stats(self) -> dict:
        return {
            "port": self.port,
            "line_format": self.line_format,
            "samples": self.samples,
            "rate_hz": self.rate_hz,
            "garbage_lines": self.garbage_lines,
            "info_lines": self.info_lines,
            "invalid_readings": self.invalid_readings,
            "lines_lost": self.lines_lost,
            "board_resets": self.board_resets,
            "samples_unread": self.samples_unread,
        }

    def _close_port(self) -> None:
        try:
            self._ser.close()
        except Exception:
            pass

    def close(self) -> None:
        """Stop the thread and release the port. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
        self._close_port()

    def __enter__(self) -> "CapBoardReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
