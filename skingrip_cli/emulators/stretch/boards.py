"""The Stretch RE1's Hello Robot boards (pimu, four steppers, wacc), each answering RPCs on a pty.

Every behaviour here is written from the two sides of the wire, without copying either:

* the client: stretch_body 0.7.31 (``stepper.py``, ``pimu.py``, ``wacc.py``, ``transport.py``),
  which fixes the RPC ids, the packed struct layouts and the protocol each firmware version maps to;
* the firmware: hello-robot/stretch_firmware (``arduino/hello_stepper/HelloController.cpp``,
  ``Common.h``; ``arduino/hello_pimu/RunstopManager.cpp``, ``Common.h``; ``hello_wacc/Common.h``),
  for what the board does with a command.

Units: a stepper works in motor radians in the *joint* frame (the firmware applies
``flip_encoder_polarity`` to the encoder and ``flip_effort_polarity`` to the effort before it
reports them, HelloController.cpp stepHelloController), so the emulator keeps every stepper
quantity in the frame stretch_body sees.
"""

from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass
from typing import Callable

from skingrip_cli.emulators.pty import PtyDevice
from skingrip_cli.emulators.stretch.framing import FrameSplitter, RpcServer, decode_frame, encode_frame

# Firmware strings an RE1 reports after the current firmware update (stretch_firmware Common.h:
# FIRMWARE_VERSION_HR "Stepper.v0.7.5p5", FIRMWARE_VERSION "Pimu.v0.7.0p5", "Wacc.v0.5.1p3").
# stretch_body 0.7.31 takes the protocol from the text after the last 'p' (stepper.py
# StepperBase.unpack_board_info) and knows stepper p0-p5, pimu p0-p6, wacc p0-p3; transport V1
# because the version is above 0.3 (transport.py Transport.configure_version).
STEPPER_FIRMWARE = "Stepper.v0.7.5p5"
PIMU_FIRMWARE = "Pimu.v0.7.0p5"
WACC_FIRMWARE = "Wacc.v0.5.1p3"
# Board variants: the firmware prints "<Board>.<BOARD_VARIANT>" (HelloController.cpp setupBoardVariants
# sprintf "Stepper.%d"); an RE1 is variant 0, which stretch_body reads as hardware_id 0.
RE1_VARIANT = 0

STEPPER_TYPES = {"hello-motor-left-wheel": 1, "hello-motor-right-wheel": 2, "hello-motor-arm": 3, "hello-motor-lift": 4}


def _cstr(s: str, n: int = 20) -> bytes:
    return s.encode()[:n].ljust(n, b"\x00")


# ============================================================== serving


class Board(PtyDevice):
    """One USB board: a pty, a thread that decodes frames and answers them through an RpcServer.

    ``lock`` is the fleet's lock: RPC handling and the physics step never interleave.
    """

    name = "board"

    def __init__(self, lock: threading.RLock, clock: Callable[[], float]):
        super().__init__()
        self.lock = lock
        self.clock = clock
        self.t0 = clock()
        self.server = RpcServer(self._handle_locked)
        self._splitter = FrameSplitter()
        self.rpc_counts: dict[int, int] = {}
        self.errors: list[BaseException] = []

    def timestamp_us(self) -> int:
        return int((self.clock() - self.t0) * 1e6)

    def _thread_name(self) -> str:
        return f"stretch-{self.name}"

    def serve(self) -> None:
        while self.serving:
            data = self._pty.read(0.05)
            if not data:
                continue
            for block in self._splitter.feed(data):
                payload = decode_frame(block)
                if payload is None:
                    continue  # bad CRC: no answer, the client times out and resets its buffers
                try:
                    answer = self.server.on_frame(payload)
                except Exception as exc:  # keep serving; a test can look at .errors
                    self.errors.append(exc)
                    answer = None
                if answer is not None:
                    self._pty.write(encode_frame(answer))

    def _handle_locked(self, rpc: bytes) -> bytes:
        with self.lock:
            self.rpc_counts[rpc[0]] = self.rpc_counts.get(rpc[0], 0) + 1
            return self.handle(rpc)

    def handle(self, rpc: bytes) -> bytes:  # pragma: no cover - overridden
        raise NotImplementedError


# ============================================================== pimu


