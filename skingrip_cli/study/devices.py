"""The study's devices: which serial port each end effector's capacitance board and tendon
motors are on (on the hardware rig the ports come from the study).

The shipped tool profiles hold default ports (``/dev/ttyUSB0``...). A study records its own in
the ``devices`` table, one new version per change (never an overwrite), so nobody edits the
shipped profiles to run a study. A port not set in the study falls back to the profile's.

Ports are stored as given: a ``/dev/serial/by-id/...`` name is the recommended form (it stays the
same across reboots and replugging), but any absolute path or pyserial URL is accepted, and a
device may be unplugged while the study is set up. :func:`port_notes` says what the operator
should know about a port (missing now; a stable name exists).

The study's cameras (one per view: top, side, bottom) are recorded the same way in the
``cameras`` table: what OpenCV opens (a device index, ``/dev/videoN`` or a URL) and the fixed
capture settings (:class:`~skingrip_cli.camera_settings.CameraSettings`), one new version per
change. Nothing here prints.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from skingrip_cli.errors import UsageError

if TYPE_CHECKING:
    from skingrip_cli.camera_settings import CameraSettings

STUDY, PROFILE = "study", "profile"
BY_ID_DIR = "/dev/serial/by-id"
"""Where udev puts the stable names of USB serial devices."""

_UNSTABLE = re.compile(r"^tty(USB|ACM)\d+$")


@dataclass(frozen=True)
class DeviceConfig:
    """Where one end effector's devices are, and where each port came from."""

    effector: str
    capacitance_port: str
    motor_port: str | None
    """None for a tool without motors (the baseline)."""
    capacitance_source: str
    """``"study"`` (set with ``skingrip devices set``) or ``"profile"`` (the profile's default)."""
    motor_source: str | None
    """``"study"``, ``"profile"``, or None for a tool without motors."""
    robot_python: str | None = None
    """The interpreter that runs the Stretch's process (``devices set --robot-python``); None:
    the tool's own."""

    def to_dict(self) -> dict:
        return {
            "capacitance_port": self.capacitance_port,
            "capacitance_source": self.capacitance_source,
            "motor_port": self.motor_port,
            "motor_source": self.motor_source,
        }


# ---------------------------------------------------------------- reading


def _profile(study, effector: str):
    from skingrip_cli.profiles import load_profile

    effectors = study.protocol.effectors
    if effector not in effectors:
        raise UsageError(
            f"effector {effector!r} is not in this study's protocol (its effectors: {', '.join(effectors)}); nothing was changed"
        )
    return load_profile(effectors[effector].profile)


def _latest(study, effector: str):
    return study.conn.execute(
        "SELECT * FROM devices WHERE effector=? ORDER BY version DESC LIMIT 1", (effector,)
    ).fetchone()


def robot_python(study) -> str | None:
    """The interpreter set to run the robot's process (None: the tool's own)."""
    row = study.conn.execute("SELECT python FROM robot_devices ORDER BY version DESC LIMIT 1").fetchone()
    return row[0] if row is not None else None


def _config(effector: str, profile, row, robot: str | None = None) -> DeviceConfig:
    cap = row["capacitance_port"] if row is not None else None
    mot = row["motor_port"] if row is not None else None
    if profile.motors is None:
        motor_port, motor_source = None, None
    else:
        motor_port = mot or profile.motors.port
        motor_source = STUDY if mot else PROFILE
    return DeviceConfig(
        effector=effector,
        capacitance_port=cap or profile.capacitance.port,
        motor_port=motor_port,
        capacitance_source=STUDY if cap else PROFILE,
        motor_source=motor_source,
        robot_python=robot,
    )


def device_config(study, effector: str) -> DeviceConfig:
    """The effector's ports: the study's setting where there is one, else the profile's defaults.

    An effector not in the study's protocol raises :class:`UsageError`."""
    profile = _profile(study, effector)
    return _config(effector, profile, _latest(study, effector), robot_python(study))


def has_study_devices(study, effector: str) -> bool:
    """True when every port the effector's tool has (the capacitance board, and the tendon
    motors if it has them) is set in the study, none left to the profile's defaults."""
    c = device_config(study, effector)
    return c.capacitance_source == STUDY and c.motor_source in (STUDY, None)


