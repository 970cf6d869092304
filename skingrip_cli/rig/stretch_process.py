"""The Stretch adapter in a process of its own: the hardware rig's robot (issue 17).

Why a process: ``stretch_body`` runs threads of its own in whatever process starts the robot
(0.7.31 ``Robot.startup``: the non-Dynamixel boards' status at 25 Hz, the wrist's and the
head's Dynamixel chains at 15 Hz, whose SDK polls the port in a loop while it waits for a
status packet, the system monitor, and an asyncio loop with its executors: about twenty
threads). In the trial's process they took the interpreter and the cores from the tick: against
the emulated bench, the capacitance line was stamped up to 2.4 ms after it was written (p99),
the tick began up to 1.7 ms after that, and the controller's and the motor goals' stages, 0.3 ms
on the emulated rig, reached 2-3 ms. Here the trial's process keeps its own threads only, and
the robot's threads have their own interpreter.

:class:`StretchProcess` starts ``python -m skingrip_cli.rig.stretch_process`` (a
:class:`~skingrip_cli.child.Child`), which makes the ``stretch_body`` robot (the only import of
it stays :func:`~skingrip_cli.rig.stretch.stretch_body_robot`), starts it and wraps it in the
same :class:`~skingrip_cli.rig.stretch.StretchRobot` adapter, and answers the adapter's methods
(:data:`CALLS`) one call per round trip. What the adapter refuses or raises (not homed, no Dex
Wrist, a beta out of range, a runstop, a joint fault) is raised here as itself, so the exit codes
are the same as in one process.

When the trial's process ends, so does the robot's:

* :meth:`StretchProcess.close` holds every joint and ends communication (the adapter's
  ``close``) and says what that left free (:attr:`StretchProcess.released`);
* if the trial's process dies (kill -9, a crash) the child sees its end of the pair close, holds
  every joint where it is in position mode (the adapter's ``stop``: an incremental base move of
  0, lift, arm and wrist ``move_to`` where they are) and exits *without* ``Robot.stop()``, which
  would let the base roll, the arm be pushed and the wrist float with the tool perhaps on the
  participant's limb: the joints stay held until the operator releases them
  (``stretch_robot_stow.py``, the runstop, or the next trial);
* a call not answered within :data:`CALL_TIMEOUT_S` raises
  :class:`~skingrip_cli.rig.stretch.RobotError` (a hardware fault, exit 1: the trial's safe stop)
  and every later call fails at once.

The child runs in a session and process group of its own, with what stretch_body starts in it:
``Robot.startup()`` forks a collision worker (robot_collision.py ``RobotCollisionMgmt.startup``, a
``multiprocessing`` process looping until ``Robot.stop()`` sets its exit event) that inherits the
boards' serial ports, locked ``exclusive`` by pyserial. A worker left behind keeps them, and the
next ``startup()`` fails with "Port ... is busy". So the group ends together: on the way out
above (``killpg`` after the hold) and, if the child itself was killed, from here
(:meth:`~skingrip_cli.child.Child.end`). Ctrl-C, Ctrl-Z and a closed terminal do not reach the
group (what they mean, a safe stop that needs the robot, is the trial's to decide), and the child
ignores SIGINT, SIGTSTP, SIGHUP and SIGTERM sent to it by number: it ends with its parent, as above.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import os
import signal
from typing import Any

from skingrip_cli.child import Child, answer, connection_from_argv, sendable
from skingrip_cli.interfaces import Pose
from skingrip_cli.rig.stretch import Joints, LimbFrame, RobotError, RobotStartError, StretchRobot, Wrist, move_and_wait, robot_taken_text

BODY = "skingrip_cli.rig.stretch:stretch_body_robot"
"""What makes the robot body in the child: ``module:callable`` (the real stretch_body robot)."""

START_TIMEOUT_S = 60.0  # stretch_body's import and Robot.startup(): a few seconds on the robot
CALL_TIMEOUT_S = 5.0  # one call answered: a command is a few round trips on the robot's USB
CLOSE_TIMEOUT_S = 15.0  # holding, then Robot.stop()

CALLS = frozenset({"command", "pose", "runstopped", "stop", "back_away", "check_betas", "check_ready", "arrived",
                   "joints", "base_position", "measured_y", "faults", "tool_name", "end_of_arm_joints",
                   "joint_range", "status_stamp", "about", "firmware"})
"""The adapter's methods the child answers (everything :class:`StretchProcess` offers)."""

