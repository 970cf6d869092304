"""Limb registration: where the limb is, so the robot's fixed motion along it starts at the
wrist/ankle and follows its top line (the paper measured each limb and set the motion by hand).

The operator jogs the tool over the start of the limb (wrist, ankle) with its face on the top
line and confirms; the tool stores, as a new version, the base position there and the lift and
arm extension of the limb's axis (from the measured start diameter), which become the
:class:`~skingrip_cli.rig.stretch.LimbFrame` of every later trial of that limb. One point: the
limb is taken to lie along the base's direction of travel (``direction_rad`` 0), as the bed and
limb holder are set up for.

On the sim and emulated rigs the simulated limb is where it really is
(:data:`~skingrip_cli.rig.stretch.SIM_TRUE_FRAME`): the tool starts off the limb, a sloppy
registration gives a worse trial, and the registration's error against the truth is stored.

The jog's frame on the robot is a guess (the adapter's default heights), so the screen never
shows a height in it: :func:`reading` gives the robot's own joint readings and, only where
something knows where the limb's start is (the simulated limb; the emulated bench, from what it
writes beside its fleet), the tool's offset from it. A registration on the emulated bench
records so (``emulated``): a rehearsal.

:class:`Jog` is the functional core (keys -> target pose); :func:`start_registration`,
:func:`joint_reading`, :func:`reading` and :func:`save` are the shell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from skingrip_cli.errors import UsageError
from skingrip_cli.interfaces import Pose

if TYPE_CHECKING:
    from skingrip_cli.profiles import RobotProfile
    from skingrip_cli.rig.rig import Rig
    from skingrip_cli.study.study import Study

START_OFFSET = Pose(y=0.06, z=0.0, x=0.03)  # where the sim/emulated tool starts, relative to the true start


@dataclass(frozen=True)
class JogLimits:
    z_m: float = 0.001  # up/down
    x_m: float = 0.005  # left/right, across the limb
    y_m: float = 0.005  # home/end (and , .), along the limb


class Jog:
    """Keys to a target pose: ↑/↓ lower/raise 1 mm (PgUp/PgDn 5 mm), ←/→ across the limb,
    Home/End (or , and .) along it; Enter confirms, q or Esc quits."""

    def __init__(self, start: Pose, limits: JogLimits = JogLimits()):
        self.target = start
        self.lim = limits
        self.outcome: str | None = None  # "confirm" or "quit"

    def key(self, k: str) -> None:
        t, lim = self.target, self.lim
        moves = {"up": ("z", lim.z_m), "down": ("z", -lim.z_m), "pgup": ("z", 5 * lim.z_m), "pgdn": ("z", -5 * lim.z_m),
                 "right": ("x", lim.x_m), "left": ("x", -lim.x_m), "end": ("y", lim.y_m), ".": ("y", lim.y_m),
                 "home": ("y", -lim.y_m), ",": ("y", -lim.y_m)}
        if k in moves:
            name, d = moves[k]
            self.target = replace(t, **{name: getattr(t, name) + d})
        elif k == "enter":
            self.outcome = "confirm"
        elif k in ("q", "esc"):
            self.outcome = "quit"

    GUIDE = (("↑/↓", "raise/lower 1 mm"), ("PgUp/PgDn", "5 mm"), ("←/→", "across the limb 5 mm"),
             ("Home/End", "along the limb 5 mm"), ("Enter", "tool face on the top line at the wrist/ankle: confirm"),
             ("q", "quit, nothing saved"))


@dataclass
class RegistrationSession:
    study: Study
    participant: str
    limb: str
    rig: Rig
    radius_m: float
    jog: Jog
    robot_profile: RobotProfile
    emulated: str | None = None  # what showed, when the rig opened, that its devices are emulated (the bench)


@dataclass(frozen=True)
class Reading:
    """What the registration screen shows: the robot's own joint readings and, where something
    knows where the limb's start is (the simulated limb, the emulated bench), the tool's offset
    from the joints that put its face on the start's top line. Elsewhere nothing knows it until
    the operator confirms: the jog's frame is a guess, never shown as a height over the limb."""

    base_x_m: float
    lift_m: float
    arm_m: float
    known_by: str | None = None  # "the simulated limb", "the emulated bench"; None: not known
    to_start_mm: tuple[float, float, float] | None = None  # (base, lift, arm) minus the start's, mm
    problem: str | None = None  # why the bench's facts do not apply (another limb in its holder)


