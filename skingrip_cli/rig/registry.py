"""Named rig backends: ``sim`` (in process), ``emulated`` (real drivers against wire-level
emulators), ``hardware`` (the real boards, motors and robot)."""

from __future__ import annotations

from dataclasses import dataclass, field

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

    def inject(self, fault: str) -> None:
        """Fault-drill hook: from now on ``fault`` (a name from :mod:`skingrip_cli.safety.faults`)
        is present on this rig, latched until it is closed. The error then reaches the runner
        through the normal interfaces. Backends without drills refuse (UsageError)."""
        if self.injector is None:
            raise UsageError(f"the {self.name} rig does not take fault drills")
        self.injector(self, fault)

    def advance(self, dt: float) -> None:
        """Let ``dt`` of physics pass: the sim steps its world; on hardware time passes by itself."""
        if self._step is not None:
            self._step(dt)
        elif self.world is not None:
            self.world.advance(dt)

    def close(self) -> None:
        for c in reversed(self._closers):
            try:
                c()
            except Exception:  # closing must never mask the reason we are closing
                pass


def open_sim(profile, world) -> Rig:
    from skingrip_cli.rig.sim import SimCapacitance, SimMotors, SimRobot, inject

    motors = SimMotors(world) if profile.motors is not None else None
    rig = Rig("sim", profile, SimCapacitance(world), motors, SimRobot(world), 1.0 / profile.control.rate_hz, world,
              injector=inject)
    return rig


def open_emulated(profile, world) -> Rig:
    from skingrip_cli.rig.emulated import open_emulated as factory

    return factory(profile, world)


BACKENDS = {"sim": open_sim, "emulated": open_emulated}

#: Fault drills each backend supports (names from skingrip_cli.safety.faults); none on hardware.
_ALL_DRILLS = frozenset({"sensor-disconnect", "sensor-stale", "sensor-garbage", "electrode-saturated",
                         "motor-no-reply", "motor-crc", "motor-overload", "runstop"})
DRILLS: dict[str, frozenset] = {"sim": _ALL_DRILLS, "emulated": _ALL_DRILLS}


def available(name: str) -> bool:
    return name in BACKENDS


def open_rig(name: str, profile, world=None) -> Rig:
    try:
        factory = BACKENDS[name]
    except KeyError:
        raise UsageError(f"the {name!r} rig is not available in this build (known: {', '.join(BACKENDS)})") from None
    return factory(profile, world)
