"""An in-process stand-in for ``stretch_body.robot.Robot`` (the emulated rig's robot).

Same attribute names, method names and signatures as the parts of stretch_body that
:class:`~skingrip_cli.rig.stretch.StretchRobot` uses, and a ``status`` dictionary of the same
shape; motion is integrated over time from the commands:

* ``lift``, ``arm`` (steppers): ``move_to`` / ``move_by`` queue a command that takes effect at
  ``push_command()``, as stretch_body's RPC does; then the joint moves toward its target at the
  commanded speed.
* ``base``: ``translate_by`` (incremental, queued until ``push_command``; speed capped at
  ``sentry_max_velocity`` 0.1 m/s unless the robot is stowed - lift below 0.3 m, arm below
  0.03 m, wrist yaw above 2.54 rad - as in stretch_body) and ``set_translate_velocity``.
* ``end_of_arm`` (Dynamixels): ``move_to(joint, x_r, v_r=None, a_r=None)`` acts at once.
* ``pimu``: ``status['runstop_event']``; while the runstop is pressed nothing moves and stepper
  commands are dropped.

Behaviours of the real stretch_body 0.7.31 it reproduces (see :mod:`skingrip_cli.rig.stretch`,
points 1-9): incremental moves (``translate_by``, ``move_by``) start from the *measured*
position (stepper firmware ``MODE_POS_TRAJ_INCR``); only the end-of-arm joints of its tool
exist (``wrist={"wrist_yaw": ...}`` is a standard RE1) and ``params['tool']`` names the tool;
wrist targets are clipped silently to the Dex Wrist's ranges (``range_t``/``zero_t``/polarity
of robot_params_RE1V0.py); ``startup()`` installs SIGINT/SIGTERM handlers that raise
:class:`ThreadServiceExit` (main thread only); ``stop()`` leaves the base free to roll and the
arm and wrist floating, and velocity mode lets the wheels freewheel once the command stops;
guarded-contact events latch until the joint's next command; commands sent while runstopped
are dropped and never replayed; steppers settle within ``SETTLE_M`` of their target, not
exactly on it; ``legacy=True`` answers ``is_calibrated()`` only (stretch_body 0.4-0.6).

Time comes from ``clock`` (default ``time.monotonic``; a simulator can pass its own). State is
brought up to date on every call (``get_status()``, ``push_command()``, ``move_to``...) and by
:meth:`StretchStandIn.update`. Fault hooks: :meth:`~StretchStandIn.press_runstop`,
:meth:`~StretchStandIn.release_runstop`, :meth:`~StretchStandIn.inject_safety_event`,
:meth:`~StretchStandIn.inject_guarded_event`, :meth:`~StretchStandIn.inject_wrist_error`,
:meth:`~StretchStandIn.inject_blocked_base`.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

from skingrip_cli.dynamixel_facts import HARDWARE_ERROR_BITS, OVERLOAD_BIT

SENTRY: dict[str, float] = {"limit_vel_m": 0.1, "limit_accel_m": 0.15, "max_arm_extension_m": 0.03, "max_lift_height_m": 0.3,
          "min_wrist_yaw_rad": 2.54}
BASE_MAX_VEL_M = 0.3
SETTLE_M = 0.0002  # where a stepper's position move ends: within 0.2 mm of the target, not on it

# Dex Wrist joints (robot_params_RE1V0.py / the tool's params): Dynamixel ticks, zero, polarity.
DEX_WRIST: dict[str, dict[str, Any]] = {
    "wrist_yaw": {"range_t": [0, 9340], "zero_t": 7175, "flip_encoder_polarity": 1, "gr": 2.4},
    "wrist_pitch": {"range_t": [730, 2048], "zero_t": 1024, "flip_encoder_polarity": 1, "gr": 1.0},
    "wrist_roll": {"range_t": [150, 3950], "zero_t": 2048, "flip_encoder_polarity": 0, "gr": 1.0},
}


class ThreadServiceExit(Exception):
    """What stretch_body's SIGINT/SIGTERM handler raises (hello_utils.ThreadServiceExit)."""


def _thread_service_shutdown(signum, frame):
    raise ThreadServiceExit
BASE_DEFAULT_VEL_M = 0.14
METERS_PER_WHEEL_RAD = 0.1016 / 2 / 3.4  # RE1: wheel_diameter_m 0.1016, gr 3.4 (robot_params_RE1V0.py base)
WHEEL_WATCHDOG_S = 1.0  # velocity mode without a fresh command: the wheels stop and freewheel
WRIST_DEFAULT_VEL_R = 1.5


