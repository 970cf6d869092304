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
from dataclasses import dataclass, field

import numpy as np

from skingrip_cli.control.trajectory import plan
from skingrip_cli.errors import FaultError, OperatorAbort, ProcessStopped, SafetyStop, UsageError
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.base import Pose
from skingrip_cli.safety.supervisor import Limits, Supervisor
from skingrip_cli.study import attempts as A
from skingrip_cli.study import calibrations, participants
from skingrip_cli.study.incidents import INCIDENT_KINDS, open_safety_draft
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


def resolve_slot(study: Study, pid: str, slot: int | None) -> int:
    if slot is not None:
        A.slot_row(study, pid, slot)
        return slot
    nxt = A.next_slot(study, pid)
    if nxt is None:
        raise UsageError(f"{pid} has completed every slot")
    return nxt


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


def prepare(study: Study, pid: str, slot: int | None, reason: str | None = None, counts: bool = False) -> Prepared:
    """Check everything a trial needs before anything moves (refusals exit 2, nothing stored):
    the participant (enrolled, not withdrawn), their consent when the protocol requires it, the slot, and a reason for
    any protocol deviation (a completed slot run again, a slot out of the planned order)."""
    from skingrip_cli.study import records

    participants.require_active(study, pid)
    participants.require_consent(study, pid)
    slot = resolve_slot(study, pid, slot)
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
        raise UsageError(f"{pid} has no {effector} calibration" + (f" taken on the {limb} (the protocol calibrates per limb)" if per_limb else "")
                         + f": run `skingrip calibrate --participant {pid} --effector {effector}" + (f" --limb {limb}" if per_limb else "") + "` first")
    reason = records.require_reason(deviations, reason)  # last: every other refusal comes first
    return Prepared(slot, row, measured[limb], cal, deviations, reason, counts)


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


def _open(study: Study, profile, pid: str, limb: str, measurement, slot: int, attempt_no: int, settings, start: Pose,
          devices=None, reg=None):
    from skingrip_cli.rig.study_rig import open_study_rig, simulated_world

    world = simulated_world(study, profile, pid, limb, measurement, key=(1, slot, attempt_no), settings=settings)
    if world is not None:
        world.place(Pose(y=start.y, z=world.clearance_z(), beta=start.beta))
    return open_study_rig(study, profile, world, devices=devices, registration=reg)


def _check_plan(rig, legs) -> None:
    """Refuse (exit 2, before the attempt exists) a plan whose beta the robot's wrist cannot reach."""
    check = getattr(rig.robot, "check_betas", None)
    if callable(check):
        check([leg.beta for leg in legs])


def _go_to_start(rig, legs, measurement) -> None:
    """On a robot outside the simulation: move to the start of trajectory #1 at a safe height
    before the loop begins (the simulated tool is placed there)."""
    from skingrip_cli.rig.study_rig import clearance_z

    robot = rig.robot
    if rig.world is None and hasattr(robot, "move_and_wait"):
        start = Pose(y=legs[0].y_from, z=clearance_z(measurement), beta=legs[0].beta)
        if not robot.move_and_wait(start, 0.05, wait=rig.advance):
            raise FaultError("the robot did not reach the start of trajectory #1 within the profile's motion_timeout_s")


def run_trial(study: Study, pid: str, slot: int | None = None, *, realtime: bool | None = None, observer=None,
              settings=None, faults=None, profile=None, trace=None, reason: str | None = None, counts: bool = False,
              note: str | None = None) -> TrialResult:
    """Run the slot (default: the next one) as a new attempt and record it.

    A protocol deviation (a completed slot again, a slot out of order) needs ``reason`` and is
    recorded with the attempt; ``counts`` makes a repeat the attempt that counts for its slot;
    ``note`` is stored with the attempt.

    One trial at a time per study: the study's trial lock is held throughout (TrialLocked, exit 2,
    when another process holds it). ``faults`` is a :class:`~skingrip_cli.safety.faults.FaultPlan`
    of drills (sim and emulated rigs). ``settings`` tunes the simulated world (drift); ``profile``
    replaces the effector's shipped profile (tests use it to show that a flipped gain makes the loop fail).
    ``trace(event, data)``, if given, is called inside every tick for timing: ``"tick"`` at its
    start (after the pacing sleep), ``"sample"`` with the CapSample read, ``"goals"`` right after
    the motor goals are sent."""
    from skingrip_cli.study.lock import trial_lock

    with trial_lock(study.root, f"run-trial --participant {pid}" + (f" --slot {slot}" if slot is not None else "")):
        A.mark_interrupted(study, lock_held=True)
        prep = prepare(study, pid, slot, reason, counts)
        return _run_locked(study, pid, prep, realtime, observer, settings, faults, profile, trace, note)


