"""Running one slot of the schedule as a new attempt: the imperative shell around the loop.

Each tick: read the newest capacitance sample → supervisor checks → controller step → supervisor
checks the command → send it → read the motors back → store the tick (committed at once) →
tell the observer. Paced to the wall clock (``realtime``) or as fast as it goes (``fast``).
Any fault, the operator's key, Ctrl-C, Ctrl-Z, SIGTERM or SIGHUP makes a safe stop: robot
stopped, fingers opened, tool backed away, the reason recorded (attempt ``aborted``, event ``safe_stop`` and a
``safe_stop_report`` of what each step did), every sample up to then kept.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from skingrip_cli.control.trajectory import plan
from skingrip_cli.errors import DiskFull, FaultError, OperatorAbort, ProcessStopped, SafetyStop, UsageError, disk_trouble
from skingrip_cli.interfaces import MotorState, Pose
from skingrip_cli.profiles import load_profile
from skingrip_cli.realtime import tidy, timekeeping
from skingrip_cli.safety.stop import safe_stop, tool_may_be_on_limb
from skingrip_cli.safety.supervisor import Limits, Supervisor
from skingrip_cli.study import attempts as A
from skingrip_cli.study import calibrations, participants, space
from skingrip_cli.study.incidents import INCIDENT_KINDS, draft_interrupted, open_safety_draft
from skingrip_cli.study.store import checkpoints_aside
from skingrip_cli.study.study import Study
from skingrip_cli.study.toolstate import clear_near_limb, mark_near_limb
from skingrip_cli.trial.loop import Calibration, TrialLoop, theta_to_goal

if TYPE_CHECKING:
    from skingrip_cli.profiles import Profile
    from skingrip_cli.rig.rig import Rig
    from skingrip_cli.safety.faults import FaultPlan

    RigOpener = Callable[..., Rig]  # open_study_rig(study, profile, world, *, devices, registration)

VIEWS = ("top", "side", "bottom")


@dataclass
class TrialResult:
    participant: str
    slot: int
    attempt: int
    attempt_id: int
    effector: str
    limb: str
    status: str  # completed, aborted
    reason: str | None
    ticks: int
    duration_s: float
    wall_s: float
    cleaning: dict = field(default_factory=dict)
    calibration_version: int | None = None
    by_operator: bool = False  # aborted by the operator (key or Ctrl-C): exit 130, not 1
    safe_stop: dict | None = None  # what each step of the safe stop did (aborted trials)


@dataclass(frozen=True)
class Snapshot:
    """What the live view shows each tick."""

    t_s: float
    tick: int
    trajectory: int
    phase: str
    raw: tuple
    norm: tuple
    theta: tuple | None
    motor_present: tuple | None
    y_m: float
    limb_length_m: float
    progress: float


@dataclass(frozen=True)
class Prepared:
    """What ``prepare`` found a trial of the slot needs and may do."""

    slot: int
    row: dict
    measurement: participants.LimbMeasurement
    calibration: calibrations.StoredCalibration
    deviations: list  # records.Deviation: what running this slot now deviates from
    reason: str | None  # the operator's reason for them
    counts: bool  # the operator's choice: this new attempt counts for its slot (once it completes)
    room: space.Room  # the study's disk against the participant's remaining trials


def prepare(study: Study, pid: str, slot: int | None, reason: str | None = None, counts: bool = False) -> Prepared:
    """Check everything a trial needs before anything moves (refusals exit 2, nothing stored):
    the participant (enrolled, not withdrawn), their consent when the protocol requires it, the slot, and a reason for
    any protocol deviation (a completed slot run again, a slot out of the planned order), and room
    on the study's disk for the participant's remaining trials (:mod:`~skingrip_cli.study.space`)."""
    from skingrip_cli.study import records

    participants.require_active(study, pid)
    participants.require_consent(study, pid)
    slot = A.resolve_slot(study, pid, slot)
    row = A.slot_row(study, pid, slot)
    deviations = records.trial_deviations(study, pid, slot)
    if counts and not any(d.kind == "repeat_completed_slot" for d in deviations):
        raise UsageError(f"--counts chooses a repeat of a completed slot to count; {pid} slot {slot} has not completed")
    effector, limb = row["effector"], row["limb"]
    measured = participants.limb_measurements(study, pid)
    if limb not in measured:
        raise UsageError(f"{pid} has no {limb} measurements; record them before running slot {slot}")
    cal = calibrations.calibration_for(study, pid, effector, limb)
    if cal is None:
        per_limb = study.protocol.calibrates_per_limb
        raise UsageError(f"{pid} has no {effector} calibration"
                         + (f" taken on the {limb} (the protocol calibrates per limb)" if per_limb else "")
                         + f": run `skingrip calibrate --participant {pid} --effector {effector}"
                         + (f" --limb {limb}" if per_limb else "") + "` first")
    room = space.require_room(study, pid)  # the rest of the participant's trials fit on the disk
    reason = records.require_reason(deviations, reason)  # last: every other refusal comes first
    return Prepared(slot, row, measured[limb], cal, deviations, reason, counts, room)


def _start_records(study: Study, prep: Prepared, pid: str, note: str | None):
    """What the new attempt's row is written with, in its transaction: the deviations with their
    reason, the operator's choice that it counts, the operator's note."""
    from skingrip_cli.study import records

    def write(conn, number: int) -> None:
        records.insert_deviations(conn, study, prep.deviations, prep.reason, number)
        if prep.counts:
            records.insert_deviations(conn, study, [records.Deviation(
                "counted_attempt", pid, prep.slot, f"attempt {number} of slot {prep.slot} counts (operator's choice, --counts)")],
                prep.reason, number)
        if note:
            records.add_note(study, pid, note, slot=prep.slot, attempt=number, attached_to="trial", conn=conn)
    return write


def _check_runstop(rig) -> None:
    """Refuse (exit 2, before the attempt exists) a trial whose robot's runstop is pressed: nothing
    would move, and it is no trial to record."""
    if rig.robot.runstopped():
        raise UsageError("the robot's runstop is pressed: release it (hold the glowing button until it goes out), "
                         "then start the trial again; nothing was recorded")


def _check_plan(rig, legs) -> None:
    """Refuse (exit 2, before the attempt exists) a plan whose beta the robot's wrist cannot reach."""
    check = getattr(rig.robot, "check_betas", None)
    if callable(check):
        check([leg.beta for leg in legs])


