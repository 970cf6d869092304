"""One trial at a time per study: an exclusive ``flock`` on ``DIR/.trial.lock``.

The lock file holds the holder's pid, hostname, start time and command (JSON), so a refused
second trial can say who runs. The kernel releases a ``flock`` when its process dies, however it
dies (SIGKILL, power cut of the process), so a lock is never left behind by a dead process; the
file itself stays and its leftover contents are simply overwritten by the next holder (and
emptied on a clean release). The file is never deleted: unlinking a lock file lets two processes
lock two different files of the same name.

The lock is reentrant within one thread (``run-trial`` takes it before drawing the live view, and
the runner takes it again around the trial). :func:`is_free` probes it without taking it (with a
shared lock), for ``attempts.mark_interrupted``: an attempt still 'running' while nobody holds
the lock was cut short.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.errors import TrialLocked

LOCK_FILE = ".trial.lock"
RETRY_S = 0.5  # how long a refused lock is retried (a status probe holds it for microseconds)

_guard = threading.Lock()
_held: dict[str, list] = {}  # realpath -> [fd, owning thread id, depth]


@dataclass(frozen=True)
class Holder:
    pid: int | None
    hostname: str | None
    started_at: str | None
    command: str | None


def lock_path(root: str | Path) -> Path:
    return Path(root) / LOCK_FILE


def read_holder(root: str | Path) -> Holder | None:
    """What the lock file says about its (last) holder; None if it says nothing readable."""
    try:
        data = json.loads(lock_path(root).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    pid = data.get("pid")
    return Holder(pid if isinstance(pid, int) else None, _s(data.get("hostname")), _s(data.get("started_at")), _s(data.get("command")))


def _s(v):
    return v if isinstance(v, str) else None


def process_alive(pid: int) -> bool:
    """Whether a process with this pid exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _message(root: Path, holder: Holder | None) -> str:
    where = f"lock {lock_path(root)}"
    if holder is None or holder.pid is None:
        return f"another trial is running in study {root} (its {where} is held); wait for it to end, then run this again"
    who = f"pid {holder.pid} on {holder.hostname or 'an unknown host'}"
    if holder.command:
        who += f" ({holder.command})"
    if holder.started_at:
        who += f", since {holder.started_at}"
    note = ""
    if holder.hostname == socket.gethostname() and not process_alive(holder.pid):
        note = f"; pid {holder.pid} is no longer running, but a process it started still holds the lock"
    return (f"another trial is running in study {root}: {who}{note}. Wait for it to end, or stop it from its terminal "
            f"(q or Ctrl-C), then run this again ({where})")


def _key(root) -> str:
    return os.path.realpath(lock_path(root))


@contextmanager
def trial_lock(root: str | Path, command: str = ""):
    """Hold the study's trial lock for the duration of the ``with`` block.

    Raises :class:`~skingrip_cli.errors.TrialLocked` (exit 2) naming the holder when another
    process (or another thread of this one) holds it."""
    from skingrip_cli.study.store import now

    root = Path(root)
    key = _key(root)
    me = threading.get_ident()
    with _guard:
        entry = _held.get(key)
        if entry is not None:
            if entry[1] != me:
                raise TrialLocked(f"another trial is running in study {root} in this process (lock {lock_path(root)})")
            entry[2] += 1
            reentered = True
        else:
            reentered = False
    if reentered:
        try:
            yield
        finally:
            with _guard:
                _held[key][2] -= 1
        return
    fd = os.open(lock_path(root), os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        deadline = time.monotonic() + RETRY_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                if time.monotonic() >= deadline:
                    raise TrialLocked(_message(root, read_holder(root))) from None
                time.sleep(0.02)
        info = {"pid": os.getpid(), "hostname": socket.gethostname(), "started_at": now(), "command": command or None}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode("utf-8"), 0)
    except BaseException:
        os.close(fd)
        raise
    with _guard:
        _held[key] = [fd, me, 1]
    try:
        yield
    finally:
        with _guard:
            del _held[key]
        try:
            os.ftruncate(fd, 0)
        finally:
            os.close(fd)  # closing the last descriptor releases the flock


def is_free(root: str | Path) -> bool | None:
    """True if nobody holds the study's trial lock, False if someone does, None if it cannot tell
    (the lock file exists but cannot be opened)."""
    key = _key(root)
    with _guard:
        if key in _held:
            return False
    try:
        fd = os.open(lock_path(root), os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        return True  # nobody ever locked it: a holder creates the file first
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return False
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)
