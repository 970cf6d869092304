"""StretchBoardsEmulator: every USB device of a Stretch RE1 (with or without the Dex Wrist) on ptys.

The unmodified stretch_body 0.7.31 talks to it: ``Robot().startup()`` opens the pimu, the four
steppers, the wacc (Hello Robot RPC transport, :mod:`.boards`) and the two Dynamixel chains
(Protocol 2.0, :mod:`.dynamixel`); the fleet directory (:mod:`.fleet`) points every ``usb_name``
at a pty. Robot.startup starts *every* device in Robot.devices, the head included (robot.py
Robot.__init__ always creates head.Head(); a failed startup makes it return False), so the head
chain (head_pan 11, head_tilt 12, XL430-W250) is emulated too.

Conversions between joint units and motor units use the same parameters the fleet files give
stretch_body (robot_params_RE1V0.nominal_params): lift.py Lift.translate_m_to_motor_rad
(pinion_t 12, belt_pitch_m 0.005), arm.py Arm.translate_m_to_motor_rad (chain_pitch 0.0167,
chain_sprocket_teeth 10, gr_spur 3.875), base.py Base.translate_to_motor_rad (wheel_diameter_m
0.1016, gr 3.4), dynamixel_hello_XL430.py world_rad_to_ticks (zero_t, gr, flip_encoder_polarity).

What happens when the client dies (kill -9) mid-motion, as the firmware does it (no host
heartbeat exists for position modes; HelloController.cpp): a stepper in MODE_POS_TRAJ /
MODE_POS_TRAJ_INCR finishes its current move and holds there; a wheel in MODE_VEL_TRAJ keeps its
velocity until the velocity watchdog (1 s after the last ingested command, RE1 wheels
``enable_vel_watchdog: 1``) forces MODE_SAFETY (freewheel); the lift and arm have the watchdog
disabled (``enable_vel_watchdog: 0``), so a velocity command to them runs until the motion
limits. The Dynamixels keep their goal (their Bus Watchdog is only armed by stretch_body's
set_velocity, DynamixelHelloXL430.set_velocity -> enable_watchdog).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Callable

from skingrip_cli.dynamixel_facts import XM430_W350_MODEL
from skingrip_cli.emulators.stretch.boards import Pimu, Stepper, Wacc
from skingrip_cli.emulators.stretch.dynamixel import XL430_W250_MODEL, StretchDynamixelBus
from skingrip_cli.emulators.stretch.fleet import write_fleet
from skingrip_cli.stretch_facts import BOARD_FIRMWARE, NEWEST_FIRMWARE, minor

TICKS_PER_RAD = 4096 / (2 * math.pi)

# robot_params_RE1V0.nominal_params stepper gains (what the boards hold in flash; stretch_body
# overwrites them with RPC_SET_GAINS at Stepper.startup anyway)
_COMMON_GAINS = dict(pKp_d=8.0, pKi_d=0.0, pKd_d=40.0, pLPF=200, pKi_limit=200, vKp_d=0.17, vKi_d=0.005,
                     vKd_d=0, vLPF=30, vKi_limit=200, vTe_d=50, iMax_pos=2.8, iMax_neg=-2.8, phase_advance_d=1.8,
                     pos_near_setpoint_d=1.0, vel_near_setpoint_d=3.5, vel_status_LPF=10.0, effort_LPF=2.0,
                     safety_stiffness=1.0, i_safety_feedforward=0.0, safety_hold=0, enable_runstop=1,
                     enable_sync_mode=1, enable_guarded_mode=0, enable_vel_watchdog=0)
GAINS = {
    "hello-motor-lift": {**_COMMON_GAINS, "iMax_pos": 3.2, "iMax_neg": -3.2, "pos_near_setpoint_d": 6.0,
                         "safety_hold": 1, "safety_stiffness": 0.0, "i_safety_feedforward": 0.4,
                         "enable_guarded_mode": 1},
    "hello-motor-arm": {**_COMMON_GAINS, "iMax_pos": 3.2, "iMax_neg": -3.2, "pos_near_setpoint_d": 2.0,
                        "enable_guarded_mode": 1},
    "hello-motor-left-wheel": {**_COMMON_GAINS, "enable_vel_watchdog": 1},
    "hello-motor-right-wheel": {**_COMMON_GAINS, "enable_vel_watchdog": 1},
}

# Dynamixel joints: id, model, zero_t, gr, polarity (flip_encoder_polarity -> -1), per
# robot_params_RE1V0 (RE1V0_wrist_yaw, RE1V0_wrist_pitch_DW2, RE1V0_wrist_roll_DW2,
# RE1V0_stretch_gripper, head_pan, head_tilt) and the configuration zero_t values.
DXL_JOINTS = {
    "wrist_yaw": (13, XL430_W250_MODEL, 7175, 2.4, -1.0),
    "stretch_gripper": (14, XL430_W250_MODEL, 5212, 1.0, 1.0),
    "wrist_pitch": (15, XM430_W350_MODEL, 1024, 1.0, -1.0),
    "wrist_roll": (16, XM430_W350_MODEL, 2048, 1.0, 1.0),
    "head_pan": (11, XL430_W250_MODEL, 1165, 1.0, -1.0),
    "head_tilt": (12, XL430_W250_MODEL, 2048, 1.0, -1.0),
}
WRIST_PITCH_RANGE_RAD = ((2048 - 1024) * -1 / TICKS_PER_RAD, (730 - 1024) * -1 / TICKS_PER_RAD)
"""RE1V0_wrist_pitch_DW2 range_t [730, 2048] -> about [-1.571, +0.451] rad."""


def lift_m_to_motor_rad(x: float) -> float:
    d = 12 * 0.005 / math.pi
    return x / (d / 2)


def arm_m_to_motor_rad(x: float) -> float:
    return x / (0.0167 * 10 / 3.875 / (2 * math.pi))


def base_m_to_motor_rad(x: float) -> float:
    return x * 2 * 3.4 / 0.1016


def dxl_rad_to_ticks(joint: str, rad: float) -> int:
    _, _, zero, gr, pol = DXL_JOINTS[joint]
    return int(round(rad * gr * pol * TICKS_PER_RAD + zero))


def dxl_ticks_to_rad(joint: str, ticks: float) -> float:
    _, _, zero, gr, pol = DXL_JOINTS[joint]
    return pol * (ticks - zero) / TICKS_PER_RAD / gr


class MotionLog:
    """Thread-safe list of (monotonic_time, joint, position); call it to get a copy."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[float, str, float]] = []

    def append(self, item: tuple[float, str, float]) -> None:
        with self._lock:
            self._items.append(item)

    def __call__(self) -> list[tuple[float, str, float]]:
        with self._lock:
            return list(self._items)

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def since(self, t: float) -> list[tuple[float, str, float]]:
        with self._lock:
            return [x for x in self._items if x[0] >= t]