def set_at(study, effector: str) -> str | None:
    """When the effector's current study setting was recorded (None: never)."""
    row = _latest(study, effector)
    return row["set_at"] if row is not None else None


def devices_document(study) -> dict:
    """The stable document behind ``devices show --json`` (and ``devices`` in ``study status``):
    every effector of the protocol, in protocol order, and the cameras set in the study (by
    view, in the protocol's view order)."""
    out = {}
    for effector in study.protocol.effectors:
        out[effector] = device_config(study, effector).to_dict() | {"set_at": set_at(study, effector)}
    return {"effectors": out, "cameras": {view: c.to_dict() for view, c in camera_config(study).items()},
            "robot": {"python": robot_python(study)}}


# ---------------------------------------------------------------- writing


def check_port_name(port: str, what: str) -> str:
    """A port must name a device: an absolute path (``/dev/serial/by-id/...``) or a pyserial URL
    (``rfc2217://host:port``). It need not exist now."""
    if not isinstance(port, str) or not port.strip():
        raise UsageError(f"the {what} port is empty; give a device path such as /dev/serial/by-id/usb-...; nothing was changed")
    if port != port.strip() or any(ch in port for ch in "\0\n\r\t") or not port.isprintable():
        raise UsageError(f"the {what} port {port!r} holds whitespace or control characters; nothing was changed")
    if not (port.startswith("/") or re.match(r"^[a-z][a-z0-9+.-]*://", port)):
        raise UsageError(
            f"the {what} port {port!r} is not an absolute device path (e.g. /dev/serial/by-id/usb-...); nothing was changed"
        )
    return port


def _same_device(a: str, b: str) -> bool:
    if a == b:
        return True
    if a.startswith("/") and b.startswith("/"):
        return os.path.realpath(a) == os.path.realpath(b)
    return False


def set_devices(study, effector: str | None, capacitance_port: str | None, motor_port: str | None) -> DeviceConfig:
    """Record the effector's ports in the study (a new version; the earlier ones are kept).

    ``effector`` None means the study's first effector in protocol order. A port not given keeps
    the study's current setting (or stays with the profile's default). Refuses, with
    :class:`UsageError` and nothing written: an effector not in the protocol, nothing to set, a
    motor port for a tool without motors, a port that is not an absolute path or URL, and the
    capacitance board and the motors on one port. Returns the effector's new configuration."""
    if effector is None:
        effector = next(iter(study.protocol.effectors))
    profile = _profile(study, effector)
    if capacitance_port is None and motor_port is None:
        hint = "--capacitance-port PORT" + (" and/or --motor-port PORT" if profile.motors is not None else "")
        raise UsageError(f"nothing to set: give {hint} (or --camera VIEW=SOURCE); nothing was changed")
    if motor_port is not None and profile.motors is None:
        raise UsageError(
            f"the {effector} tool (profile {profile.name}) has no tendon motors, so it takes no --motor-port; nothing was changed"
        )
    if capacitance_port is not None:
        check_port_name(capacitance_port, "capacitance board")
    if motor_port is not None:
        check_port_name(motor_port, "motor")
    row = _latest(study, effector)
    cap = capacitance_port if capacitance_port is not None else (row["capacitance_port"] if row is not None else None)
    mot = motor_port if motor_port is not None else (row["motor_port"] if row is not None else None)
    new = _config(effector, profile, {"capacitance_port": cap, "motor_port": mot})
    if new.motor_port is not None and _same_device(new.capacitance_port, new.motor_port):
        raise UsageError(
            f"the capacitance board and the tendon motors cannot share one port ({new.capacitance_port}"
            + ("" if new.capacitance_port == new.motor_port else f" and {new.motor_port} are the same device")
            + "); nothing was changed"
        )
    if row is not None and row["capacitance_port"] == cap and row["motor_port"] == mot:
        return new  # already the study's setting: no new version
    from skingrip_cli.study.store import now

    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        version = conn.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM devices WHERE effector=?", (effector,)).fetchone()[0]
        conn.execute(
            "INSERT INTO devices (effector, version, capacitance_port, motor_port, set_at) VALUES (?,?,?,?,?)",
            (effector, version, cap, mot, now()),
        )
    return new