def _stepper_status() -> dict[str, Any]:
    return {"mode": 0, "pos": 0.0, "vel": 0.0, "effort_pct": 0.0, "current": 0.0, "pos_calibrated": 1,
            "runstop_on": 0, "near_pos_setpoint": 1, "is_moving": 0, "in_guarded_event": 0,
            "in_safety_event": 0, "timestamp": 0.0}


def _toward(pos: float, target: float, speed: float, dt: float) -> float:
    step = speed * dt
    if abs(target - pos) <= step:
        return target
    return pos + step if target > pos else pos - step


class _Prismatic:
    """lift / arm."""

    def __init__(self, robot: "StretchStandIn", name: str, range_m: tuple[float, float], pos: float,
                 default_vel: float, max_vel: float):
        self._robot = robot
        self.name = name
        self.range_m = range_m
        self.default_vel = default_vel
        self.max_vel = max_vel
        self.motor_status = _stepper_status()
        self.status: dict[str, Any] = {"timestamp_pc": 0.0, "pos": pos, "vel": 0.0, "force": 0.0, "motor": self.motor_status}
        self.target = pos
        self.speed = default_vel
        self._pending: tuple[float, float] | None = None
        self.commands = 0
        self.free = False  # after stop(): not held (the arm floats)

    def move_to(self, x_m, v_m=None, a_m=None, stiffness=None, contact_thresh_pos_N=None, contact_thresh_neg_N=None,
                req_calibration=True, contact_thresh_pos=None, contact_thresh_neg=None):
        with self._robot.lock:
            self._robot.update()
            lo, hi = self.range_m
            x = min(hi, max(lo, float(x_m)))
            v = self.default_vel if v_m is None else min(abs(float(v_m)), self.max_vel)
            self._pending = (x, v)
            self.commands += 1

    def move_by(self, x_m, v_m=None, a_m=None, stiffness=None, contact_thresh_pos_N=None, contact_thresh_neg_N=None,
                req_calibration=True, contact_thresh_pos=None, contact_thresh_neg=None):
        with self._robot.lock:  # from the measured position (firmware MODE_POS_TRAJ_INCR)
            self._robot.update()
            self.move_to(self.status["pos"] + float(x_m), v_m, a_m)

    def _push(self) -> None:
        if self._pending is not None:
            self.target, self.speed = self._pending
            self._pending = None
            self.motor_status["in_guarded_event"] = 0  # a guarded event latches until the next command

    def _update(self, dt: float, frozen: bool) -> None:
        pos = self.status["pos"]
        goal = self.target - SETTLE_M if self.target > pos else self.target + SETTLE_M if self.target < pos else pos
        if abs(self.target - pos) <= SETTLE_M:
            goal = pos
        new = pos if frozen or self.free else _toward(pos, goal, self.speed, dt)
        self.status["vel"] = (new - pos) / dt if dt > 0 else 0.0
        self.status["pos"] = new
        self.motor_status["pos"] = new
        self.motor_status["is_moving"] = int(new != self.target)
        self.motor_status["near_pos_setpoint"] = int(abs(new - self.target) < 1e-3)