class StretchBoardsEmulator:
    """A Stretch RE1's boards on ptys, for the real stretch_body.

    Args:
        root_dir: becomes ``HELLO_FLEET_PATH``; the fleet directory is ``root_dir/fleet_id``.
        dex_wrist: True: ``tool_stretch_dex_wrist`` (wrist_yaw, wrist_pitch, wrist_roll,
            stretch_gripper). False: a standard RE1 ``tool_stretch_gripper`` (wrist_yaw and
            gripper only; no pitch/roll servos on the bus).
        homed: the steppers report pos_calibrated and the servos' calibrated flag (661) is 1.
        initial: lift_m, arm_m, base_x_m, wrist_yaw, wrist_pitch, wrist_roll (rad).
        stretch_body: the release whose robots this one looks like (a version tuple; default the
            newest): the fleet directory in its layout (:func:`~skingrip_cli.emulators.stretch.fleet.write_fleet`)
            and boards that print the newest firmware it speaks
            (:data:`~skingrip_cli.stretch_facts.NEWEST_FIRMWARE`).
        firmware: the boards' firmware generation instead (``p2`` ... ``p5``,
            :data:`~skingrip_cli.stretch_facts.BOARD_FIRMWARE`): a robot whose firmware is older or
            newer than its stretch_body speaks.
        clock: the time source of the motion (monotonic seconds).
        effort_fn: ``effort_fn(joint) -> effort_pct`` added to a stepper joint's effort
            ("lift", "arm", "base_left", "base_right"); see :meth:`set_effort` for a constant.
    """

    STEPPER_JOINTS = {"hello-motor-lift": "lift", "hello-motor-arm": "arm",
                      "hello-motor-left-wheel": "base_left", "hello-motor-right-wheel": "base_right"}

    def __init__(self, root_dir: Path, *, fleet_id: str = "stretch-re1-1001", dex_wrist: bool = True,
                 homed: bool = True, initial: dict[str, float] | None = None,
                 clock: Callable[[], float] = time.monotonic, effort_fn: Callable[[str], float] | None = None,
                 stretch_body: tuple[int, int, int] = (0, 7, 31), firmware: str | None = None):
        self.root_dir = Path(root_dir)
        self.stretch_body = stretch_body
        self.firmware = firmware or NEWEST_FIRMWARE[minor(stretch_body)]
        if self.firmware not in BOARD_FIRMWARE:
            raise ValueError(f"unknown firmware generation {self.firmware!r}: one of {', '.join(BOARD_FIRMWARE)}")
        fw = BOARD_FIRMWARE[self.firmware]
        self.fleet_id = fleet_id
        self.dex_wrist = dex_wrist
        self.homed = homed
        self.clock = clock
        self.effort_fn = effort_fn
        self._efforts: dict[str, float] = {}
        init = {"lift_m": 0.5, "arm_m": 0.1, "base_x_m": 0.0, "wrist_yaw": 0.0, "wrist_pitch": 0.0, "wrist_roll": 0.0}
        init.update(initial or {})
        self.initial = init
        self.lock = threading.RLock()
        self.motion_log = MotionLog()
        self._last_logged: dict[str, float] = {}
        self._stop = threading.Event()
        self._physics: threading.Thread | None = None
        self.started = False

        self.pimu = Pimu(self.lock, clock, firmware=fw["pimu"])
        self.wacc = Wacc(self.lock, clock, firmware=fw["wacc"])
        start = {"hello-motor-lift": lift_m_to_motor_rad(init["lift_m"]),
                 "hello-motor-arm": arm_m_to_motor_rad(init["arm_m"]),
                 "hello-motor-left-wheel": base_m_to_motor_rad(init["base_x_m"]),
                 "hello-motor-right-wheel": base_m_to_motor_rad(init["base_x_m"])}
        self.steppers: dict[str, Stepper] = {
            name: Stepper(name, joint, self.lock, clock, self.pimu, GAINS[name], position=start[name],
                          calibrated=homed, firmware=fw["stepper"], effort_fn=self._effort, on_move=self._stepper_moved)
            for name, joint in self.STEPPER_JOINTS.items()
        }
        wrist_joints = ["wrist_yaw", "stretch_gripper"] + (["wrist_pitch", "wrist_roll"] if dex_wrist else [])
        self.wrist_joints = wrist_joints
        self.wrist_bus = StretchDynamixelBus(
            {DXL_JOINTS[j][0]: (DXL_JOINTS[j][1], dxl_rad_to_ticks(j, init.get(j, 0.0))) for j in wrist_joints},
            calibrated=homed, clock=clock)
        self.head_bus = StretchDynamixelBus(
            {DXL_JOINTS[j][0]: (DXL_JOINTS[j][1], dxl_rad_to_ticks(j, 0.0)) for j in ("head_pan", "head_tilt")},
            calibrated=homed, clock=clock)

    # ------------------------------------------------------------------ lifecycle

    @property
    def env(self) -> dict:
        return {"HELLO_FLEET_PATH": str(self.root_dir), "HELLO_FLEET_ID": self.fleet_id}

    def devices(self) -> dict:
        """Each USB device by its udev name (``hello-pimu``, ``hello-motor-lift``, ...): its
        :class:`~skingrip_cli.emulators.pty.PtyDevice`."""
        return {"hello-pimu": self.pimu, "hello-wacc": self.wacc, "hello-dynamixel-wrist": self.wrist_bus,
                "hello-dynamixel-head": self.head_bus, **self.steppers}

    @property
    def ports(self) -> dict[str, str]:
        return {name: d.path for name, d in self.devices().items()}

    @property
    def fleet_dir(self) -> Path:
        return self.root_dir / self.fleet_id

    def start(self) -> "StretchBoardsEmulator":
        if self.started:
            return self
        write_fleet(self.root_dir, self.fleet_id, self.ports, dex_wrist=self.dex_wrist, stretch_body=self.stretch_body)
        for board in (self.pimu, self.wacc, *self.steppers.values()):
            board.start()
        self.wrist_bus.start()
        self.head_bus.start()
        for j, v in self.joints().items():
            self._last_logged[j] = v
        self._physics = threading.Thread(target=self._run_physics, name="stretch-physics", daemon=True)
        self._physics.start()
        self.started = True
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._physics is not None:
            self._physics.join(timeout=2.0)
        for board in (self.pimu, self.wacc, *self.steppers.values()):
            board.stop()
        self.wrist_bus.stop()
        self.head_bus.stop()
        self.started = False

    def __enter__(self) -> "StretchBoardsEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ physics

    def _run_physics(self) -> None:
        while not self._stop.is_set():
            now = self.clock()
            with self.lock:
                for s in self.steppers.values():
                    s.tick(now)
            self._log_dynamixels(now)
            self._stop.wait(0.002)

    def _stepper_moved(self, name: str, _pos: float) -> None:
        joint = "base_x_m" if name in ("hello-motor-left-wheel", "hello-motor-right-wheel") else (
            "lift_m" if name == "hello-motor-lift" else "arm_m")
        value = self._stepper_joint(joint)
        if self._last_logged.get(joint) != value:
            self._last_logged[joint] = value
            self.motion_log.append((time.monotonic(), joint, value))

    def _log_dynamixels(self, _now: float) -> None:
        for j in ("wrist_yaw", "wrist_pitch", "wrist_roll"):
            if j not in self.wrist_joints:
                continue
            v = self._dxl_joint(j)
            if abs(self._last_logged.get(j, v) - v) > 1e-9:
                self.motion_log.append((time.monotonic(), j, v))
            self._last_logged[j] = v

    def _effort(self, joint: str) -> float:
        total = self._efforts.get(joint, 0.0)
        if self.effort_fn is not None:
            total += float(self.effort_fn(joint))
        return total

    def set_effort(self, joint: str, effort_pct: float) -> None:
        """A constant external effort (effort_pct, joint frame) on "lift", "arm", "base_left" or
        "base_right" (0 to remove), added to ``effort_fn``'s."""
        with self.lock:
            self._efforts[joint] = float(effort_pct)

    # ------------------------------------------------------------------ truth

    def _stepper_joint(self, joint: str) -> float:
        if joint == "lift_m":
            return self.steppers["hello-motor-lift"].pos / lift_m_to_motor_rad(1.0)
        if joint == "arm_m":
            return self.steppers["hello-motor-arm"].pos / arm_m_to_motor_rad(1.0)
        left = self.steppers["hello-motor-left-wheel"].pos
        right = self.steppers["hello-motor-right-wheel"].pos
        # base.py Base.__update_status: forward travel = mean of the two wheels' distances
        return (left + right) / 2.0 / base_m_to_motor_rad(1.0)

    def _dxl_joint(self, joint: str) -> float:
        mid = DXL_JOINTS[joint][0]
        bus = self.head_bus if joint.startswith("head") else self.wrist_bus
        return dxl_ticks_to_rad(joint, bus.present_position(mid))

    def joints(self) -> dict[str, float]:
        """Current truth: lift_m, arm_m, base_x_m (forward travel), wrist_yaw/pitch/roll (rad; pitch
        and roll absent without the Dex Wrist)."""
        with self.lock:
            out = {j: self._stepper_joint(j) for j in ("lift_m", "arm_m", "base_x_m")}
        for j in ("wrist_yaw", "wrist_pitch", "wrist_roll"):
            if j in self.wrist_joints:
                out[j] = self._dxl_joint(j)
        return out

    def stepper(self, joint: str) -> Stepper:
        """The board behind "lift", "arm", "base_left" or "base_right" (for inspection)."""
        return next(s for s in self.steppers.values() if s.joint == joint)

    # ------------------------------------------------------------------ runstop

    def press_runstop(self) -> None:
        """The runstop button pressed (RunstopManager: runstop becomes active)."""
        with self.lock:
            self.pimu.press_runstop()

    def release_runstop(self) -> None:
        """The button held 2 s (RunstopManager's reset): runstop no longer active."""
        with self.lock:
            self.pimu.release_runstop()

    @property
    def runstop_active(self) -> bool:
        return self.pimu.runstop_active