def joint_reading(rig) -> tuple[float, float, float]:
    """(base position, lift, arm) now: the Stretch adapter's own readings on the emulated and
    hardware rigs; on the sim rig the joints of the simulated pose in the true frame."""
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig.stretch import SIM_TRUE_FRAME, Wrist, pose_to_joints

    robot = rig.robot
    if hasattr(robot, "base_position"):
        j = robot.joints()
        return robot.base_position(), j.lift_m, j.arm_m
    pose = robot.pose()
    j = pose_to_joints(pose, SIM_TRUE_FRAME, Wrist.from_profile(load_robot_profile()))
    return pose.y, j.lift_m, j.arm_m


def _bench(session: RegistrationSession) -> dict | None:
    """What the emulated bench wrote beside its fleet when it is the robot
    (:func:`~skingrip_cli.bench_marker.bench_facts`), else None."""
    from skingrip_cli.bench_marker import bench_facts

    return bench_facts() if session.rig.world is None and session.emulated else None


def true_start(session: RegistrationSession) -> tuple[str, dict] | None:
    """Who knows where the limb's start (its top line) is, and the joint readings there
    (``base_x_m``, ``lift_m``, ``arm_m``): the simulated limb on the sim and emulated rigs, the
    emulated bench when it is the robot and holds this limb; None when nothing knows it."""
    from skingrip_cli.rig.stretch import SIM_TRUE_FRAME

    world = session.rig.world
    if world is not None:
        f, tool = SIM_TRUE_FRAME, session.robot_profile.tool_length_m
        return "the simulated limb", {"base_x_m": f.base_x0_m or 0.0, "lift_m": f.center_lift_m + world.surface_z(0.0) + tool,
                                      "arm_m": f.center_arm_m}
    bench = _bench(session)
    if bench is None or bench.get("limb") != session.limb:
        return None
    return "the emulated bench", bench["start_top"]


def reading(session: RegistrationSession) -> Reading:
    """The robot's joints now, and the tool's offset from the limb's start where it is known."""
    base_x, lift, arm = joint_reading(session.rig)
    bench = _bench(session)
    if bench is not None and bench.get("limb") != session.limb:
        return Reading(base_x, lift, arm, problem=f"the emulated bench has the {bench.get('limb')} in its holder, not the "
                                                  f"{session.limb}: type `place {session.limb}` there")
    known = true_start(session)
    if known is None:
        return Reading(base_x, lift, arm)
    who, start = known
    return Reading(base_x, lift, arm, who, ((base_x - start["base_x_m"]) * 1000.0, (lift - start["lift_m"]) * 1000.0,
                                            (arm - start["arm_m"]) * 1000.0))


def start_registration(study, pid: str, limb: str, effector: str | None = None, *, seed_offset: Pose = START_OFFSET):
    """Open the study's rig for registering ``pid``'s ``limb`` with ``effector``'s tool (default:
    the protocol's first). Refuses (exit 2) an unknown participant, limb or effector and an
    unmeasured limb."""
    from skingrip_cli.bench_marker import emulated_rig
    from skingrip_cli.profiles import load_profile, load_robot_profile
    from skingrip_cli.rig.stretch import LimbFrame
    from skingrip_cli.study import participants
    from skingrip_cli.study.toolstate import mark_near_limb
    from skingrip_cli.usecases.study_rig import open_study_rig, simulated_world, study_devices

    participants.require_active(study, pid)
    if limb not in study.protocol.limbs:
        raise UsageError(f"limb {limb!r} is not in this study's protocol ({', '.join(study.protocol.limbs)})")
    effector = effector or next(iter(study.protocol.effectors))
    if effector not in study.protocol.effectors:
        raise UsageError(f"effector {effector!r} is not in this study's protocol ({', '.join(study.protocol.effectors)})")
    measured = participants.limb_measurements(study, pid)
    if limb not in measured:
        raise UsageError(f"{pid} has no {limb} measurements; record them before registering the {limb}")
    m = measured[limb]
    profile = load_profile(study.protocol.effectors[effector].profile)
    devices = study_devices(study, effector)
    world = simulated_world(study, profile, pid, limb, m, key=(2, 0, 0))
    if world is not None:
        world.cleaning_on = False
        world.place(Pose(y=seed_offset.y, z=world.clearance_z(), x=seed_offset.x))
    # jogging in a provisional frame on a real robot: where the base stands now, the adapter's default
    # heights; a guess, so the screen shows the joints (reading), never a height in it
    rig = open_study_rig(study, profile, world, devices=devices, frame=None if world is not None else LimbFrame())
    try:
        here = rig.robot.pose()
        # the jog starts with the tool pointing down (beta, gamma and the wrist's roll 0), whatever
        # a stopped trial left the wrist at
        start = Pose(y=here.y, z=here.z, x=here.x)
        if world is None:  # a real robot: the operator jogs the tool onto the limb now
            mark_near_limb(study.root, "registration", pid, effector, limb)
        return RegistrationSession(study, pid, limb, rig, m.diameters_cm[0] / 200.0, Jog(start), load_robot_profile(),
                                   emulated_rig(devices))
    except BaseException:
        rig.close()
        raise