IGNORED_SIGNALS = ("SIGINT", "SIGTSTP", "SIGHUP", "SIGTERM")


def plain_value(v):
    """``v`` with numpy scalars as Python numbers, through tuples, lists, dicts and dataclasses
    (Pose, Joints): a message that unpickles whatever numpy, if any, the other side has."""
    if type(v) in (str, bytes, bool, int, float, type(None)):  # exactly: numpy.float64 is a float too
        return v
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return dataclasses.replace(v, **{f.name: plain_value(getattr(v, f.name)) for f in dataclasses.fields(v) if f.init})
    if isinstance(v, dict):
        return {k: plain_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return type(v)(plain_value(x) for x in v) if type(v) in (list, tuple) else v
    item = getattr(v, "item", None)
    return item() if callable(item) else v


def plain(profile) -> dict:
    """The robot profile as plain data (its fields; a pydantic model's ``model_dump``), so the
    message needs no package on the robot's side."""
    return profile.model_dump() if hasattr(profile, "model_dump") else dict(vars(profile))


def as_profile(data: dict):
    """:func:`plain`'s data as an object with the profile's attributes (nested fields too)."""
    from types import SimpleNamespace

    return SimpleNamespace(**{k: as_profile(v) if isinstance(v, dict) else v for k, v in data.items()})


def make_body(spec: str, kwargs: dict):
    """The robot body ``spec`` (``module:callable``) makes with ``kwargs``."""
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)(**kwargs)