# ---------------------------------------------------------------- cameras


@dataclass(frozen=True)
class CameraConfig:
    """One view's camera as the study records it."""

    view: str
    source: str
    """What OpenCV opens: a device index (``0``), a ``/dev/...`` path or a URL."""
    settings: CameraSettings
    version: int
    set_at: str | None = None

    def to_dict(self) -> dict:
        return {"source": self.source, "settings": self.settings.to_dict(), "version": self.version, "set_at": self.set_at}


CAMERA_FIX = "skingrip devices set --camera top=SOURCE --camera side=SOURCE --camera bottom=SOURCE"
"""The command that records the cameras (SOURCE: a device index, /dev/videoN or a URL)."""


def camera_config(study) -> dict:
    """``{view: CameraConfig}`` of the views whose camera is set in the study (the newest
    version of each), in the protocol's view order; views never set are absent."""
    from skingrip_cli.camera_settings import CameraSettings
    from skingrip_cli.protocol import VIEWS

    rows = study.conn.execute(
        "SELECT c.* FROM cameras c JOIN (SELECT view, MAX(version) AS v FROM cameras GROUP BY view) m "
        "ON c.view = m.view AND c.version = m.v"
    ).fetchall()
    by_view = {r["view"]: r for r in rows}
    out = {}
    for view in (*VIEWS, *sorted(set(by_view) - set(VIEWS))):
        r = by_view.get(view)
        if r is not None:
            out[view] = CameraConfig(view, r["source"], CameraSettings.from_dict(json.loads(r["settings"])),
                                     int(r["version"]), r["set_at"])
    return out