def end_registration(session: RegistrationSession) -> dict:
    """However the registration ended (confirmed, quit, Ctrl-C, a fault): the safe stop, so the
    tool rises off the limb's start where the operator jogged it (measured,
    :func:`~skingrip_cli.safety.stop.safe_stop`), then the rig closes. On a real robot the study
    forgets the tool was near the limb once it is measured away. Returns the stop's report."""
    from skingrip_cli.safety.stop import safe_stop, tool_may_be_on_limb
    from skingrip_cli.study.toolstate import clear_near_limb

    try:
        report = safe_stop(session.rig, session.rig.profile)
    finally:
        session.rig.close()
    if session.rig.world is None and not tool_may_be_on_limb(report):
        clear_near_limb(session.study.root)
    return report


def tick(session: RegistrationSession, keys=()) -> Pose:
    """Apply the keys, send the target, let a tick pass; returns where the tool is."""
    for k in keys:
        session.jog.key(k)
    rig = session.rig
    rig.robot.command(session.jog.target, 0.05)
    rig.advance(rig.dt)
    return rig.robot.pose()


def truth_error(session: RegistrationSession, base_x: float, lift: float, arm: float) -> tuple[float, float] | None:
    """(mm, degrees) from the simulated truth, on rigs with a simulated limb; else None."""
    known = true_start(session) if session.rig.world is not None else None
    if known is None:
        return None
    start = known[1]
    err = math.dist((base_x, lift, arm), (start["base_x_m"], start["lift_m"], start["arm_m"]))
    return err * 1000.0, 0.0  # one point: the direction is taken as the truth's (parallel)


def save(session: RegistrationSession, note: str | None = None):
    """Store the registration where the tool is now, as a new version."""
    from skingrip_cli.study.registrations import save_registration

    base_x, lift, arm = joint_reading(session.rig)
    err = truth_error(session, base_x, lift, arm)
    return save_registration(session.study, session.participant, session.limb, base_x_m=base_x, lift_m=lift, arm_m=arm,
                             radius_m=session.radius_m, error_mm=err[0] if err else None,
                             error_deg=err[1] if err else None, note=note, emulated=session.emulated)


def register_auto(study, pid: str, limb: str, effector: str | None = None, note: str | None = None, *,
                  miss: Pose = Pose()):
    """The simulated operator's registration (sim and emulated): jog to the true start, plus
    ``miss`` (a deliberate error, for practice and tests), and confirm."""
    from skingrip_cli.rig import registry

    if not registry.backend(study.rig).simulated_world:
        raise UsageError(f"--auto registration needs the simulated limb: not on the {study.rig} rig")
    session = start_registration(study, pid, limb, effector)
    try:
        world = session.rig.world
        goal = Pose(y=miss.y, z=world.surface_z(0.0) + miss.z, x=miss.x)
        session.jog.target = goal
        for _ in range(400):
            here = tick(session)
            if abs(here.y - goal.y) < 0.001 and abs(here.z - goal.z) < 0.001 and abs(here.x - goal.x) < 0.002:
                break
        return save(session, note or "simulated operator")
    finally:
        session.rig.close()
