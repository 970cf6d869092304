"""Running one slot of the schedule as a new attempt: the imperative shell around the loop.

Each tick: read the newest capacitance sample → supervisor checks → controller step → supervisor
checks the command → send it → read the motors back → store the tick (committed at once) →
tell the observer. Paced to the wall clock (``realtime``) or as fast as it goes (``fast``).
Any fault or Ctrl-C makes a safe stop: robot stopped, fingers opened, tool backed away, the
reason recorded, every sample up to then kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from skingrip_cli.control.trajectory import plan
from skingrip_cli.errors import FaultError, OperatorAbort, UsageError
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.base import Pose
from skingrip_cli.safety.supervisor import Limits, Supervisor
from skingrip_cli.study import attempts as A
from skingrip_cli.study import calibrations, participants
from skingrip_cli.study.study import Study
from skingrip_cli.trial.loop import Calibration, TrialLoop, theta_to_goal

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


def resolve_slot(study: Study, pid: str, slot: int | None) -> int:
    if slot is not None:
        A.slot_row(study, pid, slot)
        return slot
    nxt = A.next_slot(study, pid)
    if nxt is None:
        raise UsageError(f"{pid} has completed every slot")
    return nxt


def prepare(study: Study, pid: str, slot: int | None):
    """Check everything a trial needs before anything moves (refusals exit 2, nothing stored)."""
    participants.require_participant(study, pid)
    slot = resolve_slot(study, pid, slot)
    row = A.slot_row(study, pid, slot)
    effector, limb = row["effector"], row["limb"]
    measured = participants.limb_measurements(study, pid)
    if limb not in measured:
        raise UsageError(f"{pid} has no {limb} measurements; record them before running slot {slot}")
    cal = calibrations.latest_calibration(study, pid, effector)
    if cal is None:
        raise UsageError(f"{pid} has no {effector} calibration: run `skingrip calibrate --participant {pid} --effector {effector}` first")
    return slot, row, measured[limb], cal


def _open(study: Study, profile, pid: str, limb: str, measurement, slot: int, attempt_no: int, settings, start: Pose):
    from skingrip_cli.rig import registry
    from skingrip_cli.sim.setup import build_world

    world = None
    if study.rig in ("sim", "emulated"):
        world = build_world(study, profile, pid, limb, measurement, key=(1, slot, attempt_no), settings=settings)
        world.place(Pose(y=start.y, z=world.clearance_z(), beta=start.beta))
    return registry.open_rig(study.rig, profile, world)


def run_trial(study: Study, pid: str, slot: int | None = None, *, realtime: bool | None = None, observer=None,
              settings=None, faults=None, profile=None, trace=None) -> TrialResult:
    """Run the slot (default: the next one) as a new attempt and record it.

    ``settings`` tunes the simulated world (drift); ``profile`` replaces the effector's shipped
    profile (tests use it to show that a flipped gain makes the loop fail). ``trace(event, data)``,
    if given, is called inside every tick for timing: ``"tick"`` at its start (after the pacing
    sleep), ``"sample"`` with the CapSample read, ``"goals"`` right after the motor goals are sent."""
    A.mark_interrupted(study)
    slot, row, measurement, stored_cal = prepare(study, pid, slot)
    effector, limb = row["effector"], row["limb"]
    profile = profile or load_profile(study.protocol.effectors[effector].profile)
    if realtime is None:
        realtime = study.rig == "hardware"
    from skingrip_cli.sim.setup import tool_margin

    legs = plan(study.protocol, effector, measurement.length_cm / 100.0, tool_margin(profile))
    cal = Calibration(np.asarray(stored_cal.c_min), np.asarray(stored_cal.c_max), stored_cal.thresholds, stored_cal.id, stored_cal.version)

    attempt_id, attempt_no = A.start_attempt(study, pid, slot, stored_cal.id)
    rig = None
    t_s = 0.0
    ticks = 0
    wall0 = time.perf_counter()
    reason = None
    status = "completed"
    try:
        rig = _open(study, profile, pid, limb, measurement, slot, attempt_no, settings, Pose(y=legs[0].y_from, beta=legs[0].beta))
        dt = rig.dt
        world = rig.world
        z0 = rig.robot.pose().z
        loop = TrialLoop(profile, cal, legs, z0, dt)
        sup = Supervisor(Limits.from_profile(profile, z_min=-(world.limb.max_radius if world else 0.2)))
        A.record_event(study, attempt_id, pid, "trial_start", f"slot {slot} {effector} {limb} attempt {attempt_no} on {study.rig}", 0.0)
        trajectory = None
        phase = None
        phase_ticks = 0
        n = profile.n_electrodes
        start = time.perf_counter()
        while not loop.done:
            if trace is not None:
                trace("tick", None)
            if faults is not None:
                faults.before_tick(t_s, rig)
            sample = rig.capacitance.read()
            if trace is not None:
                trace("sample", sample)
            raw = sample.raw if sample is not None else None
            why = sup.sensor(sample is not None, raw)
            if why:
                raise FaultError(why)
            tick_phase = loop.phase
            if loop.trajectory != trajectory:
                trajectory = loop.trajectory
                if world is not None:
                    world.new_pass()
                A.record_event(study, attempt_id, pid, "trajectory_start", f"#{trajectory} beta {math.degrees(loop.leg.beta):+.0f} deg", t_s)
            if tick_phase != phase:
                A.record_event(study, attempt_id, pid, "phase", tick_phase, t_s)
                phase = tick_phase
                phase_ticks = 0
            phase_ticks += 1
            pose, vy, theta = loop.tick(raw)
            norm = loop.last_norm
            if tick_phase == "approach" and loop.phase != "approach":
                sup.touched(pose.z)
            why = sup.contact(norm) or sup.command(theta, pose.z) or sup.progress(tick_phase, z0, pose.z, phase_ticks)
            if why:
                raise FaultError(why)
            goals = None
            state = None
            if rig.motors is not None and theta is not None:
                goals = (theta_to_goal(theta[0], "left", profile.motors), theta_to_goal(theta[1], "right", profile.motors))
                rig.motors.write_goals(*goals)
                if trace is not None:
                    trace("goals", goals)
            if rig.robot.runstopped():
                raise FaultError("robot runstop pressed")
            rig.robot.command(pose, vy)
            if rig.motors is not None:
                state = rig.motors.read_state()
                why = sup.motors(state)
                if why:
                    raise FaultError(why)
            ticks += 1
            raw_cols = list(raw if raw is not None else [None] * n) + [None] * (8 - n)
            norm_cols = [None if not math.isfinite(v) else float(v) for v in norm] + [None] * (8 - n)
            A.record_sample(
                study, attempt_id,
                (ticks, t_s, trajectory, tick_phase, *raw_cols, *norm_cols,
                 *((float(theta[0]), float(theta[1])) if theta is not None else (None, None)),
                 *(goals if goals else (None, None)),
                 *((state.present_left, state.present_right) if state else (None, None)),
                 *((state.current_left_ma, state.current_right_ma) if state else (None, None)),
                 pose.y, pose.z, pose.x, pose.alpha, pose.gamma, pose.beta),
            )
            if observer is not None:
                observer(Snapshot(t_s, ticks, trajectory, tick_phase, tuple(raw or ()), tuple(norm), tuple(theta) if theta is not None else None,
                                  (state.present_left, state.present_right) if state else None, pose.y, measurement.length_cm / 100.0, loop.progress()))
            rig.advance(dt)
            t_s = ticks * dt
            if realtime:
                delay = start + ticks * dt - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
        cleaning = {}
        if world is not None:
            cleaning = world.cleaning_percent()
    except KeyboardInterrupt:
        status, reason = "aborted", "operator abort (Ctrl-C)"
    except OperatorAbort as exc:
        status, reason = "aborted", str(exc) or "operator abort"
    except FaultError as exc:
        status, reason = "aborted", str(exc)
    except Exception as exc:  # an unexpected failure mid-trial still ends in a safe stop
        status, reason = "aborted", f"internal error: {type(exc).__name__}: {exc}"
    finally:
        if status != "completed" and rig is not None:
            _safe_stop(rig, profile)
        if rig is not None:
            rig.close()
    duration = ticks * (1.0 / profile.control.rate_hz)
    if status == "completed":
        A.finish_attempt(study, attempt_id, "completed", duration)
        A.record_event(study, attempt_id, pid, "trial_end", "completed", duration)
        if cleaning:
            record_simulated_scores(study, pid, slot, attempt_no, world)
    else:
        A.record_event(study, attempt_id, pid, "safe_stop", reason, duration)
        A.finish_attempt(study, attempt_id, "aborted", duration, reason)
        cleaning = {}
    return TrialResult(pid, slot, attempt_no, attempt_id, effector, limb, status, reason, ticks, duration,
                       time.perf_counter() - wall0, cleaning, stored_cal.version)


def _safe_stop(rig, profile) -> None:
    """Stop the robot, open the fingers, back the tool away from the limb."""
    for action in (rig.robot.stop,
                   (lambda: rig.motors.open_fingers()) if rig.motors is not None else None,
                   lambda: rig.robot.back_away(profile.safety.backoff_m)):
        if action is None:
            continue
        try:
            action()
        except Exception:
            pass
    # let the sim's (or emulator's) physics carry the stop out
    for _ in range(int(2.0 / rig.dt)):
        try:
            rig.advance(rig.dt)
        except Exception:
            break


def record_simulated_scores(study: Study, pid: str, slot: int, attempt_no: int, world) -> None:
    """The simulator's cameras score the cream, kept apart from operator scores (source 'simulator')."""
    from skingrip_cli.study.store import now

    for view in VIEWS:
        before, after = world.cream.areas(view)
        pct = 100.0 * (before - after) / before if before > 0 else 0.0
        study.conn.execute(
            "INSERT OR REPLACE INTO cleaning_scores VALUES (?,?,?,?,?,?,?,?,?)",
            (pid, slot, attempt_no, view, "simulator", before, after, pct, now()),
        )
