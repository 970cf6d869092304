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
    from skingrip_cli.rig.sim import SimCapacitance, SimMotors, SimRobot

    motors = SimMotors(world) if profile.motors is not None else None
    rig = Rig("sim", profile, SimCapacitance(world), motors, SimRobot(world), 1.0 / profile.control.rate_hz, world)
    return rig


def open_emulated(profile, world) -> Rig:
    from skingrip_cli.rig.emulated import open_emulated as factory

    return factory(profile, world)


BACKENDS = {"sim": open_sim, "emulated": open_emulated}


def open_rig(name: str, profile, world=None) -> Rig:
    try:
        factory = BACKENDS[name]
    except KeyError:
        raise UsageError(f"the {name!r} rig is not available in this build (known: {', '.join(BACKENDS)})") from None
    return factory(profile, world)