def _run_locked(study: Study, pid: str, prep: Prepared, realtime, observer, settings, faults, profile, trace, note) -> TrialResult:
    from skingrip_cli.rig import registry

    slot, row, measurement, stored_cal = prep.slot, prep.row, prep.measurement, prep.calibration
    effector, limb = row["effector"], row["limb"]
    profile = profile or load_profile(study.protocol.effectors[effector].profile)
    rig_backend = registry.backend(study.rig)
    if faults is not None:
        faults.check(study.rig, effector, profile.motors is not None, rig_backend.drills)
    if realtime is None:
        realtime = rig_backend.realtime
    from skingrip_cli.rig.study_rig import rig_setup
    from skingrip_cli.sim.setup import tool_margin

    devices, reg = rig_setup(study, effector, pid, limb)
    legs = plan(study.protocol, effector, measurement.length_cm / 100.0, tool_margin(profile))
    cal = Calibration(np.asarray(stored_cal.c_min), np.asarray(stored_cal.c_max), stored_cal.thresholds, stored_cal.id, stored_cal.version)

    # the rig opens before the attempt exists: a port, robot or plan it refuses leaves nothing written
    attempt_no = A.next_attempt_number(study, pid, slot)
    rig = _open(study, profile, pid, limb, measurement, slot, attempt_no, settings, Pose(y=legs[0].y_from, beta=legs[0].beta),
                devices, reg)
    try:
        _check_plan(rig, legs)
        attempt_id, started_no = A.start_attempt(study, pid, slot, stored_cal.id, reg.id if reg is not None else None,
                                                 on_start=_start_records(study, prep, pid, note))
        assert started_no == attempt_no  # the trial lock is held: nobody else adds attempts
    except BaseException:
        rig.close()
        raise
    t_s = 0.0
    ticks = 0
    wall0 = time.perf_counter()
    # until the loop finishes, the attempt counts as aborted: whatever ends it early, the safe stop runs
    status, reason, by_operator = "aborted", "internal error: the trial ended unexpectedly", False
    failure: BaseException | None = None  # what ended the trial early: its type gives the abort's kind
    reraise = None
    stop_report = None

    def record_fault(injection, at_s):
        A.record_event(study, attempt_id, pid, "fault_injected", f"{injection.fault} (drill planned at {injection.at_s:g} s)", at_s)

    saved_signals = _trial_signals()
    try:
        _go_to_start(rig, legs, measurement)
        rig.start_loop()
        dt = rig.dt
        world = rig.world
        z0 = rig.robot.pose().z
        loop = TrialLoop(profile, cal, legs, z0, dt)
        sup = Supervisor(Limits.from_profile(profile, z_min=-(world.limb.max_radius if world else max(measurement.diameters_cm) / 200.0)),
                         cal.c_min, cal.c_max)
        A.record_event(study, attempt_id, pid, "trial_start", f"slot {slot} {effector} {limb} attempt {attempt_no} on {study.rig}", 0.0)
        if faults is not None and faults.injections:
            A.record_event(study, attempt_id, pid, "fault_plan", f"drill: {faults}", 0.0)
        trajectory = None
        phase = None
        n = profile.n_electrodes
        start = time.perf_counter()
        while not loop.done:
            if trace is not None:
                trace("tick", None)
            if faults is not None:
                faults.before_tick(t_s, rig, record_fault)
            sample = rig.capacitance.read()
            if trace is not None:
                trace("sample", sample)
            raw = sample.raw if sample is not None else None
            why = sup.sensor(sample is not None, raw)
            if why:
                raise SafetyStop(why)
            tick_phase = loop.phase
            if loop.trajectory != trajectory:
                trajectory = loop.trajectory
                if world is not None:
                    world.new_pass()
                A.record_event(study, attempt_id, pid, "trajectory_start", f"#{trajectory} beta {math.degrees(loop.leg.beta):+.0f} deg", t_s)
            if tick_phase != phase:
                A.record_event(study, attempt_id, pid, "phase", tick_phase, t_s)
                phase = tick_phase
            pose, vy, theta = loop.tick(raw)
            norm = loop.last_norm
            if tick_phase == "approach" and loop.phase != "approach":
                sup.touched(pose.z)
            stop = sup.contact(norm, raw) or sup.progress(loop.phase, pose.z) or sup.command(theta, pose.z)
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
                if rig.motors is not None:
                    state = rig.motors.read_state()
                    stop = sup.motors(state)
            ticks += 1
            # the tick is stored before a safety rule stops the trial: its readings are the reason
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
            if stop:
                raise SafetyStop(stop)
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
        status, reason = "completed", None
    except KeyboardInterrupt:
        status, reason, by_operator = "aborted", "operator abort (Ctrl-C)", True
    except OperatorAbort as exc:
        status, reason, by_operator = "aborted", str(exc) or "operator abort", True
    except FaultError as exc:
        status, reason, failure = "aborted", str(exc), exc
    except OSError as exc:  # a port or device error the driver did not type
        status, reason, failure = "aborted", f"communication failure: {type(exc).__name__}: {exc}", exc
    except Exception as exc:  # an unexpected failure mid-trial still ends in a safe stop
        from skingrip_cli.rig.stretch import is_thread_service_exit

        if is_thread_service_exit(exc):  # stretch_body's own SIGINT handler got in: still the operator's Ctrl-C
            status, reason, by_operator = "aborted", "operator abort (Ctrl-C)", True
        else:
            status, reason, failure = "aborted", f"internal error: {type(exc).__name__}: {exc}", exc
    except BaseException as exc:  # SystemExit and the like: stop safely, record, then let it go on
        status, reason, reraise, failure = "aborted", f"process exiting ({type(exc).__name__})", exc, exc
    finally:
        _quiet_signals()  # from here to the end of the record, a second Ctrl-C cannot cut the stop short
        try:
            if status != "completed" and rig is not None:
                stop_report = _safe_stop(rig, profile)
        finally:
            if rig is not None:
                rig.close()
    try:
        duration = ticks * (1.0 / profile.control.rate_hz)
        if rig.world is not None:  # what the simulated cameras will see after the trial
            from skingrip_cli.imaging.capture import save_sim_cream

            save_sim_cream(study, pid, slot, attempt_no, rig.world.cream.cream)
        if faults is not None:
            for inj in faults.pending:
                A.record_event(study, attempt_id, pid, "fault_not_injected", f"{inj}: the trial ended at {duration:g} s", duration)
        if status == "completed":
            A.finish_attempt(study, attempt_id, "completed", duration)
            A.record_event(study, attempt_id, pid, "trial_end", "completed", duration)
            if cleaning:
                record_simulated_scores(study, pid, slot, attempt_no, world)
        else:
            A.record_event(study, attempt_id, pid, "safe_stop", reason, duration)
            if stop_report is not None:
                A.record_event(study, attempt_id, pid, "safe_stop_report", json.dumps(stop_report, sort_keys=True), duration)
            kind = A.abort_kind(failure, by_operator)
            A.finish_attempt(study, attempt_id, "aborted", duration, reason, kind)
            if kind in INCIDENT_KINDS:  # a safe stop the operator did not ask for: a draft incident to complete or dismiss
                open_safety_draft(study, pid, slot, attempt_no, reason)
            cleaning = {}
    finally:
        _restore_signals(saved_signals)
    if reraise is not None:
        raise reraise
    return TrialResult(pid, slot, attempt_no, attempt_id, effector, limb, status, reason, ticks, duration,
                       time.perf_counter() - wall0, cleaning, stored_cal.version, by_operator, stop_report)


