"""The three small interfaces every rig backend implements (sim, emulated, hardware); an
opened rig (:class:`skingrip_cli.rig.rig.Rig`) holds one of each.

Controllers never see these; the trial runner reads sensors and sends commands through them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class CapSample:
    """One reading of every electrode."""

    t: float  # host time.monotonic() when the sample arrived, s
    seq: int  # board sequence number (sim: tick count)
    raw: tuple[float, ...]  # raw counts per electrode, electrode 1 first; NaN = invalid reading (-2 timeout)


@dataclass(frozen=True)
class MotorState:
    """Present state of both tendon motors (motor units: 4096 per turn; current in mA)."""

    present_left: int
    present_right: int
    current_left_ma: float
    current_right_ma: float
    hardware_error_left: int = 0  # Hardware Error Status (address 70) bits, 0 = fine
    hardware_error_right: int = 0


@dataclass(frozen=True)
class Pose:
    """Tool pose relative to the limb.

    y: along the limb from its start (wrist/ankle), m; z: approach axis, height of the tool
    above the limb surface along the approach direction, m; x: lateral, m; alpha: yaw, rad;
    gamma: roll, rad; beta: rotation around the limb, rad.
    """

    y: float = 0.0
    z: float = 0.0
    x: float = 0.0
    alpha: float = 0.0
    gamma: float = 0.0
    beta: float = 0.0


class CapacitanceSource(Protocol):
    n_electrodes: int

    def read(self) -> CapSample | None:
        """The newest sample not yet returned, or None if none arrived since the last call."""

    def close(self) -> None: ...


class TendonMotors(Protocol):
    def write_goals(self, left: int, right: int) -> None:
        """Goal positions in motor units (sync write)."""

    def read_state(self) -> MotorState:
        """Present position, current and hardware error of both motors (sync read)."""

    def open_fingers(self) -> None:
        """Drive both motors to the profile's open position (used by every safe stop)."""

    def close(self) -> None:
        """Open the fingers, then torque off and release the port."""


class Robot(Protocol):
    def command(self, pose: Pose, y_velocity: float) -> None:
        """Move toward ``pose``; the base moves along the limb toward ``pose.y`` at ``|y_velocity|``
        m/s and stops there (0 holds the base where it is)."""

    def pose(self) -> Pose: ...

    def runstopped(self) -> bool: ...

    def stop(self) -> None:
        """Stop every joint now."""

    def back_away(self, distance_m: float) -> None:
        """Raise the tool away from the limb along the approach axis."""

    def close(self) -> None: ...

