"""The ``emulated`` rig: the real drivers against wire-level emulators fed by the sim's physics.

* capacitance: :class:`~skingrip_cli.rig.capboard.CapBoardReader` (pyserial) reading a
  :class:`~skingrip_cli.rig.capboard_emulator.CapBoardEmulator` on a pseudo-terminal that
  prints the firmware's line format with the simulated counts;
* tendon motors: :class:`~skingrip_cli.rig.dynamixel.DynamixelTendonMotors` (dynamixel-sdk,
  Protocol 2.0) talking to a :class:`~skingrip_cli.rig.dynamixel_emulator.DynamixelBusEmulator`
  whose goal positions bend the simulated fingers and whose present positions and currents
  come back from the simulation;
* robot: :class:`~skingrip_cli.rig.stretch.StretchRobot` over the in-process
  :class:`~skingrip_cli.rig.stretch_standin.StretchStandIn`, on the simulation's clock.

The board is not paced by a timer: each control tick the rig makes it print the line for the
current physics, so trials run faster than real time and still cross a real serial link.
"""

from __future__ import annotations

import time

from skingrip_cli.errors import FaultError
from skingrip_cli.rig.base import Pose

CENTER_LIFT_M = 0.6  # lift height with the tool face on the limb's axis (z = 0)
CENTER_ARM_M = 0.25
SAMPLE_WAIT_S = 0.25  # how long a tick waits for the board's line to cross the pty


class EmulatedCapacitance:
    def __init__(self, profile, world):
        from skingrip_cli.rig.capboard import CapBoardReader
        from skingrip_cli.rig.capboard_emulator import CapBoardEmulator

        self.world = world
        self.counts_max = profile.capacitance.counts_max
        self.fault: str | None = None  # sensor-garbage or electrode-saturated drills
        self.board = CapBoardEmulator.from_profile(profile, self._counts, paced=False).start()
        self.reader = CapBoardReader.from_profile(profile, port=self.board.path, first_line_timeout_s=None)
        self.n_electrodes = profile.n_electrodes

    def _counts(self):
        counts = self.world.read_counts()
        if self.fault == "electrode-saturated":
            counts = counts.copy()
            counts[0] = self.counts_max
        return counts

    def read(self):
        """The board prints this tick's line; the real reader parses it off the pty."""
        if self.fault == "sensor-garbage":  # noise on the line and timed-out readings
            self.board.send_garbage(2)
            for i in range(1, self.n_electrodes + 1):
                self.board.timeout_reading(i, 1)
        self.board.emit()
        deadline = time.monotonic() + SAMPLE_WAIT_S
        while True:
            sample = self.reader.read()
            if sample is not None or time.monotonic() > deadline:
                return sample
            time.sleep(0.0001)

    def close(self) -> None:
        try:
            self.reader.close()
        finally:
            self.board.stop()


class OffsetRobot:
    """The Stretch adapter with y counted from the limb's start rather than from where the base
    stood when the rig opened."""

    def __init__(self, adapter, y0: float):
        self.adapter = adapter
        self.y0 = y0

    def command(self, pose: Pose, y_velocity: float) -> None:
        self.adapter.command(Pose(pose.y - self.y0, pose.z, pose.x, pose.alpha, pose.gamma, pose.beta), y_velocity)

    def pose(self) -> Pose:
        p = self.adapter.pose()
        return Pose(p.y + self.y0, p.z, p.x, p.alpha, p.gamma, p.beta)

    def runstopped(self) -> bool:
        return self.adapter.runstopped()

    def stop(self) -> None:
        self.adapter.stop()

    def back_away(self, distance_m: float) -> None:
        self.adapter.back_away(distance_m)

    def close(self) -> None:
        self.adapter.close()


def inject(rig, fault: str) -> None:
    """The emulated rig's drill hook (``Rig.inject``): break the emulated device, so the fault
    reaches the runner through the real drivers."""
    from skingrip_cli.errors import UsageError

    cap = rig.capacitance
    if fault == "sensor-disconnect":
        cap.board.unplug()
    elif fault == "sensor-stale":
        cap.board.set_stale(True)
    elif fault in ("sensor-garbage", "electrode-saturated"):
        cap.fault = fault
    elif fault in ("motor-no-reply", "motor-crc", "motor-overload"):
        if rig.bus is None:
            raise UsageError(f"the {rig.profile.effector} tool has no tendon motors for the {fault} drill")
        if fault == "motor-no-reply":
            rig.bus.stop_answering(True, still_obey=True)
        elif fault == "motor-crc":
            rig.bus.corrupt_crc(None)
        else:
            rig.bus.inject_overload(rig.profile.motors.ids.left)
    elif fault == "runstop":
        rig.standin.press_runstop()
    else:
        raise UsageError(f"the emulated rig has no {fault!r} drill")


def open_emulated(profile, world):
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig.registry import Rig
    from skingrip_cli.rig.stretch import LimbFrame, StretchRobot, pose_to_joints
    from skingrip_cli.rig.stretch_standin import StretchStandIn

    closers = []
    try:
        cap = EmulatedCapacitance(profile, world)
        closers.append(cap.close)
        bus = motors = None
        if profile.motors is not None:
            from skingrip_cli.rig.dynamixel import DynamixelTendonMotors
            from skingrip_cli.rig.dynamixel_emulator import DynamixelBusEmulator

            bus = DynamixelBusEmulator.from_profile(profile.motors, follow_goal=False).start()
            closers.append(bus.stop)
            motors = DynamixelTendonMotors.from_profile(profile.motors, port=bus.path, open_wait_s=0.0)
            closers.append(motors.close)
        frame = LimbFrame(center_lift_m=CENTER_LIFT_M, center_arm_m=CENTER_ARM_M, radius_m=0.0)
        start = pose_to_joints(world.pose, frame)
        clock = {"t": world.t}
        body = StretchStandIn(clock=lambda: clock["t"], lift_m=start.lift_m, arm_m=start.arm_m,
                              wrist={"wrist_roll": start.wrist_roll_rad, "wrist_yaw": start.wrist_yaw_rad,
                                     "wrist_pitch": start.wrist_pitch_rad})
        robot = OffsetRobot(StretchRobot(body, load_robot_profile(), frame), world.pose.y)
        closers.append(robot.close)
    except BaseException:
        for c in reversed(closers):
            try:
                c()
            except Exception:
                pass
        raise

    ids = (profile.motors.ids.left, profile.motors.ids.right) if profile.motors is not None else ()

    def step(dt: float) -> None:
        if bus is not None:  # the motors' goals bend the simulated fingers
            # a sync write gets no reply: one round trip makes sure the bus has taken every
            # packet sent so far before the physics reads its goals
            try:
                motors.read_state()
            except FaultError:  # a motor drill: the physics goes on (the supervisor acts on it next tick)
                time.sleep(0.002)
            world.set_motor_goals(bus.goal_position(ids[0]), bus.goal_position(ids[1]))
        clock["t"] = world.t + dt
        body.update()
        world.advance(dt, pose=robot.pose())
        if bus is not None:  # present position and current come back from the physics
            st = world.motor_state()
            bus.set_present(ids[0], position=st.present_left, current_ma=st.current_left_ma)
            bus.set_present(ids[1], position=st.present_right, current_ma=st.current_right_ma)

    rig = Rig("emulated", profile, cap, motors, robot, 1.0 / profile.control.rate_hz, world, _closers=closers, _step=step,
              injector=inject)
    rig.bus = bus
    rig.standin = body
    return rig