SAFE_STOP_OPEN_TRIES = 3
SAFE_STOP_SETTLE_S = 3.0  # longest the safe stop waits for the fingers to open, then for the back-away


def _safe_stop(rig, profile) -> dict:
    """Stop the robot, open the fingers, back the tool away from the limb (in that order: the
    fingers let go of the limb before the tool moves). Every step is tried whatever the others
    did; returns what happened, for the ``safe_stop_report`` event.

    With the runstop pressed the robot holds still and the tool is not backed away (see
    :mod:`skingrip_cli.safety.faults`, "Runstop"): :func:`back_away_after_runstop` does it
    once the operator has released the runstop and asks for it."""
    report: dict = {}

    def attempt(name, action, tries=1):
        err = None
        for _ in range(tries):
            try:
                action()
                report[name] = "ok"
                return True
            except Exception as exc:
                err = exc
        report[name] = f"failed: {type(err).__name__}: {err}"
        return False

    def z_now():
        try:
            return float(rig.robot.pose().z)
        except Exception:
            return None

    attempt("robot_stop", rig.robot.stop)
    z_before = z_now()
    if rig.motors is not None:
        if attempt("open_fingers", rig.motors.open_fingers, SAFE_STOP_OPEN_TRIES):
            _settle(rig, lambda: _fingers_open(rig, profile))
    try:
        runstopped = bool(rig.robot.runstopped())
    except Exception:
        runstopped = False
    if runstopped:
        report["back_away"] = "skipped: the runstop is pressed; the tool holds its position until it is released"
    elif attempt("back_away", lambda: rig.robot.back_away(profile.safety.backoff_m)) and z_before is not None:
        target = z_before + profile.safety.backoff_m
        _settle(rig, lambda: (z := z_now()) is None or z >= target - 1e-3)
    z_after = z_now()
    report["z_before_m"], report["z_after_m"] = z_before, z_after
    if rig.motors is not None:
        try:
            st = rig.motors.read_state()
            report["motor_present"] = [st.present_left, st.present_right]
        except Exception as exc:
            report["motor_present"] = f"unknown: {type(exc).__name__}: {exc}"
    return report