class _Base:
    def __init__(self, robot: "StretchStandIn"):
        self._robot = robot
        self.left_wheel_status = _stepper_status()
        self.right_wheel_status = _stepper_status()
        self.status: dict[str, Any] = {"timestamp_pc": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "x_vel": 0.0, "y_vel": 0.0,
                       "theta_vel": 0.0, "pose_time_s": 0.0, "effort": (0, 0),
                       "left_wheel": self.left_wheel_status, "right_wheel": self.right_wheel_status,
                       "translation_force": 0, "rotation_torque": 0}
        self.fast_motion_allowed = True
        self.mode = "position"
        self.target = 0.0
        self.speed = 0.0
        self.velocity = 0.0
        self._pending: tuple | None = None
        self.last_translate_speed: float | None = None
        """Speed the last translate_by actually got (after stretch_body's caps)."""
        self.free = False
        """The wheels are not held: after stop(), or in velocity mode once commands stop coming."""
        self.velocity_t = 0.0
        self.x = 0.0
        """Where the base really is along its travel, m."""
        self.blocked = False
        """Something stops the wheels (a fault hook): commands are taken, the base does not move."""
        self.x_at_startup = 0.0

    def motor_rad_to_translate(self, x_r: float) -> float:
        """base.py ``Base.motor_rad_to_translate``: wheel motor radians to metres of travel."""
        return x_r * METERS_PER_WHEEL_RAD

    def _report(self) -> None:
        """``x`` is odometry since this process's startup (base.py ``pull_status``: ``first_step``
        zeroes it); the wheels' ``pos`` are their boards' own positions, kept across processes."""
        self.status["x"] = self.x - self.x_at_startup
        self.left_wheel_status["pos"] = self.right_wheel_status["pos"] = self.x / METERS_PER_WHEEL_RAD

    def translate_by(self, x_m, v_m=None, a_m=None, stiffness=None, contact_thresh_N=None, contact_thresh=None):
        with self._robot.lock:
            self._robot.update()
            v = BASE_DEFAULT_VEL_M if v_m is None else min(abs(float(v_m)), BASE_MAX_VEL_M)
            if not self.fast_motion_allowed:
                v = min(v, SENTRY["limit_vel_m"])
            self.last_translate_speed = v
            self._pending = ("incr", float(x_m), v)

    def set_translate_velocity(self, v_m, a_m=None, stiffness=None, contact_thresh_N=None, contact_thresh=None):
        with self._robot.lock:
            self._robot.update()
            v = float(v_m)
            v = max(-BASE_MAX_VEL_M, min(BASE_MAX_VEL_M, v))
            self._pending = ("vel", v)

    def _push(self) -> None:
        if self._pending is None:
            return
        kind, *args = self._pending
        self._pending = None
        self.free = False
        for w in (self.left_wheel_status, self.right_wheel_status):
            w["in_guarded_event"] = 0
        if kind == "incr":
            x_m, v = args
            # the firmware's incremental mode: the measured position plus the increment
            self.mode, self.target, self.speed = "position", self.x + x_m, v
        else:
            self.mode, self.velocity = "velocity", args[0]
            self.velocity_t = self._robot._t

    def _update(self, dt: float, frozen: bool) -> None:
        x = self.x
        if frozen:
            new = x
            self.target = x
            self.mode = "position"
        elif self.free or self.blocked:
            new = x
        elif self.mode == "position":
            new = _toward(x, self.target, self.speed, dt)
        else:
            new = x + self.velocity * dt
            self.target = new
            if self._robot._t - self.velocity_t > WHEEL_WATCHDOG_S:  # no velocity command lately
                self.free, self.velocity = True, 0.0
        self.status["x_vel"] = (new - x) / dt if dt > 0 else 0.0
        self.x = new
        self._report()
        moving = int(new != x)
        self.left_wheel_status["is_moving"] = self.right_wheel_status["is_moving"] = moving

    def step_sentry(self, robot: "StretchStandIn") -> None:
        self.fast_motion_allowed = (
            robot.lift.status["pos"] < SENTRY["max_lift_height_m"]
            and robot.arm.status["pos"] < SENTRY["max_arm_extension_m"]
            and robot.end_of_arm.motors["wrist_yaw"].status["pos"] > SENTRY["min_wrist_yaw_rad"]
            if "wrist_yaw" in robot.end_of_arm.motors else False
        )


def _dxl_status(pos: float) -> dict[str, Any]:
    return {"timestamp_pc": 0.0, "comm_errors": 0, "pos": pos, "vel": 0.0, "effort": 0.0, "temp": 30.0,
            "shutdown": 0, "hardware_error": 0, "input_voltage_error": 0, "overheating_error": 0,
            "motor_encoder_error": 0, "electrical_shock_error": 0, "overload_error": 0, "stalled": 0,
            "stall_overload": 0, "pos_ticks": 0, "vel_ticks": 0, "effort_ticks": 0, "watchdog_errors": 0}


