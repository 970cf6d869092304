"""The ``hardware`` rig, and the driver composition it shares with the ``emulated`` rig.

:func:`open_driver_stack` builds the three real drivers from a device configuration: the
capacitance reader (:class:`~skingrip_cli.rig.capboard.CapBoardReader`, pyserial), the tendon
motors (:class:`~skingrip_cli.rig.dynamixel.DynamixelTendonMotors`, dynamixel-sdk) and the
Stretch adapter (:class:`~skingrip_cli.rig.stretch.StretchRobot`) over a robot body. The
hardware rig takes the ports from the study's devices (``skingrip devices set``) and runs the
adapter over the real ``stretch_body`` in a process of its own
(:class:`~skingrip_cli.rig.stretch_process.StretchProcess`, so stretch_body's threads stay out of
the tick's process); the emulated rig takes both from its emulators, the adapter over the
in-process stand-in. So
every emulated trial also runs this composition.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

from skingrip_cli.errors import FaultError, SkingripError, UsageError
from skingrip_cli.rig.rig import Rig, closing

if TYPE_CHECKING:
    from skingrip_cli.profiles import Profile, RobotProfile
    from skingrip_cli.rig.capboard import CapBoardReader
    from skingrip_cli.rig.dynamixel import DynamixelTendonMotors
    from skingrip_cli.rig.stretch import LimbFrame, StretchRobot
    from skingrip_cli.rig.stretch_process import StretchProcess
    from skingrip_cli.study.devices import DeviceConfig


IDENTIFY_TIMEOUT_S = 4.0
"""How long a board has to answer the identity query (a Nano the port's opening reset boots in
1-2 s, and its banner then comes by itself)."""


@dataclass
class DriverStack:
    reader: CapBoardReader
    motors: DynamixelTendonMotors | None
    robot: StretchRobot | StretchProcess


def open_driver_stack(profile: Profile, robot_profile: RobotProfile, *, capacitance_port: str, motor_port: str | None,
                      open_robot: Callable[[RobotProfile, LimbFrame], StretchRobot | StretchProcess], frame: LimbFrame,
                      resources: ExitStack, reader_kwargs: dict | None = None,
                      motor_kwargs: dict | None = None, identify: bool = False) -> DriverStack:
    """Open the reader, the motors and the robot adapter (``open_robot(robot_profile, frame)``)
    in that order, each one's ``close`` joining ``resources`` as soon as it is open (the caller
    closes them, last opened first, whatever failed). ``identify``: before anything else opens,
    the board must say it is the board and firmware the profile expects (else
    :class:`UsageError`, with :func:`~skingrip_cli.rig.capboard.identity_problem`'s sentence)."""
    from skingrip_cli.rig.capboard import CapBoardReader, identity_problem

    kwargs = dict(reader_kwargs or {})
    if identify:  # the banner first: a board with other electrodes prints no line the reader accepts
        kwargs["first_line_timeout_s"] = None
    reader = CapBoardReader.from_profile(profile, port=capacitance_port, **kwargs)
    closing(resources, reader.close)
    if identify:
        problem = identity_problem(reader.identify(IDENTIFY_TIMEOUT_S), board=profile.capacitance.board,
                                   n_electrodes=profile.n_electrodes, effector=profile.effector,
                                   heard=reader.heard())
        if problem:
            raise UsageError(f"the {profile.effector} tool's capacitance board on {capacitance_port}: {problem}")
        reader.wait_first(IDENTIFY_TIMEOUT_S)
    motors = None
    if profile.motors is not None:
        from skingrip_cli.rig.dynamixel import DynamixelTendonMotors

        if not motor_port:
            raise UsageError(f"the {profile.effector} tool needs its tendon motors' port: "
                             f"skingrip devices set --effector {profile.effector} --motor-port PORT")
        motors = DynamixelTendonMotors.from_profile(profile.motors, port=motor_port, **(motor_kwargs or {}))
        closing(resources, motors.close)
    robot = open_robot(robot_profile, frame)
    closing(resources, robot.close)
    return DriverStack(reader, motors, robot)


class HardwareRig(Rig):
    """The study's boards, motors and robot: physics happens by itself, so :meth:`advance` waits
    for the next tick (the board's next line, or the wall clock); a loop's start arms the tendon
    motors' Bus Watchdog; no fault drills."""

    name = "hardware"
    self_paced = True
    motors: DynamixelTendonMotors | None
    capacitance: CapBoardReader

    def __init__(self, profile: Profile, stack: DriverStack, resources: ExitStack):
        super().__init__(profile, stack.reader, stack.motors, stack.robot, resources=resources)
        self._next_t: float | None = None
        # a board printing at the control rate clocks the loop (within 1 %)
        self._board_clocked = abs(profile.capacitance.rate_hz - profile.control.rate_hz) <= 0.01 * profile.control.rate_hz

    def start_loop(self) -> None:
        """A control loop starts ticking now: the tendon motors' Bus Watchdog is armed (a few
        missed ticks and they stop by themselves, if this process dies or hangs); the driver
        disarms it when it closes."""
        if self.motors is not None:
            from skingrip_cli.rig.dynamixel import watchdog_timeout_for_rate

            self.motors.arm_watchdog(watchdog_timeout_for_rate(1.0 / self.dt))

    @contextmanager
    def ticking(self) -> Iterator[bool]:
        """When the board's lines clock the loop, its ticks' thread is the one each line wakes,
        and it takes a core at once and keeps it through the tick, instead of queueing behind
        the robot's process and whatever else runs: it reads the board's port itself
        (:meth:`CapBoardReader.read_in_caller`) at real-time priority where the system lets it
        (:func:`~skingrip_cli.realtime.priority`; yields whether it got it). A tick waits in the
        kernel (for the line, for the motors' sync read in ``poll``, for the robot's answer);
        the Dynamixel SDK's own polling reads (the loop's start, the safe stop) run outside, at
        ordinary priority."""
        if not self._board_clocked:
            yield False
            return
        from skingrip_cli.realtime import priority

        with self.capacitance.read_in_caller(), priority() as raised:
            yield raised

    def advance(self, dt: float) -> None:
        """Wait for the next tick, ``dt`` after the previous call.

        When the board prints at the control rate its line clocks the loop: the tick starts as
        the line arrives, so the controller acts on a sample a moment old rather than one up to a
        period old. A line is taken from half a period after the previous tick on; if none comes
        by half a period past the deadline (a silent board), the tick goes ahead without one (the
        supervisor counts stale ticks). Otherwise (or when no line clocks it) the tick is paced
        to the deadline, so a slow tick does not make the next one late; more than a period late,
        counting starts again from now."""
        now = time.monotonic()
        deadline = now + dt if self._next_t is None else self._next_t + dt
        if deadline < now:
            deadline = now
        if self._board_clocked and self._next_t is not None:
            earliest = self._next_t + 0.5 * dt
            if earliest > now:
                time.sleep(earliest - now)
            if self.capacitance.wait_new(deadline + 0.5 * dt - time.monotonic()):
                self._next_t = time.monotonic()
                return
        now = time.monotonic()
        if deadline > now:
            time.sleep(deadline - now)
        self._next_t = deadline


def open_hardware(profile: Profile, world=None, *, devices: DeviceConfig | None = None,
                  frame: LimbFrame | None = None) -> HardwareRig:
    """The real boards, motors and Stretch for ``profile``'s tool.

    ``devices``: the study's :class:`~skingrip_cli.study.devices.DeviceConfig` for the effector;
    ``frame``: the limb's registration as a :class:`~skingrip_cli.rig.stretch.LimbFrame`.
    Refuses (exit 2, nothing moved) without either."""
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig.stretch_process import StretchProcess

    if devices is None:
        raise UsageError(f"the hardware rig needs the {profile.effector} tool's ports: "
                         f"skingrip devices set --effector {profile.effector} --capacitance-port PORT"
                         + (" --motor-port PORT" if profile.motors is not None else ""))
    if frame is None:
        raise UsageError("the hardware rig needs to know where the limb is: skingrip register --participant ID --limb LIMB")
    try:
        with ExitStack() as resources:  # closed (last opened first) if anything fails to open
            stack = open_driver_stack(profile, load_robot_profile(), capacitance_port=devices.capacitance_port,
                                      motor_port=devices.motor_port, frame=frame,
                                      open_robot=functools.partial(StretchProcess, python=devices.robot_python),
                                      resources=resources, identify=True)
            return HardwareRig(profile, stack, resources.pop_all())
    except SkingripError as exc:
        from skingrip_cli.rig.stretch import RobotConfigError, RobotStartError

        if isinstance(exc, (RobotStartError, RobotConfigError)):  # the robot's own: its message says what to do
            hint = "; nothing was recorded" if "nothing moved" in str(exc) else "; nothing moved and nothing was recorded"
        else:
            hint = (f"; nothing moved and nothing was recorded. Check the {profile.effector} tool's ports "
                    "(skingrip devices show) and run skingrip doctor")
        raise (UsageError if exc.exit_code == 2 else FaultError)(f"{exc}{hint}") from None