def _go_to_start(rig, legs, measurement) -> None:
    """On a robot outside the simulation: move to the start of trajectory #1 at a safe height
    before the loop begins (the simulated tool is placed there)."""
    from skingrip_cli.usecases.study_rig import clearance_z

    robot = rig.robot
    if rig.world is None and hasattr(robot, "move_and_wait"):
        start = Pose(y=legs[0].y_from, z=clearance_z(measurement), beta=legs[0].beta)
        if not robot.move_and_wait(start, 0.05, wait=rig.advance, clock=rig.clock):
            raise FaultError("the robot did not reach the start of trajectory #1 within the profile's motion_timeout_s")


# A tick's stages in order, each traced when it ends (``run_trial``'s ``trace``; the benchmarks'
# per-stage profile): the capacitance read, the supervisor's sensor check, the controller and the
# command checks, the motor goals on the bus, the robot's command, the motors' state read back,
# the tick stored, the observer (the live view), the garbage collector's young generation in the
# slack (real-time trials, :func:`skingrip_cli.realtime.tidy`), then the rig's advance (the emulated rig's
# physics before the pacing sleep; the hardware rig's wait for the next tick, its own pacing).
TICK_STAGES = ("sample", "sensor_check", "controller", "goals", "robot", "motor_state", "store", "view", "collect",
               "advance")


