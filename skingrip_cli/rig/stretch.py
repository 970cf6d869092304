"""The Stretch RE1 as a :class:`~skingrip_cli.rig.base.Robot`: an adapter over ``stretch_body``.

:class:`StretchRobot` drives any object with the method names and signatures of
``stretch_body.robot.Robot``: ``startup()``, ``stop()``, ``push_command()``, ``get_status()``,
``base.translate_by(x_m, v_m=None, a_m=None)``, ``base.set_translate_velocity(v_m, a_m=None)``,
``lift.move_to(x_m, v_m=None, a_m=None)``, ``arm.move_to(x_m, v_m=None, a_m=None)``,
``end_of_arm.move_to(joint, x_r, v_r=None, a_r=None)`` and the ``status`` dictionary
(``status['pimu']['runstop_event']``, the steppers' ``in_safety_event`` / ``in_guarded_event``,
the wrist Dynamixels' ``hardware_error``). The real one comes from :func:`hardware_robot`, the
only place ``stretch_body`` is imported; :mod:`skingrip_cli.rig.stretch_standin` provides an
in-process stand-in with the same names for the emulated rig.

Pose -> joints (:func:`pose_to_joints`; DESIGN.md section 2). The limb lies along the base's
direction of travel, so:

* ``y`` (along the limb) -> base translation (``translate_by`` increments, odometry ``x``);
* ``z`` (height above the skin along the approach direction) -> lift;
* ``x`` (lateral) -> arm extension;
* ``gamma`` (roll) -> ``wrist_roll``; ``alpha`` (yaw) -> ``wrist_yaw``;
* ``beta`` (rotation around the limb) -> ``wrist_pitch``. **Assumption**: the tool sits on a
  wrist whose pitch axis is parallel to the limb (the base's direction of travel) when yaw is 0,
  as on Hello Robot's dexterous wrist. Turning the tool by β about that axis alone would make it
  point past the limb, so the adapter also moves lift and arm to orbit the tool around the
  limb's axis: with the limb's centre at (``center_lift_m``, ``center_arm_m``) and nominal
  radius ``radius_m`` (:class:`LimbFrame`), the tool centre sits at distance ``radius_m + z``
  from the centre, at angle β from vertical (β > 0 toward larger arm extension). At β = 0 this
  is lift = centre + radius + z, arm = centre + x.

Speed: ``translate_by`` is capped by stretch_body at 0.1 m/s (``sentry_max_velocity``) unless
the robot is stowed (lift low, arm in, wrist stowed), which it never is while bathing; the
adapter clips the base speed to the robot profile's ``base_speed_max_m_s`` and records it
(:attr:`StretchRobot.notes`). Lift/arm/wrist targets are clipped to the profile's ranges, too.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.errors import FaultError
from skingrip_cli.rig.base import Pose


class RobotError(FaultError):
    """The robot failed or refused (exit 1)."""


class StretchUnavailable(RobotError):
    """stretch_body cannot be used on this machine (not installed, no fleet configuration)."""


class RobotRunstopped(RobotError):
    """The runstop is pressed."""


class RobotFault(RobotError):
    """A joint reports a fault (stepper safety/guarded event, wrist Dynamixel hardware error)."""


@dataclass(frozen=True)
class LimbFrame:
    """Where the limb is, in robot joint coordinates, when the adapter starts.

    ``center_lift_m``/``center_arm_m``: lift height and arm extension that put the tool centre on
    the limb's axis; ``radius_m``: nominal limb radius; ``y_sign``: +1 if driving the base
    forward moves along the limb from its start (wrist/ankle), -1 if backward.
    """

    center_lift_m: float = 0.7
    center_arm_m: float = 0.25
    radius_m: float = 0.0
    y_sign: int = 1


@dataclass(frozen=True)
class Joints:
    lift_m: float
    arm_m: float
    wrist_roll_rad: float
    wrist_yaw_rad: float
    wrist_pitch_rad: float


def pose_to_joints(pose: Pose, frame: LimbFrame) -> Joints:
    """Joint targets for a tool pose (see the module docstring; y is handled by the base)."""
    r = frame.radius_m + pose.z
    sb, cb = math.sin(pose.beta), math.cos(pose.beta)
    return Joints(
        lift_m=frame.center_lift_m + r * cb - pose.x * sb,
        arm_m=frame.center_arm_m + r * sb + pose.x * cb,
        wrist_roll_rad=pose.gamma,
        wrist_yaw_rad=pose.alpha,
        wrist_pitch_rad=pose.beta,
    )


def joints_to_pose(j: Joints, y: float, frame: LimbFrame) -> Pose:
    """Inverse of :func:`pose_to_joints`."""
    beta = j.wrist_pitch_rad
    dl, da = j.lift_m - frame.center_lift_m, j.arm_m - frame.center_arm_m
    sb, cb = math.sin(beta), math.cos(beta)
    r = dl * cb + da * sb
    x = -dl * sb + da * cb
    return Pose(y=y, z=r - frame.radius_m, x=x, alpha=j.wrist_yaw_rad, gamma=j.wrist_roll_rad, beta=beta)


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


WRIST_JOINTS = ("wrist_roll", "wrist_yaw", "wrist_pitch")


class StretchRobot:
    """:class:`~skingrip_cli.rig.base.Robot` over a ``stretch_body.robot.Robot``-like ``body``.

    Args:
        body: the robot object (real or stand-in), not yet started.
        profile: ``profiles.RobotProfile`` (ranges, speeds).
        frame: where the limb is (:class:`LimbFrame`).
        startup: call ``body.startup()`` now (raises :class:`RobotError` if it returns False).
        wrist_joints: the end-of-arm joints the tool needs (default roll, yaw, pitch); a robot
            without one of them is refused rather than silently not servoing that axis.
    """

    def __init__(self, body, profile, frame: LimbFrame | None = None, *, startup: bool = True,
                 wrist_joints: tuple[str, ...] = ("wrist_roll", "wrist_yaw", "wrist_pitch")):
        self.body = body
        self.profile = profile
        self.frame = frame or LimbFrame()
        self.wrist_joints = tuple(wrist_joints)
        self.notes: list[str] = []
        """Things the adapter did that the caller did not ask for exactly (clipping), newest last."""
        self.clipped: set[str] = set()
        self._closed = False
        if startup:
            if body.startup() is False:
                raise RobotError("Stretch: startup() failed (another process using the robot? run "
                                 "stretch_free_robot_process.py; is it powered and its USB hub connected?)")
        is_homed = getattr(body, "is_homed", None)
        if callable(is_homed) and not is_homed():
            raise RobotError("Stretch is not homed: run stretch_robot_home.py first")
        have = set(self._status().get("end_of_arm", {}))
        missing = [j for j in self.wrist_joints if j not in have]
        if missing:
            raise RobotError(
                f"Stretch end of arm has no {', '.join(missing)} joint (has: {', '.join(sorted(have)) or 'none'}); "
                "the tool mount needs a wrist with roll, yaw and pitch (dexterous wrist)"
            )
        self._y0 = self._odometry_x()
        self._y_cmd = 0.0

    # -------------------------------------------------------------- status

    def _status(self) -> dict:
        get = getattr(self.body, "get_status", None)
        return get() if callable(get) else self.body.status

    def _odometry_x(self) -> float:
        return float(self._status()["base"]["x"])

    def _wrist(self, status: dict, joint: str) -> float:
        eoa = status.get("end_of_arm", {})
        return float(eoa[joint]["pos"]) if joint in eoa else 0.0

    def runstopped(self) -> bool:
        return bool(self._status()["pimu"]["runstop_event"])

    def faults(self) -> list[str]:
        """Joint faults now: stepper safety/guarded events, wrist Dynamixel hardware errors."""
        s = self._status()
        out = []
        steppers = {"lift": s["lift"].get("motor", {}), "arm": s["arm"].get("motor", {}),
                    "left wheel": s["base"].get("left_wheel", {}), "right wheel": s["base"].get("right_wheel", {})}
        for name, st in steppers.items():
            if st.get("in_safety_event"):
                out.append(f"{name}: safety event")
            if st.get("in_guarded_event"):
                out.append(f"{name}: guarded contact (pushed against something)")
        for joint, st in s.get("end_of_arm", {}).items():
            if isinstance(st, dict) and st.get("hardware_error"):
                bits = [k[: -len("_error")] for k in ("input_voltage_error", "overheating_error",
                                                        "motor_encoder_error", "electrical_shock_error",
                                                        "overload_error") if st.get(k)]
                out.append(f"{joint}: hardware error {st['hardware_error']} ({', '.join(bits) or 'see status'})")
        return out

    def joints(self) -> Joints:
        s = self._status()
        return Joints(
            lift_m=float(s["lift"]["pos"]),
            arm_m=float(s["arm"]["pos"]),
            wrist_roll_rad=self._wrist(s, "wrist_roll"),
            wrist_yaw_rad=self._wrist(s, "wrist_yaw"),
            wrist_pitch_rad=self._wrist(s, "wrist_pitch"),
        )

    def pose(self) -> Pose:
        y = (self._odometry_x() - self._y0) * self.frame.y_sign
        return joints_to_pose(self.joints(), y, self.frame)

    # -------------------------------------------------------------- motion

    def _note(self, what: str, text: str) -> None:
        self.clipped.add(what)
        self.notes.append(text)
        del self.notes[:-50]

    def _send_joints(self, pose: Pose) -> None:
        p = self.profile
        j = pose_to_joints(pose, self.frame)
        targets = {
            "lift": (j.lift_m, p.lift_m.min, p.lift_m.max),
            "arm": (j.arm_m, p.arm_m.min, p.arm_m.max),
            "wrist_roll": (j.wrist_roll_rad, p.wrist_roll_rad.min, p.wrist_roll_rad.max),
            "wrist_yaw": (j.wrist_yaw_rad, p.wrist_yaw_rad.min, p.wrist_yaw_rad.max),
            "wrist_pitch": (j.wrist_pitch_rad, p.beta_rad.min, p.beta_rad.max),
        }
        out = {}
        for name, (v, lo, hi) in targets.items():
            c = _clip(v, lo, hi)
            if c != v:
                self._note(name, f"{name} target {v:.4f} clipped to {c:.4f} (profile range {lo}..{hi})")
            out[name] = c
        self.body.lift.move_to(out["lift"], v_m=p.lift_speed_m_s)
        self.body.arm.move_to(out["arm"], v_m=p.arm_speed_m_s)
        for joint in self.wrist_joints:
            self.body.end_of_arm.move_to(joint, out[joint])

    def command(self, pose: Pose, y_velocity: float) -> None:
        """Move toward ``pose``; the base moves toward ``pose.y`` at ``|y_velocity|`` m/s.

        The base gets ``translate_by`` increments (it stops by itself at the target, so a hung
        controller cannot drive it away); ``y_velocity`` 0 holds the base. Raises
        :class:`RobotRunstopped` or :class:`RobotFault` instead of moving.
        """
        if self._closed:
            raise RobotError("Stretch: command after close")
        if self.runstopped():
            raise RobotRunstopped("Stretch runstop is pressed: release it (the glowing button) before moving")
        faults = self.faults()
        if faults:
            raise RobotFault("Stretch joint fault: " + "; ".join(faults))
        speed = abs(float(y_velocity))
        cap = self.profile.base_speed_max_m_s
        if speed > cap:
            self._note("base", f"base speed {speed:.3f} m/s clipped to {cap:.3f} m/s (stretch_body caps "
                               "translate_by at 0.1 m/s unless the robot is stowed)")
            speed = cap
        dy = pose.y - self._y_cmd
        if speed > 0 and abs(dy) > 1e-5:
            self.body.base.translate_by(dy * self.frame.y_sign, v_m=speed)
            self._y_cmd = pose.y
        self._send_joints(pose)
        self.body.push_command()

    def stop(self) -> None:
        """Stop every joint now: base velocity 0, lift/arm/wrist hold where they are.

        (Not ``stretch_body``'s ``Robot.stop()``, which ends communication: that is :meth:`close`.)
        """
        s = self._status()
        self.body.base.set_translate_velocity(0.0)
        self.body.lift.move_to(float(s["lift"]["pos"]))
        self.body.arm.move_to(float(s["arm"]["pos"]))
        for joint in self.wrist_joints:
            if joint in s.get("end_of_arm", {}):
                self.body.end_of_arm.move_to(joint, self._wrist(s, joint))
        self.body.push_command()
        self._y_cmd = self.pose().y

    def back_away(self, distance_m: float) -> None:
        """Raise the tool ``distance_m`` away from the limb along the approach axis (base held).

        Works while runstopped or faulted (it is part of every safe stop); the joints move once
        the robot lets them.
        """
        here = self.pose()
        self.body.base.set_translate_velocity(0.0)
        target = Pose(y=here.y, z=here.z + abs(distance_m), x=here.x, alpha=here.alpha, gamma=here.gamma,
                      beta=here.beta)
        self._send_joints(target)
        self.body.push_command()
        self._y_cmd = here.y

    def close(self) -> None:
        """Stop, then end communication (``body.stop()``). Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self.stop()
        finally:
            self.body.stop()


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


def hardware_robot(profile, frame: LimbFrame | None = None, *, startup: bool = True) -> StretchRobot:
    """The real Stretch RE1 via ``stretch_body`` (the only place it is imported).

    Checks first what makes stretch_body ``sys.exit`` on import and raises
    :class:`StretchUnavailable` with a clear message instead.
    """
    problems = fleet_problems()
    if problems:
        raise StretchUnavailable("Stretch robot unavailable: " + "; ".join(problems))
    try:
        import stretch_body.robot as sb_robot  # noqa: PLC0415  (optional dependency)
    except ImportError:
        raise StretchUnavailable(
            "Stretch robot unavailable: stretch_body is not installed (pip install 'skingrip-cli[stretch]')"
        ) from None
    except SystemExit as exc:
        raise StretchUnavailable(f"Stretch robot unavailable: stretch_body exited on import ({exc.code}); "
                                 "check its parameter files") from None
    try:
        body = sb_robot.Robot()
    except SystemExit as exc:
        raise StretchUnavailable(f"Stretch robot unavailable: stretch_body exited ({exc.code}); check its "
                                 "parameter files and the robot's tool setting") from None
    return StretchRobot(body, profile, frame, startup=startup)


def wait_until(pred, timeout_s: float, poll_s: float = 0.02) -> bool:
    """Poll ``pred`` until true or ``timeout_s`` (helper for callers and tests)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return bool(pred())
