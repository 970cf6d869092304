"""Calibrating a participant's effector in a study and storing the new version."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from skingrip_cli.calibration.auto import CalibrationResult, auto_calibrate, participant_report
from skingrip_cli.control.trajectory import plan
from skingrip_cli.errors import UsageError
from skingrip_cli.profiles import Profile, load_profile
from skingrip_cli.study import calibrations, participants
from skingrip_cli.study.participants import LimbMeasurement
from skingrip_cli.study.study import Study
from skingrip_cli.study.toolstate import clear_near_limb, mark_near_limb

if TYPE_CHECKING:
    from skingrip_cli.study.devices import DeviceConfig
    from skingrip_cli.study.registrations import Registration


def calibration_limb(study: Study, pid: str, limb: str | None = None) -> tuple[str, LimbMeasurement]:
    """The limb calibration is taken on: ``limb`` if given, else the protocol's first limb that
    has measurements."""
    measured = participants.limb_measurements(study, pid)
    if limb is not None:
        if limb not in study.protocol.limbs:
            raise UsageError(f"limb {limb!r} is not in this study's protocol ({', '.join(study.protocol.limbs)})")
        if limb not in measured:
            raise UsageError(f"{pid} has no {limb} measurements yet; record them with `skingrip participant add` first")
        return limb, measured[limb]
    for limb in study.protocol.limbs:
        if limb in measured:
            return limb, measured[limb]
    raise UsageError(f"{pid} has no limb measurements yet; record them with `skingrip participant add` first")


@dataclass
class CalibrationSetup:
    """What a calibration of one participant's effector needs, checked before anything moves."""

    profile: Profile
    limb: str
    measurement: LimbMeasurement
    y_m: float  # where along the limb: the start of trajectory #1
    devices: DeviceConfig | None = None  # the study's ports (hardware)
    registration: Registration | None = None  # where the limb is (required on hardware)

    def where(self) -> str:
        return f"{self.limb}, at the start of trajectory #1"


def prepare_calibration(study: Study, pid: str, effector: str, limb: str | None = None) -> CalibrationSetup:
    """Refuse unknown participants and effectors, a withdrawn participant, one without the consent
    the protocol requires, and unmeasured limbs (exit 2, nothing stored)."""
    from skingrip_cli.sim.setup import tool_margin
    from skingrip_cli.study.participants import require_consent

    participants.require_active(study, pid)
    require_consent(study, pid)
    if effector not in study.protocol.effectors:
        raise UsageError(f"effector {effector!r} is not in this study's protocol ({', '.join(study.protocol.effectors)})")
    profile = load_profile(study.protocol.effectors[effector].profile)
    limb, measurement = calibration_limb(study, pid, limb)
    legs = plan(study.protocol, effector, measurement.length_cm / 100.0, tool_margin(profile))
    from skingrip_cli.usecases.study_rig import rig_setup

    devices, reg = rig_setup(study, effector, pid, limb)
    return CalibrationSetup(profile, limb, measurement, legs[0].y_from, devices, reg)


def open_calibration_rig(study: Study, pid: str, setup: CalibrationSetup, settings=None):
    """The study's rig for calibrating; on the sim and emulated rigs with the participant's
    simulated body (``settings`` tunes it: drift, electrode faults)."""
    from skingrip_cli.usecases.study_rig import open_study_rig, simulated_world

    world = simulated_world(study, setup.profile, pid, setup.limb, setup.measurement, key=(0, 0, 0), settings=settings)
    if world is not None:
        world.cleaning_on = False
    return open_study_rig(study, setup.profile, world, devices=setup.devices, registration=setup.registration)


def save_result(study: Study, pid: str, result: CalibrationResult, *, method: str, note: str | None,
                dead: tuple[str, ...] = (), limb: str | None = None) -> calibrations.StoredCalibration:
    """Store a new calibration version, or refuse (exit 2, nothing stored) if it is not valid."""
    from skingrip_cli.calibration.checks import CalibrationRefused, calibration_problems

    profile = load_profile(study.protocol.effectors[result.effector].profile)
    problems = calibration_problems(result, profile.calibration, dead)
    if problems:
        raise CalibrationRefused(f"calibration of {pid} {result.effector} refused, nothing saved: " + "; ".join(problems))
    return calibrations.save_calibration(study, pid, result.effector, result.c_min, result.c_max, result.noise, result.thresholds,
                                         method=method, note=note, limb=limb)


