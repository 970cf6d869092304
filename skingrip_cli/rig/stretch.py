"""The Stretch RE1 as a :class:`~skingrip_cli.interfaces.Robot`: an adapter over ``stretch_body``.

:class:`StretchRobot` drives any object with the method names and signatures of
``stretch_body.robot.Robot`` (0.7.x; RE1 robots also run 0.4-0.6): ``startup()``, ``stop()``,
``push_command()``, ``get_status()``, ``base.translate_by(x_m, v_m=None, a_m=None)``,
``lift.move_to(x_m, v_m=None, a_m=None)``, ``arm.move_to(...)``,
``end_of_arm.move_to(joint, x_r, v_r=None, a_r=None)`` and the ``status`` dictionary. The real
one comes from :func:`hardware_robot`, the only place ``stretch_body`` is imported;
:mod:`skingrip_cli.emulators.stretch_standin` is an in-process stand-in that reproduces the behaviours
below, and ``skingrip emulate --robot stretch-re1`` serves emulated boards to the real package.

Pose -> joints (:func:`pose_to_joints`). The limb lies along the base's direction of travel:

* ``y`` (along the limb) -> base translation (the wheels' positions, behaviour 10);
* the tool's position around the limb (``beta``: the angle from the top, ``z``: height above
  the limb's axis, ``x``: lateral) -> lift and arm, which carry the wrist; the wrist pitch axis
  lies parallel to the limb when wrist yaw is 0 (Hello Robot's Dex Wrist);
* the tool's turn about the limb's direction (``beta + gamma``) -> ``wrist_pitch``, in
  stretch_body's convention: pitch 0 points the tool horizontally, -pi/2 straight down (the
  Dex Wrist's pitch reaches about [-1.571, +0.451] rad: ``range_t`` [730, 2048] about
  ``zero_t`` 1024 with the encoder polarity flipped, robot_params_RE1V0.py ``wrist_pitch``).
  ``beta > 0`` turns the tool toward the robot (pitch above -pi/2); ``beta < 0`` reaches the
  far side of the limb with the wrist yawed back by ``far_side_yaw_rad`` (pi), since pitch
  cannot go below -pi/2;
* ``alpha`` (yaw about the approach axis) -> ``wrist_roll``, which turns about the tool's
  pointing direction.

The wrist (what lift and arm place) sits ``tool_length_m`` behind the contact face along the
tool's pointing direction. Every planned beta is checked against the joints' ranges read from
the robot's own parameters before anything moves (:meth:`StretchRobot.check_betas`), because
stretch_body clips out-of-range wrist targets silently
(dynamixel_hello_XL430.py ``DynamixelHelloXL430.move_to``: ``t_des`` clipped to ``range_t``).

Releases: stretch_body 0.5, 0.6 and 0.7 (:mod:`skingrip_cli.stretch_facts` says what differs
between them, from their sdists; tests/test_stretch_adapter.py runs 0.5.7, 0.6.8 and 0.7.31 against
the emulated boards); 0.4 is refused before it is imported. A ``startup()`` that returns False is
explained from what stretch_body read: boards whose firmware the release does not speak, boards
that did not answer, or the robot held by another process; whatever stretch_body raises or
exits with becomes one :class:`RobotError` naming the release.

stretch_body behaviours this adapter relies on (0.7.31, checked against its source; where 0.5-0.6
differ, said so):

1. The steppers' incremental mode (``base.translate_by`` -> ``Stepper.set_command(mode=
   MODE_POS_TRAJ_INCR)``) moves to the *measured* position plus the increment, not the previous
   target plus it: the adapter sends ``target - measured`` each tick, at most
   ``base_step_max_m`` (1 cm), so a process that dies leaves at most one increment to run, and
   stops with :class:`RobotFault` if the base lags its target by more than
   ``base_tracking_error_max_m``.
2. ``wrist_pitch``/``wrist_roll`` exist only with the Dex Wrist (``tool_stretch_dex_wrist``,
   from stretch_body 0.7; before that from stretch_tool_share); a standard RE1 has
   ``wrist_yaw`` only: refused at start (:class:`RobotConfigError`, exit 2).
3. Wrist ranges from the robot's parameters (``range_t``/``zero_t``/``flip_encoder_polarity``).
4. ``Robot.startup()`` installs SIGINT/SIGTERM handlers that raise ``ThreadServiceExit``
   (robot.py ``Robot.startup``, hello_utils.py ``thread_service_shutdown``): the adapter puts
   the previous handlers back, so Ctrl-C stays the operator's safe stop; a
   ``ThreadServiceExit`` that escapes anyway is treated as Ctrl-C.
5. ``Robot.stop()`` and velocity mode leave the base free to roll and the arm and wrist
   floating: :meth:`StretchRobot.stop` holds every joint in position mode instead (an
   incremental move of 0, lift/arm/wrist ``move_to`` where they are), and :meth:`close` says
   what ``body.stop()`` leaves free (:attr:`StretchRobot.released`; before 0.7 the wrist pitch
   keeps its torque, :data:`RELEASED_ON_STOP_BEFORE_07`).
6. Guarded-contact events latch until the next command. A lift/arm guarded event is the
   contact a trial seeks (the tool meeting the skin): noted, not a fault; a wheel guarded event
   (the base pushed against something) and every safety event are faults.
7. Commands sent while runstopped are dropped, not replayed: nothing is sent while the runstop
   is pressed; backing away afterwards is the operator's decision, after release.
8. Motion waits (:meth:`StretchRobot.move_and_wait`) use the profile's tolerances and timeout.
9. A missing dependency of stretch_body is named; ``is_homed`` (0.7) falls back to
   ``is_calibrated`` (0.4-0.6), and a robot that answers neither is refused, not assumed homed.
10. ``status['base']['x']`` is odometry integrated from the wheels since *this process's*
    ``startup()`` (base.py ``Base.pull_status``: ``first_step`` sets x to 0), so it means nothing
    to the next process. Where the base is along the limb comes from the wheel steppers'
    positions instead, which their boards keep until power-off: the mean of
    ``status['base']['left_wheel']['pos']`` and ``['right_wheel']['pos']`` through
    ``base.motor_rad_to_translate`` (straight travel only, which is all the study drives).
11. Each Dynamixel servo of the end of arm and the head opens a port of its own at startup
    (dynamixel_hello_XL430.py: its ``DynamixelXL430`` is made with the chain's
    ``port_handler``, still None then, so ``DynamixelXL430.create_port_handler`` opens one), and
    ``Robot.stop()`` leaves those open (dynamixel_X_chain.py ``stop``: each servo's
    ``stop(close_port=False)``, then only the chain's own port is closed): six ports, 42 file
    descriptors with pyserial's pipes, per robot started, so a session of trials would run out of
    ``select``'s 1024. :meth:`StretchRobot.close` closes the servos' ports after ``stop()``
    (:func:`close_servo_ports`).
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.dynamixel_facts import HARDWARE_ERROR_BITS
from skingrip_cli.errors import FaultError, UsageError
from skingrip_cli.interfaces import Pose


class RobotError(FaultError):
    """The robot failed or refused (exit 1)."""


class RobotStartError(RobotError):
    """The robot did not start (stretch_body raised, exited, returned False or did not answer
    in ``Robot()`` or ``startup()``; a board silent; the robot held by another program): nothing
    moved; exit 2 with what to do."""

    exit_code = 2


class StretchUnavailable(RobotStartError):
    """stretch_body cannot be used on this machine (not installed, no fleet configuration)."""


class RobotConfigError(UsageError):
    """The robot is not set up for this tool or plan (missing Dex Wrist, a beta its wrist
    cannot reach, not homed): nothing moved; exit 2 with the fix."""


class RobotRunstopped(RobotError):
    """The runstop is pressed."""


class RobotFault(RobotError):
    """A joint reports a fault (stepper safety/guarded event, wrist Dynamixel hardware error)."""


@dataclass(frozen=True)
class LimbFrame:
    """Where the limb is, in robot joint coordinates (from the limb's registration).

    ``center_lift_m``/``center_arm_m``: lift height and arm extension that put the tool's
    contact face on the limb's axis with the tool pointing down; ``radius_m``: nominal limb
    radius added to z; ``y_sign``: +1 if driving the base forward moves along the limb from its
    start (wrist/ankle), -1 if backward; ``base_x0_m``: base position (behaviour 10) at the limb's start (None:
    where the base stands when the adapter starts); ``direction_rad``: the limb's angle from the
    base's direction of travel (positive toward larger arm extension), followed with the arm.
    """

    center_lift_m: float = 0.7
    center_arm_m: float = 0.25
    radius_m: float = 0.0
    y_sign: int = 1
    base_x0_m: float | None = None
    direction_rad: float = 0.0


@dataclass(frozen=True)
class Wrist:
    """The wrist's geometry (robot profile): see the module docstring."""

    pitch_down_rad: float = -math.pi / 2
    far_side_yaw_rad: float = math.pi
    tool_length_m: float = 0.10

    @classmethod
    def from_profile(cls, profile) -> "Wrist":
        return cls(profile.pitch_down_rad, profile.far_side_yaw_rad, profile.tool_length_m)