def run_trial(study: Study, pid: str, slot: int | None = None, *, realtime: bool | None = None, observer=None,
              settings=None, faults=None, profile=None, trace=None, reason: str | None = None, counts: bool = False,
              note: str | None = None, open_rig: RigOpener | None = None,
              on_ready: Callable[[], object] | None = None) -> TrialResult:
    """Run the slot (default: the next one) as a new attempt and record it.

    A protocol deviation (a completed slot again, a slot out of order) needs ``reason`` and is
    recorded with the attempt; ``counts`` makes a repeat the attempt that counts for its slot;
    ``note`` is stored with the attempt.

    One trial at a time per study: the study's trial lock is held throughout (TrialLocked, exit 2,
    when another process holds it). ``faults`` is a :class:`~skingrip_cli.safety.faults.FaultPlan`
    of drills (sim and emulated rigs). ``settings`` tunes the simulated world (drift); ``profile``
    replaces the effector's shipped profile (tests use it to show that a flipped gain makes the loop fail).
    ``open_rig(study, profile, world, *, devices, registration)`` opens the rig (default: the
    study's, :func:`~skingrip_cli.usecases.study_rig.open_study_rig`; tests wrap it to watch or break the rig).
    ``trace(event, data)``, if given, is called inside every tick for timing: ``"tick"`` at its
    start (after the pacing sleep), then once after each stage of :data:`TICK_STAGES` (``"sample"``
    with the CapSample read, ``"goals"`` with the motor goals sent, the others with None; a stage
    the tick skips is not traced). ``on_ready()`` runs once the rig is open and ready to move
    (its runstop released, the plan reachable) and before the attempt exists: the before images."""
    from skingrip_cli.study.lock import trial_lock
    from skingrip_cli.usecases.study_rig import open_study_rig

    with trial_lock(study.root, f"run-trial --participant {pid}" + (f" --slot {slot}" if slot is not None else "")):
        A.mark_interrupted(study, lock_held=True)
        draft_interrupted(study)
        prep = prepare(study, pid, slot, reason, counts)
        run = _start(study, pid, prep, realtime, observer, settings, faults, profile, trace, note, open_rig or open_study_rig,
                     on_ready)
        return _run_and_record(run)


@dataclass
class _Run:
    """One started attempt: what its ticks need, and how far it got (``ticks``, ``t_s``)."""

    study: Study
    pid: str
    prep: Prepared
    profile: Profile
    rig: Rig
    legs: list
    cal: Calibration
    attempt_id: int
    attempt_no: int
    realtime: bool
    faults: FaultPlan | None
    observer: Callable | None
    trace: Callable | None
    ticks: int = 0
    t_s: float = 0.0
    trajectory: int | None = None  # the trajectory and phase of the last tick (their events mark each change)
    phase: str | None = None
    parked: bool = False  # a real robot's tool brought to its clearance height, pointing down, after the trial

    def event(self, kind: str, detail: str | None, t_s: float | None) -> None:
        A.record_event(self.study, self.attempt_id, self.pid, kind, detail, t_s)


def _start(study: Study, pid: str, prep: Prepared, realtime, observer, settings, faults, profile, trace, note,
           open_rig: RigOpener, on_ready: Callable[[], object] | None) -> _Run:
    """Check the drills, open the rig, refuse a pressed runstop, call ``on_ready`` (the before
    images), then create the attempt (the rig opens before the attempt exists: a port, robot,
    runstop or plan it refuses leaves nothing written)."""
    from skingrip_cli.rig import registry
    from skingrip_cli.sim.setup import tool_margin
    from skingrip_cli.usecases.study_rig import rig_setup, simulated_world

    slot, measurement, stored_cal = prep.slot, prep.measurement, prep.calibration
    effector, limb = prep.row["effector"], prep.row["limb"]
    profile = profile or load_profile(study.protocol.effectors[effector].profile)
    rig_backend = registry.backend(study.rig)
    if faults is not None:
        faults.check(rig_backend, effector, profile.motors is not None)
    if realtime is None:
        realtime = rig_backend.realtime
    devices, reg = rig_setup(study, effector, pid, limb)
    legs = plan(study.protocol, effector, measurement.length_cm / 100.0, tool_margin(profile))
    cal = Calibration(np.asarray(stored_cal.c_min), np.asarray(stored_cal.c_max), stored_cal.thresholds, stored_cal.id, stored_cal.version)

    attempt_no = A.next_attempt_number(study, pid, slot)
    world = simulated_world(study, profile, pid, limb, measurement, key=(1, slot, attempt_no), settings=settings)
    if world is not None:
        world.place(Pose(y=legs[0].y_from, z=world.clearance_z(), beta=legs[0].beta))
        if not realtime:  # no tick waits for the physics: the cream is wiped in batches of ticks
            world.defer_wipes()
    rig = open_rig(study, profile, world, devices=devices, registration=reg)
    try:
        _check_plan(rig, legs)
        _check_runstop(rig)
        if on_ready is not None:
            on_ready()
        attempt_id, started_no = A.start_attempt(study, pid, slot, stored_cal.id, reg.id if reg is not None else None,
                                                 on_start=_start_records(study, prep, pid, note), devices=devices)
        assert started_no == attempt_no  # the trial lock is held: nobody else adds attempts
        if rig.world is None:  # a real robot: the tool goes to the limb now
            mark_near_limb(study.root, "trial", pid, effector, limb, slot=slot, attempt=attempt_no)
        about = getattr(rig.robot, "about", None)
        if callable(about):  # what drove the robot: stretch_body, its interpreter, the boards' firmware
            A.record_event(study, attempt_id, pid, "robot", json.dumps(about(), sort_keys=True))
    except BaseException:
        rig.close()
        raise
    return _Run(study, pid, prep, profile, rig, legs, cal, attempt_id, attempt_no, bool(realtime), faults, observer, trace)