def _serve() -> None:
    """The child: make and start the robot behind the adapter, answer calls until the pair says
    close (close the adapter) or closes (hold, and leave it held)."""
    for name in IGNORED_SIGNALS:
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    from skingrip_cli.realtime import keep_time_in_this_process

    keep_time_in_this_process()  # a call is answered while stretch_body's threads compute
    conn = connection_from_argv()
    try:
        profile, frame, body, body_kwargs = conn.recv()
        robot = StretchRobot(make_body(body, body_kwargs), as_profile(profile), frame)
    except BaseException as exc:
        conn.send(("err", sendable(ours(exc, "start"))))
        return
    conn.send(("ok", None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the trial's process is gone: hold, and leave the joints held
            try:
                robot.stop()
            finally:  # not Robot.stop(), which would free the joints; stretch_body's own processes end too
                os.killpg(0, signal.SIGKILL)
        if msg is None:
            answer(conn, lambda: _close(robot))
            return
        name, args = msg
        answer(conn, functools.partial(_call, robot, name, args))


def ours(exc: BaseException, what: str) -> BaseException:
    """What stretch_body raised (or exited with), as the tool's own error naming the release
    and what it was doing: the operator reads one line, never stretch_body's traceback. The
    tool's own errors pass as they are. At the start, nothing has moved (exit 2)."""
    from skingrip_cli.errors import SkingripError
    from skingrip_cli.rig.stretch import _sb

    if isinstance(exc, SkingripError):
        return exc
    said = f"exited ({exc.code})" if isinstance(exc, SystemExit) else f"raised {type(exc).__name__}: {exc}"
    if what == "start":
        return RobotStartError(f"Stretch: {_sb()} {said} (start; nothing moved)")
    return RobotError(f"Stretch: {_sb()} {said} ({what})")


def _call(robot: StretchRobot, name: str, args: tuple):
    if name not in CALLS:
        raise ValueError(f"the Stretch robot's process does not answer {name!r}")
    try:
        return plain_value(getattr(robot, name)(*args))
    except BaseException as exc:
        raise ours(exc, name) from None


def _close(robot: StretchRobot) -> list[str]:
    robot.close()
    return robot.released


ROBOT_TAKEN = "Another process is already using Stretch"  # stretch_body robot.py, Robot.startup, when its lock is held


class StretchProcess:
    """The :class:`~skingrip_cli.rig.stretch.StretchRobot` adapter over ``stretch_body`` in a
    process of its own (see the module's docstring); the same methods.

    Args:
        profile: ``profiles.RobotProfile``.
        frame: where the limb is (:class:`~skingrip_cli.rig.stretch.LimbFrame`).
        body: what makes the robot body in the child (``module:callable``, :data:`BODY`).
        body_kwargs: its keyword arguments.
        python: the interpreter of the robot's process (``devices set --robot-python``; default
            this one): the robot's own, beside the stretch_body the lab keeps.
    """

    def __init__(self, profile, frame: LimbFrame | None = None, *, body: str = BODY, body_kwargs: dict | None = None,
                 call_timeout_s: float = CALL_TIMEOUT_S, python: str | None = None):
        self.profile = profile
        self.frame = frame or LimbFrame()
        self.wrist = Wrist.from_profile(profile)
        self.call_timeout_s = call_timeout_s
        self.released: list[str] = []
        """What ``Robot.stop()`` left free when the process closed the robot."""
        try:
            self._child = Child(__name__, (plain(profile), self.frame, body, body_kwargs or {}), name="the Stretch robot's process",
                                error=RobotError, start_error=RobotStartError, start_timeout_s=START_TIMEOUT_S,
                                own_group=True, python=python)
        except RobotError as exc:
            if ROBOT_TAKEN in str(exc):  # stretch_body's own advice would kill whatever holds the robot
                raise RobotStartError(robot_taken_text()) from None
            raise

    @property
    def pid(self) -> int:
        return self._child.pid

    def _call(self, name: str, *args: Any):
        return self._child.ask((name, plain_value(args)), self.call_timeout_s, name)

    def command(self, pose: Pose, y_velocity: float) -> None:
        self._call("command", pose, y_velocity)

    def pose(self) -> Pose:
        return self._call("pose")

    def runstopped(self) -> bool:
        return self._call("runstopped")

    def stop(self) -> None:
        self._call("stop")

    def back_away(self, distance_m: float) -> None:
        self._call("back_away", distance_m)

    def check_betas(self, betas, gamma_max_rad: float | None = None) -> None:
        self._call("check_betas", list(betas), gamma_max_rad)

    def check_ready(self) -> None:
        self._call("check_ready")

    def arrived(self, pose: Pose) -> bool:
        return self._call("arrived", pose)

    def move_and_wait(self, pose: Pose, y_velocity: float, *, wait=None, timeout_s: float | None = None, clock=None) -> bool:
        """:func:`~skingrip_cli.rig.stretch.move_and_wait`: each command and check a call, the
        waits here (``wait`` and ``clock`` are the rig's)."""
        return move_and_wait(self, pose, y_velocity, wait=wait, timeout_s=timeout_s, clock=clock)

    def joints(self) -> Joints:
        return self._call("joints")

    def base_position(self) -> float:
        return self._call("base_position")

    def measured_y(self) -> float:
        return self._call("measured_y")

    def faults(self) -> list[str]:
        return self._call("faults")

    def status_stamp(self) -> float:
        return self._call("status_stamp")

    def tool_name(self) -> str | None:
        return self._call("tool_name")

    def end_of_arm_joints(self) -> list[str]:
        return self._call("end_of_arm_joints")

    def joint_range(self, joint: str) -> tuple[float, float]:
        return self._call("joint_range", joint)

    def about(self) -> dict:
        return self._call("about")

    def firmware(self) -> dict:
        return self._call("firmware")

    def close(self) -> None:
        """Hold, end communication (the adapter's ``close``), end the process. Idempotent."""
        released = self._child.close(None, CLOSE_TIMEOUT_S)
        if released is not None:
            self.released = list(released)


if __name__ == "__main__":  # the child: run from the module by its name, so what it sends unpickles in the parent
    from skingrip_cli.rig.stretch_process import _serve as serve

    serve()
    os._exit(0)