class _WristJoint:
    def __init__(self, name: str, pos: float, range_r: tuple[float, float] | None = None):
        self.name = name
        self.params = dict(DEX_WRIST.get(name, {"range_t": [0, 4095], "zero_t": 2048, "flip_encoder_polarity": 0, "gr": 1.0}))
        if range_r is None:
            a, b = (self.ticks_to_world_rad(t) for t in self.params["range_t"])
            range_r = (min(a, b), max(a, b))
        self.range_r = range_r
        self.free = False
        self.status = _dxl_status(pos)
        self.target = pos
        self.speed = WRIST_DEFAULT_VEL_R

    def ticks_to_world_rad(self, t: float) -> float:
        """dynamixel_hello_XL430.py ``ticks_to_world_rad``: (t - zero_t) in radians over the gear
        ratio ``gr``, sign flipped with ``flip_encoder_polarity``."""
        polarity = -1.0 if self.params["flip_encoder_polarity"] else 1.0
        return polarity * (t - self.params["zero_t"]) * 2 * 3.141592653589793 / 4096 / self.params["gr"]

    def _update(self, dt: float, frozen: bool) -> None:
        pos = self.status["pos"]
        new = pos if (frozen or self.free or self.status["hardware_error"]) else _toward(pos, self.target, self.speed, dt)
        self.status["vel"] = (new - pos) / dt if dt > 0 else 0.0
        self.status["pos"] = new


class _EndOfArm:
    def __init__(self, robot: "StretchStandIn", joints: dict[str, float]):
        self._robot = robot
        self.motors = {name: _WristJoint(name, pos) for name, pos in joints.items()}
        self.joints = list(self.motors)
        self.status = {name: m.status for name, m in self.motors.items()}

    def move_to(self, joint, x_r, v_r=None, a_r=None):
        with self._robot.lock:
            self._robot.update()
            m = self.motors[joint]
            if self._robot.pimu.status["runstop_event"] or m.status["hardware_error"]:
                return
            lo, hi = m.range_r  # clipped silently, as DynamixelHelloXL430.move_to does
            m.target = min(hi, max(lo, float(x_r)))
            m.free = False
            m.speed = WRIST_DEFAULT_VEL_R if v_r is None else abs(float(v_r))

    def move_by(self, joint, x_r, v_r=None, a_r=None):
        with self._robot.lock:
            self.move_to(joint, self.motors[joint].target + float(x_r), v_r, a_r)


class _Pimu:
    def __init__(self, robot: "StretchStandIn"):
        self._robot = robot
        self.status = {"voltage": 12.5, "current": 2.0, "temp": 30.0, "cpu_temp": 40.0, "runstop_event": False,
                       "bump_event_cnt": 0, "cliff_event": False, "low_voltage_alert": False,
                       "high_current_alert": False, "over_tilt_alert": False, "timestamp": 0.0}

    def runstop_event_trigger(self):
        with self._robot.lock:
            self._robot.update()
            self.status["runstop_event"] = True
            self._robot._drop_pending()

    def runstop_event_reset(self):
        with self._robot.lock:
            self._robot.update()
            self.status["runstop_event"] = False