@dataclass(frozen=True)
class Joints:
    lift_m: float
    arm_m: float
    wrist_roll_rad: float
    wrist_yaw_rad: float
    wrist_pitch_rad: float


def _side(beta: float) -> int:
    """+1: the tool reaches the limb from the robot's side (yaw 0); -1: from the far side."""
    return 1 if beta >= 0 else -1


def wrist_pitch_for(beta: float, gamma: float, wrist: Wrist) -> tuple[float, float]:
    """(wrist_yaw, wrist_pitch) that point the tool at the limb's axis from angle ``beta``,
    turned by ``gamma``."""
    s = _side(beta)
    yaw = 0.0 if s > 0 else wrist.far_side_yaw_rad
    return yaw, wrist.pitch_down_rad + s * (beta + gamma)


def pose_to_joints(pose: Pose, frame: LimbFrame, wrist: Wrist = Wrist()) -> Joints:
    """Joint targets for a tool pose (y is the base's; see the module docstring).

    Around the limb (arm, lift): the contact face sits at ``(radius + z)`` from the axis at angle
    ``beta`` from the top (beta > 0 toward the robot, smaller arm extension), shifted ``x``
    along the tangent; the wrist sits ``tool_length_m`` further out along the tool's direction
    ``beta + gamma``."""
    r = frame.radius_m + pose.z
    b, phi = pose.beta, pose.beta + pose.gamma
    face_arm = -r * math.sin(b) + pose.x * math.cos(b)
    face_lift = r * math.cos(b) + pose.x * math.sin(b)
    L = wrist.tool_length_m
    yaw, pitch = wrist_pitch_for(pose.beta, pose.gamma, wrist)
    return Joints(
        lift_m=frame.center_lift_m + face_lift + L * math.cos(phi),
        arm_m=frame.center_arm_m + face_arm - L * math.sin(phi) + pose.y * math.tan(frame.direction_rad),
        wrist_roll_rad=pose.alpha,
        wrist_yaw_rad=yaw,
        wrist_pitch_rad=pitch,
    )


def joints_to_pose(j: Joints, y: float, frame: LimbFrame, wrist: Wrist = Wrist(), beta: float | None = None) -> Pose:
    """The tool pose the joints put it in: the inverse of :func:`pose_to_joints`.

    Around the limb the tool has three degrees of freedom (where its face is, in the plane
    across the limb, and which way it points) and the pose four (beta, z, x, gamma): ``beta``,
    the orbit angle the trajectory sets (the paper does not sense it), resolves that. Given
    (the angle last commanded), z and x are the face's radial and tangential offsets at that
    angle and gamma the rest of the wrist's turn; without it, beta is the face's own angle from
    the top (x = 0), the same placement of the tool."""
    s = 1 if math.cos(j.wrist_yaw_rad) >= math.cos(j.wrist_yaw_rad - wrist.far_side_yaw_rad) else -1
    phi = s * (j.wrist_pitch_rad - wrist.pitch_down_rad)
    L = wrist.tool_length_m
    da = j.arm_m - frame.center_arm_m - y * math.tan(frame.direction_rad) + L * math.sin(phi)
    dl = j.lift_m - frame.center_lift_m - L * math.cos(phi)
    if beta is None:
        beta = math.atan2(-da, dl)
    sb, cb = math.sin(beta), math.cos(beta)
    r = -da * sb + dl * cb  # along u(beta), away from the axis
    x = da * cb + dl * sb  # along the tangent t(beta)
    return Pose(y=y, z=r - frame.radius_m, x=x, alpha=j.wrist_roll_rad, gamma=phi - beta, beta=beta)


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


GUARDED_IS_CONTACT = ("lift", "arm")
WRIST_SAME_GOAL_RAD = 1e-4  # a wrist goal within this of the one last sent is the same goal
"""Steppers whose guarded-contact event is the skin contact a trial seeks (behaviour 6)."""


def _restore_handlers(saved: dict) -> None:
    for sig, handler in saved.items():
        try:
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        except (ValueError, OSError):  # not the main thread
            pass


