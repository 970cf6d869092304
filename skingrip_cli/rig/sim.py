"""The ``sim`` rig: the three interfaces over an in-process :class:`~skingrip_cli.sim.world.World`."""

from __future__ import annotations

import time

from skingrip_cli.rig.base import CapSample, MotorState, Pose


class SimCapacitance:
    def __init__(self, world):
        self.world = world
        self.n_electrodes = world.cap.base.shape[0]
        self.stale = False  # fault drill: stop producing samples

    def read(self) -> CapSample | None:
        if self.stale:
            return None
        raw = self.world.read_counts()
        return CapSample(time.monotonic(), self.world.seq, tuple(float(v) for v in raw))

    def close(self) -> None:
        pass


class SimMotors:
    def __init__(self, world):
        self.world = world
        self._goals = (world.profile.motors.open_position,) * 2

    def write_goals(self, left: int, right: int) -> None:
        self._goals = (left, right)
        self.world.set_motor_goals(left, right)

    def read_state(self) -> MotorState:
        return self.world.motor_state()

    def open_fingers(self) -> None:
        o = self.world.profile.motors.open_position
        self.write_goals(o, o)

    def close(self) -> None:
        self.open_fingers()


class SimRobot:
    def __init__(self, world):
        self.world = world
        self.runstop = False

    def command(self, pose: Pose, y_velocity: float) -> None:
        self.world.command(pose, y_velocity)

    def pose(self) -> Pose:
        return self.world.pose

    def runstopped(self) -> bool:
        return self.runstop

    def stop(self) -> None:
        self.world.command(self.world.pose, 0.0)

    def back_away(self, distance_m: float) -> None:
        p = self.world.pose
        self.world.command(Pose(p.y, p.z + distance_m, p.x, p.alpha, 0.0, p.beta), 0.0)

    def close(self) -> None:
        pass
