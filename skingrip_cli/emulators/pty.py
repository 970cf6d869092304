"""A pseudo-terminal pair for the wire-level emulators, and the device base they share.

:class:`PtyDevice` is one emulated USB serial device: a pty pair, one serving thread, the
start / stop lifecycle and the context manager. The capacitance board
(:mod:`skingrip_cli.emulators.capboard`), the Dynamixel bus (:mod:`skingrip_cli.emulators.dynamixel`)
and the Stretch's Hello Robot boards (:mod:`skingrip_cli.emulators.stretch.boards`) subclass it
and write only what they do with the bytes (:meth:`PtyDevice.serve`).

The emulator owns the master side; the slave path (``/dev/pts/N``) is what pyserial and the
Dynamixel SDK open, exactly as they would open ``/dev/ttyUSB0``. The slave is put in raw mode
(no echo, no line discipline), so bytes pass untouched in both directions.

The emulator also keeps one slave descriptor open for its whole life. Without it, Linux answers
master reads with EIO whenever no client has the slave open (before the first open, and between
a client closing and the next opening), which would look like a broken link. That descriptor is
never read, so it steals no bytes from the client.

Threading: one thread reads and writes (the emulator's), another may call :meth:`close` (an
``unplug`` fault hook, or shutdown). A wake-up pipe gets the reader out of ``select`` at once,
and every descriptor use re-checks ``closed`` under a lock, so a closed descriptor number that
the OS hands out again is never touched.
"""

from __future__ import annotations

import errno
import os
import select
import termios
import threading
import tty
from typing import TypeVar

# termios speed constants -> baud, to tell which baud rate the client opened the port at.
_SPEEDS: dict[int, int] = {}
for _baud in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000,
              921600, 1000000, 1152000, 1500000, 2000000, 2500000, 3000000, 3500000, 4000000):
    _const = getattr(termios, f"B{_baud}", None)
    if _const is not None:
        _SPEEDS[_const] = _baud


class PseudoTerminal:
    """One pty pair. ``path`` is the device a client opens; the owner reads/writes the master."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path: str = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._lock = threading.Lock()
        self._closed = False
        self.bytes_dropped = 0
        """Bytes that could not be written because nobody read the slave and its buffer was full."""

    @property
    def closed(self) -> bool:
        return self._closed

    def read(self, timeout: float) -> bytes:
        """Bytes the client wrote, waiting at most ``timeout`` s; ``b''`` on timeout or once closed."""
        if self._closed:
            return b""
        try:
            ready, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
        except (OSError, ValueError):
            return b""
        if self._master not in ready:
            return b""
        with self._lock:
            if self._closed:
                return b""
            try:
                return os.read(self._master, 65536)
            except BlockingIOError:
                return b""
            except OSError as exc:
                if exc.errno == errno.EIO:  # no client right now: nothing to read
                    return b""
                raise

    def write(self, data: bytes) -> int:
        """Write to the client; bytes that do not fit (nobody reading, buffer full) are dropped."""
        written = 0
        with self._lock:
            if self._closed:
                return 0
            view = memoryview(data)
            while written < len(data):
                try:
                    n = os.write(self._master, view[written:])
                except BlockingIOError:
                    break
                except OSError as exc:
                    if exc.errno == errno.EIO:
                        break
                    raise
                if n <= 0:
                    break
                written += n
        self.bytes_dropped += len(data) - written
        return written

    def client_baud(self) -> int | None:
        """The baud rate the client configured (None if not a standard rate or closed)."""
        with self._lock:
            if self._closed:
                return None
            try:
                speed = termios.tcgetattr(self._slave)[5]
            except termios.error:
                return None
        return _SPEEDS.get(speed)

    def close(self) -> None:
        """Hang up: the client's next read fails as if the USB cable had been pulled. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                os.write(self._wake_w, b"x")
            except OSError:
                pass
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def release(self) -> None:
        """Close everything, the wake-up pipe too. Call once the reading thread has finished."""
        self.close()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> "PseudoTerminal":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


_Device = TypeVar("_Device", bound="PtyDevice")


class PtyDevice:
    """An emulated serial device on a :class:`PseudoTerminal`, served by one thread.

    Subclasses implement :meth:`serve`, which runs in the thread and loops while
    :attr:`serving`. ``thread_name`` names the thread (the device path is appended unless the
    subclass overrides :meth:`_thread_name`).
    """

    thread_name = "pty-device"

    def __init__(self) -> None:
        self._pty = PseudoTerminal()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def path(self) -> str:
        """The device path a client opens (``/dev/pts/N``), as it would open ``/dev/ttyUSB0``."""
        return self._pty.path

    @property
    def unplugged(self) -> bool:
        return self._pty.closed

    @property
    def serving(self) -> bool:
        """Neither stopped nor unplugged: :meth:`serve` keeps looping while this holds."""
        return not self._stop.is_set() and not self._pty.closed

    def _thread_name(self) -> str:
        return f"{self.thread_name} {self.path}"

    def start(self: _Device) -> _Device:
        """Start serving (once; a second call does nothing). Returns the device."""
        if self._thread is None:
            self._thread = threading.Thread(target=self.serve, name=self._thread_name(), daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, hang the pty up, wait for the thread (2 s at most) and close everything."""
        self._stop.set()
        self._pty.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._pty.release()

    def unplug(self) -> None:
        """Pull the USB cable: the pty hangs up and the client's next read fails."""
        self._pty.close()

    def serve(self) -> None:  # pragma: no cover - overridden
        """The thread's loop: read the client's bytes, answer them, until not :attr:`serving`."""
        raise NotImplementedError

    def __enter__(self: _Device) -> _Device:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