@dataclass(frozen=True)
class _Outcome:
    """How a trial ended: completed, or aborted with a reason (``failure``: what ended it early,
    its type gives the abort's kind; ``reraise``: a SystemExit and the like, to let go on)."""

    status: str
    reason: str | None
    by_operator: bool = False
    failure: BaseException | None = None
    reraise: BaseException | None = None


def _run_and_record(run: _Run) -> TrialResult:
    """The loop, the safe stop if it ended early (nothing can cut it short), the rig closed, then
    the attempt's end recorded."""
    wall0 = time.perf_counter()
    # until the loop finishes, the attempt counts as aborted: whatever ends it early, the safe stop runs
    outcome = _Outcome("aborted", "internal error: the trial ended unexpectedly")
    cleaning: dict = {}
    stop_report = None
    saved_signals = _trial_signals()
    try:
        cleaning = _run_loop(run)
        outcome = _Outcome("completed", None)
    except BaseException as exc:
        outcome = _aborted(exc)
    finally:
        _quiet_signals()  # from here to the end of the record, a second Ctrl-C cannot cut the stop short
        try:
            if outcome.status != "completed":
                stop_report = safe_stop(run.rig, run.profile)
        finally:
            run.rig.close()
    try:
        duration = run.ticks * (1.0 / run.profile.control.rate_hz)
        try:
            cleaning = _finish(run, outcome, duration, cleaning, stop_report)
        except Exception as exc:
            if disk_trouble(exc) is None:
                raise
            raise _unrecorded(run, outcome, stop_report, exc) from exc
        away = run.parked if outcome.status == "completed" else not tool_may_be_on_limb(stop_report)
        if run.rig.world is None and away:
            clear_near_limb(run.study.root)
    finally:
        _restore_signals(saved_signals)
    if outcome.reraise is not None:
        raise outcome.reraise
    prep = run.prep
    return TrialResult(run.pid, prep.slot, run.attempt_no, run.attempt_id, prep.row["effector"], prep.row["limb"],
                       outcome.status, outcome.reason, run.ticks, duration, time.perf_counter() - wall0, cleaning,
                       prep.calibration.version, outcome.by_operator, stop_report)


def _unrecorded(run: _Run, outcome: _Outcome, stop_report: dict | None, exc: BaseException) -> DiskFull:
    """The trial's end that the disk would not let be written in full, as one message: how it
    ended, the safe stop, the samples the study holds (counted, not assumed) and whether the
    attempt's end is recorded (else the next command marks it interrupted and drafts an incident)."""
    from skingrip_cli.safety.stop import describe

    con = run.study.conn
    stored = con.execute("SELECT COUNT(*) FROM samples WHERE attempt_id=?", (run.attempt_id,)).fetchone()[0]
    status = A.attempt(run.study, run.attempt_id)["status"]
    ended = "completed" if outcome.status == "completed" else f"ended early: {outcome.reason}. {describe(stop_report)}"
    record = (f"its end is recorded ({status})" if status != "running" else
              "its end could not be recorded: the next run-trial or session marks it interrupted and drafts an incident")
    refused = "" if disk_trouble(outcome.failure) else f" The study's disk then refused a write ({disk_trouble(exc)})."
    return DiskFull(f"slot {run.prep.slot} attempt {run.attempt_no} {ended.rstrip('.')}. The study holds {stored} of "
                    f"its {run.ticks} samples; {record}.{refused} Free space on that disk (skingrip doctor shows it) "
                    f"before the next trial")


