"""How the tool knows that a ``hardware`` study's devices are its own emulators (the emulated
bench, ``skingrip emulate --robot stretch-re1``), from facts a real robot never has:

* the fleet directory stretch_body reads (``$HELLO_FLEET_PATH/$HELLO_FLEET_ID``) holds
  :data:`MARKER_FILE`, which only the emulated Stretch boards write (a real robot's fleet
  directory comes from Hello Robot's factory setup and never has it); the bench also writes
  there where the limb and the tool are (:func:`bench_facts`), for the registration screen;
* a device port that is a pseudo-terminal (``/dev/pts/N``, also through a symlink): a USB serial
  device never is one.

:func:`emulated_rig` says which of them holds, in words, when the rig is opened; attempts and
registrations store it (``emulated``), and the exports mark those rows rehearsal.
Only the standard library: the study and export layers import this.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

MARKER_FILE = "skingrip_emulated.json"
"""In the fleet directory: written by :func:`~skingrip_cli.emulators.stretch.fleet.write_fleet` alone."""


def fleet_dir(environ=None) -> Path | None:
    """``$HELLO_FLEET_PATH/$HELLO_FLEET_ID``, or None when either is unset."""
    env = os.environ if environ is None else environ
    path, fleet_id = env.get("HELLO_FLEET_PATH"), env.get("HELLO_FLEET_ID")
    return Path(path) / fleet_id if path and fleet_id else None


def write_marker(directory: Path, doc: dict) -> None:
    """Write the marker (whole: a reader never sees half of it)."""
    path = Path(directory) / MARKER_FILE
    tmp = path.with_name(f".{MARKER_FILE}.{os.getpid()}")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def read_marker(environ=None) -> dict | None:
    """The marker of the fleet directory stretch_body would read here, or None (a real robot)."""
    d = fleet_dir(environ)
    if d is None:
        return None
    try:
        doc = json.loads((d / MARKER_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def bench_facts(environ=None) -> dict | None:
    """What the emulated bench says is where (``limb_axis``, ``start_top``, ``limb``, ``mounted``),
    or None when the robot is not the bench."""
    doc = read_marker(environ)
    bench = doc.get("bench") if doc else None
    return bench if isinstance(bench, dict) else None


def is_pty(port: str | None) -> bool:
    """A pseudo-terminal's port (``/dev/pts/N``), also behind a symlink."""
    return bool(port) and os.path.realpath(str(port)).startswith("/dev/pts/")


def emulated_rig(devices, environ=None) -> str | None:
    """What shows that a hardware rig opened with ``devices`` (a
    :class:`~skingrip_cli.study.devices.DeviceConfig`; None: a rig that opens no study devices,
    which is never the robot) is emulated, in words; None: nothing does (real devices)."""
    if devices is None:
        return None
    found = []
    d = fleet_dir(environ)
    marker = read_marker(environ)
    if marker is not None:
        found.append(f"the robot's fleet directory {d} was written by {marker.get('written_by', 'skingrip')}")
    for what, port in (("capacitance", devices.capacitance_port), ("motor", devices.motor_port)):
        if is_pty(port):
            found.append(f"the {what} port {port} is a pseudo-terminal")
    return "; ".join(found) or None