def _fingers_open(rig, profile, tol_units: int = 20) -> bool:
    try:
        st = rig.motors.read_state()
    except Exception:
        return False
    o = profile.motors.open_position
    return abs(st.present_left - o) <= tol_units and abs(st.present_right - o) <= tol_units


def _settle(rig, done) -> None:
    """Let the rig carry out the stop: the sim (and emulator) step their physics; on hardware
    time passes by itself. Returns once ``done()`` or after SAFE_STOP_SETTLE_S."""
    for _ in range(int(round(SAFE_STOP_SETTLE_S / rig.dt))):
        try:
            if done():
                return
            rig.advance(rig.dt)
        except Exception:
            return
        if rig.world is None:
            time.sleep(rig.dt)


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


def back_away_after_runstop(study: Study, pid: str, slot: int) -> dict:
    """After a safe stop under a pressed runstop, once the operator has released it and asks:
    open the rig again and raise the tool away from the limb (stretch_body dropped everything
    sent while the runstop was pressed, so nothing was queued). Refuses (exit 2) while it is
    still pressed. Records a ``back_away_after_runstop`` event on the slot's last attempt."""
    from skingrip_cli.rig import registry
    from skingrip_cli.rig.study_rig import open_study_rig, rig_setup

    if registry.backend(study.rig).simulated_world:
        raise UsageError(f"nothing to back away on the {study.rig} rig: its simulated robot ends with each trial")
    row = A.slot_row(study, pid, slot)
    effector, limb = row["effector"], row["limb"]
    profile = load_profile(study.protocol.effectors[effector].profile)
    devices, reg = rig_setup(study, effector, pid, limb)
    last = A.latest_attempt(study, pid, slot)
    rig = open_study_rig(study, profile, None, devices=devices, registration=reg)
    try:
        if rig.robot.runstopped():
            raise UsageError("the runstop is still pressed: release it (hold the glowing button), then ask again")
        z0 = rig.robot.pose().z
        rig.robot.back_away(profile.safety.backoff_m)
        _settle(rig, lambda: rig.robot.pose().z >= z0 + profile.safety.backoff_m - 1e-3)
        done = {"z_before_m": z0, "z_after_m": rig.robot.pose().z}
    finally:
        rig.close()
    if last is not None:
        A.record_event(study, last["id"], pid, "back_away_after_runstop", json.dumps(done, sort_keys=True), None)
    return done