def _aborted(exc: BaseException) -> _Outcome:
    """What ended the trial early, as the attempt's outcome."""
    if isinstance(exc, KeyboardInterrupt):
        return _Outcome("aborted", "operator abort (Ctrl-C)", True)
    if isinstance(exc, OperatorAbort):
        return _Outcome("aborted", str(exc) or "operator abort", True)
    if isinstance(exc, FaultError):
        return _Outcome("aborted", str(exc), failure=exc)
    disk = disk_trouble(exc)
    if disk is not None:  # a sample's write refused: the study's disk, not the robot
        return _Outcome("aborted", f"the study's disk refused a sample's write ({disk})", failure=exc)
    if isinstance(exc, OSError):  # a port or device error the driver did not type
        return _Outcome("aborted", f"communication failure: {type(exc).__name__}: {exc}", failure=exc)
    if isinstance(exc, Exception):  # an unexpected failure mid-trial still ends in a safe stop
        from skingrip_cli.rig.stretch import is_thread_service_exit

        if is_thread_service_exit(exc):  # stretch_body's own SIGINT handler got in: still the operator's Ctrl-C
            return _Outcome("aborted", "operator abort (Ctrl-C)", True)
        return _Outcome("aborted", f"internal error: {type(exc).__name__}: {exc}", failure=exc)
    # SystemExit and the like: stop safely, record, then let it go on
    return _Outcome("aborted", f"process exiting ({type(exc).__name__})", failure=exc, reraise=exc)


def _run_loop(run: _Run) -> dict:
    """Move to the start, then tick until the loop is done; returns the simulated cleaning
    percentages (empty without a simulated world). Raises whatever ends the trial early. A
    real-time loop keeps time with the interpreter (:func:`skingrip_cli.realtime.timekeeping`),
    set before the motors' watchdog is armed: its one full collection happens before that; and
    its ticks' commits leave the WAL's checkpoints to a thread of their own
    (:func:`skingrip_cli.study.store.checkpoints_aside`)."""
    rig, measurement = run.rig, run.prep.measurement
    _go_to_start(rig, run.legs, measurement)
    with (timekeeping() if run.realtime else nullcontext(),
          checkpoints_aside(run.study.conn, run.study.db_path) if run.realtime else nullcontext()):
        rig.start_loop()
        world = rig.world
        loop = TrialLoop(run.profile, run.cal, run.legs, rig.robot.pose().z, rig.dt)
        z_min = -(world.limb.max_radius if world else max(measurement.diameters_cm) / 200.0)
        sup = Supervisor(Limits.from_profile(run.profile, z_min=z_min), run.cal.c_min, run.cal.c_max)
        prep = run.prep
        run.event("trial_start", f"slot {prep.slot} {prep.row['effector']} {prep.row['limb']} attempt {run.attempt_no} "
                  f"on {run.study.rig}", 0.0)
        if run.faults is not None and run.faults.injections:
            run.event("fault_plan", f"drill: {run.faults}", 0.0)
        with rig.ticking() if run.realtime else nullcontext():
            _ticks(run, loop, sup)
    if world is None:
        run.parked = park(rig, measurement)
        run.event("parked" if run.parked else "park_failed",
                  "the tool at clearance height, pointing down" if run.parked
                  else "the tool did not reach its clearance height pointing down within motion_timeout_s", run.t_s)
    return world.cleaning_percent() if world is not None else {}


PARK_STEP_RAD = math.radians(10.0)


