"""A process of the tool's own, spoken to over a socket pair: the emulated rig's devices
(:mod:`skingrip_cli.emulators.host`) and the Stretch robot (:mod:`skingrip_cli.rig.stretch_process`).

:class:`Child` starts ``python -m MODULE FD`` (a fresh interpreter, so a threaded process is
never forked and no caller's ``__main__`` is imported again), whose end of the pair
(multiprocessing's ``Connection``) is the descriptor it is given, sends it its first message and
waits for its answer. Every answer is ``("ok", value)`` or ``("err", exception)``; an exception
the child sends is raised here as itself (:func:`sendable`). The child's standard error goes to
a file of its own (its standard output too, unbuffered), whose last line names why it ended when
it ends unasked, and whose last lines of complaint (:meth:`Child.said`) follow the child's error
when it cannot start.

A child ends when its end of the pair closes: when :meth:`Child.close` closes it, or when the
process that started it dies, kill -9 included (the pair's descriptors are not inherited by any
other process), so no child outlives its parent by more than what it does on the way out.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
from multiprocessing.connection import Connection, Pipe
from typing import Any


def sendable(exc: BaseException) -> BaseException:
    """The exception itself if it pickles and unpickles, else a RuntimeError that names it."""
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def answer(conn: Connection, fn) -> None:
    """The child's side of one call: ``fn()``'s value, or what it raised, sent back."""
    try:
        value = fn()
    except BaseException as exc:
        conn.send(("err", sendable(exc)))
    else:
        conn.send(("ok", value))


def connection_from_argv() -> Connection:
    """In the child: its end of the pair, the descriptor its command line names."""
    return Connection(int(sys.argv[1]))


_TOOL_ONLY: list[str] = []


def tool_only_path() -> str:
    """A directory that holds the tool's own package and nothing else (a symbolic link to it), for
    another interpreter's ``PYTHONPATH``: the directory the package is installed in would also
    put this environment's packages (built for this Python) ahead of that interpreter's own."""
    if not _TOOL_ONLY:
        import atexit
        import shutil

        d = tempfile.mkdtemp(prefix="skingrip-tool-only-")
        os.symlink(os.path.dirname(os.path.abspath(__file__)), os.path.join(d, "skingrip_cli"))
        atexit.register(shutil.rmtree, d, True)
        _TOOL_ONLY.append(d)
    return _TOOL_ONLY[0]


class Child:
    """The parent's side (see the module's docstring).

    Args:
        module: the child's module (run with ``-m``).
        first: the first message, the child's arguments.
        name: what the child is, for messages ("the Stretch robot's process").
        error: the exception raised when it does not answer or has ended.
        start_error: the same before it has started (default ``error``).
        start_timeout_s: how long the first answer may take (:attr:`started` holds it).
        own_group: the child in a session and process group of its own: no signal from the
            operator's terminal reaches it, and when it ends, whatever it started (forked) and
            left behind is ended with it (:meth:`end`).
        python: the interpreter that runs it (default: this one). Another interpreter imports
            the tool's own modules from where this process has them (``PYTHONPATH``), and its
            own packages for the rest; so the child's module and what it imports take only the
            standard library, and its messages hold only the tool's own types and builtins.
    """

    def __init__(self, module: str, first: Any, *, name: str, error: type[Exception], start_timeout_s: float,
                 own_group: bool = False, python: str | None = None, start_error: type[Exception] | None = None):
        self.name = name
        self.error = error
        start_error = start_error or error
        self._conn, child = Pipe()
        self._lock = threading.Lock()
        self._broken: str | None = None  # a call not answered in time: later answers would not match
        self._stderr = tempfile.TemporaryFile()
        self._own_group = own_group
        fd = child.fileno()
        # unbuffered: what it printed is in the file by the time it answers, or dies
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        if python is not None and python != sys.executable:
            env["PYTHONPATH"] = os.pathsep.join([tool_only_path(), *filter(None, [os.environ.get("PYTHONPATH")])])
        try:
            self._proc = subprocess.Popen([python or sys.executable, "-m", module, str(fd)], pass_fds=(fd,),
                                          start_new_session=own_group, stdin=subprocess.DEVNULL, stdout=self._stderr,
                                          stderr=self._stderr, env=env)
        except OSError as exc:
            child.close()
            self._conn.close()
            raise start_error(f"{name} could not start: {python or sys.executable}: {exc.strerror or exc}") from None
        child.close()
        try:
            self._conn.send(first)
            self.started: Any = self._receive(start_timeout_s, "start", start_error)
        except BaseException as exc:
            said = self.said() if type(exc) in (start_error, error) else []
            self.end()
            if said:  # the child's own account of why it could not start
                raise type(exc)(f"{exc}\n{self.name} wrote:\n" + "\n".join(f"  {line}" for line in said)) from None
            raise

    @property
    def pid(self) -> int:
        return self._proc.pid

    @property
    def closed(self) -> bool:
        return self._conn.closed

    def _output_lines(self) -> list[str]:
        """The non-empty lines of the last 8 KiB the child wrote (standard output and error)."""
        try:
            self._stderr.seek(0, os.SEEK_END)
            size = self._stderr.tell()
            self._stderr.seek(max(0, size - 8192))
            text = self._stderr.read().decode("utf-8", "replace")
        except (OSError, ValueError):
            return []
        return [ln.strip() for ln in text.splitlines() if ln.strip()]

    def last_words(self) -> str:
        """The last line the child wrote ('' if none)."""
        lines = self._output_lines()
        return lines[-1] if lines else ""

    def said(self, n: int = 10) -> list[str]:
        """The child's last ``n`` distinct lines of output that say something went wrong: not
        logging's records below ERROR (``[WARNING] [name]: ...``, the console format
        stretch_body's logging configuration gives, robot_params.py ``nominal_system_params``)."""
        quiet = ("[WARNING]", "[INFO]", "[DEBUG]")
        kept: list[str] = []
        for line in self._output_lines():
            if not line.startswith(quiet) and line not in kept:
                kept.append(line)
        return [line[:200] for line in kept[-n:]]

    def _ended(self, what: str, error: type[Exception]) -> Exception:
        words = self.last_words()
        return error(f"{self.name} ended ({what})" + (f": {words}" if words else ""))

    def _receive(self, timeout: float, what: str, error: type[Exception] | None = None):
        """The child's answer within ``timeout`` s; ``error`` (default :attr:`error`) when none comes."""
        error = error or self.error
        if not self._conn.poll(timeout):
            self._broken = f"it did not answer ({what}) within {timeout:g} s"
            raise error(f"{self.name} did not answer ({what}) within {timeout:g} s")
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            self._broken = "it has ended"
            raise self._ended(what, error) from None
        if status == "err":
            raise value
        return value

    def ask(self, msg: Any, timeout: float, what: str):
        """Send ``msg``; the child's answer within ``timeout`` s (its exception raised here)."""
        with self._lock:
            if self._conn.closed:
                raise self.error(f"{self.name} is gone ({what}): it was closed")
            if self._broken is not None:
                raise self.error(f"{self.name} cannot be used ({what}): {self._broken}")
            try:
                self._conn.send(msg)
            except (OSError, ValueError):  # the child's end is gone
                self._broken = "it has ended"
                raise self.error(f"{self.name} is gone ({what})") from None
            return self._receive(timeout, what)

    def close(self, msg: Any, timeout: float) -> Any:
        """Send ``msg`` (the child's last), take its answer (None if it gave none), end the child.
        Idempotent."""
        with self._lock:
            if self._conn.closed:
                return None
            value = None
            if self._broken is None:
                try:
                    self._conn.send(msg)
                    value = self._receive(timeout, "close")
                except (Exception, KeyboardInterrupt):
                    value = None
            self.end()
        return value

    def end(self, wait_s: float = 3.0) -> None:
        """Close the pair (the child sees it and ends) and wait for it; killed if it lingers.
        With ``own_group``, what is left of its process group is killed too."""
        self._conn.close()
        try:
            self._proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=1.0)
        if self._own_group:
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):  # nothing left
                pass
        self._stderr.close()
