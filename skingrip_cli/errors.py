"""Typed errors. The CLI maps each to one message and an exit code."""

from __future__ import annotations

import errno
import os
from typing import Iterable

from skingrip_cli.dynamixel_facts import PACKET_ERRORS, decode_hardware_error


class SkingripError(Exception):
    """An expected error: one clear message, no traceback."""

    exit_code = 1


class UsageError(SkingripError):
    """Bad usage or invalid input; nothing was written (exit 2)."""

    exit_code = 2


class ConfigError(UsageError):
    """A protocol or profile file is invalid: names the file, line and key path."""

    def __init__(self, path, problems):
        self.path = str(path)
        self.problems = list(problems)  # [(line | None, key_path, message)]
        lines = []
        for line, key, message in self.problems:
            where = f"{self.path}:{line}" if line else self.path
            lines.append(f"{where}: {key or '<document>'}: {message}")
        super().__init__("\n".join(lines))


class StudyError(UsageError):
    """The study directory is missing, already exists, or refuses the request."""


class ReasonRequired(UsageError):
    """A protocol deviation was asked for without its reason (exit 2; nothing was written).
    ``deviations`` lists them, so that a terminal can ask for the reason and try again."""

    def __init__(self, message: str, deviations=()):
        super().__init__(message)
        self.deviations = list(deviations)


class FaultError(SkingripError):
    """The work ran but failed: a safety stop or a hardware fault (exit 1)."""

    exit_code = 1


class SafetyStop(FaultError):
    """A safety rule of the supervisor stopped the trial (contact, limits, stale sensor, runstop) (exit 1)."""


class ProcessStopped(FaultError):
    """The process was told to stop during the trial (SIGTERM, SIGHUP, SIGQUIT) (exit 1)."""


class DiskFull(FaultError):
    """The study's disk refused a write: full, over quota, read-only or failing (exit 1). What was
    written before it stays; the message says what could not be."""


DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})
"""A write's errno that is the disk's doing, not the tool's (not EIO: a serial port unplugged
mid-read raises it too, and that is a communication failure; SQLite names its own disk's I/O
errors, below)."""

SQLITE_DISK_MESSAGES = ("database or disk is full", "attempt to write a readonly database", "disk i/o error")
"""What SQLite says (sqlite3.OperationalError) when the disk refuses its write."""


def disk_trouble(exc: BaseException | None) -> str | None:
    """What ``exc`` (or an exception it was raised while handling) says about the disk, in a few
    words (``No space left on device: images/P01/x.png``); None when it is not the disk's doing."""
    seen = 0
    while exc is not None and seen < 8:
        if isinstance(exc, OSError) and exc.errno in DISK_ERRNOS:
            return (exc.strerror or os.strerror(exc.errno)) + (f": {exc.filename}" if exc.filename else "")
        text = str(exc).lower()
        if type(exc).__name__ == "OperationalError" and any(m in text for m in SQLITE_DISK_MESSAGES):
            return f"the study's database: {exc}"
        exc, seen = exc.__cause__ or (None if exc.__suppress_context__ else exc.__context__), seen + 1
    return None


class OperatorAbort(SkingripError):
    """The operator interrupted the work (exit 130)."""

    exit_code = 130


class TrialLocked(StudyError):
    """Another process is running a trial in this study (exit 2; nothing was written)."""


# ---------------------------------------------------------------- the capacitance board


class SensorError(FaultError):
    """The capacitance board failed (exit 1)."""


class SensorOpenError(SensorError):
    """The board's serial port could not be opened."""


class SensorNoData(SensorError):
    """The port opened but no valid line arrived in time."""


class SensorDisconnected(SensorError):
    """The board stopped answering: port gone, cable pulled (USB unplugged, port closed under us)."""


# ---------------------------------------------------------------- the tendon motors


class MotorError(FaultError):
    """The tendon motors failed (exit 1)."""


class MotorCommError(MotorError):
    """A tendon-motor transaction failed after the driver's bounded retries: no status packet
    (timeout) or a corrupt one (CRC), or the port could not be used. Raised by
    ``TendonMotors.read_state`` and friends."""

    def __init__(self, message: str, *, motor_id: int | None = None, result: int | None = None, attempts: int = 0):
        self.motor_id = motor_id
        self.result = result
        self.attempts = attempts
        super().__init__(message)


class MotorsDisconnected(MotorCommError):
    """The serial port went away (U2D2 unplugged)."""


class MotorRefused(MotorError):
    """A motor answered with an error number (access, data range, ...)."""

    def __init__(self, message: str, *, motor_id: int, address: int | None, error_number: int):
        self.motor_id = motor_id
        self.address = address
        self.error_number = error_number
        self.error_name = PACKET_ERRORS.get(error_number, f"error {error_number}")
        super().__init__(message)


class MotorModelMismatch(MotorError):
    """A motor answered with another model number than the profile's."""


class MotorFault(MotorError):
    """A tendon motor reports a hardware error (Hardware Error Status, address 70). ``state``: the
    motors' :class:`~skingrip_cli.interfaces.MotorState` at that read, if there was one."""

    def __init__(self, motor_id: int, side: str, bits: int, state=None):
        self.motor_id = motor_id
        self.side = side
        self.bits = bits
        self.names = decode_hardware_error(bits)
        self.state = state
        names = ", ".join(self.names) or "unknown bits"
        super().__init__(
            f"tendon motor {motor_id} ({side}) hardware error 0x{bits:02X}: {names}. The motor shuts its torque "
            "off; remove the cause, then power-cycle or reboot it"
        )


class MotorWatchdogTripped(MotorError):
    """A motor's Bus Watchdog (98) ran out: it got no instruction in time, stopped, and refuses goals."""

    def __init__(self, motor_ids: Iterable[int], sides: Iterable[str], timeout_s: float | None = None):
        self.motor_ids = tuple(motor_ids)
        self.sides = tuple(sides)
        self.timeout_s = timeout_s
        which = ", ".join(f"{mid} ({side})" for mid, side in zip(self.motor_ids, self.sides))
        after = f" for more than {timeout_s:.2f} s" if timeout_s else ""
        super().__init__(
            f"tendon motor {which}: Bus Watchdog tripped (no instruction from the host{after}): the motor "
            "stopped where it was and refuses goal positions. Find why the control loop stalled; "
            "disarm_watchdog() clears it (then arm it again before moving)"
        )


class MotorGoalError(MotorError):
    """A goal position outside the motor's range was asked for."""