def calibrate_auto(study: Study, pid: str, effector: str, note: str | None = None,
                   limb: str | None = None) -> calibrations.StoredCalibration:
    """Unattended calibration (sim and emulated rigs only): the simulated participant answers."""
    from skingrip_cli.rig import registry

    if not registry.backend(study.rig).simulated_world:
        raise UsageError(f"--auto calibration needs a simulated participant: not on the {study.rig} rig "
                         "(only on the sim and emulated rigs)")
    setup = prepare_calibration(study, pid, effector, limb)
    rig = open_calibration_rig(study, pid, setup)
    try:
        result = auto_calibrate(rig, rig.world, setup.y_m)
    finally:
        rig.close()
    return save_result(study, pid, result, method="auto", note=note or f"simulated participant, {setup.where()}", limb=setup.limb)


def calibration_site(rig, setup: CalibrationSetup):
    """Where the operator's calibration happens. The sim and emulated rigs know where the limb
    is; on hardware the limb's registration and measured diameters say it. Without either the
    tool starts where the operator put it, away from the body, and the operator jogs it onto
    the limb."""
    from skingrip_cli.usecases.interactive_calibration import Site

    world = rig.world
    if world is not None:
        return Site(setup.y_m, world.clearance_z(), world.surface_z(setup.y_m))
    if setup.registration is not None:
        from skingrip_cli.sim.limb import Limb
        from skingrip_cli.usecases.study_rig import clearance_z

        m = setup.measurement
        limb = Limb(m.length_cm / 100.0, [d / 100.0 for d in m.diameters_cm])
        return Site(setup.y_m, clearance_z(m), float(limb.radius(setup.y_m)))
    return Site(rig.robot.pose().y)


def start_operator_calibration(study: Study, pid: str, effector: str, settings=None, limb: str | None = None):
    """Open the rig and build the operator's calibration session (the caller drives its ticks
    and closes ``session.rig``)."""
    from skingrip_cli.usecases.interactive_calibration import Calibrator, Session

    setup = prepare_calibration(study, pid, effector, limb)
    rig = open_calibration_rig(study, pid, setup, settings)
    try:
        machine = Calibrator(setup.profile, calibration_site(rig, setup), rig.robot.pose())
        report = (lambda step: participant_report(rig.world, step)) if rig.world is not None else bench_participant()
        session = Session(rig, machine, report)
        rig.start_loop()
        if rig.world is None:  # a real robot: the tool goes to the limb now
            mark_near_limb(study.root, "calibration", pid, effector, setup.limb)
        return session, setup
    except BaseException:
        rig.close()
        raise


def bench_participant():
    """On the emulated bench (its marker in the robot's fleet directory), what its simulated
    participant says at each calibration step, as the bench last wrote it (every half second):
    nobody is in the bed to hear them. None on a real robot."""
    from skingrip_cli.bench_marker import bench_facts

    if bench_facts() is None:
        return None

    def says(step: str) -> str | None:
        facts = bench_facts() or {}
        words = facts.get("participant_says", {})
        return words.get(step) if isinstance(words, dict) else None

    return says


def end_operator_calibration(study: Study, session, saved: bool) -> None:
    """However the operator's calibration ended: unless it was saved (the tool left the limb at
    its last step), the safe stop first; then the rig closes. On a real robot the study forgets
    the tool was near the limb only once it is away (saved, or the stop's back-away measured ok)."""
    from skingrip_cli.safety.stop import tool_may_be_on_limb

    try:
        if not saved:
            session.abort()
    finally:
        session.rig.close()
    if session.rig.world is None and (saved or not tool_may_be_on_limb(session.stop_report)):
        clear_near_limb(study.root)


def save_operator_calibration(study: Study, pid: str, session, note: str | None, limb: str | None = None) -> calibrations.StoredCalibration:
    m = session.machine
    return save_result(study, pid, m.result(), method="operator", note=note, dead=m.air.problems if m.air else (), limb=limb)


def recalibration_advice(study: Study, pid: str, effector: str, limb: str, reason: str | None,
                         calibration_version: int | None) -> str | None:
    """After a trial stopped by the grip itself (tight contact, the motors' current limit): what
    to do, in words, or None for any other stop. Calibrating on the limb the trial ran on is the
    remedy when the calibration came from the other limb; on the same limb, a looser
    comfortable contact at step 3."""
    from skingrip_cli.safety.supervisor import grip_stop

    if not grip_stop(reason):
        return None
    row = study.conn.execute("SELECT limb FROM calibrations WHERE participant=? AND effector=? AND version=?",
                             (pid, effector, calibration_version)).fetchone()
    taken_on = row["limb"] if row is not None else None
    command = f"`skingrip calibrate --participant {pid} --effector {effector} --limb {limb}`"
    if taken_on == limb:
        return (f"The grip stopped this trial. Its calibration (v{calibration_version}) was taken on the {limb}: calibrate again "
                f"there with a looser comfortable contact at step 3: {command}.")
    where = f"on the {taken_on}" if taken_on else "on another limb"
    return (f"The grip stopped this trial. Its calibration (v{calibration_version}) was taken {where}, the trial ran on the {limb}: "
            f"calibrate on the {limb}: {command}.")