class Pimu(Board):
    """hello-pimu. RPC ids and struct layouts per stretch_body pimu.py PimuBase (RPC_*,
    pack_config, pack_trigger, Pimu_Protocol_P5.unpack_status) and stretch_firmware
    hello_pimu/Common.h (Pimu_Status, Pimu_Motor_Sync_Reply, Pimu_Board_Info).

    Runstop per hello_pimu/RunstopManager.cpp RunstopManager::step: a button press (or
    TRIGGER_RUNSTOP_ON) makes the runstop active; it is released by holding the button 2 s or
    by TRIGGER_RUNSTOP_RESET (deactivate_runstop). The status bit STATE_RUNSTOP_EVENT is
    ``active and config.stop_at_runstop``. The steppers see the runstop line (on an RE1 the
    runstop and motor-sync share one line, pimu.py PimuBase.is_ready_for_sync comment).
    """

    name = "pimu"
    RPC_SET_PIMU_CONFIG, RPC_GET_PIMU_STATUS, RPC_SET_PIMU_TRIGGER, RPC_GET_PIMU_BOARD_INFO = 1, 3, 5, 7
    RPC_SET_MOTOR_SYNC, RPC_READ_TRACE, RPC_GET_PIMU_STATUS_AUX = 9, 11, 13
    RPC_LOAD_TEST_PULL, RPC_LOAD_TEST_PUSH = 15, 17
    STATE_RUNSTOP_EVENT, STATE_FAN_ON, STATE_BUZZER_ON = 16, 64, 128
    TRIGGER_BOARD_RESET, TRIGGER_RUNSTOP_RESET, TRIGGER_CLIFF_EVENT_RESET = 1, 2, 4
    TRIGGER_BUZZER_ON, TRIGGER_BUZZER_OFF, TRIGGER_FAN_ON, TRIGGER_FAN_OFF = 8, 16, 32, 64
    TRIGGER_IMU_RESET, TRIGGER_RUNSTOP_ON, TRIGGER_BEEP = 128, 256, 512

    def __init__(self, lock, clock, *, firmware: str = PIMU_FIRMWARE, voltage_v: float = 12.4):
        super().__init__(lock, clock)
        self.firmware = firmware
        self.runstop_active = False
        self.stop_at_runstop = True  # pimu.config.stop_at_runstop (RE1V0 nominal 1) until a config arrives
        self.fan_on = False
        self.buzzer_on = False
        self.sync_count = 0
        self.bump_event_cnt = 0
        self.voltage_v = voltage_v
        self.current_a = 2.0
        self.config_raw = b""
        self.triggers_seen = 0

    # the line the steppers see
    @property
    def runstop_line(self) -> bool:
        return self.runstop_active and self.stop_at_runstop

    def press_runstop(self) -> None:
        self.runstop_active = True

    def release_runstop(self) -> None:
        self.runstop_active = False

    def _status(self) -> bytes:
        imu = struct.pack("<17f", 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                          1.0, 0.0, 0.0, 0.0, 0.0)
        # raw ADC values the way pimu.py PimuBase.get_voltage / get_current_shunt / get_temp read them
        v_raw = self.voltage_v * 1024 / 20.0
        i_raw = self.current_a * 1000 * 0.408 * 1024 / 3300.0
        t_raw = (30.0 * 19.5 + 400) * 1024 / 3300.0
        state = 0
        if self.runstop_line:
            state |= self.STATE_RUNSTOP_EVENT
        if self.fan_on:
            state |= self.STATE_FAN_ON
        if self.buzzer_on:
            state |= self.STATE_BUZZER_ON
        body = imu + struct.pack("<3f4fIQHff", v_raw, i_raw, t_raw, 0.0, 0.0, 0.0, 0.0, state,
                                 self.timestamp_us(), self.bump_event_cnt & 0xFFFF, 0.0, 0.0)
        if self.firmware.endswith("p6"):
            body += b"\x00"  # over_tilt_type (pimu.py Pimu_Protocol_P6.unpack_status)
        return body

    def handle(self, rpc: bytes) -> bytes:
        rid, data = rpc[0], rpc[1:]
        if rid == self.RPC_GET_PIMU_BOARD_INFO:
            return bytes([rid + 1]) + _cstr(f"Pimu.{RE1_VARIANT}") + _cstr(self.firmware)
        if rid == self.RPC_GET_PIMU_STATUS:
            return bytes([rid + 1]) + self._status()
        if rid == self.RPC_SET_PIMU_CONFIG:
            self.config_raw = bytes(data)
            # pimu.py PimuBase.pack_config: 4 cliff_zero + 5 floats, then stop_at_cliff, stop_at_runstop
            if len(data) >= 38:
                self.stop_at_runstop = bool(data[37])
            return bytes([rid + 1])
        if rid == self.RPC_SET_PIMU_TRIGGER:
            trg = struct.unpack_from("<I", data)[0] if len(data) >= 4 else 0
            self.triggers_seen |= trg
            if trg & self.TRIGGER_RUNSTOP_RESET:
                self.runstop_active = False
            if trg & self.TRIGGER_RUNSTOP_ON:
                self.runstop_active = True
            if trg & self.TRIGGER_FAN_ON:
                self.fan_on = True
            if trg & self.TRIGGER_FAN_OFF:
                self.fan_on = False
            if trg & self.TRIGGER_BUZZER_ON:
                self.buzzer_on = True
            if trg & self.TRIGGER_BUZZER_OFF:
                self.buzzer_on = False
            return bytes([rid + 1]) + struct.pack("<I", trg)
        if rid == self.RPC_SET_MOTOR_SYNC:
            # Each accepted sync pulse increments the count (pimu.py Pimu_Protocol_P3.trigger_motor_sync
            # warns of an overrun when it does not); the steppers in sync mode take their queued command.
            self.sync_count += 1
            return bytes([rid + 1]) + struct.pack("<h", ((self.sync_count + 0x8000) & 0xFFFF) - 0x8000)
        if rid == self.RPC_GET_PIMU_STATUS_AUX:
            return bytes([rid + 1]) + struct.pack("<H", 0)
        if rid == self.RPC_LOAD_TEST_PUSH:
            return bytes([rid + 1])
        if rid == self.RPC_LOAD_TEST_PULL:
            return bytes([rid + 1]) + bytes((i + 1) % 256 for i in range(1024))
        if rid == self.RPC_READ_TRACE:
            return bytes([rid + 1, 0, 2]) + bytes(44)
        return bytes([rid + 1])


