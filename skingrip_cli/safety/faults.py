"""Fault drills: ``run-trial --inject FAULT@SECONDS`` on the sim and emulated rigs.

A drill makes one of the failures the supervisor must handle happen at a chosen trial time, so
the safe stop (stop the robot, open the fingers, back the tool away, record why, keep every
sample) can be rehearsed and tested end to end. Drills never run on the hardware rig.

The pieces:

- :data:`FAULTS`: every drill by name, which part of the rig it breaks (capacitance, motors,
  robot, operator) and what the supervisor is expected to do about it.
- :func:`parse_spec` / :func:`parse_specs`: ``FAULT@SECONDS`` text (outside input) to a
  :class:`FaultPlan`; anything malformed raises :class:`~skingrip_cli.errors.UsageError` with one
  clear message.
- :class:`FaultPlan`: checked against the rig and the effector before anything is written
  (:meth:`FaultPlan.check`), then called by the trial runner once per tick
  (:meth:`FaultPlan.before_tick`). When a drill is due it is recorded (an event
  ``fault_injected``) and applied: rig faults through the rig's hook ``rig.inject(name)``,
  operator faults by raising what the operator's key or Ctrl-C would raise.

The rig hook contract (:meth:`skingrip_cli.rig.rig.Rig.inject`, which each backend's rig class
overrides), for every backend that registers drills:

- ``inject`` is called between two ticks, never during one; from then on the fault is present
  and stays present (latched) until the rig is closed, unless the table below says otherwise.
- The backend reproduces the fault as close to the wire as it can (the emulated rig: its board
  emulator prints garbage lines or stops, its Dynamixel bus emulator drops or corrupts status
  packets, its stand-in robot reports the runstop) so the *real* drivers see it, and the error
  reaches the runner through the normal interfaces (``CapacitanceSource.read``,
  ``TendonMotors.read_state``, ``Robot.runstopped``), not through ``inject`` itself.
- A backend lists the drills it supports in its record (``registry.BACKENDS[name].drills``, from
  :data:`RIG_FAULTS`); a plan naming one it does not support is refused before the trial starts (exit 2).

What each drill does, and what must happen:

=====================  ==========  ==================================================================
drill                  breaks      expected: the reason recorded, the safe stop, exit 1 (130 operator)
=====================  ==========  ==================================================================
sensor-disconnect      capacitance ``read()`` raises SensorDisconnected → stop at that tick
sensor-stale           capacitance ``read()`` returns None forever → stop after ``stale_ticks``
sensor-garbage         capacitance every line unparsable: readings NaN (invalid) forever. Single
                                   invalid samples are tolerated (the window mean skips NaN); after
                                   ``stale_ticks`` invalid samples in a row the supervisor stops
electrode-saturated    capacitance electrode 1 reads 30000 counts (C_max is 1-2 thousand), the
                                   tight-contact rule's hard ceiling trips after 2 samples
motor-no-reply         motors      status packets stop: ``read_state`` raises MotorCommError (after
                                   the driver's bounded retries); sync writes (no status packet)
                                   still reach the motors, so the safe stop can open the fingers
motor-crc              motors      status packets arrive with a bad CRC: as motor-no-reply
motor-overload         motors      left motor's Hardware Error Status bit 5 (overload) set → stop
runstop                robot       ``runstopped()`` True; the robot holds still → stop; the fingers
                                   open, but the tool is NOT backed away while the runstop is held
operator-abort         operator    the operator's key (q / Esc): OperatorAbort → exit 130
ctrl-c                 operator    KeyboardInterrupt inside the loop → exit 130
=====================  ==========  ==================================================================

Decisions (for every backend, not only the drills):

- Bounded retries. A motor driver retries a failed *status* transaction (sync read, ping) at most
  twice more within the same tick (3 tries, each bounded by the packet timeout), then raises
  :class:`~skingrip_cli.errors.MotorCommError`. Sync writes get no status packet in Protocol 2.0,
  so they are sent once and only a port error fails them. The runner never retries a tick: the
  first MotorCommError is a safe stop. The safe stop itself sends "open" up to 3 times.
- Invalid readings. A sample with any NaN electrode (the firmware's −2 timeout, an unparsable
  line) is not fresh; the control window skips NaN, and ``stale_ticks`` such samples in a row
  stop the trial, exactly as missing samples do.
- Hardware errors. A motor reporting a hardware error has turned its torque off; a backend's
  ``open_fingers`` must clear it (Reboot instruction) before driving to the open position. The
  sim's motors keep obeying goals, which is what a reboot-then-open gives.
- Runstop. A pressed runstop holds the Stretch still; commands are not executed until the
  operator releases it. So the safe stop stops, opens the fingers (their motors are on the tool's
  own bus) and records that the tool holds its position instead of backing away: moving the arm
  while the operator holds the runstop would defeat the runstop.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Protocol

from skingrip_cli.errors import OperatorAbort, UsageError

CAPACITANCE, MOTORS, ROBOT, OPERATOR = "capacitance", "motors", "robot", "operator"

#: Raw counts the saturated electrode reports in the electrode-saturated drill.
SATURATED_COUNTS = 30000.0
#: Latest drill time accepted (s of trial time); no trial is this long.
MAX_AT_S = 3600.0


@dataclass(frozen=True)
class Fault:
    name: str
    part: str  # capacitance, motors, robot, operator
    summary: str


FAULTS: dict[str, Fault] = {
    f.name: f
    for f in (
        Fault("sensor-disconnect", CAPACITANCE, "the capacitance board disconnects (reads raise SensorDisconnected)"),
        Fault("sensor-stale", CAPACITANCE, "the capacitance board stops sending samples"),
        Fault("sensor-garbage", CAPACITANCE, "the capacitance board sends unparsable lines (invalid readings)"),
        Fault("electrode-saturated", CAPACITANCE, f"electrode 1 reads {SATURATED_COUNTS:.0f} counts, far above C_max"),
        Fault("motor-no-reply", MOTORS, "the tendon motors stop answering (no status packet)"),
        Fault("motor-crc", MOTORS, "the tendon motors' status packets fail their CRC"),
        Fault("motor-overload", MOTORS, "the left tendon motor reports an overload (hardware error bit 5)"),
        Fault("runstop", ROBOT, "the robot's runstop is pressed"),
        Fault("operator-abort", OPERATOR, "the operator presses q (or Esc) in the live view"),
        Fault("ctrl-c", OPERATOR, "the operator presses Ctrl-C"),
    )
}

#: Drills that involve the rig (``rig.inject``); operator drills are carried out by the plan.
RIG_FAULTS = frozenset(n for n, f in FAULTS.items() if f.part != OPERATOR)

_SPEC = re.compile(r"^([a-z][a-z0-9-]*)@([0-9]+(?:\.[0-9]*)?|\.[0-9]+)$")


class DrillSupport(Protocol):
    """What a plan is checked against: a rig backend's record (``registry.RigBackend``)."""

    @property
    def name(self) -> str: ...

    @property
    def rehearsal(self) -> bool: ...  # its data are rehearsal data (False: drills never run there)

    @property
    def drills(self) -> frozenset[str]: ...  # the rig drills it takes