def park(rig, measurement) -> bool:
    """On a robot outside the simulation, once a trial has retracted: out to the clearance height
    at the angle it ended at, then round the limb at that radius back to the top (beta 0, the
    wrist pointing down, as registration and the next trial expect), in steps of 10 degrees so
    the tool never cuts closer to the limb. Returns whether every step arrived."""
    from skingrip_cli.usecases.study_rig import clearance_z

    robot = rig.robot
    if not hasattr(robot, "move_and_wait"):
        return True
    here = robot.pose()
    z = max(here.z, clearance_z(measurement))
    n = int(math.ceil(abs(here.beta) / PARK_STEP_RAD))
    betas = [here.beta * (1 - i / n) for i in range(n)] + [0.0] if n else [0.0]
    return all(robot.move_and_wait(Pose(y=here.y, z=z, beta=b), 0.0, wait=rig.advance, clock=rig.clock) for b in betas)


def _ticks(run: _Run, loop: TrialLoop, sup: Supervisor) -> None:
    """Tick until the loop is done, each tick paced to its deadline in real time (or by the rig)."""
    rig = run.rig
    start = time.perf_counter()
    while not loop.done:
        _tick(run, loop, sup)
        tidy(run.ticks)  # the garbage collector's turn, in the tick's slack (real time only)
        if run.trace is not None:
            run.trace("collect", None)
        rig.advance(rig.dt)
        if run.trace is not None:
            run.trace("advance", None)
        run.t_s = run.ticks * rig.dt
        if run.realtime and not rig.self_paced:
            delay = start + run.ticks * rig.dt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)


def _tick(run: _Run, loop: TrialLoop, sup: Supervisor) -> None:
    """One tick: read the sample, check it, step the controller, check and send the command, read
    the motors back, store the tick (before a safety rule stops the trial: its readings are the
    reason), tell the observer. Raises SafetyStop when a rule stops the trial."""
    rig, profile, trace, t_s = run.rig, run.profile, run.trace, run.t_s
    if trace is not None:
        trace("tick", None)
    if run.faults is not None:
        run.faults.before_tick(t_s, rig, lambda inj, at_s: run.event(
            "fault_injected", f"{inj.fault} (drill planned at {inj.at_s:g} s)", at_s))
    sample = rig.capacitance.read()
    if trace is not None:
        trace("sample", sample)
    raw = sample.raw if sample is not None else None
    why = sup.sensor(sample is not None, raw)
    if why:
        raise SafetyStop(why)
    if trace is not None:
        trace("sensor_check", None)
    tick_phase = loop.phase
    if loop.trajectory != run.trajectory:
        run.trajectory = loop.trajectory
        if rig.world is not None:
            rig.world.new_pass()
        run.event("trajectory_start", f"#{run.trajectory} beta {math.degrees(loop.leg.beta):+.0f} deg", t_s)
    if tick_phase != run.phase:
        run.event("phase", tick_phase, t_s)
        run.phase = tick_phase
    pose, vy, theta = loop.tick(raw)
    norm = loop.last_norm
    if tick_phase == "approach" and loop.phase != "approach":
        sup.touched(pose.z)
    stop = sup.contact(norm, raw) or sup.progress(loop.phase, pose.z) or sup.command(theta, pose.z)
    if trace is not None:
        trace("controller", None)
    goals = None
    state = None
    if not stop and rig.motors is not None and theta is not None:
        goals = (theta_to_goal(theta[0], "left", profile.motors), theta_to_goal(theta[1], "right", profile.motors))
        rig.motors.write_goals(*goals)
        if trace is not None:
            trace("goals", goals)
    stop = stop or sup.robot(rig.robot.runstopped())
    if not stop:
        rig.robot.command(pose, vy)
        if trace is not None:
            trace("robot", None)
        if rig.motors is not None:
            state = rig.motors.read_state()
            stop = sup.motors(state)
            if trace is not None:
                trace("motor_state", state)
    run.ticks += 1
    A.record_sample(run.study, run.attempt_id, sample_row(run.ticks, t_s, run.trajectory, tick_phase, raw, norm, theta,
                                                          goals, state, pose))
    if trace is not None:
        trace("store", None)
    if stop:
        raise SafetyStop(stop)
    if run.observer is not None:
        run.observer(Snapshot(t_s, run.ticks, run.trajectory, tick_phase, tuple(raw or ()), tuple(norm),
                              tuple(theta) if theta is not None else None,
                              (state.present_left, state.present_right) if state else None, pose.y,
                              run.prep.measurement.length_cm / 100.0, loop.progress()))
        if trace is not None:
            trace("view", None)


