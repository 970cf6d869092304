"""Named rig backends: ``sim`` (in process), ``emulated`` (real drivers against wire-level
emulators), ``hardware`` (the real boards, motors and robot).

One :class:`RigBackend` record per backend holds every fact about it that the rest of the tool
needs (how to open it, the fault drills it takes, whether it needs a simulated world, its
pacing, whether its data are rehearsal data), the way python-can's interface table names each
bus interface once. Code asks :func:`backend` instead of comparing rig names.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from skingrip_cli.errors import UsageError


@dataclass
class Rig:
    name: str
    profile: object
    capacitance: object
    motors: object | None
    robot: object
    dt: float
    world: object | None = None  # the simulated body behind sim and emulated rigs
    _closers: list = field(default_factory=list)
    _step: object | None = None  # how the emulated rig couples its emulators to the world
    injector: object | None = None  # fault drills: callable(rig, fault name); None = no drills
    realtime: bool = False  # advance() waits for the wall clock (hardware: physics happens by itself)
    watchdog: bool = False  # arm the tendon motors' Bus Watchdog when a loop starts (hardware)
    _next_t: float | None = None

    def start_loop(self) -> None:
        """A control loop starts ticking now: on hardware the tendon motors' Bus Watchdog is armed
        (a few missed ticks and they stop by themselves, if this process dies or hangs); the
        driver disarms it when it closes."""
        if self.watchdog and self.motors is not None:
            from skingrip_cli.rig.dynamixel import watchdog_timeout_for_rate

            self.motors.arm_watchdog(watchdog_timeout_for_rate(1.0 / self.dt))

    def inject(self, fault: str) -> None:
        """Fault-drill hook: from now on ``fault`` (a name from :mod:`skingrip_cli.safety.faults`)
        is present on this rig, latched until it is closed. The error then reaches the runner
        through the normal interfaces. Backends without drills refuse (UsageError)."""
        if self.injector is None:
            raise UsageError(f"the {self.name} rig does not take fault drills")
        self.injector(self, fault)

    def advance(self, dt: float) -> None:
        """Let ``dt`` of physics pass: the sim steps its world; the emulated rig steps its
        emulators; on hardware time passes by itself, so this waits until ``dt`` after the
        previous call (deadline-paced, so a slow tick does not make the next one late)."""
        if self._step is not None:
            self._step(dt)
        elif self.world is not None:
            self.world.advance(dt)
        if self.realtime:
            now = time.monotonic()
            target = now + dt if self._next_t is None else self._next_t + dt
            if target < now:  # more than a period late: start counting again from now
                target = now
            if target > now:
                time.sleep(target - now)
            self._next_t = target

    def close(self) -> None:
        for c in reversed(self._closers):
            try:
                c()
            except Exception:  # closing must never mask the reason we are closing
                pass


#: Every drill that involves a rig part (operator drills need no rig support).
ALL_RIG_DRILLS = frozenset({"sensor-disconnect", "sensor-stale", "sensor-garbage", "electrode-saturated",
                            "motor-no-reply", "motor-crc", "motor-overload", "runstop"})


@dataclass(frozen=True)
class RigBackend:
    """What the tool knows about one rig backend.

    ``opener(profile, world, *, devices=None, frame=None)`` opens it: ``world`` is the simulated
    body (None unless ``simulated_world``), ``devices`` the study's
    :class:`~skingrip_cli.study.devices.DeviceConfig` for the effector (hardware), ``frame`` the
    participant's limb registration as a :class:`~skingrip_cli.rig.stretch.LimbFrame` (None:
    the rig's own idea of where the limb is, which only a simulated rig has).
    """

    name: str
    opener: Callable
    drills: frozenset = frozenset()
    simulated_world: bool = False  # it runs a simulated participant (the world, --auto answers, true cream)
    realtime: bool = False  # trials are paced to the wall clock by default
    rehearsal: bool = True  # its data are rehearsal data, never study data
    needs_devices: bool = False  # it opens the study's device ports
    needs_registration: bool = False  # a trial needs the limb's registration
    cameras: str = "simulated"  # its cameras (imaging.sources): "simulated" renders, "mjpeg" streams of them, "devices" the study's
    description: str = ""

    def open(self, profile, world=None, *, devices=None, frame=None) -> Rig:
        return self.opener(profile, world, devices=devices, frame=frame)


def _open_sim(profile, world, *, devices=None, frame=None) -> Rig:
    from skingrip_cli.rig.sim import SimCapacitance, SimMotors, SimRobot, inject
    from skingrip_cli.rig.stretch import FramedSimRobot

    motors = SimMotors(world) if profile.motors is not None else None
    robot = SimRobot(world)
    if frame is not None:
        robot = FramedSimRobot(robot, frame)
    return Rig("sim", profile, SimCapacitance(world), motors, robot, 1.0 / profile.control.rate_hz, world, injector=inject)


def _open_emulated(profile, world, *, devices=None, frame=None) -> Rig:
    from skingrip_cli.rig.emulated import open_emulated

    return open_emulated(profile, world, frame=frame)


def _open_hardware(profile, world=None, *, devices=None, frame=None) -> Rig:
    from skingrip_cli.rig.hardware import open_hardware

    return open_hardware(profile, devices, frame)


BACKENDS: dict[str, RigBackend] = {
    b.name: b
    for b in (
        RigBackend("sim", _open_sim, ALL_RIG_DRILLS, simulated_world=True, cameras="simulated",
                   description="physics model in process"),
        RigBackend("emulated", _open_emulated, ALL_RIG_DRILLS, simulated_world=True, cameras="mjpeg",
                   description="the real drivers against wire-level emulators fed by the simulation"),
        RigBackend("hardware", _open_hardware, frozenset(), realtime=True, rehearsal=False, needs_devices=True,
                   needs_registration=True, cameras="devices", description="the study's boards, motors and the Stretch RE1"),
    )
}

RIG_NAMES: tuple[str, ...] = tuple(BACKENDS)
REHEARSAL_RIGS: tuple[str, ...] = tuple(n for n, b in BACKENDS.items() if b.rehearsal)


def backend(name: str) -> RigBackend:
    try:
        return BACKENDS[name]
    except KeyError:
        raise UsageError(f"unknown rig {name!r}: choose one of {', '.join(BACKENDS)}") from None


def open_rig(name: str, profile, world=None, *, devices=None, frame=None) -> Rig:
    return backend(name).open(profile, world, devices=devices, frame=frame)