@dataclass(frozen=True)
class Injection:
    fault: str  # a key of FAULTS
    at_s: float  # trial time, s

    def __str__(self) -> str:
        return f"{self.fault}@{self.at_s:g}"


def parse_spec(text) -> Injection:
    """``FAULT@SECONDS`` (trial time, s, a plain non-negative decimal) to an :class:`Injection`."""
    if not isinstance(text, str):
        raise UsageError(f"--inject {text!r}: give FAULT@SECONDS, like motor-crc@12.5")
    s = text.strip().lower()
    m = _SPEC.match(s)
    if not m:
        name = s.split("@", 1)[0].strip().lower()
        if "@" not in s and name in FAULTS:
            raise UsageError(f"--inject {text!r}: say when, as FAULT@SECONDS of trial time, like {name}@12.5")
        raise UsageError(f"--inject {text!r}: give FAULT@SECONDS with SECONDS a non-negative number of trial seconds, "
                         f"like motor-crc@12.5 (faults: {', '.join(FAULTS)})")
    name, at = m.group(1), m.group(2)
    if name not in FAULTS:
        raise UsageError(f"--inject {text!r}: unknown fault {m.group(1)!r} (known: {', '.join(FAULTS)})")
    at_s = float(at)
    if not math.isfinite(at_s) or at_s > MAX_AT_S:
        raise UsageError(f"--inject {text!r}: {at} s is beyond any trial (at most {MAX_AT_S:g} s)")
    return Injection(name, at_s)


