"""Facts of stretch_body's releases that the Stretch adapter, the robot's process and the emulated
bench share: which releases the tool supports, which board firmware (protocol) each understands,
and where each takes the Dex Wrist from. Only the standard library: it runs in the robot's own
interpreter too.

Sources (each release's sdist on the package registry, hello-robot-stretch-body):

* protocols: ``supported_protocols`` of ``Stepper``/``Pimu``/``Wacc`` -- 0.4.33 stepper.py,
  pimu.py, wacc.py: p0-p2 each; 0.5.7: p0-p3 each; 0.6.8: stepper and pimu p0-p4, wacc p0-p3;
  0.7.31: stepper p0-p5, pimu p0-p6, wacc p0-p3. The protocol is the text after the last ``p`` of
  the board's firmware string (``unpack_board_info``); a board whose protocol is not listed is
  disabled ("Firmware protocol mismatch on ... Disabling device"), and ``Robot.startup()`` then
  returns False, no exception.
* firmware strings a board of each age prints: hello-robot/stretch_firmware ``Common.h``
  (``FIRMWARE_VERSION``): Stepper p2 = v0.3.x, p3 = v0.4.0-0.5.1, p4 = v0.6.x, p5 = v0.7.x; Pimu the
  same; Wacc p2 = v0.3.x, p3 = v0.4.0-0.5.1.
* the Dex Wrist: before 0.7 ``robot_params_RE1V0.nominal_params`` knows only ``tool_none`` and
  ``tool_stretch_gripper``; ``tool_stretch_dex_wrist`` comes from the module
  ``stretch_tool_share.stretch_dex_wrist.params`` listed under ``params:`` in the fleet's
  parameter files (hello-robot-stretch-tool-share 0.3.2 and older ship it; 0.3.3 on do not).
  From 0.7 stretch_body holds the Dex Wrist itself (robot_params_RE1V0 ``supported_eoa``).
* the robot lock: none in 0.4-0.5; 0.6 ``Robot.__init__`` takes
  ``/tmp/stretch_body_robot_pid.txt.lock`` (filelock, 1 s) and ``sys.exit(1)`` when another
  process holds it; 0.7 ``Robot.startup()`` takes
  ``/tmp/stretch_pid_dir/stretch_body_robot_pid.txt.lock`` (hello_utils.acquire_body_filelock) and
  returns False.
* 0.4: no process lock and, with P2 firmware, at most 20 Hz of motor syncs
  (pimu.py ``is_ready_for_sync``, ``max_sync_rate_hz``): a command pushed within 50 ms of the last
  sync waits for the next push, so a final hold may never run. Refused (below).
"""

from __future__ import annotations

import re
from typing import Dict, Optional, Tuple

OLDEST_SUPPORTED = (0, 5, 0)
"""stretch_body releases older than this are refused before anything moves (0.4: see above)."""
TESTED = ("0.5.7", "0.6.8", "0.7.31")
"""The last release of each supported minor, run against the emulated bench by the tests."""
INSTALL_HINT = 'pip install "hello-robot-stretch-body==0.7.31"'

SUPPORTED_PROTOCOLS: Dict[Tuple[int, int], Dict[str, Tuple[str, ...]]] = {
    (0, 4): {"stepper": ("p0", "p1", "p2"), "pimu": ("p0", "p1", "p2"), "wacc": ("p0", "p1", "p2")},
    (0, 5): {"stepper": ("p0", "p1", "p2", "p3"), "pimu": ("p0", "p1", "p2", "p3"), "wacc": ("p0", "p1", "p2", "p3")},
    (0, 6): {"stepper": ("p0", "p1", "p2", "p3", "p4"), "pimu": ("p0", "p1", "p2", "p3", "p4"),
             "wacc": ("p0", "p1", "p2", "p3")},
    (0, 7): {"stepper": ("p0", "p1", "p2", "p3", "p4", "p5"), "pimu": ("p0", "p1", "p2", "p3", "p4", "p5", "p6"),
             "wacc": ("p0", "p1", "p2", "p3")},
}
"""(major, minor) -> board -> the protocols that release's client speaks."""

