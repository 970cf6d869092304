"""``skingrip devices set|show``: the study's ports for each end effector and its cameras (one
per view).

Thin: parse, call one library function (:mod:`skingrip_cli.study.devices`), render.
"""

from __future__ import annotations

import json
import sys
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import JsonOpt, StudyOpt, study_dir


def _describe(c) -> str:
    parts = [f"capacitance board {c.capacitance_port} ({'study' if c.capacitance_source == 'study' else 'profile default'})"]
    if c.motor_port is not None:
        parts.append(f"tendon motors {c.motor_port} ({'study' if c.motor_source == 'study' else 'profile default'})")
    return ", ".join(parts)


def _source_name(source: str) -> str:
    return "study" if source == "study" else "profile default"


def _camera_args(cameras: Optional[list[str]], size: Optional[str], exposure, white_balance, focus):
    """``--camera VIEW=SOURCE`` options and the settings options as set_study_devices takes them."""
    from skingrip_cli.errors import UsageError

    out: dict[str, str] = {}
    for item in cameras or []:
        view, sep, source = item.partition("=")
        if not sep or not view:
            raise UsageError(f"--camera {item!r}: give VIEW=SOURCE (e.g. --camera top=/dev/video0); nothing was changed")
        if view in out:
            raise UsageError(f"--camera {view} is given twice; nothing was changed")
        out[view] = source
    changes: dict = {}
    if size is not None:
        w, sep, h = size.lower().partition("x")
        if not (sep and w.isdigit() and h.isdigit()):
            raise UsageError(f"--camera-size {size!r}: give WIDTHxHEIGHT (e.g. 1280x720); nothing was changed")
        changes |= {"width": int(w), "height": int(h)}
    for key, value in (("exposure", exposure), ("white_balance_k", white_balance), ("focus", focus)):
        if value is not None:
            changes[key] = value
    return out, (changes or None)


def _describe_camera(c) -> str:
    st = c.settings
    roi = f"; region of interest {','.join(map(str, st.roi))} (x,y,w,h)" if st.roi else ""
    return (f"{c.view} camera {c.source} ({st.width}x{st.height}, exposure {st.exposure:g}, white balance "
            f"{st.white_balance_k} K, focus {st.focus:g}; automatic modes off{roi}; version {c.version})")


def _rois(items: Optional[list[str]]) -> dict:
    """``--camera-roi VIEW=x,y,w,h`` (or ``VIEW=none``) options as ``{view: (x, y, w, h) or None}``."""
    from skingrip_cli.cli.options import parse_roi
    from skingrip_cli.errors import UsageError

    out: dict = {}
    for item in items or []:
        view, sep, value = item.partition("=")
        roi = parse_roi(value)  # its size is checked with the camera's (CameraSettings)
        if value.strip().lower() == "none":
            roi = None
        elif not (sep and view and roi is not None):
            raise UsageError(f"--camera-roi {item!r}: give VIEW=x,y,w,h in pixels (e.g. --camera-roi top=80,120,480,240) "
                             "or VIEW=none; nothing was changed")
        if view in out:
            raise UsageError(f"--camera-roi {view} is given twice; nothing was changed")
        out[view] = roi
    return out


def devices_set(
    ctx: typer.Context,
    effector: Annotated[
        Optional[str], typer.Option("--effector", help="skingrip or baseline (default: the protocol's first effector).", show_default=False)
    ] = None,
    capacitance_port: Annotated[
        Optional[str],
        typer.Option("--capacitance-port", help="The capacitance board's port; /dev/serial/by-id/... is best.", show_default=False),
    ] = None,
    motor_port: Annotated[
        Optional[str],
        typer.Option("--motor-port", help="The tendon motors' (U2D2's) port; /dev/serial/by-id/... is best.", show_default=False),
    ] = None,
    camera: Annotated[
        Optional[list[str]],
        typer.Option(
            "--camera",
            help="VIEW=SOURCE, once per view (top, side, bottom); SOURCE is what OpenCV opens: a device index (0), /dev/videoN or a URL (http://host/video.mjpg).",
            show_default=False,
        ),
    ] = None,
    camera_size: Annotated[
        Optional[str], typer.Option("--camera-size", help="WIDTHxHEIGHT the cameras capture (default 1280x720).", show_default=False)
    ] = None,
    camera_exposure: Annotated[
        Optional[float],
        typer.Option(
            "--camera-exposure", help="Fixed exposure, V4L2 units of 100 µs (default 156); automatic exposure is off.", show_default=False
        ),
    ] = None,
    camera_white_balance: Annotated[
        Optional[int],
        typer.Option(
            "--camera-white-balance",
            help="Fixed white balance in kelvin (default 4600); automatic white balance is off.",
            show_default=False,
        ),
    ] = None,
    camera_focus: Annotated[
        Optional[float],
        typer.Option("--camera-focus", help="Fixed focus, the driver's units (default 30); autofocus is off.", show_default=False),
    ] = None,
    camera_roi: Annotated[
        Optional[list[str]],
        typer.Option("--camera-roi", metavar="VIEW=x,y,w,h",
                     help="Where the limb lies in one view, in px (VIEW=none clears it): nothing outside it is ever "
                          "limb or cream (the holder's posts, the bed rail, the robot).", show_default=False),
    ] = None,
    robot_python: Annotated[
        Optional[str],
        typer.Option("--robot-python", metavar="PATH",
                     help="The interpreter that runs the Stretch's process (Python 3.8 or newer, e.g. the robot's own "
                          "/usr/bin/python3 beside the stretch_body the lab keeps); default: the tool's own.",
                     show_default=False),
    ] = None,
    by_id_dir: Annotated[
        str, typer.Option("--serial-by-id", hidden=True, help="Where the stable names are (for tests).")
    ] = "/dev/serial/by-id",
    study: StudyOpt = None,
):
    """Record the ports of one end effector's devices and/or the cameras in the study (a new
    version; earlier ones are kept). A port or camera not given keeps its current setting; camera
    settings without --camera apply to every camera set. A device may be unplugged now: it is
    stored with a warning."""
    from skingrip_cli.study.devices import port_notes, set_study_devices
    from skingrip_cli.study.study import open_study

    cameras, settings = _camera_args(camera, camera_size, camera_exposure, camera_white_balance, camera_focus)
    rois = _rois(camera_roi)
    with open_study(study_dir(ctx, study)) as s:
        c, cams = set_study_devices(s, effector, capacitance_port, motor_port, cameras, settings, robot_python, rois=rois)
        if robot_python is not None:
            from skingrip_cli.study.devices import robot_python as stored_robot_python

            typer.echo(f"the robot's process of study {s.root} runs on {stored_robot_python(s)}")
        if c is not None:
            typer.echo(f"{c.effector} devices of study {s.root}: {_describe(c)}")
            for kind, message in port_notes(c, by_id_dir=by_id_dir):
                typer.echo(f"{kind}: {message}", err=kind == "warning")
        if cams is not None:
            typer.echo(f"cameras of study {s.root}:")
            for cam in cams.values():
                typer.echo(f"  {_describe_camera(cam)}")
            missing = [v for v in ("top", "side", "bottom") if v not in cams]
            if missing:
                typer.echo(f"warning: no camera set for {', '.join(missing)} (--camera {missing[0]}=SOURCE)", err=True)


