"""The ``emulated`` rig: the real drivers against wire-level emulators fed by the sim's physics.

* capacitance: :class:`~skingrip_cli.rig.capboard.CapBoardReader` (pyserial) reading a
  :class:`~skingrip_cli.emulators.capboard.CapBoardEmulator` on a pseudo-terminal that
  prints the firmware's line format with the simulated counts;
* tendon motors: :class:`~skingrip_cli.rig.dynamixel.DynamixelTendonMotors` (dynamixel-sdk,
  Protocol 2.0) talking to a :class:`~skingrip_cli.emulators.dynamixel.DynamixelBusEmulator`
  whose goal positions bend the simulated fingers and whose present positions and currents
  come back from the simulation;
* robot: :class:`~skingrip_cli.rig.stretch.StretchRobot` over the in-process
  :class:`~skingrip_cli.emulators.stretch_standin.StretchStandIn`, on the simulation's clock; the
  simulated tool's pose comes from the stand-in's joints through the limb's true frame
  (:data:`~skingrip_cli.rig.stretch.SIM_TRUE_FRAME`), the adapter works in the registered one.

The reader, motors and adapter are opened by the hardware rig's own composition
(:func:`~skingrip_cli.rig.hardware.open_driver_stack`).

The board and bus emulators run in a process of their own
(:class:`~skingrip_cli.emulators.host.DeviceHost`), as the real devices are outside the host's
process: in this one, the SDK's polling wait for a status packet held up the emulator's answer.
The world and the stand-in stay here, stepped by the trial's ticks; each tick the rig sends the
board its counts, reads the goals off the bus and sends back the present positions and currents
(three round trips on a pipe).

The board is not paced by a timer: each control tick the rig makes it print the line for the
current physics, so trials run faster than real time and still cross a real serial link.
"""

from __future__ import annotations

import time
from contextlib import ExitStack
from typing import TYPE_CHECKING

from skingrip_cli.errors import FaultError, UsageError
from skingrip_cli.interfaces import Pose
from skingrip_cli.rig.rig import Rig, closing

if TYPE_CHECKING:
    from skingrip_cli.emulators.host import DeviceHost, DeviceReport
    from skingrip_cli.emulators.stretch_standin import StretchStandIn
    from skingrip_cli.profiles import Profile
    from skingrip_cli.rig.dynamixel import DynamixelTendonMotors
    from skingrip_cli.rig.stretch import LimbFrame, StretchRobot, Wrist
    from skingrip_cli.sim.world import World

SAMPLE_WAIT_S = 0.25  # how long a tick waits for the board's line to cross the pty


class EmulatedCapacitance:
    """The real reader over the board emulator; each read sends the board this tick's counts
    from the world and makes it print them."""

    def __init__(self, host: DeviceHost, reader, profile: Profile, world: World):
        from skingrip_cli.emulators.host import RemoteDevice

        self.host = host
        self.board = RemoteDevice(host, "board")  # every host has one
        self.reader = reader
        self.world = world
        self.fault: str | None = None  # sensor-garbage or electrode-saturated drills
        self.n_electrodes = profile.n_electrodes
        self.counts_max = profile.capacitance.counts_max

    def read(self):
        """The board prints this tick's line; the real reader parses it off the pty."""
        if self.fault == "sensor-garbage":  # noise on the line and timed-out readings
            self.host.batch(("board", "send_garbage", (2,)),
                            *(("board", "timeout_reading", (i, 1)) for i in range(1, self.n_electrodes + 1)))
        counts = self.world.read_counts()
        if self.fault == "electrode-saturated":
            counts = counts.copy()
            counts[0] = self.counts_max
        self.host.emit(counts.tolist())
        deadline = time.monotonic() + SAMPLE_WAIT_S
        while True:
            sample = self.reader.read()
            if sample is not None or time.monotonic() > deadline:
                return sample
            time.sleep(0.0001)

    def close(self) -> None:
        self.reader.close()


