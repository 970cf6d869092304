"""Opening a study's rig for one participant's limb: what the rig backend needs (the study's
devices, the limb's registration, a simulated body), checked before anything moves."""

from __future__ import annotations

from skingrip_cli.errors import UsageError


def study_devices(study, effector: str):
    """The study's ports for ``effector``'s tool on a rig that opens them (else None); refuses
    (exit 2) a hardware study whose ports for it are not set."""
    from skingrip_cli.rig import registry
    from skingrip_cli.study.devices import device_config, has_study_devices

    if not registry.backend(study.rig).needs_devices:
        return None
    if not has_study_devices(study, effector):
        raise UsageError(f"the {study.rig} rig needs the {effector} tool's ports: run `skingrip devices set --effector "
                         f"{effector} --capacitance-port PORT [--motor-port PORT]` (see `skingrip devices show`)")
    return device_config(study, effector)


def rig_setup(study, effector: str, pid: str, limb: str):
    """(devices, registration) for ``pid``'s ``limb`` with ``effector``'s tool on this study's rig;
    refuses (exit 2, nothing stored) a rig that needs the study's devices or the limb's
    registration without them."""
    from skingrip_cli.rig import registry
    from skingrip_cli.study.registrations import latest_registration

    devices = study_devices(study, effector)
    reg = latest_registration(study, pid, limb)
    if registry.backend(study.rig).needs_registration and reg is None:
        raise UsageError(f"{pid}'s {limb} is not registered: the robot does not know where it is. Run "
                         f"`skingrip register --participant {pid} --limb {limb}` first")
    return devices, reg


def simulated_world(study, profile, pid: str, limb: str, measurement, key: tuple[int, ...], settings=None):
    """The participant's simulated body on rigs that have one (sim, emulated), else None."""
    from skingrip_cli.rig import registry
    from skingrip_cli.sim.setup import build_world

    if not registry.backend(study.rig).simulated_world:
        return None
    return build_world(study, profile, pid, limb, measurement, key=key, settings=settings)


def open_study_rig(study, profile, world, *, devices=None, registration=None, frame=None):
    """The study's rig for ``profile``'s tool; the registration (if any) becomes the robot's limb
    frame (``frame`` overrides it: a provisional frame while registering)."""
    from skingrip_cli.profiles import load_robot_profile
    from skingrip_cli.rig import registry

    if frame is None and registration is not None:
        frame = limb_frame(registration, load_robot_profile())
    return registry.open_rig(study.rig, profile, world, devices=devices, frame=frame)


def clearance_z(measurement) -> float:
    """A safe height above the limb's axis: 8 cm above its thickest section (as the sim's)."""
    return max(measurement.diameters_cm) / 200.0 + 0.08


def limb_frame(reg, robot_profile):
    """The :class:`~skingrip_cli.rig.stretch.LimbFrame` of a stored registration: with the tool
    pointing down and its face on the top line at the start, the limb's axis lies the start
    radius (and the tool's length) below the registered lift."""
    from skingrip_cli.rig.stretch import LimbFrame

    return LimbFrame(center_lift_m=reg.lift_m - reg.radius_m - robot_profile.tool_length_m, center_arm_m=reg.arm_m,
                     radius_m=0.0, y_sign=reg.y_sign, base_x0_m=reg.base_x_m, direction_rad=reg.direction_rad)
