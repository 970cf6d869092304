"""Calibrating a participant's effector in a study and storing the new version."""

from __future__ import annotations

from skingrip_cli.calibration.auto import auto_calibrate
from skingrip_cli.control.trajectory import plan
from skingrip_cli.errors import UsageError
from skingrip_cli.profiles import load_profile
from skingrip_cli.study import calibrations, participants
from skingrip_cli.study.study import Study


def calibration_limb(study: Study, pid: str) -> tuple[str, object]:
    """The limb calibration is taken on: the protocol's first limb that has measurements."""
    measured = participants.limb_measurements(study, pid)
    for limb in study.protocol.limbs:
        if limb in measured:
            return limb, measured[limb]
    raise UsageError(f"{pid} has no limb measurements yet; record them with `skingrip participant add` first")


def calibrate_auto(study: Study, pid: str, effector: str, note: str | None = None) -> calibrations.StoredCalibration:
    """Unattended calibration (sim and emulated rigs only): the simulated participant answers."""
    from skingrip_cli.rig import registry
    from skingrip_cli.sim.setup import build_world, tool_margin

    participants.require_participant(study, pid)
    if effector not in study.protocol.effectors:
        raise UsageError(f"effector {effector!r} is not in this study's protocol ({', '.join(study.protocol.effectors)})")
    if study.rig == "hardware":
        raise UsageError("--auto calibration needs a simulated participant: only on the sim and emulated rigs")
    profile = load_profile(study.protocol.effectors[effector].profile)
    limb, measurement = calibration_limb(study, pid)
    world = build_world(study, profile, pid, limb, measurement, key=(0, 0, 0))
    legs = plan(study.protocol, effector, world.limb.length, tool_margin(profile))
    rig = registry.open_rig(study.rig, profile, world)
    try:
        result = auto_calibrate(rig, world, legs[0].y_from)
    finally:
        rig.close()
    return calibrations.save_calibration(
        study, pid, effector, result.c_min, result.c_max, result.noise, result.thresholds,
        method="auto", note=note or f"simulated participant, {limb}, at the start of trajectory #1",
    )