class EmulatedRig(Rig):
    """The real drivers over the emulators, coupled to the world each tick (:meth:`advance`).

    ``host``: the process of the board and bus emulators (:class:`~skingrip_cli.emulators.host.DeviceHost`);
    ``bus``: the Dynamixel bus emulator seen from here (None for a tool without motors);
    ``standin``: the Stretch stand-in. The drills break them (:meth:`inject`); what reached the
    board and the bus is in :attr:`devices_report` once the rig is closed."""

    name = "emulated"
    capacitance: EmulatedCapacitance
    motors: DynamixelTendonMotors | None
    robot: StretchRobot
    world: World

    def __init__(self, profile: Profile, capacitance: EmulatedCapacitance, motors: DynamixelTendonMotors | None,
                 robot: StretchRobot, *, world: World, host: DeviceHost, standin: StretchStandIn, wrist: Wrist,
                 clock: _WorldClock, resources: ExitStack):
        super().__init__(profile, capacitance, motors, robot, world=world, resources=resources)
        self.host = host
        self.bus = host.device("bus")
        self.standin = standin
        self._wrist = wrist
        self._clock = clock
        self._ids = (profile.motors.ids.left, profile.motors.ids.right) if profile.motors is not None else None

    def _true_pose(self) -> Pose:
        from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, Joints, joints_to_pose

        st = self.standin.get_status()
        eoa = st["end_of_arm"]
        j = Joints(st["lift"]["pos"], st["arm"]["pos"], eoa["wrist_roll"]["pos"], eoa["wrist_yaw"]["pos"],
                   eoa["wrist_pitch"]["pos"])
        return joints_to_pose(j, self.standin.base.x, SIM_TRUE_FRAME, self._wrist, self.robot.commanded_beta)

    def advance(self, dt: float) -> None:
        """The motors' goals bend the simulated fingers, the stand-in's joints move the tool, the
        world steps, and the present positions and currents come back to the bus."""
        world, bus, ids = self.world, self.bus, self._ids
        if bus is not None and ids is not None and self.motors is not None:
            # a sync write gets no reply: an answered round trip makes sure the bus has taken
            # every packet sent so far before the physics reads its goals (the tick's own read
            # back of the motors is one, unless the tick stopped before it)
            if self.motors.write_unconfirmed:
                try:
                    self.motors.read_state()
                except FaultError:  # a motor drill: the physics goes on (the supervisor acts on it next tick)
                    time.sleep(0.002)
            world.set_motor_goals(*self.host.batch(("bus", "goal_position", (ids[0],)), ("bus", "goal_position", (ids[1],))))
        self._clock.t = world.t + dt
        self.standin.update()
        world.advance(dt, pose=self._true_pose())
        if bus is not None and ids is not None:  # present position and current come back from the physics
            st = world.motor_state()
            self.host.batch(("bus", "set_present", (ids[0], st.present_left, st.current_left_ma)),
                            ("bus", "set_present", (ids[1], st.present_right, st.current_right_ma)))

    @property
    def devices_report(self) -> DeviceReport | None:
        """What the emulated board and bus saw (the instructions received, the last goals), taken
        as they stopped when the rig closed; None while it is open."""
        return self.host.report

    def inject(self, fault: str) -> None:
        """Break the emulated device, so the fault reaches the runner through the real drivers."""
        cap = self.capacitance
        if fault == "sensor-disconnect":
            cap.board.unplug()
        elif fault == "sensor-stale":
            cap.board.set_stale(True)
        elif fault in ("sensor-garbage", "electrode-saturated"):
            cap.fault = fault
        elif fault in ("motor-no-reply", "motor-crc", "motor-overload"):
            if self.bus is None or self.profile.motors is None:
                raise UsageError(f"the {self.profile.effector} tool has no tendon motors for the {fault} drill")
            if fault == "motor-no-reply":
                self.bus.stop_answering(True, still_obey=True)
            elif fault == "motor-crc":
                self.bus.corrupt_crc(None)
            else:
                self.bus.inject_overload(self.profile.motors.ids.left)
        elif fault == "runstop":
            self.standin.press_runstop()
        else:
            raise UsageError(f"the emulated rig has no {fault!r} drill")


class _WorldClock:
    """The stand-in's time source: the simulation's clock, moved on by the rig each tick."""

    def __init__(self, t: float):
        self.t = t

    def __call__(self) -> float:
        return self.t


def open_emulated(profile: Profile, world: World, *, devices=None, frame: LimbFrame | None = None) -> EmulatedRig:
    """The emulated rig: emulators on pseudo-terminals, then the hardware rig's own driver
    composition (:func:`~skingrip_cli.rig.hardware.open_driver_stack`) on their ports, with the
    stand-in as the robot body. ``frame``: the limb's registration (None: the true frame)."""
    from skingrip_cli.emulators.capboard import CapBoardEmulator
    from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
    from skingrip_cli.emulators.host import DeviceHost
    from skingrip_cli.emulators.stretch_standin import StretchStandIn
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig.hardware import open_driver_stack
    from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, StretchRobot, Wrist, pose_to_joints

    robot_profile = load_robot_profile()
    wrist = Wrist.from_profile(robot_profile)
    with ExitStack() as resources:  # closed (last opened first) if anything fails to open
        host = DeviceHost(CapBoardEmulator.profile_kwargs(profile),
                          None if profile.motors is None else
                          {**DynamixelBusEmulator.profile_kwargs(profile.motors), "follow_goal": False})
        closing(resources, host.close)
        # the simulated limb is where it really is: its start at odometry 0, its axis on the true frame
        start = pose_to_joints(world.pose, SIM_TRUE_FRAME, wrist)
        clock = _WorldClock(world.t)
        body = StretchStandIn(clock=clock, lift_m=start.lift_m, arm_m=start.arm_m, base_x_m=world.pose.y,
                              wrist={"wrist_roll": start.wrist_roll_rad, "wrist_yaw": start.wrist_yaw_rad,
                                     "wrist_pitch": start.wrist_pitch_rad})
        stack = open_driver_stack(profile, robot_profile, capacitance_port=host.paths["board"],
                                  motor_port=host.paths.get("bus"),
                                  open_robot=lambda rp, fr: StretchRobot(body, rp, fr),
                                  frame=frame or SIM_TRUE_FRAME, resources=resources,
                                  reader_kwargs={"first_line_timeout_s": None}, motor_kwargs={"open_wait_s": 0.0})
        cap = EmulatedCapacitance(host, stack.reader, profile, world)
        assert isinstance(stack.robot, StretchRobot)  # the adapter here, over the stand-in
        return EmulatedRig(profile, cap, stack.motors, stack.robot, world=world, host=host, standin=body, wrist=wrist,
                           clock=clock, resources=resources.pop_all())