def sample_row(tick: int, t_s: float, trajectory: int | None, phase: str, raw, norm, theta, goals: tuple[int, int] | None,
               state: MotorState | None, pose: Pose) -> dict:
    """One tick's stored record, by column (:data:`~skingrip_cli.study.attempts.SAMPLE_COLUMNS`):
    raw counts as read (None: no sample), normalized values (None where not finite), the
    fingers' θ, the goals sent, the motors read back, the pose commanded. Electrodes the tool
    does not have, and what this tick did not send or read, are left out (stored NULL)."""
    row: dict = {"tick": tick, "t_s": t_s, "trajectory": trajectory, "phase": phase,
                 "y_m": pose.y, "z_m": pose.z, "x_m": pose.x, "alpha_rad": pose.alpha, "gamma_rad": pose.gamma,
                 "beta_rad": pose.beta}
    if raw is not None:
        row.update(zip(A.RAW_COLUMNS, raw, strict=False))
    values = norm.tolist() if isinstance(norm, np.ndarray) else [float(v) for v in norm]  # plain floats, as float(v) gives
    row.update(zip(A.NORM_COLUMNS, [v if math.isfinite(v) else None for v in values], strict=False))
    if theta is not None:
        row["theta_left"], row["theta_right"] = float(theta[0]), float(theta[1])
    if goals:
        row["motor_goal_left"], row["motor_goal_right"] = goals
    if state:
        row["motor_present_left"], row["motor_present_right"] = state.present_left, state.present_right
        row["motor_current_left_ma"], row["motor_current_right_ma"] = state.current_left_ma, state.current_right_ma
    return row


def _finish(run: _Run, outcome: _Outcome, duration: float, cleaning: dict, stop_report: dict | None) -> dict:
    """Record the attempt's end (:func:`_record_end`: drills that never fired, then completed with
    the simulator's scores, or the safe stop, its report, the abort's kind and a draft incident
    for a stop the operator did not ask for), then the simulated cream for the cameras. Returns
    the cleaning kept."""
    study, pid, slot, rig = run.study, run.pid, run.prep.slot, run.rig
    try:
        return _record_end(run, outcome, duration, cleaning, stop_report)
    finally:  # after the record, which matters more when the disk is short
        if rig.world is not None:  # what the simulated cameras will see after the trial
            from skingrip_cli.usecases.capture import save_sim_cream

            save_sim_cream(study, pid, slot, run.attempt_no, rig.world.cream.cream)


def _record_end(run: _Run, outcome: _Outcome, duration: float, cleaning: dict, stop_report: dict | None) -> dict:
    study, pid, slot, rig = run.study, run.pid, run.prep.slot, run.rig
    if run.faults is not None:
        for inj in run.faults.pending:
            run.event("fault_not_injected", f"{inj}: the trial ended at {duration:g} s", duration)
    if outcome.status == "completed":
        A.finish_attempt(study, run.attempt_id, "completed", duration)
        run.event("trial_end", "completed", duration)
        if cleaning:
            record_simulated_scores(study, pid, slot, run.attempt_no, rig.world)
        return cleaning
    run.event("safe_stop", outcome.reason, duration)
    if stop_report is not None:
        run.event("safe_stop_report", json.dumps(stop_report, sort_keys=True), duration)
    kind = A.abort_kind(outcome.failure, outcome.by_operator)
    A.finish_attempt(study, run.attempt_id, "aborted", duration, outcome.reason, kind)
    on_limb = tool_may_be_on_limb(stop_report)
    if kind in INCIDENT_KINDS or on_limb:  # a stop nobody asked for, or a tool that may be left on the limb: a draft
        why = outcome.reason or "no reason recorded"
        if on_limb:
            why += f"; the tool may still be on the participant (back-away: {stop_report['back_away']})"  # type: ignore[index]
        open_safety_draft(study, pid, slot, run.attempt_no, why)
    return {}