# ============================================================== wacc


class Wacc(Board):
    """hello-wacc. Per stretch_body wacc.py WaccBase (RPC ids, pack_config, pack_command,
    Wacc_Protocol_P2.unpack_status) and stretch_firmware hello_wacc/Common.h."""

    name = "wacc"

    def __init__(self, lock, clock, *, firmware: str = WACC_FIRMWARE):
        super().__init__(lock, clock)
        self.firmware = firmware
        self.d2 = self.d3 = 0
        self.single_tap_count = 0

    def handle(self, rpc: bytes) -> bytes:
        rid, data = rpc[0], rpc[1:]
        if rid == 7:  # RPC_GET_WACC_BOARD_INFO
            return bytes([8]) + _cstr(f"Wacc.{RE1_VARIANT}") + _cstr(self.firmware)
        if rid == 3:  # RPC_GET_WACC_STATUS
            return bytes([4]) + struct.pack("<3fh4BIIQI", 0.0, 0.0, 9.81, 0, 0, 0, self.d2, self.d3,
                                            self.single_tap_count, 0, self.timestamp_us(), 0)
        if rid == 5:  # RPC_SET_WACC_COMMAND: d2 u8, d3 u8, trigger u32
            if len(data) >= 2:
                self.d2, self.d3 = data[0], data[1]
            return bytes([6])
        if rid == 1:  # RPC_SET_WACC_CONFIG
            return bytes([2])
        if rid == 9:  # RPC_READ_TRACE
            return bytes([10, 0, 2]) + bytes(44)
        if rid == 13:  # RPC_LOAD_TEST_PULL
            return bytes([14]) + bytes((i + 1) % 256 for i in range(1024))
        return bytes([rid + 1])


# ============================================================== stepper

MODE_SAFETY, MODE_FREEWHEEL, MODE_HOLD, MODE_POS_PID, MODE_VEL_PID = 0, 1, 2, 3, 4
MODE_POS_TRAJ, MODE_VEL_TRAJ, MODE_CURRENT, MODE_POS_TRAJ_INCR, MODE_POS_TRAJ_WAYPOINT = 5, 6, 7, 8, 9
MOTION_MODES = (MODE_POS_TRAJ, MODE_POS_TRAJ_INCR, MODE_VEL_TRAJ, MODE_POS_TRAJ_WAYPOINT, MODE_POS_PID, MODE_VEL_PID)

DIAG_POS_CALIBRATED, DIAG_RUNSTOP_ON, DIAG_NEAR_POS_SETPOINT, DIAG_NEAR_VEL_SETPOINT = 1, 2, 4, 8
DIAG_IS_MOVING, DIAG_AT_CURRENT_LIMIT, DIAG_IS_MG_ACCELERATING, DIAG_IS_MG_MOVING = 16, 32, 64, 128
DIAG_CALIBRATION_RCVD, DIAG_IN_GUARDED_EVENT, DIAG_IN_SAFETY_EVENT, DIAG_WAITING_ON_SYNC = 256, 512, 1024, 2048
DIAG_IN_SYNC_MODE = 16384

CONFIG_SAFETY_HOLD, CONFIG_ENABLE_RUNSTOP, CONFIG_ENABLE_SYNC_MODE = 1, 2, 4
CONFIG_ENABLE_GUARDED_MODE, CONFIG_ENABLE_VEL_WATCHDOG = 8, 64

TRIGGER_MARK_POS, TRIGGER_RESET_MOTION_GEN, TRIGGER_BOARD_RESET = 1, 2, 4
TRIGGER_RESET_POS_CALIBRATED, TRIGGER_POS_CALIBRATED, TRIGGER_MARK_POS_ON_CONTACT = 16, 32, 64

GUARDED_EFF_THRESH_S = 0.050  # HelloController.cpp GUARDED_EFF_THRESH 50 control cycles (1 kHz): 50 ms
VEL_WATCHDOG_S = 1.0          # HelloController.cpp vel_watchdog=TC4_LOOP_RATE "counts down from 1s"
MA_PER_TICK_RE1 = (3300 / 255) / (10 * 0.1)  # stepper.py current_to_effort_ticks, hardware_id 0