class StretchStandIn:
    """Stand-in for ``stretch_body.robot.Robot`` (see the module docstring).

    Args:
        clock: time source (s).
        lift_m, arm_m: starting lift height and arm extension.
        wrist: starting wrist joint positions by name (default roll, yaw, pitch at 0).
        base_x_m: where the base starts along its travel (odometry starts at 0 at startup).
        homed: what ``is_homed()`` answers.
    """

    def __init__(self, *, clock: Callable[[], float] = time.monotonic, lift_m: float = 0.9, arm_m: float = 0.25,
                 wrist: dict[str, float] | None = None, base_x_m: float = 0.0, homed: bool = True,
                 legacy: bool = False):
        self.lock = threading.RLock()
        self.clock = clock
        self._t = clock()
        self.homed = homed
        self.started = False
        self.stopped = False
        self.pushes = 0
        self.pimu = _Pimu(self)
        self.base = _Base(self)
        self.base.x = self.base.target = float(base_x_m)
        self.base._report()
        self.lift = _Prismatic(self, "lift", (0.0, 1.1), lift_m, default_vel=0.1, max_vel=0.2)
        self.arm = _Prismatic(self, "arm", (0.0, 0.52), arm_m, default_vel=0.1, max_vel=0.2)
        joints = {"wrist_roll": 0.0, "wrist_yaw": 0.0, "wrist_pitch": -1.1} if wrist is None else dict(wrist)
        self.end_of_arm = _EndOfArm(self, joints)
        dex = {"wrist_pitch", "wrist_roll"} <= set(joints)
        self.params = {"tool": "tool_stretch_dex_wrist" if dex else "tool_stretch_gripper"}
        self.legacy = legacy
        self.handlers_installed = False
        self.head = None
        self.status = {"pimu": self.pimu.status, "base": self.base.status, "lift": self.lift.status,
                       "arm": self.arm.status, "head": {}, "wacc": {}, "end_of_arm": self.end_of_arm.status}

    # -------------------------------------------------------------- stretch_body.robot.Robot API

    def startup(self, start_non_dxl_thread=True, start_dxl_thread=True, start_sys_mon_thread=True) -> bool:
        with self.lock:
            self.update()
            self.started = True
            self.stopped = False
            self.base.x_at_startup = self.base.x
            self.base._report()
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():  # as Robot.startup does
            signal.signal(signal.SIGINT, _thread_service_shutdown)
            signal.signal(signal.SIGTERM, _thread_service_shutdown)
            self.handlers_installed = True
        return True

    def stop(self) -> None:
        """Robot.stop(): communication ends; steppers to safety mode (the base rolls freely, the
        arm floats), the wrist's torque off; the lift holds on its brake."""
        with self.lock:
            self.update()
            self.stopped = True
            self.base.free = self.arm.free = True
            for m in self.end_of_arm.motors.values():
                m.free = True

    def push_command(self) -> None:
        with self.lock:
            self.update()
            self.pushes += 1
            if self.pimu.status["runstop_event"]:
                self._drop_pending()
                return
            self.lift._push()
            self.arm._push()
            self.base._push()

    def get_status(self) -> dict:
        with self.lock:
            self.update()
            return self.status.copy()

    @property
    def is_homed(self) -> Callable[[], bool] | None:
        """``Robot.is_homed()`` from stretch_body 0.7; None with ``legacy=True`` (0.4-0.6 answer is_calibrated() only)."""
        return None if self.legacy else self.is_calibrated

    def is_calibrated(self) -> bool:
        return self.homed

    # -------------------------------------------------------------- simulation

    def _drop_pending(self) -> None:
        self.lift._pending = self.arm._pending = self.base._pending = None
        for j in (self.lift, self.arm):
            j.target = j.status["pos"]
        self.base.target = self.base.x
        self.base.mode, self.base.velocity = "position", 0.0
        for m in self.end_of_arm.motors.values():
            m.target = m.status["pos"]

    def update(self) -> None:
        """Integrate motion up to ``clock()``."""
        with self.lock:
            now = self.clock()
            dt = now - self._t
            if dt <= 0:
                return
            self._t = now
            frozen = bool(self.pimu.status["runstop_event"]) or not self.started
            for j in (self.lift, self.arm):
                j._update(dt, frozen or bool(j.motor_status["in_safety_event"]))
            self.base._update(dt, frozen)
            for m in self.end_of_arm.motors.values():
                m._update(dt, frozen)
            self.base.step_sentry(self)
            for d in (self.lift.status, self.arm.status, self.base.status):
                d["timestamp_pc"] = now
            for j in (self.lift, self.arm):  # the stepper board's own clock, in every status it sends
                j.motor_status["timestamp"] = now

    # -------------------------------------------------------------- fault hooks

    def press_runstop(self) -> None:
        self.pimu.runstop_event_trigger()

    def release_runstop(self) -> None:
        self.pimu.runstop_event_reset()

    def inject_safety_event(self, joint: str = "lift", on: bool = True) -> None:
        """A stepper (``lift``, ``arm``) enters its safety mode and stops."""
        with self.lock:
            getattr(self, joint).motor_status["in_safety_event"] = int(on)

    def inject_guarded_event(self, joint: str = "lift", on: bool = True) -> None:
        """A stepper's contact detection tripped (it pushed against something)."""
        with self.lock:
            getattr(self, joint).motor_status["in_guarded_event"] = int(on)

    def inject_blocked_base(self, on: bool = True) -> None:
        """The base is held back (a bed wheel, a cable): it takes commands but does not move."""
        with self.lock:
            self.update()
            self.base.blocked = on

    def inject_wrist_error(self, joint: str, bits: int = OVERLOAD_BIT) -> None:
        """A wrist Dynamixel reports Hardware Error Status ``bits`` (0x20 overload)."""
        with self.lock:
            st = self.end_of_arm.motors[joint].status
            st["hardware_error"] = bits
            for bit, name in HARDWARE_ERROR_BITS.items():
                st[f"{name}_error"] = int(bool(bits & (1 << bit)))