_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGTSTP")) if s is not None)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _trial_signals() -> dict:
    """During a trial, SIGTERM, SIGHUP (a closed terminal, a dropped ssh) and SIGQUIT (Ctrl-\\)
    end it with a safe stop instead of killing the process with the robot moving, and Ctrl-Z
    (SIGTSTP) is an operator abort instead of suspending the process mid-motion; Ctrl-C raises
    KeyboardInterrupt as usual. Main thread only. Returns the handlers to put back afterwards."""
    if not _main_thread():
        return {}
    saved = {sig: signal.getsignal(sig) for sig in _SIGNALS}

    def handler(signum, frame):
        raise ProcessStopped(f"the process received {signal.Signals(signum).name} during the trial")

    def suspend(signum, frame):
        raise OperatorAbort("operator abort (Ctrl-Z)")

    for sig in _SIGNALS:
        if sig != signal.SIGINT:
            signal.signal(sig, suspend if sig == getattr(signal, "SIGTSTP", None) else handler)
    return saved


def _quiet_signals() -> None:
    """While the safe stop runs and the attempt is recorded, Ctrl-C, SIGTERM, SIGHUP, SIGQUIT and
    Ctrl-Z are ignored: nothing may cut the safe stop short."""
    if _main_thread():
        for sig in _SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


def _restore_signals(saved: dict) -> None:
    if _main_thread():
        for sig, h in saved.items():
            signal.signal(sig, h if h is not None else signal.SIG_DFL)


def record_simulated_scores(study: Study, pid: str, slot: int, attempt_no: int, world) -> None:
    """The simulator's cameras score the cream, kept apart from operator scores (source 'simulator')."""
    from skingrip_cli.study.scores import record_score

    for view in VIEWS:
        before, after = world.cream.areas(view)
        record_score(study, pid, slot, attempt_no, view, before, after, source="simulator")


def back_away(study: Study, pid: str | None = None, slot: int | None = None) -> dict:
    """Free the limb on a robot outside the simulation: open the rig again and run the safe stop
    (robot held, fingers opened, tool raised by the profile's ``backoff_m``, each step measured;
    :func:`~skingrip_cli.safety.stop.safe_stop`). For a slot's tool and limb (``slot``), else for
    what the last interrupted command left near a limb (:mod:`skingrip_cli.study.toolstate`).
    Refuses (exit 2) while the runstop is pressed, and when there is nothing to back away. Records
    a ``back_away`` event (on the slot's last attempt, if any) and, once the tool is measured away,
    forgets that it was near the limb. Returns the stop's report."""
    from skingrip_cli.rig import registry
    from skingrip_cli.rig.stretch import LimbFrame
    from skingrip_cli.study.registrations import latest_registration
    from skingrip_cli.study.toolstate import left_near_limb
    from skingrip_cli.usecases.study_rig import open_study_rig, study_devices

    if registry.backend(study.rig).simulated_world:
        raise UsageError(f"nothing to back away on the {study.rig} rig: its simulated robot ends with each command")
    near = left_near_limb(study.root)
    if slot is None and near is not None and near.effector in study.protocol.effectors:
        pid, slot_row = pid or near.participant, {"effector": near.effector, "limb": near.limb}
        slot = near.slot
    elif slot is not None and pid is not None:
        slot_row = A.slot_row(study, pid, slot)
    else:
        raise UsageError("no interrupted command left the tool near a limb; to raise it anyway, name the slot whose tool "
                         "is mounted: skingrip back-away --participant ID --slot N")
    assert pid is not None
    effector, limb = slot_row["effector"], slot_row["limb"]
    profile = load_profile(study.protocol.effectors[effector].profile)
    devices, reg = study_devices(study, effector), latest_registration(study, pid, limb)
    # a limb killed mid-registration has none yet: the tool still rises, in the registration's own provisional frame
    rig = open_study_rig(study, profile, None, devices=devices, registration=reg, frame=None if reg else LimbFrame())
    try:
        if rig.robot.runstopped():
            raise UsageError("the runstop is still pressed: release it (hold the glowing button), then ask again")
        report = safe_stop(rig, profile)
    finally:
        rig.close()
    last = A.latest_attempt(study, pid, slot) if slot is not None else None
    A.record_event(study, last["id"] if last is not None else None, pid, "back_away", json.dumps(report, sort_keys=True), None)
    if not tool_may_be_on_limb(report):
        clear_near_limb(study.root)
    return report
