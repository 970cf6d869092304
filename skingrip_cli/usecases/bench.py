"""The emulated bench: every device of a hardware study on pseudo-terminals, coupled to one
simulated world, so the ``hardware`` rig (the real drivers and the real ``stretch_body``) can be
rehearsed end to end (``skingrip emulate --robot stretch-re1 --study DIR --participant ID``).

* the Stretch's own boards (:class:`~skingrip_cli.emulators.stretch.robot.StretchBoardsEmulator`),
  for the unmodified stretch_body;
* each tool's capacitance board (:class:`~skingrip_cli.emulators.capboard.CapBoardEmulator`,
  paced at its profile's rate, in a process of its own: a
  :class:`~skingrip_cli.emulators.host.DeviceHost`, as a real board has its own clock; in this
  process its lines were late behind the physics, the robot's boards and the cameras, up to
  2 ms at p99 against the emulated bench. It prints what its electrodes read at the physics' last
  step, from a :class:`~skingrip_cli.emulators.capboard.SharedCounts` the physics writes and
  neither side waits on) and, for the SkinGrip, its tendon motors
  (:class:`~skingrip_cli.emulators.dynamixel.DynamixelBusEmulator`);
* the three cameras (top, side, bottom) as MJPEG streams on 127.0.0.1
  (:class:`~skingrip_cli.imaging.mjpeg.MjpegServer`), showing the placed limb and the cream on it
  now, as network cameras would; set them with ``skingrip devices set --camera VIEW=URL``;
* the simulated participant's limbs (:func:`~skingrip_cli.sim.setup.build_world`, one world per
  tool and limb), lying where :data:`~skingrip_cli.rig.stretch.SIM_TRUE_FRAME` says: the tool's
  pose comes from the joints stretch_body moves, the capacitance the tool reads and the fingers'
  motion come from that pose.

What an operator does with their hands is a call (or a line on ``skingrip emulate``'s stdin;
``motion`` tells when each joint and motor last moved):
:meth:`Bench.mount` a tool, :meth:`Bench.place` a limb in the holder, :meth:`Bench.fresh_cream`
before a trial, :meth:`Bench.status` to read the cream left (what the cameras would show). A
tool that is not mounted reads open air. A new pass of the washcloth starts whenever the base
reverses its direction of travel (the trajectories' turning points).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from skingrip_cli.errors import UsageError
from skingrip_cli.interfaces import Pose

if TYPE_CHECKING:
    from skingrip_cli.imaging.mjpeg import MjpegServer
    from skingrip_cli.imaging.scene import Scene
    from skingrip_cli.profiles import MotorIds

SAYS_EVERY_S = 0.5
PHYSICS_DT_S = 0.01
STALL_S = 2.0
"""Physics that has not stepped for this long dumps every thread's stack on stderr."""
RESTING_EVERY = 5
"""Physics steps between fresh readings of the tool lying on the table (20 a second)."""
# each tool's capacitance board: the Python emulator of its line format, or (the Nano) its firmware in simavr
CAPACITANCE_BOARDS = ("emulator", "firmware")
START_OFFSET = Pose(y=0.06, z=0.0, x=0.03)
"""Where the tool starts relative to the limb's start (and 8 cm above the thickest section):
off the limb, so a registration has something to find."""