def parse_specs(texts) -> "FaultPlan":
    """One or more ``FAULT@SECONDS`` (a string or a list) to a :class:`FaultPlan`."""
    if isinstance(texts, str):
        texts = [texts]
    return FaultPlan([parse_spec(t) for t in texts])


def applies(fault: str, has_motors: bool) -> bool:
    """Motor drills need tendon motors; the baseline tool has none."""
    return FAULTS[fault].part != MOTORS or has_motors


@dataclass
class FaultPlan:
    """The drills of one trial, each applied once when the trial clock reaches its time."""

    injections: list[Injection]
    fired: list[tuple[Injection, float]] = field(default_factory=list)  # (drill, trial time it fired)

    def __post_init__(self):
        self.injections = sorted(self.injections, key=lambda i: i.at_s)
        self._pending = list(self.injections)

    def __str__(self) -> str:
        return ", ".join(str(i) for i in self.injections)

    @property
    def pending(self) -> list[Injection]:
        return list(self._pending)

    def check(self, backend: DrillSupport, effector: str, has_motors: bool) -> None:
        """Refuse (UsageError, exit 2) before anything is written: drills on the hardware rig,
        drills the rig backend does not support, motor drills on a tool without motors.
        ``backend``: the study's rig's record (:class:`~skingrip_cli.rig.registry.RigBackend`)."""
        self.check_rig(backend)
        for inj in self.injections:
            if not applies(inj.fault, has_motors):
                raise UsageError(f"--inject {inj}: the {effector} tool has no tendon motors; motor drills apply to the skingrip")

    def check_rig(self, backend: DrillSupport) -> None:
        if not self.injections:
            return
        if not backend.rehearsal:
            raise UsageError("fault drills (--inject) never run on the hardware rig: a participant is in the bed. "
                             "Rehearse them in a sim or emulated study")
        supported = backend.drills
        for inj in self.injections:
            if inj.fault in RIG_FAULTS and inj.fault not in supported:
                raise UsageError(f"--inject {inj}: the {backend.name} rig does not support the {inj.fault} drill"
                                 + (f" (it supports: {', '.join(sorted(supported))})" if supported else ""))

    def due(self, t_s: float) -> list[Injection]:
        """Drills whose time has come at trial time ``t_s`` (removed from the pending list)."""
        out = []
        while self._pending and self._pending[0].at_s <= t_s + 1e-9:
            out.append(self._pending.pop(0))
        return out

    def before_tick(self, t_s: float, rig, record=None) -> None:
        """Apply every drill due at ``t_s``: first ``record(injection, t_s)`` (the runner stores an
        event), then the rig's hook ``rig.inject(name)``, or the operator's interrupt."""
        for inj in self.due(t_s):
            self.fired.append((inj, t_s))
            if record is not None:
                record(inj, t_s)
            if inj.fault == "operator-abort":
                raise OperatorAbort(f"operator abort (key q, drill {inj})")
            if inj.fault == "ctrl-c":
                raise KeyboardInterrupt(f"drill {inj}")
            rig.inject(inj.fault)
