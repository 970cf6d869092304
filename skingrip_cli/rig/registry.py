"""Named rig backends: ``sim`` (in process), ``emulated`` (real drivers against wire-level
emulators), ``hardware`` (the real boards, motors and robot).

One :class:`RigBackend` record per backend, the way python-can's interface table names each bus
interface once: its row of :data:`skingrip_cli.rigs.RIGS` (whether it needs a simulated world,
its pacing, whether its data are rehearsal data: facts the study and the export read from that
table without loading any driver), how to open it and the fault drills it takes. Code asks
:func:`backend` instead of comparing rig names.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

from skingrip_cli.rig.emulated import open_emulated
from skingrip_cli.rig.hardware import open_hardware
from skingrip_cli.rig.rig import Rig
from skingrip_cli.rig.sim import open_sim
from skingrip_cli.rigs import RIGS, RigFacts, rig_facts
from skingrip_cli.safety.faults import RIG_FAULTS


@dataclass(frozen=True)
class RigBackend(RigFacts):
    """What the tool knows about one rig backend: its row of :data:`skingrip_cli.rigs.RIGS`, how to
    open it and the fault drills it takes.

    ``opener(profile, world, *, devices=None, frame=None)`` opens it: ``world`` is the simulated
    body (None unless ``simulated_world``), ``devices`` the study's
    :class:`~skingrip_cli.study.devices.DeviceConfig` for the effector (hardware), ``frame`` the
    participant's limb registration as a :class:`~skingrip_cli.rig.stretch.LimbFrame` (None:
    the rig's own idea of where the limb is, which only a simulated rig has).
    """

    opener: Callable[..., Rig] | None = None
    drills: frozenset[str] = frozenset()  # the fault drills it takes (safety.faults.RIG_FAULTS)

    def open(self, profile, world=None, *, devices=None, frame=None) -> Rig:
        assert self.opener is not None
        return self.opener(profile, world, devices=devices, frame=frame)


_OPENERS: dict[str, tuple[Callable[..., Rig], frozenset[str]]] = {
    "sim": (open_sim, RIG_FAULTS),
    "emulated": (open_emulated, RIG_FAULTS),
    "hardware": (open_hardware, frozenset()),
}

BACKENDS: dict[str, RigBackend] = {
    name: RigBackend(**asdict(facts), opener=_OPENERS[name][0], drills=_OPENERS[name][1]) for name, facts in RIGS.items()
}

def backend(name: str) -> RigBackend:
    return BACKENDS[rig_facts(name).name]


def open_rig(name: str, profile, world=None, *, devices=None, frame=None) -> Rig:
    return backend(name).open(profile, world, devices=devices, frame=frame)