GAIN_NAMES = ("pKp_d", "pKi_d", "pKd_d", "pLPF", "pKi_limit", "vKp_d", "vKi_d", "vKd_d", "vLPF",
              "vKi_limit", "vTe_d", "iMax_pos", "iMax_neg", "phase_advance_d", "pos_near_setpoint_d",
              "vel_near_setpoint_d", "vel_status_LPF", "effort_LPF", "safety_stiffness",
              "i_safety_feedforward")


@dataclass
class Command:
    """stretch_firmware hello_stepper/Common.h struct Command (stepper.py StepperBase.pack_command)."""

    mode: int = MODE_SAFETY
    x_des: float = 0.0
    v_des: float = 0.0
    a_des: float = 0.0
    stiffness: float = 1.0
    i_feedforward: float = 0.0
    i_contact_pos: float = 0.0
    i_contact_neg: float = 0.0
    incr_trigger: int = 0

    @classmethod
    def unpack(cls, data: bytes) -> "Command":
        return cls(*struct.unpack_from("<B7fB", data))


@dataclass
class MotionGenerator:
    """Trapezoidal motion generator (the firmware's MotionGenerator: follow x_des at vmax / amax,
    safe_switch_on(x, v) starting from the measured state). Units: rad, rad/s, rad/s^2."""

    x: float = 0.0
    v: float = 0.0
    a: float = 0.0
    vmax: float = 1.0
    amax: float = 1.0

    def switch_on(self, x: float, v: float) -> None:
        self.x, self.v, self.a = x, v, 0.0

    def update(self, target: float, dt: float) -> float:
        vmax, amax = max(abs(self.vmax), 1e-9), max(abs(self.amax), 1e-9)
        err = target - self.x
        if abs(err) < 1e-9 and abs(self.v) < amax * dt:
            self.x, self.v, self.a = target, 0.0, 0.0
            return self.x
        stop_dist = self.v * self.v / (2 * amax)
        direction = 1.0 if err > 0 else -1.0
        if self.v * direction > 0 and abs(err) <= stop_dist + abs(self.v) * dt * 0.5:
            desired_v = 0.0  # time to brake
        else:
            desired_v = direction * vmax
        dv = max(-amax * dt, min(amax * dt, desired_v - self.v))
        v_new = self.v + dv
        x_new = self.x + 0.5 * (self.v + v_new) * dt
        # arriving: do not overshoot the target
        if (target - x_new) * direction < 0 or (abs(target - x_new) < abs(v_new) * dt and abs(v_new) <= amax * dt * 2):
            x_new, v_new, dv = target, 0.0, 0.0
        self.a = dv / dt if dt > 0 else 0.0
        self.x, self.v = x_new, v_new
        return self.x

    @property
    def moving(self) -> bool:
        return abs(self.v) > 1e-9

    @property
    def accelerating(self) -> bool:
        return abs(self.a) > 1e-9


@dataclass
class VelocityGenerator:
    """The firmware's VelocityGenerator: ramp the velocity to v_des at amax, integrate position."""

    x: float = 0.0
    v: float = 0.0
    a: float = 0.0
    amax: float = 1.0

    def switch_on(self, x: float, v: float) -> None:
        self.x, self.v, self.a = x, v, 0.0

    def update(self, v_des: float, dt: float) -> float:
        amax = max(abs(self.amax), 1e-9)
        dv = max(-amax * dt, min(amax * dt, v_des - self.v))
        v_new = self.v + dv
        self.x += 0.5 * (self.v + v_new) * dt
        self.a = dv / dt if dt > 0 else 0.0
        self.v = v_new
        return self.x