def devices_show(
    ctx: typer.Context,
    json_out: JsonOpt = False,
    study: StudyOpt = None,
):
    """Every effector of the protocol with its capacitance and motor ports, and where each came
    from: the study (devices set) or the profile's default; and the study's cameras."""
    from skingrip_cli.study.devices import devices_document
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        doc = devices_document(s)
        root, rig = s.root, s.rig
    if json_out:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        return
    typer.echo(f"devices of study {root} (rig {rig}):")
    for effector, d in doc["effectors"].items():
        typer.echo(f"  {effector}: capacitance board {d['capacitance_port']} ({_source_name(d['capacitance_source'])})")
        if d["motor_port"] is not None:
            typer.echo(f"  {' ' * len(effector)}  tendon motors {d['motor_port']} ({_source_name(d['motor_source'])})")
        else:
            typer.echo(f"  {' ' * len(effector)}  no tendon motors")
        if d["set_at"]:
            typer.echo(f"  {' ' * len(effector)}  set {d['set_at']}")
    from skingrip_cli.camera_settings import CameraSettings
    from skingrip_cli.protocol import VIEWS
    from skingrip_cli.study.devices import CameraConfig

    typer.echo("  cameras:")
    for view in VIEWS:
        cam = doc["cameras"].get(view)
        if cam is None:
            typer.echo(f"    {view}: not set (skingrip devices set --camera {view}=SOURCE)")
        else:
            c = CameraConfig(view, cam["source"], CameraSettings.from_dict(cam["settings"]), cam["version"], cam["set_at"])
            typer.echo(f"    {_describe_camera(c)}, set {cam['set_at']}")
    python = doc["robot"]["python"]
    typer.echo("  the robot's process runs on " + (python or "the tool's own interpreter (devices set --robot-python PATH)"))


def devices_udev(ctx: typer.Context):
    """udev rules for the tool's boards plugged in here (the SkinGrip's Nano and U2D2, the
    baseline's Teensy): stable names (/dev/hello-skingrip-capacitance, ...), dialout access, the
    U2D2's latency timer. Save them with: skingrip devices udev | sudo tee
    /etc/udev/rules.d/99-skingrip-serial.rules, then sudo udevadm control --reload-rules && sudo
    udevadm trigger. Exit 1 when no board of the tool's is plugged in."""
    from skingrip_cli.errors import FaultError
    from skingrip_cli.profiles import load_profile
    from skingrip_cli.usecases.doctor import SERIAL_RULE_FILE, robot_own_devices, stable_names, udev_rules, usb_serial_ports

    names = stable_names([load_profile("skingrip"), load_profile("baseline")])
    lines = udev_rules(usb_serial_ports(), names, robot_own_devices())
    if not lines:
        raise FaultError("no board of the tool's (an Arduino Nano, a Teensy LC, a U2D2) is plugged in here: plug them "
                         "in and run this again (ls /dev/serial/by-id/ lists the USB serial devices this computer sees)")
    typer.echo(f"# skingrip devices udev: save as {SERIAL_RULE_FILE}, then sudo udevadm control --reload-rules && "
               "sudo udevadm trigger; the operator's user in dialout: sudo usermod -aG dialout $USER")
    for line in lines:
        typer.echo(line)
