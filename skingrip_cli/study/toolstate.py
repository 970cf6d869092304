"""Whether the last command that moved the real robot left the tool near a limb.

A command that moves the tool to a limb on a robot outside the simulation (a trial, a
calibration, a registration) writes ``DIR/.tool-near-limb.json`` before the tool goes near the limb, and removes
it once the tool is measured away (a trial's end at its clearance, a safe stop whose back-away
is measured ``ok``, a saved calibration, ``skingrip back-away``). A process killed in between (kill
-9, a power cut) or a stop that could not back away leaves it behind; the next command that
moves the robot finds it with :func:`left_near_limb`, says so, and offers the back-away first.

The file is written whole (a temporary file renamed over it), so a reader never sees half of it.
On the sim and emulated rigs the simulated robot ends with each process: nothing is marked.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import asdict, dataclass
from pathlib import Path

from skingrip_cli.study.store import now

TOOL_FILE = ".tool-near-limb.json"


@dataclass(frozen=True)
class NearLimb:
    """What moved the tool to the limb, and where."""

    command: str  # trial, calibration, registration (unknown: the file could not be read)
    participant: str
    effector: str
    limb: str
    slot: int | None = None
    attempt: int | None = None
    pid: int | None = None
    hostname: str | None = None
    since: str | None = None

    def text(self) -> str:
        if self.command == "trial" and self.slot is not None:
            what = f"slot {self.slot} attempt {self.attempt}"
        elif self.command in ("calibration", "registration"):
            what = f"the {self.effector} {self.command}"
        else:
            what = "a command that moved the robot"
        return (f"{what} ({self.effector} on {self.participant}'s {self.limb}, started {self.since}) did not end with "
                f"the tool measured away from the limb: it may still be on or near {self.participant}'s {self.limb}")


def _path(root: str | Path) -> Path:
    return Path(root) / TOOL_FILE


def mark_near_limb(root: str | Path, command: str, participant: str, effector: str, limb: str, *,
                   slot: int | None = None, attempt: int | None = None) -> NearLimb:
    """The tool is about to go near ``participant``'s ``limb``: say so where the next command looks."""
    near = NearLimb(command, participant, effector, limb, slot, attempt, os.getpid(), socket.gethostname(), now())
    path = _path(root)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(asdict(near)) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return near


def clear_near_limb(root: str | Path) -> None:
    """The tool is measured away from the limb."""
    try:
        _path(root).unlink()
    except FileNotFoundError:
        pass


def left_near_limb(root: str | Path) -> NearLimb | None:
    """What the last command that moved the tool to a limb left behind, if it did not end with
    the tool away (None: nothing). Unreadable contents count as a tool near an unknown limb."""
    path = _path(root)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return NearLimb(**{k: data.get(k) for k in NearLimb.__dataclass_fields__})
    except FileNotFoundError:
        return None
    except (OSError, ValueError, TypeError):
        return NearLimb("unknown", "?", "?", "limb")
