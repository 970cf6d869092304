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

The board is not paced by a timer: each control tick the rig makes it print the line for the
current physics, so trials run faster than real time and still cross a real serial link.
"""

from __future__ import annotations

import time

from skingrip_cli.errors import FaultError

SAMPLE_WAIT_S = 0.25  # how long a tick waits for the board's line to cross the pty


class EmulatedCapacitance:
    """The real reader over the board emulator; each read makes the board print this tick's line."""

    def __init__(self, board, reader, profile):
        self.board = board
        self.reader = reader
        self.fault: str | None = None  # sensor-garbage or electrode-saturated drills
        self.n_electrodes = profile.n_electrodes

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
        self.reader.close()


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


def open_emulated(profile, world, frame=None):
    """The emulated rig: emulators on pseudo-terminals, then the hardware rig's own driver
    composition (:func:`~skingrip_cli.rig.hardware.open_driver_stack`) on their ports, with the
    stand-in as the robot body. ``frame``: the limb's registration (None: the true frame)."""
    from skingrip_cli.emulators.capboard import CapBoardEmulator
    from skingrip_cli.emulators.stretch_standin import StretchStandIn
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig.hardware import close_all, open_driver_stack
    from skingrip_cli.rig.registry import Rig
    from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, Joints, Wrist, joints_to_pose, pose_to_joints

    robot_profile = load_robot_profile()
    wrist = Wrist.from_profile(robot_profile)
    closers: list = []
    bus = None
    counts_max = profile.capacitance.counts_max
    holder: dict = {}

    def counts():
        c = world.read_counts()
        cap = holder.get("cap")
        if cap is not None and cap.fault == "electrode-saturated":
            c = c.copy()
            c[0] = counts_max
        return c

    try:
        board = CapBoardEmulator.from_profile(profile, counts, paced=False).start()
        closers.append(board.stop)
        if profile.motors is not None:
            from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator

            bus = DynamixelBusEmulator.from_profile(profile.motors, follow_goal=False).start()
            closers.append(bus.stop)
        # the simulated limb is where it really is: its start at odometry 0, its axis on the true frame
        start = pose_to_joints(world.pose, SIM_TRUE_FRAME, wrist)
        clock = {"t": world.t}
        body = StretchStandIn(clock=lambda: clock["t"], lift_m=start.lift_m, arm_m=start.arm_m, base_x_m=world.pose.y,
                              wrist={"wrist_roll": start.wrist_roll_rad, "wrist_yaw": start.wrist_yaw_rad,
                                     "wrist_pitch": start.wrist_pitch_rad})
        stack = open_driver_stack(profile, robot_profile, capacitance_port=board.path,
                                  motor_port=bus.path if bus else None, body=body,
                                  frame=frame or SIM_TRUE_FRAME, closers=closers,
                                  reader_kwargs={"first_line_timeout_s": None}, motor_kwargs={"open_wait_s": 0.0})
    except BaseException:
        close_all(closers)
        raise
    cap = EmulatedCapacitance(board, stack.reader, profile)
    holder["cap"] = cap
    motors, robot = stack.motors, stack.robot
    ids = (profile.motors.ids.left, profile.motors.ids.right) if profile.motors is not None else ()

    def true_pose():
        st = body.get_status()
        eoa = st["end_of_arm"]
        j = Joints(st["lift"]["pos"], st["arm"]["pos"], eoa["wrist_roll"]["pos"], eoa["wrist_yaw"]["pos"],
                   eoa["wrist_pitch"]["pos"])
        return joints_to_pose(j, body.base.x, SIM_TRUE_FRAME, wrist, robot.commanded_beta)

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
        world.advance(dt, pose=true_pose())
        if bus is not None:  # present position and current come back from the physics
            st = world.motor_state()
            bus.set_present(ids[0], position=st.present_left, current_ma=st.current_left_ma)
            bus.set_present(ids[1], position=st.present_right, current_ma=st.current_right_ma)

    rig = Rig("emulated", profile, cap, motors, robot, 1.0 / profile.control.rate_hz, world, _closers=closers, _step=step,
              injector=inject)
    rig.bus = bus
    rig.standin = body
    return rig