class Bench:
    def __init__(self, root_dir: Path, study, pid: str, effectors: list[str], *, dex_wrist: bool = True,
                 stretch_body: tuple[int, int, int] = (0, 7, 31), firmware: str | None = None,
                 capacitance_board: str = "emulator"):
        from skingrip_cli.emulators.stretch.robot import StretchBoardsEmulator
        from skingrip_cli.profiles import load_profile, load_robot_profile
        from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, Wrist, pose_to_joints
        from skingrip_cli.study import participants

        participants.require_participant(study, pid)
        self.measured = participants.limb_measurements(study, pid)
        if not self.measured:
            raise UsageError(f"{pid} has no limb measurements: the bench needs the simulated limbs")
        for e in effectors:
            if e not in study.protocol.effectors:
                raise UsageError(f"effector {e!r} is not in this study's protocol ({', '.join(study.protocol.effectors)})")
        self.study, self.pid, self.effectors = study, pid, list(effectors)
        self.profiles = {e: load_profile(study.protocol.effectors[e].profile) for e in self.effectors}
        if capacitance_board not in CAPACITANCE_BOARDS:
            raise UsageError(f"--capacitance-board {capacitance_board!r}: one of {', '.join(CAPACITANCE_BOARDS)}")
        self.capacitance_board = capacitance_board
        if capacitance_board == "firmware":
            from skingrip_cli.emulators.firmware_board import require_nano

            for prof in self.profiles.values():
                require_nano(prof)
        self.wrist = Wrist.from_profile(load_robot_profile())
        self.frame = SIM_TRUE_FRAME
        self.lock = threading.RLock()
        self.worlds: dict = {}
        self._steps = 0  # physics steps so far
        self.creamed: set[str] = set()  # the limbs the operator has put cream on: the cameras see the others bare
        self.mounted = self.effectors[0]
        self.limb = next(iter(self.measured))
        w = self.world()
        start = Pose(y=START_OFFSET.y, z=w.clearance_z(), x=START_OFFSET.x)
        j = pose_to_joints(start, self.frame, self.wrist)
        self.boards = StretchBoardsEmulator(Path(root_dir), dex_wrist=dex_wrist, initial={
            "lift_m": j.lift_m, "arm_m": j.arm_m, "base_x_m": start.y, "wrist_yaw": j.wrist_yaw_rad,
            "wrist_pitch": j.wrist_pitch_rad, "wrist_roll": j.wrist_roll_rad}, stretch_body=stretch_body, firmware=firmware)
        self.capboards: dict = {}
        self.buses: dict = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_y: float | None = None
        self._direction = 0
        self._counts: dict = {}  # each tool's SharedCounts: what its board prints at its next line
        from skingrip_cli.usecases.capture import scene_params

        self.cameras: MjpegServer | None = None
        self._scene_params = {limb: scene_params(study, pid, limb) for limb in self.measured}  # read here: cameras serve from threads
        self._scene_key: tuple | None = None
        self._scene_now: Scene | None = None

    # ------------------------------------------------------------ the world

    def world(self, effector: str | None = None, limb: str | None = None):
        """The world of a tool on a limb (built once, seeded from the study like the sim rig's)."""
        from skingrip_cli.sim.setup import build_world

        key = (effector or self.mounted, limb or self.limb)
        with self.lock:
            if key not in self.worlds:
                e, lb = key
                n = len(self.worlds)
                w = build_world(self.study, self.profiles[e], self.pid, lb, self.measured[lb], key=(4, n, 0))
                w.place(Pose(y=START_OFFSET.y, z=w.clearance_z(), x=START_OFFSET.x))
                self.worlds[key] = w
            return self.worlds[key]

    def _publish_resting(self) -> None:
        """Each tool's board prints, from now on, what it reads where it is: a tool lying on the
        table reads open air; the mounted one reads the limb where the arm holds it; each physics
        step reads both again, so that every line has its own noise as a real board's does (call
        with the lock held)."""
        for e, shared in self._counts.items():
            w = self.world(e)
            if e != self.mounted:
                w.place(Pose(y=0.0, z=w.clearance_z() + 0.5))
            shared.write(w.read_counts().tolist())

    def true_pose(self) -> Pose:
        from skingrip_cli.rig.stretch import Joints, joints_to_pose

        j = self.boards.joints()
        joints = Joints(j["lift_m"], j["arm_m"], j.get("wrist_roll", 0.0), j.get("wrist_yaw", 0.0), j.get("wrist_pitch", 0.0))
        return joints_to_pose(joints, j["base_x_m"], self.frame, self.wrist)

    def _step(self, dt: float) -> None:
        pose = self.true_pose()
        with self.lock:
            w = self.world()
            if self._last_y is not None:  # a new washcloth pass where the base turns round
                d = pose.y - self._last_y
                if abs(d) > 1e-4:
                    direction = 1 if d > 0 else -1
                    if self._direction and direction != self._direction:
                        w.new_pass()
                    self._direction = direction
            self._last_y = pose.y
            bus = self.buses.get(self.mounted)
            if bus is not None:
                ids = self._motor_ids(self.mounted)
                w.set_motor_goals(bus.target_position(ids.left), bus.target_position(ids.right))
            w.advance(dt, pose=pose)
            if bus is not None:
                ids = self._motor_ids(self.mounted)
                st = w.motor_state()
                bus.set_present(ids.left, position=st.present_left, current_ma=st.current_left_ma)
                bus.set_present(ids.right, position=st.present_right, current_ma=st.current_right_ma)
            for e, shared in self._counts.items():  # what each board's next line reads, with its noise:
                # the mounted tool where the arm holds it, the other lying on the table in open air
                # (at the board's own rate: it prints ten lines a second, the physics steps a hundred)
                if e == self.mounted or self._steps % RESTING_EVERY == 0:
                    shared.write((w if e == self.mounted else self.world(e)).read_counts().tolist())
            self._steps += 1

    def _motor_ids(self, effector: str) -> MotorIds:
        """The tendon motors' ids of a tool that has a bus (one is made only for a profile with motors)."""
        motors = self.profiles[effector].motors
        assert motors is not None, f"{effector} has no tendon motors"
        return motors.ids

    def _run(self) -> None:
        """The physics, every PHYSICS_DT_S. A step that raises is told on stderr with its
        traceback and the next one tries again (each board goes on printing what the last step
        wrote: a thread that died silently left every electrode a flat line); physics that has
        not stepped for STALL_S has every thread's stack dumped on stderr by a watchdog thread
        (faulthandler.dump_traceback, once per stall), so a bench that stalls says where. (Not
        faulthandler.dump_traceback_later re-armed each step: each arming waits, holding the
        GIL, for the last watchdog thread to end and starts a new one, 100 times a second.)"""
        import sys
        import traceback

        last = published = time.monotonic()
        told: set[str] = set()
        stepped = [last]
        watchdog = threading.Thread(target=self._watch, args=(stepped,), name="bench-watchdog", daemon=True)
        watchdog.start()
        while not self._stop.wait(PHYSICS_DT_S):
            now = time.monotonic()
            try:
                self._step(min(now - last, 0.1))
                if now - published >= SAYS_EVERY_S:  # what the participant says, for the calibration screen
                    self._publish_where()
                    published = now
            except Exception as e:  # noqa: BLE001 - told, and the physics goes on
                if repr(e) not in told:  # once each, not a hundred times a second
                    told.add(repr(e))
                    print(f"bench physics: a step failed ({e!r}); the next one tries again", file=sys.stderr)
                    traceback.print_exc(file=sys.stderr)
                    sys.stderr.flush()
            last = stepped[0] = now

    def _watch(self, stepped: list[float]) -> None:
        """Every thread's stack on stderr when the physics has not stepped for STALL_S (once per stall)."""
        import faulthandler
        import sys

        told = False
        while not self._stop.wait(STALL_S / 4):
            late = time.monotonic() - stepped[0] > STALL_S
            if late and not told:
                print(f"bench physics: no step for {STALL_S:g} s; every thread's stack:", file=sys.stderr)
                sys.stderr.flush()
                faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            told = late

    # ------------------------------------------------------------ the operator's hands

    def mount(self, effector: str) -> None:
        if effector not in self.effectors:
            raise UsageError(f"the bench serves {', '.join(self.effectors)}, not {effector!r}")
        with self.lock:
            self.mounted = effector
            self._publish_resting()
            self._publish_where()

    def place(self, limb: str) -> None:
        if limb not in self.measured:
            raise UsageError(f"{self.pid} has no {limb} measurements")
        with self.lock:
            self.limb = limb
            self._publish_resting()
            self._publish_where()

    def fresh_cream(self) -> None:
        with self.lock:
            w = self.world()
            w.reset_cream()
            w.cleaning_on = True
            self.creamed.add(self.limb)
            self._direction = 0

    def where(self) -> dict:
        """What is where, in the robot's joint coordinates, as an operator at the bed sees it: the
        placed limb, the mounted tool, the limb's axis (the lift and arm extension that put the
        tool's face on it, pointing down), the joints that put the face on the limb's top line at
        its start (``start_top``: where a registration is confirmed) and the limb's length along
        the base's travel from there."""
        with self.lock:
            w, f, tool = self.world(), self.frame, self.wrist.tool_length_m
            base = f.base_x0_m or 0.0
            return {"limb": self.limb, "mounted": self.mounted, "limb_length_m": w.limb.length,
                    "limb_axis": {"lift_m": f.center_lift_m + tool, "arm_m": f.center_arm_m, "base_x_m": base},
                    "start_top": {"lift_m": f.center_lift_m + w.surface_z(0.0) + tool, "arm_m": f.center_arm_m,
                                  "base_x_m": base}}

    def tool_gap(self) -> dict:
        """Where the tool's face is against the placed limb now: how far along it from its start,
        and its distance from the skin below it (None off the limb's length)."""
        pose = self.true_pose()
        with self.lock:
            w = self.world()
            over = 0.0 <= pose.y <= w.limb.length
            gap = (pose.z - w.surface_z(pose.y)) * 1000.0 if over else None
            return {"along_limb_mm": pose.y * 1000.0, "over_limb": over, "face_to_skin_mm": gap}

    def _publish_where(self) -> None:
        """The bench's facts beside the fleet's marker, for the registration screen, and what the
        participant in the bed would say now, for the calibration screen (rewritten every
        SAYS_EVERY_S: on the bench nobody is in the bed to hear)."""
        from skingrip_cli.bench_marker import write_marker

        if not self.boards.started:
            return
        from skingrip_cli.calibration.auto import participant_report

        with self.lock:
            w = self.world()
            says = {step: participant_report(w, step) for step in ("tight", "thresholds")}
            bench = {**self.where(), "participant_says": says}
        write_marker(self.boards.fleet_dir, {"written_by": "skingrip emulate --robot stretch-re1 (the emulated bench)",
                                             "fleet_id": self.boards.fleet_id, "participant": self.pid, "bench": bench})

    def status(self) -> dict:
        from skingrip_cli.calibration.auto import participant_report

        with self.lock:
            w = self.world()
            areas = {v: w.cream.areas(v) for v in ("top", "side", "bottom")}
            return {"mounted": self.mounted, "limb": self.limb, "where": self.where(), "tool": self.tool_gap(),
                    "pose": self.true_pose().__dict__,
                    "joints": self.boards.joints(), "runstop": self.boards.runstop_active,
                    "cleaning_percent": w.cleaning_percent(),
                    "cream_area": {v: {"before": a[0], "after": a[1]} for v, a in areas.items()},
                    "surface_z_at_start_m": w.surface_z(0.0),
                    "tendon_motors": self._tendon_motors(),
                    # what each tool's electrodes read now, as the physics has it (its board prints them)
                    "counts": {e: shared.read() for e, shared in self._counts.items()},
                    # what the participant in the bed would tell the operator during a calibration
                    "participant_says": {step: participant_report(w, step) for step in ("tight", "thresholds")}}

    def scene(self):
        """What the cameras see now: the placed limb and its cream, bare until the operator's first
        ``cream`` on it, as a participant's limb comes to the bed (a new snapshot only when the
        cream changed)."""
        import hashlib

        import numpy as np

        from skingrip_cli.imaging.scene import Scene

        with self.lock:
            w = self.world()
            cream = w.cream.cream if self.limb in self.creamed else np.zeros_like(w.cream.cream)
            key = (self.limb, self.mounted, hashlib.blake2b(cream.tobytes(), digest_size=16).digest())
            if key != self._scene_key:
                self._scene_now = Scene(cream=cream.copy(), **self._scene_params[self.limb])
                self._scene_key = key
            return self._scene_now

    # ------------------------------------------------------------ lifecycle

    def start(self) -> "Bench":
        """Open every device and start the physics. The process keeps time from here on
        (:func:`~skingrip_cli.realtime.keep_time_in_this_process`): each device's thread stands
        for a board with a clock of its own, and must not wait 5 ms for the GIL while the physics
        or a camera's encoder computes."""
        from skingrip_cli.emulators.capboard import CapBoardEmulator, SharedCounts
        from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
        from skingrip_cli.emulators.firmware_board import built_harness
        from skingrip_cli.emulators.host import DeviceHost
        from skingrip_cli.realtime import keep_time_in_this_process

        keep_time_in_this_process()
        try:
            self.boards.start()
            self._publish_where()
            for e, prof in self.profiles.items():
                self._counts[e] = SharedCounts.create(prof.n_electrodes)
                with self.lock:
                    self._publish_resting()
                board = {**CapBoardEmulator.profile_kwargs(prof), "shared_counts": self._counts[e].path}
                if self.capacitance_board == "firmware":
                    board["firmware"] = built_harness()
                self.capboards[e] = DeviceHost(board)
                if prof.motors is not None:
                    self.buses[e] = DynamixelBusEmulator.from_profile(prof.motors, follow_goal=False).start()
            from skingrip_cli.imaging.mjpeg import MjpegServer
            from skingrip_cli.imaging.scene import SimCamera
            from skingrip_cli.protocol import VIEWS

            self.cameras = MjpegServer({v: SimCamera(self.scene, v, self.study.seed) for v in VIEWS})
            self.cameras.start()
            self._thread = threading.Thread(target=self._run, name="bench-physics", daemon=True)
            self._thread.start()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for host in self.capboards.values():
            host.close()
        for shared in self._counts.values():
            shared.close(unlink=True)
        for emu in self.buses.values():
            emu.stop()
        if self.cameras is not None:
            self.cameras.stop()
        self.boards.stop()

    def document(self) -> dict:
        """Ports and environment, for ``skingrip emulate --json``."""
        return {
            "effectors": {e: {"capacitance": {"port": self.capboards[e].paths["board"], "board": self.capacitance_board},
                              "motors": {"port": self.buses[e].path} if e in self.buses else None}
                          for e in self.effectors},
            "robot": {"model": "stretch-re1", "tool": "tool_stretch_dex_wrist" if self.boards.dex_wrist else "tool_stretch_gripper",
                      "ports": self.boards.ports, "fleet_dir": str(self.boards.fleet_dir), "env": self.boards.env,
                      "stretch_body_layout": ".".join(map(str, self.boards.stretch_body)), "firmware": {
                          "generation": self.boards.firmware, "pimu": self.boards.pimu.firmware, "wacc": self.boards.wacc.firmware,
                          "steppers": next(iter(self.boards.steppers.values())).firmware}},
            "cameras": {v: self.cameras.url(v) for v in ("top", "side", "bottom")} if self.cameras else {},
            "participant": self.pid, "mounted": self.mounted, "limb": self.limb, "where": self.where(),
            "commands": self.setup_commands(),
        }

    def setup_commands(self) -> list[str]:
        """The shell lines that point a study's tool at this bench, ready to paste: the fleet's
        environment, each tool's ports and the cameras at the size they produce."""
        import shlex

        from skingrip_cli.imaging.scene import IMAGE_SIZE

        study = f"skingrip --study {shlex.quote(str(Path(self.study.root).absolute()))} devices set"
        lines = ["export " + " ".join(f"{k}={shlex.quote(v)}" for k, v in self.boards.env.items())]
        for e in self.effectors:
            motors = f" --motor-port {self.buses[e].path}" if e in self.buses else ""
            lines.append(f"{study} --effector {e} --capacitance-port {self.capboards[e].paths['board']}{motors}")
        if self.cameras is not None:
            cams = " ".join(f"--camera {v}={shlex.quote(self.cameras.url(v))}" for v in ("top", "side", "bottom"))
            lines.append(f"{study} {cams} --camera-size {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]}")
        return lines

    COMMANDS = {
        "mount E": "mount tool E on the wrist (the other one lies on the table, reading open air)",
        "place LIMB": "lay the participant's LIMB in the holder",
        "cream": "fresh shaving cream on the placed limb (until then the cameras see it bare)",
        "runstop press|release": "press the runstop button, or hold it to release it",
        "unplug DEVICE": "pull one device's USB cable (its port hangs up; plugging it back in is a new bench)",
        "status": "what is where: the limb's axis in joint coordinates, the tool, the cream, the participant's words",
        "motion": "when each joint and tendon motor last moved",
        "help": "these commands",
    }
    """The bench's stdin lines (``skingrip emulate --robot``), each answered with one JSON line."""

    def command(self, line: str) -> dict:
        """One control line (see :data:`COMMANDS`)."""
        words = line.split()
        if not words:
            return {"ok": True}
        verb, args = words[0], words[1:]
        if verb == "mount" and len(args) == 1:
            self.mount(args[0])
        elif verb == "place" and len(args) == 1:
            self.place(args[0])
        elif verb == "cream" and not args:
            self.fresh_cream()
        elif verb == "runstop" and args in (["press"], ["release"]):
            (self.boards.press_runstop if args[0] == "press" else self.boards.release_runstop)()
        elif verb == "unplug" and len(args) == 1:
            self.unplug(args[0])
        elif verb == "motion" and not args:
            return {"ok": True, **self.motion()}
        elif verb == "help" and not args:
            return {"ok": True, "commands": self.COMMANDS, "devices": sorted(self._devices())}
        elif verb != "status":
            raise UsageError(f"unknown bench command {line!r} ({', '.join(self.COMMANDS)})")
        return {"ok": True, **self.status()}

    def _devices(self) -> dict:
        """Each device the bench serves, by name: its ``unplug``."""
        out = {f"{e}-capacitance": host.device("board").unplug for e, host in self.capboards.items()}
        out.update({f"{e}-motors": bus.unplug for e, bus in self.buses.items()})
        out.update({name: d.unplug for name, d in self.boards.devices().items()})
        return out

    def unplug(self, device: str) -> None:
        """Pull one device's cable: its pty hangs up, so its client's next read or write fails
        (stays unplugged: a new cable is a new port, so a new bench)."""
        devices = self._devices()
        if device not in devices:
            raise UsageError(f"the bench has no device {device!r} ({', '.join(sorted(devices))})")
        devices[device]()

    def _tendon_motors(self) -> dict:
        bus = self.buses.get(self.mounted)
        if bus is None:
            return {}
        ids = self._motor_ids(self.mounted)
        return {side: {"id": mid, "goal": bus.goal_position(mid), "present": bus.present_position(mid)}
                for side, mid in (("left", ids.left), ("right", ids.right))}

    def motion(self) -> dict:
        """When each joint and tendon motor last moved (``time.monotonic()``, the same clock in every
        process on the machine), from the emulated devices' own logs."""
        last: dict = {}
        for t, joint, _ in self.boards.motion_log():
            last[joint] = t
        for e, bus in self.buses.items():
            for t, motor_id, _ in bus.motion_log():
                last[f"{e} motor {motor_id}"] = t
        return {"now": time.monotonic(), "last_move": last}


def finite(d: dict) -> dict:
    """JSON-safe copy (NaN/inf as None)."""
    out: dict = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[k] = finite(v)
        elif isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out
