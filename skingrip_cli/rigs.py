"""What every layer may know about the rig backends, as a table that imports nothing: their names,
whether their data are rehearsal data, what they need and what their cameras are.

How each one is opened, and the fault drills it takes, are the devices' business
(:mod:`skingrip_cli.rig.registry`, one :class:`~skingrip_cli.rig.registry.RigBackend` per row of
this table). The study, the export and the analysis ask this table, so opening a study loads no
rig driver.
"""

from __future__ import annotations

from dataclasses import dataclass

from skingrip_cli.errors import UsageError


@dataclass(frozen=True)
class RigFacts:
    """One rig backend, as the rest of the tool sees it."""

    name: str
    simulated_world: bool = False  # it runs a simulated participant (the world, --auto answers, true cream)
    realtime: bool = False  # trials are paced to the wall clock by default
    rehearsal: bool = True  # its data are rehearsal data, never study data
    needs_devices: bool = False  # it opens the study's device ports
    needs_registration: bool = False  # a trial needs the limb's registration
    cameras: str = "simulated"  # its cameras (usecases.camera_sources): "simulated" renders, "mjpeg" streams of them, "devices" the study's
    description: str = ""


RIGS: dict[str, RigFacts] = {
    f.name: f
    for f in (
        RigFacts("sim", simulated_world=True, cameras="simulated", description="physics model in process"),
        RigFacts("emulated", simulated_world=True, cameras="mjpeg",
                 description="the real drivers against wire-level emulators fed by the simulation"),
        RigFacts("hardware", realtime=True, rehearsal=False, needs_devices=True, needs_registration=True, cameras="devices",
                 description="the study's boards, motors and the Stretch RE1"),
    )
}

RIG_NAMES: tuple[str, ...] = tuple(RIGS)
REHEARSAL_RIGS: tuple[str, ...] = tuple(n for n, f in RIGS.items() if f.rehearsal)


def rig_facts(name: str) -> RigFacts:
    """The row of rig ``name``; an unknown name is a usage error (exit 2)."""
    try:
        return RIGS[name]
    except KeyError:
        raise UsageError(f"unknown rig {name!r}: choose one of {', '.join(RIGS)}") from None
