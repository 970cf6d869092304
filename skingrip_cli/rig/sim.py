"""The ``sim`` rig: the three interfaces over an in-process :class:`~skingrip_cli.sim.world.World`.

Fault drills (:mod:`skingrip_cli.safety.faults`) are applied by :meth:`SimRig.inject`; each part
keeps its drill latched until the rig is closed.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from skingrip_cli.dynamixel_facts import OVERLOAD_BIT
from skingrip_cli.errors import MotorCommError, SensorDisconnected, UsageError
from skingrip_cli.interfaces import CapSample, MotorState, Pose, Robot
from skingrip_cli.rig.rig import Rig
from skingrip_cli.safety.faults import SATURATED_COUNTS

if TYPE_CHECKING:
    from skingrip_cli.profiles import Profile
    from skingrip_cli.rig.stretch import LimbFrame
    from skingrip_cli.sim.world import World


class SimCapacitance:
    def __init__(self, world):
        self.world = world
        self.n_electrodes = world.cap.base.shape[0]
        self.stale = False  # stop producing samples (the sensor-stale drill sets it)
        self.fault: str | None = None  # sensor-disconnect, sensor-garbage, electrode-saturated

    def read(self) -> CapSample | None:
        if self.fault == "sensor-disconnect":
            raise SensorDisconnected("capacitance board disconnected: its port stopped answering (sim drill)")
        if self.stale:
            return None
        raw = self.world.read_counts().tolist()  # plain floats
        if self.fault == "sensor-garbage":  # every line unparsable: each reading invalid
            raw = [float("nan")] * len(raw)
        elif self.fault == "electrode-saturated":
            raw[0] = SATURATED_COUNTS
        return CapSample(time.monotonic(), self.world.seq, tuple(raw))

    def close(self) -> None:
        pass


class SimMotors:
    def __init__(self, world):
        self.world = world
        self._goals = (world.profile.motors.open_position,) * 2
        self.fault: str | None = None  # motor-no-reply, motor-crc, motor-overload

    @property
    def goals(self) -> tuple[int, int]:
        """The last goal positions sent (motor units)."""
        return self._goals

    def write_goals(self, left: int, right: int) -> None:
        # a sync write gets no status packet: it reaches the motors even when their replies fail
        self._goals = (left, right)
        self.world.set_motor_goals(left, right)

    def read_state(self) -> MotorState:
        ids = self.world.profile.motors.ids
        if self.fault == "motor-no-reply":
            raise MotorCommError(f"tendon motors: no status packet from ID {ids.left} (left) after 3 tries (sim drill)")
        if self.fault == "motor-crc":
            raise MotorCommError(f"tendon motors: status packet from ID {ids.left} (left) failed its CRC 3 times (sim drill)")
        state = self.world.motor_state()
        if self.fault == "motor-overload":
            state = MotorState(state.present_left, state.present_right, state.current_left_ma, state.current_right_ma,
                               state.hardware_error_left | OVERLOAD_BIT, state.hardware_error_right)
        return state

    def open_fingers(self) -> None:
        o = self.world.profile.motors.open_position
        self.write_goals(o, o)

    def close(self) -> None:
        self.open_fingers()


class SimRobot:
    """While the runstop is pressed the robot holds still and ignores motion commands, as the
    Stretch does until the operator releases it."""

    def __init__(self, world):
        self.world = world
        self.runstop = False

    def press_runstop(self) -> None:
        self.runstop = True
        self.world.command(self.world.pose, 0.0)

    def command(self, pose: Pose, y_velocity: float) -> None:
        if self.runstop:
            return
        self.world.command(pose, y_velocity)

    def pose(self) -> Pose:
        return self.world.pose

    def runstopped(self) -> bool:
        return self.runstop

    def stop(self) -> None:
        self.world.command(self.world.pose, 0.0)

    def back_away(self, distance_m: float) -> None:
        if self.runstop:
            return
        p = self.world.pose
        self.world.command(Pose(p.y, p.z + distance_m, p.x, p.alpha, 0.0, p.beta), 0.0)

    def close(self) -> None:
        pass


class SimRig(Rig):
    """The sim rig: its parts over the world, its drills latched on the part each breaks."""

    name = "sim"
    capacitance: SimCapacitance
    motors: SimMotors | None

    def __init__(self, profile: Profile, world: World, frame: LimbFrame | None = None):
        from skingrip_cli.rig.stretch import FramedSimRobot

        self._body = SimRobot(world)
        robot: Robot = self._body if frame is None else FramedSimRobot(self._body, frame)
        super().__init__(profile, SimCapacitance(world), SimMotors(world) if profile.motors is not None else None, robot,
                         world=world)

    def inject(self, fault: str) -> None:
        if fault == "sensor-stale":
            self.capacitance.stale = True
        elif fault in ("sensor-disconnect", "sensor-garbage", "electrode-saturated"):
            self.capacitance.fault = fault
        elif fault in ("motor-no-reply", "motor-crc", "motor-overload"):
            if self.motors is None:
                raise UsageError(f"the {self.profile.effector} tool has no tendon motors for the {fault} drill")
            self.motors.fault = fault
        elif fault == "runstop":
            self._body.press_runstop()
        else:
            raise UsageError(f"the sim rig has no {fault!r} drill")


def open_sim(profile: Profile, world: World, *, devices=None, frame: LimbFrame | None = None) -> SimRig:
    """The sim rig over ``world``; ``frame``: the limb's registration (None: the true frame)."""
    return SimRig(profile, world, frame)