BOARD_FIRMWARE: Dict[str, Dict[str, str]] = {
    "p2": {"stepper": "Stepper.v0.3.1p2", "pimu": "Pimu.v0.3.1p2", "wacc": "Wacc.v0.3.1p2"},
    "p3": {"stepper": "Stepper.v0.5.1p3", "pimu": "Pimu.v0.5.1p3", "wacc": "Wacc.v0.5.1p3"},
    "p4": {"stepper": "Stepper.v0.6.3p4", "pimu": "Pimu.v0.6.3p4", "wacc": "Wacc.v0.5.1p3"},
    "p5": {"stepper": "Stepper.v0.7.5p5", "pimu": "Pimu.v0.7.0p5", "wacc": "Wacc.v0.5.1p3"},
}
"""A firmware generation -> what each board prints (stretch_firmware Common.h); p5 is the current
firmware, what an RE1 runs after its last firmware update."""

NEWEST_FIRMWARE = {(0, 4): "p2", (0, 5): "p3", (0, 6): "p4", (0, 7): "p5"}
"""(major, minor) -> the newest firmware generation that release's client accepts on every board."""

DEX_WRIST_PARAMS_MODULE = "stretch_tool_share.stretch_dex_wrist.params"
TOOL_SHARE_HINT = 'pip install "hello-robot-stretch-tool-share<=0.3.2"'


DISTRIBUTION = "hello-robot-stretch-body"


def installed_version() -> Optional[str]:
    """The stretch_body this interpreter would import (its distribution's metadata: importing
    stretch_body itself reads the fleet directory, and exits without one), or None."""
    from importlib import metadata

    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return None


def parse_version(text: str) -> Tuple[int, int, int]:
    """``"0.6.8"`` -> (0, 6, 8); a suffix (``0.7.31.dev1``) is ignored. ValueError if not a version."""
    m = re.match(r"\s*(\d+)\.(\d+)(?:\.(\d+))?", str(text))
    if not m:
        raise ValueError(f"not a stretch_body version: {text!r}")
    return int(m.group(1)), int(m.group(2)), int(m.group(3) or 0)


def minor(version: Tuple[int, int, int]) -> Tuple[int, int]:
    """The release line a version belongs to, clamped to the lines known here (a newer 0.x or
    1.x behaves as the newest known)."""
    known = sorted(SUPPORTED_PROTOCOLS)
    key = (version[0], version[1])
    if key > known[-1]:
        return known[-1]
    return key if key in SUPPORTED_PROTOCOLS else known[0]


def refusal(version_text: Optional[str]) -> Optional[str]:
    """Why the tool will not drive the robot with this stretch_body (one line), or None."""
    if version_text is None:
        return None
    try:
        v = parse_version(version_text)
    except ValueError:
        return f"stretch_body reports the version {version_text!r}, which the tool cannot read; install a release: {INSTALL_HINT}"
    if v < OLDEST_SUPPORTED:
        oldest = ".".join(map(str, OLDEST_SUPPORTED))
        return (f"stretch_body {version_text} is installed; the oldest this tool drives is {oldest} (0.4 has no robot "
                f"lock and can hold back a final stop command): update it, {INSTALL_HINT} (the robot's firmware must "
                "be one that release speaks; see docs/operator.md, 'Running on the robot')")
    return None


def needs_tool_share(version: Tuple[int, int, int]) -> bool:
    """Before 0.7 the Dex Wrist's parameters come from stretch_tool_share (see above)."""
    return version < (0, 7, 0)


def protocol_of(firmware: str) -> str:
    """The protocol a board's firmware string names: the text from its last ``p``."""
    i = str(firmware).rfind("p")
    return str(firmware)[i:] if i >= 0 else ""


def firmware_refusal(version: Tuple[int, int, int], boards: Dict[str, Tuple[str, Optional[str]]]) -> Optional[str]:
    """Why this stretch_body disables some of ``boards`` (name -> (kind: stepper, pimu or wacc,
    the firmware string it printed)) for their firmware's protocol, in one sentence; None when
    it speaks every one that answered. Every release speaks every protocol from p0 up to its
    newest, so a refused board always runs newer firmware than the release knows."""
    refused: Dict[str, list] = {}
    for name, (kind, fw) in boards.items():
        if fw and protocol_of(fw) not in SUPPORTED_PROTOCOLS[minor(version)][kind]:
            refused.setdefault(fw, []).append(name)
    if not refused:
        return None
    v = ".".join(map(str, version))
    speaks = ", ".join(f"{k} {ps[0]}-{ps[-1]}" for k, ps in SUPPORTED_PROTOCOLS[minor(version)].items())
    which = "; ".join(f"{', '.join(names)}: {fw}" for fw, names in refused.items())
    return (f"stretch_body {v} does not speak the firmware of these boards ({which}); it speaks {speaks}: update "
            f"stretch_body ({INSTALL_HINT}: 0.7 speaks today's firmware, p5)")
