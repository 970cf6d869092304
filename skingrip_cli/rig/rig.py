"""An opened rig: one of each of the three interfaces (:mod:`skingrip_cli.interfaces`), its control
period, and the resources it owns. Each backend's module subclasses :class:`Rig`."""

from __future__ import annotations

import time
from contextlib import AbstractContextManager, ExitStack, nullcontext
from typing import TYPE_CHECKING, Callable

from skingrip_cli.errors import UsageError
from skingrip_cli.interfaces import CapacitanceSource, Robot, TendonMotors

if TYPE_CHECKING:
    from skingrip_cli.profiles import Profile
    from skingrip_cli.sim.world import World


class Rig:
    """One opened rig: its three parts, its control period, and the resources it owns.

    The backends subclass it (:class:`~skingrip_cli.rig.sim.SimRig`,
    :class:`~skingrip_cli.rig.emulated.EmulatedRig`, :class:`~skingrip_cli.rig.hardware.HardwareRig`)
    for what differs: how physics passes (:meth:`advance`), what a loop's start arms
    (:meth:`start_loop`), what its ticks need (:meth:`ticking`) and the fault drills it takes (:meth:`inject`). ``resources`` holds what
    :meth:`close` releases, last opened first; one that fails to close does not stop the others.
    """

    name = "rig"
    self_paced = False
    """Its :meth:`advance` waits for the next tick itself (the hardware rig): a real-time loop
    adds no pacing sleep of its own."""

    def __init__(self, profile: Profile, capacitance: CapacitanceSource, motors: TendonMotors | None, robot: Robot, *,
                 world: World | None = None, resources: ExitStack | None = None):
        self.profile = profile
        self.capacitance = capacitance
        self.motors = motors
        self.robot = robot
        self.world = world  # the simulated body behind sim and emulated rigs
        self.dt: float = 1.0 / profile.control.rate_hz
        self._resources = resources if resources is not None else ExitStack()

    def start_loop(self) -> None:
        """A control loop starts ticking now (the hardware rig arms its motors' watchdog)."""

    def ticking(self) -> AbstractContextManager[bool]:
        """Around a real-time loop's ticks (not its start, nor the safe stop after them): what
        the loop's thread needs while it keeps time (the hardware rig: real-time priority).
        Yields whether it got anything."""
        return nullcontext(False)

    def inject(self, fault: str) -> None:
        """Fault-drill hook: from now on ``fault`` (a name from :mod:`skingrip_cli.safety.faults`)
        is present on this rig, latched until it is closed. The error then reaches the runner
        through the normal interfaces. Backends without drills refuse (UsageError)."""
        raise UsageError(f"the {self.name} rig does not take fault drills")

    def clock(self) -> float:
        """Seconds on the rig's own clock, for timeouts: the simulated world's time where there is
        one (sim, emulated: it passes as :meth:`advance` steps it, however fast that runs), else
        the wall clock (hardware: its :meth:`advance` waits for the board's next line, which may
        come sooner than ``dt``, so a count of calls is no clock)."""
        return self.world.t if self.world is not None else time.monotonic()

    def advance(self, dt: float) -> None:
        """Let ``dt`` of physics pass (here: the simulated world steps, if there is one)."""
        if self.world is not None:
            self.world.advance(dt)

    def close(self) -> None:
        self._resources.close()


def closing(resources: ExitStack, close: Callable[[], object]) -> None:
    """Register ``close`` with ``resources``: it runs when they close, and an error in it is
    swallowed (closing must never mask the reason we are closing, nor skip the next close)."""
    def quietly() -> None:
        try:
            close()
        except Exception:
            pass

    resources.callback(quietly)
