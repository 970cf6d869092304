"""Named rig backends: ``sim`` (in process), ``emulated`` (real drivers against wire-level
emulators), ``hardware`` (the real boards, motors and robot).

One :class:`RigBackend` record per backend holds every fact about it that the rest of the tool
needs (how to open it, the fault drills it takes, whether it needs a simulated world, its
pacing, whether its data are rehearsal data), the way python-can's interface table names each
bus interface once. Code asks :func:`backend` instead of comparing rig names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from skingrip_cli.errors import UsageError
from skingrip_cli.rig.emulated import open_emulated
from skingrip_cli.rig.hardware import open_hardware
from skingrip_cli.rig.rig import Rig
from skingrip_cli.rig.sim import open_sim
from skingrip_cli.safety.faults import RIG_FAULTS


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
    opener: Callable[..., Rig]
    drills: frozenset[str] = frozenset()  # the fault drills it takes (safety.faults.RIG_FAULTS)
    simulated_world: bool = False  # it runs a simulated participant (the world, --auto answers, true cream)
    realtime: bool = False  # trials are paced to the wall clock by default
    rehearsal: bool = True  # its data are rehearsal data, never study data
    needs_devices: bool = False  # it opens the study's device ports
    needs_registration: bool = False  # a trial needs the limb's registration
    cameras: str = "simulated"  # its cameras (imaging.sources): "simulated" renders, "mjpeg" streams of them, "devices" the study's
    description: str = ""

    def open(self, profile, world=None, *, devices=None, frame=None) -> Rig:
        return self.opener(profile, world, devices=devices, frame=frame)


BACKENDS: dict[str, RigBackend] = {
    b.name: b
    for b in (
        RigBackend("sim", open_sim, RIG_FAULTS, simulated_world=True, cameras="simulated",
                   description="physics model in process"),
        RigBackend("emulated", open_emulated, RIG_FAULTS, simulated_world=True, cameras="mjpeg",
                   description="the real drivers against wire-level emulators fed by the simulation"),
        RigBackend("hardware", open_hardware, frozenset(), realtime=True, rehearsal=False, needs_devices=True,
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