def check_camera_source(view: str, source) -> str:
    """A camera source is what OpenCV opens: all digits (a device index), a ``/dev/...`` path
    (``/dev/video0``, ``/dev/v4l/by-id/...``) or a URL with a scheme (``http://host/video.mjpg``,
    ``rtsp://...``). It need not be reachable now."""
    if not isinstance(source, str) or not source.strip():
        raise UsageError(f"the {view} camera's source is empty; give a device index (0), /dev/videoN or a URL "
                         f"(--camera {view}=SOURCE); nothing was changed")
    if source != source.strip() or not source.isprintable():
        raise UsageError(f"the {view} camera's source {source!r} holds whitespace or control characters; nothing was changed")
    if not (source.isdigit() or source.startswith("/dev/") or re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://\S+$", source)):
        raise UsageError(
            f"the {view} camera's source {source!r} is not a device index (0), a /dev path (/dev/video0) or a URL "
            "with a scheme (http://host/video.mjpg); nothing was changed"
        )
    return source


def set_cameras(study, cameras: dict, settings=None) -> dict:
    """Record the study's cameras (a new version for each view that changes; the earlier ones
    are kept) and return :func:`camera_config`.

    ``cameras`` is ``{view: source}`` (may be empty when only the settings change). ``settings``
    is a :class:`~skingrip_cli.camera_settings.CameraSettings` (every named view gets it), a
    mapping of the fields to change (``{"exposure": 200}``: the rest stay each view's current
    ones), or None (each view keeps its settings; a new view gets the defaults). Settings without
    cameras apply to every camera already set. Refuses, with :class:`UsageError` and nothing
    written: a view that is not top, side or bottom, a source that is not a device index, a /dev
    path or a URL, two views on one source, invalid settings, and nothing to set."""
    _write_cameras(study, _plan_cameras(study, cameras, settings))
    return camera_config(study)


def set_study_devices(study, effector: str | None = None, capacitance_port: str | None = None,
                      motor_port: str | None = None, cameras: dict | None = None, camera_settings=None,
                      robot: str | None = None, rois: dict | None = None):
    """``skingrip devices set``: an effector's ports (:func:`set_devices`), the cameras
    (:func:`set_cameras`) and/or the robot's interpreter (``robot``: :func:`check_robot_python`),
    all checked before anything is written (a refusal leaves the study as it was). Returns
    ``(DeviceConfig or None, {view: CameraConfig} or None)``: None for the part not asked for.
    ``rois``: view -> its region of interest ``(x, y, w, h)``, or None to clear it."""
    want_cameras = bool(cameras) or camera_settings is not None or bool(rois)
    want_ports = capacitance_port is not None or motor_port is not None or not (want_cameras or robot is not None)
    plan = _plan_cameras(study, cameras or {}, camera_settings, rois) if want_cameras else None
    python = check_robot_python(robot) if robot is not None else None
    config = set_devices(study, effector, capacitance_port, motor_port) if want_ports else None
    if plan is not None:
        _write_cameras(study, plan)
    if python is not None and python != robot_python(study):
        from skingrip_cli.study.store import now

        with study.conn:
            study.conn.execute("BEGIN IMMEDIATE")
            study.conn.execute("INSERT INTO robot_devices (version, python, set_at) VALUES "
                               "((SELECT COALESCE(MAX(version), 0) + 1 FROM robot_devices), ?, ?)", (python, now()))
    return config, (camera_config(study) if want_cameras else None)


OLDEST_ROBOT_PYTHON = (3, 8)
"""The robot's process runs on Python 3.8 and newer (Ubuntu 20.04's; its module and what it
imports are checked for it in .ci/run)."""


def check_robot_python(path: str) -> str:
    """The interpreter ``path`` (absolute) as it is stored, after running it once: it must be
    Python 3.8 or newer (UsageError, one line, otherwise)."""
    import subprocess

    p = Path(path).expanduser()
    if not p.is_absolute():
        raise UsageError(f"--robot-python {path!r}: give the interpreter's absolute path (e.g. /usr/bin/python3); nothing was changed")
    try:
        out = subprocess.run([str(p), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"], capture_output=True,
                             text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise UsageError(f"--robot-python {path}: cannot run it ({exc}); nothing was changed") from None
    try:
        version = tuple(int(x) for x in out.stdout.strip().split("."))
    except ValueError:
        version = ()
    if out.returncode != 0 or len(version) != 2:
        raise UsageError(f"--robot-python {path}: it is not a Python interpreter that runs; nothing was changed")
    if version < OLDEST_ROBOT_PYTHON:
        raise UsageError(f"--robot-python {path} is Python {version[0]}.{version[1]}; the robot's process needs 3.8 or "
                         "newer; nothing was changed")
    return str(p)


def _plan_cameras(study, cameras: dict, settings, rois: dict | None = None) -> list[tuple[str, str, object]]:
    """The ``(view, source, settings)`` rows :func:`set_cameras` would write (only the views that
    change); raises :class:`UsageError` for anything it refuses. Writes nothing."""
    from skingrip_cli.camera_settings import CameraSettings
    from skingrip_cli.protocol import VIEWS

    cameras = dict(cameras or {})
    for view in cameras:
        if view not in VIEWS:
            raise UsageError(f"unknown camera view {view!r}: the views are {', '.join(VIEWS)}; nothing was changed")
    for view, source in cameras.items():
        check_camera_source(view, source)
    rois = dict(rois or {})
    if not cameras and settings is None and not rois:
        raise UsageError(f"nothing to set: give --camera VIEW=SOURCE (e.g. {CAMERA_FIX}); nothing was changed")
    current = camera_config(study)
    if not cameras and not current:
        raise UsageError(f"no camera is set in this study to apply the settings to: give {CAMERA_FIX}; nothing was changed")
    changes = {}
    if settings is not None and not isinstance(settings, CameraSettings):
        changes = dict(settings)
        unknown = set(changes) - set(CameraSettings().to_dict())
        if unknown:
            raise UsageError(f"unknown camera settings {', '.join(sorted(unknown))}; nothing was changed")
    for view in rois:
        if view not in VIEWS:
            raise UsageError(f"--camera-roi: unknown camera view {view!r}: the views are {', '.join(VIEWS)}; nothing was changed")
        if view not in cameras and view not in current:
            raise UsageError(f"--camera-roi {view}: no {view} camera is set: give --camera {view}=SOURCE too; nothing was changed")
    if cameras:  # the settings apply to the cameras given; a region of interest to its view
        targets = list(cameras) + [v for v in rois if v not in cameras]
    elif settings is not None:  # ... else to every camera set
        targets = list(current)
    else:
        targets = list(rois)
    new: dict[str, tuple[str, CameraSettings]] = {}
    for view in targets:
        old = current.get(view)
        source = cameras[view] if view in cameras else current[view].source  # else: no --camera, a view already set
        if isinstance(settings, CameraSettings):
            chosen = settings
        else:
            chosen = replace(old.settings if old else CameraSettings(), **changes)  # validates (UsageError)
        if view in rois:
            chosen = replace(chosen, roi=rois[view])  # validates against the size (UsageError)
        new[view] = (source, chosen)
    final = {v: c.source for v, c in current.items()} | {v: src for v, (src, _) in new.items()}
    seen: dict[str, str] = {}
    for view in VIEWS:
        src = final.get(view)
        if src is None:
            continue
        key = os.path.realpath(src) if src.startswith("/") else src
        if key in seen:
            raise UsageError(f"the {seen[key]} and {view} cameras cannot share one source ({src}); nothing was changed")
        seen[key] = view
    return [(view, source, chosen) for view, (source, chosen) in new.items()
            if view not in current or (current[view].source, current[view].settings) != (source, chosen)]


def _write_cameras(study, plan) -> None:
    if not plan:
        return  # already the study's setting: no new version
    from skingrip_cli.study.store import now

    conn = study.conn
    stamp = now()
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        for view, source, chosen in plan:
            version = conn.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM cameras WHERE view=?", (view,)).fetchone()[0]
            conn.execute(
                "INSERT INTO cameras (view, version, source, settings, set_at) VALUES (?,?,?,?,?)",
                (view, version, source, json.dumps(chosen.to_dict(), sort_keys=True), stamp),
            )


# ---------------------------------------------------------------- stable names


def serial_by_id(by_id_dir: str | Path = BY_ID_DIR) -> list[tuple[str, str]]:
    """The stable names udev made for USB serial devices: ``[(by-id path, device it points at)]``,
    sorted by name; empty when the directory is missing (no USB serial device plugged in)."""
    d = Path(by_id_dir)
    try:
        entries = sorted(d.iterdir())
    except OSError:
        return []
    return [(str(p), os.path.realpath(p)) for p in entries if p.is_symlink() or p.exists()]


def stable_name(port: str, by_id_dir: str | Path = BY_ID_DIR) -> str | None:
    """The ``/dev/serial/by-id/...`` name of a ``ttyUSB*``/``ttyACM*`` port, if udev made one."""
    if not _UNSTABLE.match(os.path.basename(port)):
        return None
    real = os.path.realpath(port)
    for name, target in serial_by_id(by_id_dir):
        if target in (port, real):
            return name
    return None


def port_notes(config: DeviceConfig, *, by_id_dir: str | Path = BY_ID_DIR, only_study: bool = True) -> list[tuple[str, str]]:
    """What the operator should know about the effector's ports: ``[(kind, message)]`` where kind
    is ``"warning"`` (the device is not there now) or ``"note"`` (a stable name exists)."""
    out = []
    ports: list[tuple[str, str, str, str | None]] = [
        ("capacitance board", "--capacitance-port", config.capacitance_port, config.capacitance_source)]
    if config.motor_port is not None:
        ports.append(("tendon motors", "--motor-port", config.motor_port, config.motor_source))
    for what, option, port, source in ports:
        if only_study and source != STUDY:
            continue
        if port.startswith("/") and not os.path.exists(port):
            out.append(("warning", f"{port} ({config.effector} {what}) does not exist now (unplugged?); stored anyway"))
        stable = stable_name(port, by_id_dir)
        if stable:
            out.append((
                "note",
                f"{port} is {stable}, a name that stays the same across reboots and replugging; to use it: "
                f"skingrip devices set --effector {config.effector} {option} {stable}",
            ))
    return out