def _saved_handlers() -> dict:
    out = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            out[sig] = signal.getsignal(sig)
        except (ValueError, OSError):
            pass
    return out


class StretchRobot:
    """:class:`~skingrip_cli.interfaces.Robot` over a ``stretch_body.robot.Robot``-like ``body``.

    Args:
        body: the robot object (real or stand-in), not yet started.
        profile: ``profiles.RobotProfile`` (ranges, speeds, wrist geometry, tolerances).
        frame: where the limb is (:class:`LimbFrame`).
        startup: call ``body.startup()`` now (raises :class:`RobotError` if it returns False),
            keeping the process's own SIGINT/SIGTERM handlers.
    """

    def __init__(self, body, profile, frame: LimbFrame | None = None, *, startup: bool = True):
        self.body = body
        self.profile = profile
        self.frame = frame or LimbFrame()
        self.wrist = Wrist.from_profile(profile)
        self.wrist_joints = tuple(profile.wrist_joints)
        self.notes: list[str] = []
        """Things the adapter did that the caller did not ask for exactly (clipping), newest last."""
        self.clipped: set[str] = set()
        self.contacts: list[str] = []
        """Guarded-contact events seen on the lift/arm (skin contact, not faults), newest last."""
        self.released: list[str] = []
        """What ``body.stop()`` left free when the adapter closed (behaviour 5)."""
        self._closed = False
        if startup:
            self._check_contact_params()
            self._check_ports_free()
            saved = _saved_handlers()
            try:
                with _words_of_stretch_body() as words:
                    ok = body.startup()
            except (Exception, SystemExit) as exc:  # 0.4-0.5 raise from a busy or silent port (SerialException, IndexError)
                self._stop_quietly()
                said = f"exited ({exc.code})" if isinstance(exc, SystemExit) else f"{type(exc).__name__}: {exc}"
                raise RobotStartError(f"Stretch: {_sb()} startup() failed: {said}{words.text()} (nothing moved)") from None
            finally:
                _restore_handlers(saved)
            if ok is False:
                why = self._refused_boards()
                silent = self._silent_boards()
                self._stop_quietly()
                if why:
                    raise RobotConfigError(f"Stretch: {_sb()} startup() failed: {why}")
                if silent and len(silent) < len(self._boards()):
                    raise RobotStartError(f"Stretch: {_sb()} startup() failed: these boards did not answer: "
                                          f"{', '.join(silent)} (check their USB cables and the hub's power; ls /dev/hello-* "
                                          "lists the boards the robot's computer sees; nothing moved)")
                if robot_lock_holder():  # 0.7: startup() returns False when another process holds its lock
                    raise RobotStartError(robot_taken_text())
                raise RobotStartError(f"Stretch: {_sb()} startup() failed{words.text()}: another program may be using "
                                      "the robot (stretch_body lets one process at a time hold it: end that skingrip "
                                      "command, stretch_body tool or ROS node), or the robot is off or its USB hub "
                                      "unplugged (nothing moved)")
        try:
            self._check_homed()
            self._check_tool()
        except BaseException:
            if startup:
                self._end()
            raise
        self._y0 = self.base_position() if self.frame.base_x0_m is None else self.frame.base_x0_m
        self._last_target_y: float | None = None
        self._wrist_sent: dict[str, float] = {}  # each wrist joint's goal last sent
        self.commanded_beta: float = 0.0
        """The orbit angle beta last sent; 0 (over the top of the limb, where registration,
        calibration and every trial begin) before the first command."""
        self._pitch_range = self.joint_range("wrist_pitch") if "wrist_pitch" in self.wrist_joints else (-math.inf, math.inf)

    # -------------------------------------------------------------- checks at start

    def _check_contact_params(self) -> None:
        """Parameters from before stretch_body 0.4's contact model make every release since
        ``sys.exit(1)`` at the lift's, arm's or base's first move (hello_utils.py
        ``check_deprecated_contact_model_prismatic_joint`` / ``_base``): refused here, before
        anything moves."""
        old = self.unmigrated_contact_params()
        if old:
            raise RobotConfigError(f"Stretch: the robot's contact parameters are from before stretch_body 0.4 "
                                   f"({'; '.join(f'{j}: {k}' for j, k in old.items())}); {_sb()} would exit at the "
                                   "first move with them. Run RE1_migrate_contacts.py on the robot (nothing moved)")

    def unmigrated_contact_params(self) -> dict[str, str]:
        """Joint -> its parameters of the old contact model (empty: migrated)."""
        old = {}
        for joint in ("lift", "arm", "base"):
            params = getattr(getattr(self.body, joint, None), "params", None)
            if isinstance(params, dict):
                keys = [k for k in DEPRECATED_CONTACT_PARAMS if k in params]
                if keys:
                    old[joint] = ", ".join(keys)
        return old

    def board_ports(self) -> dict[str, str]:
        """Each board's serial port as stretch_body will open it (``usb`` of a stepper, the
        ``usb_name`` parameter of the pimu and wacc)."""
        ports = {}
        for name, (_, dev) in self._boards().items():
            params = getattr(dev, "params", None)
            port = getattr(dev, "usb", None) or (params.get("usb_name") if isinstance(params, dict) else None)
            if isinstance(port, str):
                ports[name] = port
        return ports

    def _check_ports_free(self) -> None:
        """Another process with the boards' ports: stretch_body's transport locks each port
        (``flock``, transport.py ``TransportConnection.startup``) in every release, but only 0.6
        and 0.7 keep a robot lock that names the process; 0.5's second ``startup()`` just finds
        the ports busy. The holder is named from the kernel's lock table, for any release."""
        held = port_holders(self.board_ports().values())
        if held:
            raise RobotStartError(taken_text(process_text(next(iter(held.values()))),
                                             f"it holds the robot's boards ({', '.join(sorted(held))}). "))

    def _check_homed(self) -> None:
        for name in ("is_homed", "is_calibrated"):  # is_homed from 0.7; is_calibrated in 0.4-0.6
            fn = getattr(self.body, name, None)
            if callable(fn):
                if not fn():
                    raise RobotConfigError("Stretch is not homed: run stretch_robot_home.py first (nothing moved)")
                return
        raise RobotConfigError("Stretch: this stretch_body answers neither is_homed() nor is_calibrated(), so the "
                               "tool cannot tell whether the robot is homed; update stretch_body (0.4 or newer)")

    def end_of_arm_joints(self) -> list[str]:
        eoa = getattr(self.body, "end_of_arm", None)
        joints = getattr(eoa, "joints", None)
        if joints is None:
            joints = list(getattr(eoa, "motors", {}) or {})
        return list(joints)

    def tool_name(self) -> str | None:
        params = getattr(self.body, "params", None)
        if isinstance(params, dict):
            return params.get("tool")
        return None

    def _boards(self) -> dict:
        """The robot's own boards as stretch_body holds them: name -> (kind, device)."""
        b = self.body
        found = {"hello-pimu": ("pimu", getattr(b, "pimu", None)), "hello-wacc": ("wacc", getattr(b, "wacc", None)),
                 "hello-motor-lift": ("stepper", getattr(getattr(b, "lift", None), "motor", None)),
                 "hello-motor-arm": ("stepper", getattr(getattr(b, "arm", None), "motor", None)),
                 "hello-motor-left-wheel": ("stepper", getattr(getattr(b, "base", None), "left_wheel", None)),
                 "hello-motor-right-wheel": ("stepper", getattr(getattr(b, "base", None), "right_wheel", None))}
        return {name: kd for name, kd in found.items() if kd[1] is not None}

    def firmware(self) -> dict[str, str | None]:
        """Each board's firmware string as it answered at startup (``board_info``; None: it did not)."""
        out = {}
        for name, (_, dev) in self._boards().items():
            info = getattr(dev, "board_info", None)
            out[name] = (info.get("firmware_version") or None) if isinstance(info, dict) else None
        return out

    def _refused_boards(self) -> str | None:
        """Which boards this stretch_body disabled for their firmware's protocol, in words."""
        from skingrip_cli.stretch_facts import firmware_refusal, installed_version, parse_version

        try:
            version = parse_version(installed_version() or "")
        except ValueError:
            return None
        firmware = self.firmware()
        return firmware_refusal(version, {name: (kind, firmware.get(name)) for name, (kind, _) in self._boards().items()})

    def _silent_boards(self) -> list[str]:
        """The boards stretch_body could not open or get an answer from at startup (``hw_valid``)."""
        return [name for name, (_, dev) in self._boards().items() if getattr(dev, "hw_valid", True) is False]

    def about(self) -> dict:
        """What this robot runs, as read here: stretch_body's version and where it was imported
        from, the interpreter, each board's firmware, the end-of-arm tool and its joints, whether
        the parameters are in the layout this release reads (``migrated``: the two parameter
        files of 0.3 on, checked before import; no parameter of the old contact model), and who
        holds stretch_body's lock (from 0.6; no other process holds the boards' ports, or the
        start would have refused)."""
        import platform
        import sys

        from skingrip_cli.stretch_facts import installed_version

        module = sys.modules.get("stretch_body")
        return {"stretch_body": installed_version(), "stretch_body_path": os.path.dirname(getattr(module, "__file__", "") or "") or None,
                "python": sys.executable, "python_version": platform.python_version(), "firmware": self.firmware(),
                "tool": self.tool_name(), "joints": self.end_of_arm_joints(),
                "migrated": not self.unmigrated_contact_params(), "pid": os.getpid(),
                "lock_file": next((f for f in PID_FILES if _pid_in(f) == os.getpid()), None)}

    def _stop_quietly(self) -> None:
        """``body.stop()`` after a start that failed: 0.5-0.6 raise AttributeError from a
        ``stop()`` whose ``startup()`` never started its threads (robot.py ``Robot.stop``)."""
        try:
            self.body.stop()
        except Exception:
            pass

    def _check_tool(self) -> None:
        have = self.end_of_arm_joints()
        missing = [j for j in self.wrist_joints if j not in have]
        if missing:
            tool = self.tool_name()
            raise RobotConfigError(
                f"Stretch end of arm ({tool or 'tool unknown'}; joints: {', '.join(have) or 'none'}) has no "
                f"{', '.join(missing)}: the tool mount needs Hello Robot's Dex Wrist ({self.profile.end_of_arm_tool}). "
                "Fit the Dex Wrist and set robot.tool: tool_stretch_dex_wrist in the robot's stretch_user_params.yaml "
                "(stretch_body 0.7 or newer; before 0.7 it came from hello-robot-stretch-tool-share), then run "
                "`skingrip doctor`"
            )

    def joint_range(self, joint: str) -> tuple[float, float]:
        """The wrist joint's range in radians from the robot's own parameters (``range_t``,
        ``zero_t``, polarity through the motor's ``ticks_to_world_rad``)."""
        motor = self.body.end_of_arm.motors[joint]
        lo_t, hi_t = motor.params["range_t"]
        a, b = motor.ticks_to_world_rad(lo_t), motor.ticks_to_world_rad(hi_t)
        return (min(a, b), max(a, b))

    def check_betas(self, betas, gamma_max_rad: float | None = None) -> None:
        """Refuse (:class:`RobotConfigError`, nothing moved) a plan whose beta, turned by up to
        +-``gamma_max_rad``, needs a wrist pitch or yaw outside the joints' ranges."""
        gamma_max_rad = self.profile.gamma_max_rad if gamma_max_rad is None else gamma_max_rad
        lo, hi = self.joint_range("wrist_pitch")
        ylo, yhi = self.joint_range("wrist_yaw") if "wrist_yaw" in self.end_of_arm_joints() else (-math.inf, math.inf)
        for beta in betas:
            for g in (-gamma_max_rad, 0.0, gamma_max_rad):
                yaw, pitch = wrist_pitch_for(beta, g, self.wrist)
                if not lo - 1e-6 <= pitch <= hi + 1e-6 or not ylo - 1e-6 <= yaw <= yhi + 1e-6:
                    raise RobotConfigError(
                        f"beta {math.degrees(beta):+.0f} deg (roll {math.degrees(g):+.0f} deg) needs wrist_pitch "
                        f"{pitch:+.3f} rad with wrist_yaw {yaw:+.3f} rad, outside this robot's ranges "
                        f"(wrist_pitch [{lo:+.3f}, {hi:+.3f}], wrist_yaw [{ylo:+.3f}, {yhi:+.3f}]); stretch_body would "
                        "clip it silently. Check the robot profile's pitch_down_rad and far_side_yaw_rad for this "
                        "mount, or the protocol's beta"
                    )

    # -------------------------------------------------------------- status

    def _status(self) -> dict:
        get = getattr(self.body, "get_status", None)
        return get() if callable(get) else self.body.status

    def base_position(self) -> float:
        """Where the base is along its direction of travel, m, from the wheels' own positions
        (kept by their boards across processes; behaviour 10)."""
        base = self._status()["base"]
        mean = (float(base["left_wheel"]["pos"]) + float(base["right_wheel"]["pos"])) / 2.0
        return float(self.body.base.motor_rad_to_translate(mean))

    def _wrist_pos(self, status: dict, joint: str) -> float:
        eoa = status.get("end_of_arm", {})
        return float(eoa[joint]["pos"]) if joint in eoa else 0.0

    def runstopped(self) -> bool:
        return bool(self._status()["pimu"]["runstop_event"])

    def status_stamp(self) -> float:
        """The lift stepper board's own timestamp in stretch_body's status: it changes with every
        status the board sends, and stands still when the board is gone (stretch_body keeps the
        last status it read, so positions alone cannot tell a still robot from a dead one)."""
        return float(self._status()["lift"]["motor"].get("timestamp", 0.0))

    def faults(self) -> list[str]:
        """Joint faults now: stepper safety events, wheel guarded events, wrist Dynamixel
        hardware errors. Lift/arm guarded events are contact (:attr:`contacts`), not faults."""
        s = self._status()
        out = []
        steppers = {"lift": s["lift"].get("motor", {}), "arm": s["arm"].get("motor", {}),
                    "left wheel": s["base"].get("left_wheel", {}), "right wheel": s["base"].get("right_wheel", {})}
        for name, st in steppers.items():
            if st.get("in_safety_event"):
                out.append(f"{name}: safety event")
            if st.get("in_guarded_event"):
                if name in GUARDED_IS_CONTACT:
                    self.contacts.append(name)
                    del self.contacts[:-50]
                else:
                    out.append(f"{name}: guarded contact (pushed against something)")
        for joint, st in s.get("end_of_arm", {}).items():
            if isinstance(st, dict) and st.get("hardware_error"):
                bits = [name for name in HARDWARE_ERROR_BITS.values() if st.get(f"{name}_error")]
                out.append(f"{joint}: hardware error {st['hardware_error']} ({', '.join(bits) or 'see status'})")
        return out

    def joints(self) -> Joints:
        s = self._status()
        return Joints(
            lift_m=float(s["lift"]["pos"]),
            arm_m=float(s["arm"]["pos"]),
            wrist_roll_rad=self._wrist_pos(s, "wrist_roll"),
            wrist_yaw_rad=self._wrist_pos(s, "wrist_yaw"),
            wrist_pitch_rad=self._wrist_pos(s, "wrist_pitch"),
        )

    def measured_y(self) -> float:
        return (self.base_position() - self._y0) * self.frame.y_sign

    def pose(self) -> Pose:
        """Where the tool is, at the orbit angle beta last commanded (see :func:`joints_to_pose`)."""
        return joints_to_pose(self.joints(), self.measured_y(), self.frame, self.wrist, self.commanded_beta)

    # -------------------------------------------------------------- motion

    def _note(self, what: str, text: str) -> None:
        self.clipped.add(what)
        self.notes.append(text)
        del self.notes[:-50]

    def _send_joints(self, pose: Pose) -> None:
        p = self.profile
        j = pose_to_joints(pose, self.frame, self.wrist)
        targets = {
            "lift": (j.lift_m, p.lift_m.min, p.lift_m.max),
            "arm": (j.arm_m, p.arm_m.min, p.arm_m.max),
            "wrist_roll": (j.wrist_roll_rad, p.wrist_roll_rad.min, p.wrist_roll_rad.max),
            "wrist_yaw": (j.wrist_yaw_rad, p.wrist_yaw_rad.min, p.wrist_yaw_rad.max),
            "wrist_pitch": (j.wrist_pitch_rad, *self._pitch_range),  # the plan was checked by check_betas
        }
        out = {}
        for name, (v, lo, hi) in targets.items():
            c = _clip(v, lo, hi)
            if c != v:
                self._note(name, f"{name} target {v:.4f} clipped to {c:.4f} (profile range {lo}..{hi})")
            out[name] = c
        self.commanded_beta = pose.beta
        self.body.lift.move_to(out["lift"], v_m=p.lift_speed_m_s)
        self.body.arm.move_to(out["arm"], v_m=p.arm_speed_m_s)
        have = self.joints() if any(j in self._wrist_sent for j in self.wrist_joints) else None
        for joint in self.wrist_joints:
            if have is not None and self._wrist_goal_held(joint, out[joint], have):
                continue
            self.body.end_of_arm.move_to(joint, out[joint])
            self._wrist_sent[joint] = out[joint]

    def _wrist_goal_held(self, joint: str, target: float, have: Joints) -> bool:
        """The wrist joint was sent this goal and is within the profile's tolerance of it: its
        servo holds it by itself, and sending it again each tick only takes the wrist's bus from
        stretch_body's status thread (each ``move_to`` is a round trip on it, under its lock).
        A joint not there yet (moving, or a command lost) is sent its goal again."""
        sent = self._wrist_sent.get(joint)
        return (sent is not None and abs(sent - target) <= WRIST_SAME_GOAL_RAD
                and abs(getattr(have, f"{joint}_rad") - target) <= self.profile.wrist_tolerance_rad)

    def _base_increment(self, target_y: float, speed: float) -> None:
        """Behaviour 1: the increment is taken from the measured position."""
        p = self.profile
        err = target_y - self.measured_y()
        last, self._last_target_y = self._last_target_y, target_y
        following = last is not None and 0 < abs(target_y - last) <= p.base_step_max_m  # a setpoint moving along the limb
        if following and abs(err) > p.base_tracking_error_max_m:
            raise RobotFault(f"Stretch base is {abs(err) * 100:.1f} cm from its target along the limb "
                             f"(more than {p.base_tracking_error_max_m * 100:.1f} cm): blocked or slipping")
        step = _clip(err, -p.base_step_max_m, p.base_step_max_m)
        if speed > 0 and abs(step) >= 0.0005:  # below half a millimetre the base holds
            self.body.base.translate_by(step * self.frame.y_sign, v_m=speed)

    def check_ready(self) -> None:
        if self._closed:
            raise RobotError("Stretch: command after close")
        if self.runstopped():
            raise RobotRunstopped("Stretch runstop is pressed: release it (the glowing button) before moving")
        faults = self.faults()
        if faults:
            raise RobotFault("Stretch joint fault: " + "; ".join(faults))

    def command(self, pose: Pose, y_velocity: float) -> None:
        """Move toward ``pose``; the base moves toward ``pose.y`` at ``|y_velocity|`` m/s.

        The base gets ``translate_by`` increments from where the base is, at most
        ``base_step_max_m`` each (it stops by itself at the target, so a hung or dead process
        leaves at most one to run); ``y_velocity`` 0 holds the base. Raises
        :class:`RobotRunstopped` or :class:`RobotFault` instead of moving (nothing is sent while
        the runstop is pressed: stretch_body drops it and would not replay it).
        """
        self.check_ready()
        speed = abs(float(y_velocity))
        cap = self.profile.base_speed_max_m_s
        if speed > cap:
            self._note("base", f"base speed {speed:.3f} m/s clipped to {cap:.3f} m/s (stretch_body caps "
                               "translate_by at 0.1 m/s unless the robot is stowed)")
            speed = cap
        self._base_increment(pose.y, speed)
        self._send_joints(pose)
        self.body.push_command()

    def arrived(self, pose: Pose) -> bool:
        """Every joint within the profile's tolerance of ``pose``'s targets."""
        p = self.profile
        want = pose_to_joints(pose, self.frame, self.wrist)
        have = self.joints()
        if abs(have.lift_m - _clip(want.lift_m, p.lift_m.min, p.lift_m.max)) > p.lift_tolerance_m:
            return False
        if abs(have.arm_m - _clip(want.arm_m, p.arm_m.min, p.arm_m.max)) > p.arm_tolerance_m:
            return False
        for joint in self.wrist_joints:
            if abs(getattr(have, f"{joint}_rad") - getattr(want, f"{joint}_rad")) > p.wrist_tolerance_rad:
                return False
        return abs(self.measured_y() - pose.y) <= max(p.lift_tolerance_m, 0.005)

    def move_and_wait(self, pose: Pose, y_velocity: float, *, wait=None, timeout_s: float | None = None, clock=None) -> bool:
        """:func:`move_and_wait` on this robot."""
        return move_and_wait(self, pose, y_velocity, wait=wait, timeout_s=timeout_s, clock=clock)

    def stop(self) -> None:
        """Hold every joint where it is now, in position mode (behaviour 5): an incremental
        base move of 0 (not velocity 0, which lets the wheels freewheel), lift/arm/wrist
        ``move_to`` their present positions. Not ``stretch_body``'s ``Robot.stop()``, which ends
        communication: that is :meth:`close`."""
        self._hold()

    def _hold(self) -> None:
        s = self._status()
        self.body.base.translate_by(0.0)
        self.body.lift.move_to(float(s["lift"]["pos"]))
        self.body.arm.move_to(float(s["arm"]["pos"]))
        for joint in self.wrist_joints:
            if joint in s.get("end_of_arm", {}):
                self.body.end_of_arm.move_to(joint, self._wrist_pos(s, joint))
                self._wrist_sent[joint] = self._wrist_pos(s, joint)
        self.body.push_command()

    def back_away(self, distance_m: float) -> None:
        """Raise the tool ``distance_m`` away from the limb along the approach axis (base held).

        Refused while the runstop is pressed (stretch_body would drop it): the caller asks the
        operator to release it first."""
        if self.runstopped():
            raise RobotRunstopped("Stretch runstop is pressed: the tool stays where it is until it is released")
        here = self.pose()
        target = Pose(y=here.y, z=here.z + abs(distance_m), x=here.x, alpha=here.alpha, gamma=here.gamma,
                      beta=here.beta)
        self.body.base.translate_by(0.0)
        self._send_joints(target)
        self.body.push_command()

    def _end(self) -> None:
        self.released = list(released_on_stop())
        try:
            self.body.stop()
        finally:
            close_servo_ports(self.body)

    def close(self) -> None:
        """Hold, then end communication (``body.stop()``); :attr:`released` says what that left
        free. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._hold()
        finally:
            self._end()


def move_and_wait(robot, pose: Pose, y_velocity: float, *, wait=None, timeout_s: float | None = None, clock=None) -> bool:
    """Send ``pose`` to ``robot`` (a :class:`StretchRobot`, here or in a process of its own) until
    every joint has arrived (the profile's tolerances, :meth:`StretchRobot.arrived`) or
    ``timeout_s`` (default the profile's ``motion_timeout_s``) has passed on ``clock`` (the rig's
    :meth:`~skingrip_cli.rig.rig.Rig.clock`; default the wall clock); ``wait(dt)`` lets time pass
    (the rig's ``advance``, which on hardware may return sooner than ``dt``). Returns whether it arrived."""
    timeout_s = robot.profile.motion_timeout_s if timeout_s is None else timeout_s
    wait = wait or time.sleep
    clock = clock or time.monotonic
    t0 = clock()
    while True:
        robot.command(pose, y_velocity)
        if robot.arrived(pose):
            return True
        if clock() - t0 >= timeout_s:
            return False
        wait(0.1)


def close_servo_ports(body) -> int:
    """Behaviour 11: close the ports the end of arm's and the head's servos opened for
    themselves and ``Robot.stop()`` left open; returns how many it closed. A body without
    servos (the stand-in) has none."""
    closed = 0
    for chain in (getattr(body, "end_of_arm", None), getattr(body, "head", None)):
        for servo in (getattr(chain, "motors", None) or {}).values():
            port = getattr(getattr(servo, "motor", None), "port_handler", None)
            if port is not None and getattr(port, "is_open", False):
                port.closePort()
                closed += 1
    return closed


RELEASED_ON_STOP = ("the base wheels (free to roll)", "the arm (free to push in and out)",
                    "the wrist (yaw torque off; pitch and roll float)")
"""What stretch_body 0.7's ``Robot.stop()`` leaves free on an RE1 (robot.py ``Robot.stop``: every
stepper to MODE_SAFETY, where the wheels and arm have ``safety_hold`` 0; the lift floats on its
gravity feed-forward, ``safety_hold`` 1; wrist_yaw ``disable_torque_on_stop``; wrist_pitch and
wrist_roll ``float_on_stop``)."""
RELEASED_ON_STOP_BEFORE_07 = ("the base wheels (free to roll)", "the arm (free to push in and out)",
                              "the wrist (yaw and roll torque off; pitch holds)")
"""The same before 0.7: the Dex Wrist from stretch_tool_share has no ``float_on_stop``; its
wrist_pitch keeps its torque (``disable_torque_on_stop: 0``), wrist_roll and wrist_yaw lose it
(``disable_torque_on_stop: 1``; tool-share 0.2.8 / 0.3.2 stretch_dex_wrist/params.py)."""


def released_on_stop() -> tuple[str, ...]:
    """What ``Robot.stop()`` of the stretch_body installed here leaves free."""
    from skingrip_cli.stretch_facts import installed_version, needs_tool_share, parse_version

    try:
        old = needs_tool_share(parse_version(installed_version() or "0.7"))
    except ValueError:
        old = False
    return RELEASED_ON_STOP_BEFORE_07 if old else RELEASED_ON_STOP


class FramedSimRobot:
    """The sim rig's robot seen through a limb registration: the controllers command in the
    registered frame, the simulated body moves in its true one, so a sloppy registration
    gives a worse trial. The sim's joints are the poses of the true frame
    (:data:`SIM_TRUE_FRAME`), mapped with :func:`pose_to_joints`."""

    def __init__(self, robot, frame: LimbFrame, wrist: Wrist = Wrist()):
        self.robot = robot
        self.frame = frame
        self.wrist = wrist

    def _to_true(self, pose: Pose) -> Pose:
        j = pose_to_joints(pose, self.frame, self.wrist)
        base = (self.frame.base_x0_m or 0.0) + pose.y * self.frame.y_sign
        return joints_to_pose(j, base, SIM_TRUE_FRAME, self.wrist, pose.beta)

    def _from_true(self, pose: Pose) -> Pose:
        j = pose_to_joints(pose, SIM_TRUE_FRAME, self.wrist)
        y = (pose.y - (self.frame.base_x0_m or 0.0)) * self.frame.y_sign
        return joints_to_pose(j, y, self.frame, self.wrist, pose.beta)

    def command(self, pose: Pose, y_velocity: float) -> None:
        self.robot.command(self._to_true(pose), y_velocity)

    def pose(self) -> Pose:
        return self._from_true(self.robot.pose())

    def runstopped(self) -> bool:
        return self.robot.runstopped()

    def press_runstop(self) -> None:
        self.robot.press_runstop()

    def stop(self) -> None:
        self.robot.stop()

    def back_away(self, distance_m: float) -> None:
        self.robot.back_away(distance_m)

    def close(self) -> None:
        self.robot.close()


SIM_TRUE_FRAME = LimbFrame(center_lift_m=0.6, center_arm_m=0.25, radius_m=0.0, base_x0_m=0.0)
"""Where the simulated and emulated limbs really are in robot joint coordinates: the limb's
axis at lift 0.6 m (tool pointing down) and arm 0.25 m, its start at base position 0."""


# ---------------------------------------------------------------- the real robot


FLEET_FILES = ("stretch_user_params.yaml", "stretch_configuration_params.yaml")


def fleet_problems(environ: dict | None = None) -> list[str]:
    """Why ``stretch_body`` would exit on import here (empty: it can be imported).

    stretch_body reads ``$HELLO_FLEET_PATH/$HELLO_FLEET_ID/`` and its two parameter files at
    import time and calls ``sys.exit`` if any is missing.
    """
    env = os.environ if environ is None else environ
    problems = []
    path, fid = env.get("HELLO_FLEET_PATH"), env.get("HELLO_FLEET_ID")
    if not path:
        problems.append("HELLO_FLEET_PATH is not set (it is set in the robot's ~/.bashrc, e.g. /home/hello-robot/stretch_user)")
    if not fid:
        problems.append("HELLO_FLEET_ID is not set (the robot's serial, e.g. stretch-re1-1001)")
    if path and fid:
        d = Path(path) / fid
        if not d.is_dir():
            problems.append(f"fleet directory {d} does not exist")
        else:
            for f in FLEET_FILES:
                if not (d / f).is_file():
                    problems.append(f"{d / f} is missing (run RE1_migrate_params.py)")
    return problems


def _sb() -> str:
    """``stretch_body X.Y.Z``, the one this interpreter imports (for messages)."""
    from skingrip_cli.stretch_facts import installed_version

    return f"stretch_body {installed_version() or '(version unknown)'}"


class _Words:
    """What stretch_body printed while it ran (it explains its ``sys.exit`` and its refusals on
    standard output, e.g. robot_params.py "... not supported for robot ...", "Check your YAML
    definition of robot.tool"); passed through as well."""

    def __init__(self, through):
        self.through = through
        self.lines: list[str] = []
        self._part = ""

    def write(self, text: str) -> int:
        self._part += text
        *done, self._part = self._part.split("\n")
        self.lines += [ln.strip() for ln in done if ln.strip() and not ln.startswith(("[WARNING]", "[INFO]", "[DEBUG]"))]
        return self.through.write(text) if self.through is not None else len(text)

    def flush(self) -> None:
        if self.through is not None:
            self.through.flush()

    def text(self, n: int = 3) -> str:
        """``; stretch_body said: "..."`` of its last ``n`` lines, or ''."""
        said = [ln[:160] for ln in (self.lines + ([self._part.strip()] if self._part.strip() else []))[-n:]]
        return f'; stretch_body said: "{" / ".join(said)}"' if said else ""


def _words_of_stretch_body():
    """``with _words_of_stretch_body() as words:`` -- standard output through :class:`_Words`."""
    import contextlib
    import sys

    return contextlib.redirect_stdout(_Words(sys.stdout))


def stretch_body_robot():
    """A new, not started ``stretch_body.robot.Robot`` (the only place stretch_body is imported).

    Refuses a release older than :data:`~skingrip_cli.stretch_facts.OLDEST_SUPPORTED`
    (:class:`RobotConfigError`, before it is imported). Checks first what makes stretch_body
    ``sys.exit`` on import and raises :class:`StretchUnavailable` with a clear message instead; a
    module stretch_body needs that is missing is named as such (behaviour 9)."""
    from skingrip_cli.stretch_facts import installed_version, refusal

    why = refusal(installed_version())
    if why:
        raise RobotConfigError(why + " (nothing moved)")
    problems = fleet_problems()
    if problems:
        raise StretchUnavailable("Stretch robot unavailable: " + "; ".join(problems))
    with _words_of_stretch_body() as words:
        try:
            import stretch_body.robot as sb_robot  # noqa: PLC0415  (optional dependency)
        except ImportError as exc:
            raise _import_failed(exc) from None
        except SystemExit as exc:
            raise StretchUnavailable(f"Stretch robot unavailable: {_sb()} exited on import ({exc.code}){words.text()}; "
                                     "check its parameter files (nothing moved)") from None
        except Exception as exc:  # it reads the fleet's parameter files on import (robot_params.py)
            raise StretchUnavailable(f"Stretch robot unavailable: {_sb()} could not be imported: {type(exc).__name__}: "
                                     f"{' '.join(str(exc).split())}{words.text()}; check the fleet's parameter files "
                                     f"(nothing moved)") from None
        try:
            return sb_robot.Robot()
        except SystemExit as exc:
            if robot_lock_holder():  # 0.6 takes its lock in Robot(), and exits when another process holds it
                raise RobotStartError(robot_taken_text()) from None
            raise StretchUnavailable(f"Stretch robot unavailable: {_sb()} exited ({exc.code}) making the robot"
                                     f"{words.text()}; check its parameter files and the robot's tool setting "
                                     "(nothing moved)") from None
        except KeyError as exc:  # a tool the parameters name without its definition
            raise StretchUnavailable(_tool_undefined(exc.args[0] if exc.args else "")) from None
        except Exception as exc:
            raise StretchUnavailable(f"Stretch robot unavailable: {_sb()} could not build the robot: "
                                     f"{type(exc).__name__}: {exc}{words.text()} (nothing moved)") from None


def _tool_undefined(key) -> str:
    """Why ``Robot()`` raised KeyError: before 0.7 robot.py reads ``params[tool]['py_module_name']``
    of the tool ``robot.tool`` names (and the Dex Wrist's definition comes from the tool share)."""
    from skingrip_cli.stretch_facts import DEX_WRIST_PARAMS_MODULE, TOOL_SHARE_HINT

    if key in ("py_module_name", "tool_stretch_dex_wrist"):
        return (f"Stretch robot unavailable: {_sb()} could not build the robot from its parameters (no {key!r} for the "
                "end-of-arm tool): for the Dex Wrist before stretch_body 0.7 the fleet's stretch_user_params.yaml needs "
                f"'params: [{DEX_WRIST_PARAMS_MODULE}]' ({TOOL_SHARE_HINT}) (nothing moved)")
    return (f"Stretch robot unavailable: {_sb()} could not build the robot: its parameters name {key!r}, which it does not "
            "define (robot.tool in the fleet's stretch_user_params.yaml or stretch_configuration_params.yaml: "
            "tool_none, tool_stretch_gripper or tool_stretch_dex_wrist) (nothing moved)")


def _import_failed(exc: ImportError) -> StretchUnavailable:
    """Why stretch_body could not be imported, in words: the tool share before 0.7, stretch_body
    itself, or a module it needs."""
    from skingrip_cli.stretch_facts import TOOL_SHARE_HINT

    missing = (exc.name or "").split(".")[0]
    if missing == "stretch_tool_share":  # before 0.7 the Dex Wrist's parameters come from it
        return StretchUnavailable(
            f"Stretch robot unavailable: {_sb()} takes the Dex Wrist from stretch_tool_share (the fleet's params "
            f"name {exc.name!r}), which this interpreter cannot import: {TOOL_SHARE_HINT} (0.3.3 and newer no longer "
            "ship it)")
    if missing == "stretch_body" or not missing:
        return StretchUnavailable("Stretch robot unavailable: stretch_body is not installed (pip install "
                                  "'skingrip-cli[stretch]')")
    return StretchUnavailable(
        f"Stretch robot unavailable: stretch_body is installed but cannot import {exc.name!r}, a module it "
        f"needs ({exc}); install it (pip install {missing}) or reinstall stretch_body with its dependencies")


ROBOT_TAKEN_BY_ANOTHER = "another program is using the robot"
DEPRECATED_CONTACT_PARAMS = ("contact_thresh_max_N", "contact_thresh_N", "homing_force_N")
"""The old contact model's parameters (hello_utils.py ``check_deprecated_contact_model_*``)."""


PID_FILES = ("/tmp/stretch_pid_dir/stretch_body_robot_pid.txt", "/tmp/stretch_body_robot_pid.txt")
"""Where stretch_body writes the pid of the process holding the robot: 0.7 (hello_utils.py
``BODY_FILE``), 0.6 (robot.py ``Robot.__init__``); one each for the whole machine."""


def process_text(pid: int) -> str:
    """`` (pid N: its command line)``, or `` (pid N)`` when it cannot be read."""
    try:
        cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode("utf-8", "replace").strip()
    except OSError:
        cmd = ""
    return f" (pid {pid}: {cmd[:120]})" if cmd else f" (pid {pid})"


def _pid_in(lock_file: str) -> int | None:
    """The pid a stretch_body pid file names, or None."""
    try:
        return int(open(lock_file, encoding="utf-8").read().strip())
    except (OSError, ValueError):
        return None


def robot_lock_holder(*lock_files: str) -> str:
    """Who holds stretch_body's robot lock, as `` (pid N: its command line)``: the first of
    ``lock_files`` (default :data:`PID_FILES`) naming a live process other than this one; ""
    when none does."""
    for lock_file in lock_files or PID_FILES:
        pid = _pid_in(lock_file)
        if pid is not None and pid != os.getpid() and os.path.exists(f"/proc/{pid}"):
            return process_text(pid)
    return ""


def port_holders(ports, locks: str = "/proc/locks") -> dict[str, int]:
    """Which of ``ports`` another process holds an exclusive ``flock`` on: port -> pid. Read
    from the kernel's table of file locks (proc(5) ``/proc/locks``: ``N: FLOCK ADVISORY WRITE
    PID MAJOR:MINOR:INODE 0 EOF``, the device numbers in hex), matched by the port's device and
    inode."""
    want = {}
    for port in ports:
        try:
            st = os.stat(port)
        except OSError:
            continue
        want[(os.major(st.st_dev), os.minor(st.st_dev), st.st_ino)] = port
    try:
        with open(locks, encoding="ascii", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return {}
    held: dict[str, int] = {}
    for line in lines:
        fields = line.split()
        if len(fields) < 6 or fields[1] != "FLOCK" or fields[3] != "WRITE":  # "N: -> FLOCK ..." waits for a lock
            continue
        try:
            pid = int(fields[4])
            major, minor, inode = fields[5].split(":")
            key = (int(major, 16), int(minor, 16), int(inode))
        except ValueError:
            continue
        if key in want and pid != os.getpid():
            held.setdefault(want[key], pid)
    return held


def taken_text(holder: str, how: str = "") -> str:
    """Why the robot could not start when another program has it: ``holder`` (`` (pid N: ...)``
    or ''), ``how`` it has it, and what to do."""
    return (f"{ROBOT_TAKEN_BY_ANOTHER}{holder}: {how}stretch_body lets one process at a time hold the robot. End that "
            "program (another skingrip command, a stretch_body tool, a ROS driver), then try again (nothing moved)")


def robot_taken_text(*lock_files: str) -> str:
    """:func:`taken_text` when another process holds stretch_body's robot lock, naming who
    (:func:`robot_lock_holder`)."""
    return taken_text(robot_lock_holder(*lock_files))


def hardware_robot(profile, frame: LimbFrame | None = None, *, startup: bool = True) -> StretchRobot:
    """The real Stretch RE1 via ``stretch_body`` behind the adapter."""
    return StretchRobot(stretch_body_robot(), profile, frame, startup=startup)


def is_thread_service_exit(exc: BaseException) -> bool:
    """stretch_body's SIGINT/SIGTERM handler raises ``hello_utils.ThreadServiceExit`` (behaviour 4)."""
    return type(exc).__name__ == "ThreadServiceExit"