class Stepper(Board):
    """A hello-motor-* stepper board running Stepper firmware (protocol p5).

    What the control loop does, per stretch_firmware HelloController.cpp stepHelloController:

    * **Safety / runstop** - every cycle, if the runstop line is active and the gains enable it
      (``CONFIG_ENABLE_RUNSTOP``), or the velocity watchdog has run out and
      ``CONFIG_ENABLE_VEL_WATCHDOG`` is set, both the active and the *incoming* command mode are
      forced to MODE_SAFETY. The incoming one is overwritten before it is ingested, so a command
      sent while runstopped is taken as MODE_SAFETY: it is dropped, never replayed after the
      release, and the joint stays in MODE_SAFETY until the next command arrives. (The firmware
      sets ``safety_override`` and clears it on the next line, so DIAG_IN_SAFETY_EVENT is never
      reported; we reproduce that.)
    * **MODE_SAFETY** - ``CONFIG_SAFETY_HOLD`` (gains.safety_hold) off: motor current zero and the
      drivers disabled (free to backdrive: wheels, arm). On: hold ``hold_pos`` with
      ``safety_stiffness`` times the PID plus ``i_safety_feedforward`` (the RE1 lift: stiffness 0,
      0.4 A feed-forward, a gravity-compensated float). We model both as "stays where it is" (no
      gravity or external motion model), with zero effort when free.
    * **Sync mode** (gains.enable_sync_mode) - a new command waits until the pimu's next motor sync
      (RPC_SET_MOTOR_SYNC) unless its mode is MODE_SAFETY ("Don't require sync to go into safety").
    * **Ingesting a command** - clears ``guarded_override`` ("Reset on new command"); in
      MODE_POS_TRAJ_INCR with a new ``incr_trigger`` the target becomes the *measured* position
      plus the increment (``x_des_incr = yw + rad_to_deg(cmd_in.x_des)``, the previous target is
      not used); on a mode change the motion generator restarts from the measured position and
      velocity; v/a limits update on the fly; the velocity watchdog is re-armed (1 s).
    * **Velocity watchdog** - counts down only in MODE_VEL_TRAJ / MODE_VEL_PID; refreshed by each
      ingested command. With the RE1 wheels' ``enable_vel_watchdog: 1`` a velocity command that is
      not renewed for 1 s puts the wheel in MODE_SAFETY (freewheel).
    * **Motion limits** (RPC_SET_MOTION_LIMITS) clamp MODE_POS_TRAJ targets, and MODE_POS_TRAJ_INCR
      targets when the joint is calibrated.
    * **Guarded mode** (``CONFIG_ENABLE_GUARDED_MODE``) - when the filtered effort exceeds the
      command's ``i_contact_pos`` / ``i_contact_neg`` for more than 50 control cycles (50 ms),
      ``guarded_event`` counts up every further cycle and, in a motion mode, the joint latches
      ``guarded_override`` (DIAG_IN_GUARDED_EVENT), sets ``hold_pos`` to the measured position and
      switches to MODE_SAFETY (hold or freewheel as above). It stays latched until the next command
      is ingested; disabling guarded mode clears the latch and the counter.

    External effort: ``effort_fn(joint) -> effort_pct`` (stretch_body's effort_pct units, -100..100,
    the joint frame) is added to the feed-forward effort while the motor is powered.
    """

    RPC_SET_COMMAND, RPC_GET_STATUS, RPC_SET_GAINS, RPC_SET_TRIGGER = 1, 3, 5, 9
    RPC_READ_GAINS_FROM_FLASH, RPC_SET_MENU_ON, RPC_GET_STEPPER_BOARD_INFO = 13, 15, 17
    RPC_SET_MOTION_LIMITS, RPC_SET_NEXT_TRAJECTORY_SEG, RPC_START_NEW_TRAJECTORY = 19, 21, 23
    RPC_RESET_TRAJECTORY, RPC_READ_TRACE, RPC_GET_STATUS_AUX = 25, 27, 29
    RPC_LOAD_TEST_PUSH, RPC_LOAD_TEST_PULL, RPC_SET_STEPPER_TYPE, RPC_READ_STEPPER_TYPE_FROM_FLASH = 7, 31, 33, 35

    def __init__(self, name: str, joint: str, lock, clock, pimu: Pimu, gains: dict, *,
                 position: float = 0.0, calibrated: bool = True, firmware: str = STEPPER_FIRMWARE,
                 effort_fn: Callable[[str], float] | None = None,
                 on_move: Callable[[str, float], None] | None = None):
        super().__init__(lock, clock)
        self.name = name
        self.joint = joint
        self.firmware = firmware
        self.pimu = pimu
        self.effort_fn = effort_fn
        self.on_move = on_move
        self.gains = {k: float(gains.get(k, 0.0)) for k in GAIN_NAMES}
        self.config = 0
        for bit, key in ((CONFIG_SAFETY_HOLD, "safety_hold"), (CONFIG_ENABLE_RUNSTOP, "enable_runstop"),
                         (CONFIG_ENABLE_SYNC_MODE, "enable_sync_mode"),
                         (CONFIG_ENABLE_GUARDED_MODE, "enable_guarded_mode"),
                         (CONFIG_ENABLE_VEL_WATCHDOG, "enable_vel_watchdog")):
            if gains.get(key):
                self.config |= bit
        self.gains_raw = b""
        self.pos = float(position)
        self.vel = 0.0
        self.cmd = Command()
        self.cmd_in = Command()
        self.dirty_cmd = False
        self.mg = MotionGenerator(x=self.pos)
        self.vg = VelocityGenerator(x=self.pos)
        self.x_des_incr = self.pos
        self.hold_pos = self.pos
        self.pos_calibrated = calibrated
        self.motion_limits: tuple[float, float] | None = None
        self.guarded_override = False
        self.guarded_event_cnt = 0
        self._over_s = 0.0
        self.vel_watchdog_s = VEL_WATCHDOG_S
        self.sync_seen = pimu.sync_count
        self.runstop_on = False
        self.waiting_on_sync = False
        self.effort_pct = 0.0
        self.cmd_cnt_rpc = 0
        self.cmd_cnt_exec = 0
        self.ctrl_cycle_cnt = 0
        self.commands_dropped_by_runstop = 0
        self.last_t = clock()

    # ---------------------------------------------------------- helpers

    @property
    def i_max(self) -> tuple[float, float]:
        return abs(self.gains["iMax_pos"]) or 3.2, abs(self.gains["iMax_neg"]) or 3.2

    def current_to_pct(self, i_a: float) -> float:
        """stepper.py StepperBase.current_to_effort_pct."""
        pos_max, neg_max = self.i_max
        if i_a > 0:
            return 100 * max(0.0, min(1.0, i_a / pos_max))
        return 100 * min(0.0, max(-1.0, i_a / neg_max))

    def pct_to_current(self, pct: float) -> float:
        """stepper.py StepperBase.effort_pct_to_current."""
        pos_max, neg_max = self.i_max
        return min(1.0, pct / 100.0) * pos_max if pct > 0 else max(-1.0, pct / 100.0) * neg_max

    def target(self) -> float | None:
        if self.cmd.mode == MODE_POS_TRAJ_INCR:
            return self.x_des_incr
        if self.cmd.mode in (MODE_POS_TRAJ, MODE_POS_PID):
            return self.cmd.x_des
        if self.cmd.mode in (MODE_HOLD,) or (self.cmd.mode == MODE_SAFETY and self.config & CONFIG_SAFETY_HOLD):
            return self.hold_pos
        return None

    def _clamp(self, x: float) -> float:
        if self.motion_limits is None:
            return x
        lo, hi = self.motion_limits
        return min(max(x, lo), hi)

    # ---------------------------------------------------------- control loop

    def tick(self, now: float) -> None:
        dt = now - self.last_t
        if dt <= 0:
            return
        self.last_t = now
        self.ctrl_cycle_cnt = (self.ctrl_cycle_cnt + max(1, int(dt * 1000))) & 0xFFFF
        # ---- safety logic
        self.runstop_on = self.pimu.runstop_line and bool(self.config & CONFIG_ENABLE_RUNSTOP)
        watchdog_out = self.vel_watchdog_s <= 0 and bool(self.config & CONFIG_ENABLE_VEL_WATCHDOG)
        if self.runstop_on or watchdog_out:
            if self.dirty_cmd and self.cmd_in.mode != MODE_SAFETY and self.runstop_on:
                self.commands_dropped_by_runstop += 1
            self.cmd_in.mode = MODE_SAFETY
            self._set_mode(MODE_SAFETY)
        # ---- ingest a new command
        sync_mode = bool(self.config & CONFIG_ENABLE_SYNC_MODE)
        new_sync = self.pimu.sync_count != self.sync_seen
        self.waiting_on_sync = sync_mode and self.dirty_cmd and not new_sync
        if self.dirty_cmd and (not sync_mode or new_sync or self.cmd_in.mode == MODE_SAFETY):
            self._ingest()
        # ---- velocity watchdog
        if self.cmd.mode in (MODE_VEL_TRAJ, MODE_VEL_PID):
            self.vel_watchdog_s = max(0.0, self.vel_watchdog_s - dt)
        else:
            self.vel_watchdog_s = VEL_WATCHDOG_S
        # ---- control
        before = self.pos
        mode = self.cmd.mode
        powered = True
        if mode in (MODE_FREEWHEEL, MODE_CURRENT) or (mode == MODE_SAFETY and not self.config & CONFIG_SAFETY_HOLD):
            powered = mode == MODE_CURRENT
            self.vel = 0.0
            self.mg.switch_on(self.pos, 0.0)
        elif mode in (MODE_SAFETY, MODE_HOLD):
            self.vel = 0.0
            self.mg.switch_on(self.pos, 0.0)
        elif mode in (MODE_POS_TRAJ, MODE_POS_PID, MODE_POS_TRAJ_INCR):
            if self.cmd.stiffness <= 0.0:
                self.mg.switch_on(self.pos, 0.0)  # floating: the motion generator tracks the joint
            else:
                if mode == MODE_POS_TRAJ_INCR:
                    if self.pos_calibrated:
                        self.x_des_incr = self._clamp(self.x_des_incr)
                    goal = self.x_des_incr
                else:
                    self.cmd.x_des = self._clamp(self.cmd.x_des)
                    goal = self.cmd.x_des
                self.pos = self.mg.update(goal, dt)
                self.vel = self.mg.v
        elif mode in (MODE_VEL_TRAJ, MODE_VEL_PID):
            self.vg.x = self.pos
            self.pos = self.vg.update(self.cmd.v_des, dt)
            self.vel = self.vg.v
        else:  # MODE_POS_TRAJ_WAYPOINT without a trajectory: hold
            self.vel = 0.0
        # ---- effort and guarded mode
        ext = float(self.effort_fn(self.joint)) if self.effort_fn is not None else 0.0
        if powered:
            ff = self.cmd.i_feedforward if mode != MODE_SAFETY else self.gains["i_safety_feedforward"]
            self.effort_pct = max(-100.0, min(100.0, self.current_to_pct(ff) + ext))
        else:
            self.effort_pct = 0.0
        self._guarded(dt)
        if abs(self.pos - before) > 1e-12 and self.on_move is not None:
            self.on_move(self.name, self.pos)

    def _set_mode(self, mode: int) -> None:
        if mode == self.cmd.mode:
            return
        self.cmd.mode = mode
        if mode in (MODE_SAFETY, MODE_HOLD):
            self.hold_pos = self.pos

    def _ingest(self) -> None:
        cin = self.cmd_in
        self.cmd_cnt_exec += 1
        self.waiting_on_sync = False
        self.guarded_override = False
        mode_last = self.cmd.mode
        self.cmd.mode = cin.mode
        if self.cmd.mode == MODE_POS_TRAJ_INCR and cin.incr_trigger != self.cmd.incr_trigger:
            self.x_des_incr = self.pos + cin.x_des  # measured position + increment
        else:
            self.cmd.x_des = cin.x_des
        self.cmd.incr_trigger = cin.incr_trigger
        self.cmd.i_feedforward = cin.i_feedforward
        self.cmd.stiffness = cin.stiffness
        self.cmd.i_contact_pos = cin.i_contact_pos
        self.cmd.i_contact_neg = cin.i_contact_neg
        if self.cmd.mode != mode_last:
            m = self.cmd.mode
            if m in (MODE_SAFETY, MODE_HOLD):
                self.hold_pos = self.pos
            elif m in (MODE_VEL_TRAJ, MODE_VEL_PID):
                self.vg.switch_on(self.pos, self.vel)
                self.vg.amax = abs(cin.a_des)
            elif m in (MODE_POS_TRAJ, MODE_POS_TRAJ_INCR, MODE_POS_TRAJ_WAYPOINT, MODE_POS_PID):
                self.mg.switch_on(self.pos, self.vel)
                self.mg.vmax, self.mg.amax = abs(cin.v_des), abs(cin.a_des)
        if self.cmd.mode in (MODE_POS_TRAJ, MODE_POS_TRAJ_INCR, MODE_POS_TRAJ_WAYPOINT, MODE_POS_PID):
            self.mg.vmax, self.mg.amax = abs(cin.v_des), abs(cin.a_des)
        if self.cmd.mode in (MODE_VEL_TRAJ, MODE_VEL_PID):
            self.vg.amax = abs(cin.a_des)
        self.cmd.v_des, self.cmd.a_des = cin.v_des, cin.a_des
        self.dirty_cmd = False
        self.vel_watchdog_s = VEL_WATCHDOG_S
        self.sync_seen = self.pimu.sync_count

    def _guarded(self, dt: float) -> None:
        if not self.config & CONFIG_ENABLE_GUARDED_MODE:
            self.guarded_override = False
            self.guarded_event_cnt = 0
            self._over_s = 0.0
            return
        i = self.pct_to_current(self.effort_pct)
        if i > abs(self.cmd.i_contact_pos) or i < -abs(self.cmd.i_contact_neg):
            self._over_s += dt
            if self._over_s > GUARDED_EFF_THRESH_S:
                self.guarded_event_cnt += max(1, int(dt * 1000))
                if not self.guarded_override and self.cmd.mode in MOTION_MODES:
                    self.guarded_override = True
                    self.hold_pos = self.pos
                    self.cmd.mode = MODE_SAFETY
                    self.mg.switch_on(self.pos, 0.0)
                    self.vel = 0.0
        else:
            self._over_s = 0.0

    # ---------------------------------------------------------- status

    def diag(self) -> int:
        d = DIAG_CALIBRATION_RCVD
        if self.pos_calibrated:
            d |= DIAG_POS_CALIBRATED
        if self.runstop_on:
            d |= DIAG_RUNSTOP_ON
        tgt = self.target()
        if tgt is not None and abs(math.degrees(tgt - self.pos)) < self.gains["pos_near_setpoint_d"]:
            d |= DIAG_NEAR_POS_SETPOINT
        if (self.cmd.mode in (MODE_VEL_TRAJ, MODE_VEL_PID)
                and abs(math.degrees(self.cmd.v_des - self.vel)) < self.gains["vel_near_setpoint_d"]):
            d |= DIAG_NEAR_VEL_SETPOINT
        if abs(math.degrees(self.vel)) > self.gains["vel_near_setpoint_d"]:
            d |= DIAG_IS_MOVING
        gen = self.vg if self.cmd.mode in (MODE_VEL_TRAJ, MODE_VEL_PID) else self.mg
        if self.cmd.mode in (MODE_POS_TRAJ, MODE_POS_TRAJ_INCR, MODE_VEL_TRAJ, MODE_VEL_PID):
            if abs(gen.v) > 1e-9:
                d |= DIAG_IS_MG_MOVING
            if abs(gen.a) > 1e-9:
                d |= DIAG_IS_MG_ACCELERATING
        if self.guarded_override:
            d |= DIAG_IN_GUARDED_EVENT
        if self.waiting_on_sync:
            d |= DIAG_WAITING_ON_SYNC
        if self.config & CONFIG_ENABLE_SYNC_MODE:
            d |= DIAG_IN_SYNC_MODE
        return d

    def status_bytes(self) -> bytes:
        """stretch_firmware Common.h struct Status (stepper.py Stepper_Protocol_P4.unpack_status)."""
        effort_ticks = self.pct_to_current(self.effort_pct) * 1000.0 / MA_PER_TICK_RE1
        tgt = self.target()
        err = (tgt - self.pos) if tgt is not None else 0.0
        return struct.pack("<Bfdff I Q f I f H f".replace(" ", ""), self.cmd.mode, effort_ticks, self.pos,
                           self.vel, err, self.diag(), self.timestamp_us(), 0.0,
                           self.guarded_event_cnt & 0xFFFFFFFF, 0.0, 0, 0.0)

    # ---------------------------------------------------------- RPCs

    def handle(self, rpc: bytes) -> bytes:
        self.tick(self.clock())
        rid, data = rpc[0], rpc[1:]
        if rid == self.RPC_GET_STEPPER_BOARD_INFO:
            return bytes([rid + 1]) + _cstr(f"Stepper.{RE1_VARIANT}") + _cstr(self.firmware) + bytes([STEPPER_TYPES.get(self.name, 0)])
        if rid == self.RPC_GET_STATUS:
            return bytes([rid + 1]) + self.status_bytes()
        if rid == self.RPC_SET_COMMAND:
            self.cmd_in = Command.unpack(data)
            self.dirty_cmd = True
            self.cmd_cnt_rpc += 1
            self.tick(self.clock() + 1e-6)  # the firmware's next control cycle (1 ms later)
            return bytes([rid + 1]) + struct.pack("<H", self.ctrl_cycle_cnt)
        if rid == self.RPC_SET_GAINS:
            self.gains_raw = bytes(data)
            vals = struct.unpack_from("<20f", data)
            self.gains.update(dict(zip(GAIN_NAMES, vals)))
            self.config = data[80]
            if not self.config & CONFIG_ENABLE_GUARDED_MODE:
                self.guarded_override = False
                self.guarded_event_cnt = 0
            return bytes([rid + 1])
        if rid == self.RPC_SET_MOTION_LIMITS:
            lo, hi = struct.unpack_from("<2f", data)
            self.motion_limits = (lo, hi)
            return bytes([rid + 1])
        if rid == self.RPC_SET_TRIGGER:
            trg, tdata = struct.unpack_from("<If", data)
            if trg & TRIGGER_MARK_POS:
                self.pos = self.hold_pos = self.x_des_incr = tdata
                self.mg.switch_on(tdata, 0.0)
                self.vel = 0.0
            if trg & TRIGGER_RESET_MOTION_GEN:
                self.mg.switch_on(self.pos, self.vel)
                self.vg.switch_on(self.pos, self.vel)
            if trg & TRIGGER_RESET_POS_CALIBRATED:
                self.pos_calibrated = False
            if trg & TRIGGER_POS_CALIBRATED:
                self.pos_calibrated = True
            return bytes([rid + 1])
        if rid == self.RPC_READ_GAINS_FROM_FLASH:
            raw = self.gains_raw or (struct.pack("<20f", *(self.gains[k] for k in GAIN_NAMES)) + bytes([self.config])
                                     + struct.pack("<f", 1.0))
            return bytes([rid + 1]) + raw
        if rid in (self.RPC_START_NEW_TRAJECTORY, self.RPC_SET_NEXT_TRAJECTORY_SEG):
            return bytes([rid + 1, 0])  # waypoint trajectories are not emulated: refused
        if rid == self.RPC_GET_STATUS_AUX:
            return bytes([rid + 1]) + struct.pack("<6H", self.cmd_cnt_rpc & 0xFFFF, self.cmd_cnt_exec & 0xFFFF, 0,
                                                  self.pimu.sync_count & 0xFFFF, 0, self.ctrl_cycle_cnt)
        if rid == self.RPC_READ_STEPPER_TYPE_FROM_FLASH:
            return bytes([rid + 1, STEPPER_TYPES.get(self.name, 0)])
        if rid == self.RPC_LOAD_TEST_PULL:
            return bytes([rid + 1]) + bytes((i + 1) % 256 for i in range(1024))
        if rid == self.RPC_READ_TRACE:
            return bytes([rid + 1, 0, 2]) + bytes(44)
        return bytes([rid + 1])  # menu on, reset trajectory, load test push, stepper type, enc calib
