"""``skingrip doctor``: is the rig ready? Each check names the part, what it found, and the fix.

Plain functions that take explicit ports and profiles (so tests point them at the emulators and
the study's rig wiring points them at the profile's ports) and return :class:`Check` results;
nothing here prints. :func:`run_doctor` runs them in order and skips the checks that need a part
found missing (a missing port is named once, not five times).
"""

from __future__ import annotations

import grp
import os
import stat
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from skingrip_cli.errors import FaultError

if TYPE_CHECKING:
    from skingrip_cli.interfaces import Robot

PASS, FAIL, SKIP = "pass", "fail", "skip"

LATENCY_UDEV_RULE = (
    'ACTION=="add", SUBSYSTEM=="usb-serial", DRIVER=="ftdi_sio", ATTR{latency_timer}="1"'
)
LATENCY_RULE_FILE = "/etc/udev/rules.d/99-skingrip-ftdi-latency.rules"
SERIAL_RULE_FILE = "/etc/udev/rules.d/99-skingrip-serial.rules"

# (idVendor, idProduct, what) of the USB serial adapters each board shows up as.
USB_IDS: dict[str, list[tuple[str, str, str]]] = {
    "arduino-nano": [("1a86", "7523", "CH340 (Nano clone)"), ("0403", "6001", "FTDI FT232R")],
    "teensy-lc": [("16c0", "0483", "Teensy USB serial")],
    "u2d2": [("0403", "6014", "FTDI FT232H (U2D2)")],
}


def udev_rule(vendor: str, product: str, symlink: str, serial: str | None = None) -> str:
    """A udev rule line that gives a USB serial device read/write access for everyone (and the
    dialout group) and a stable ``/dev/<symlink>`` name."""
    ser = f'ATTRS{{serial}}=="{serial}", ' if serial else ""
    return (f'SUBSYSTEM=="tty", ATTRS{{idVendor}}=="{vendor}", ATTRS{{idProduct}}=="{product}", {ser}'
            f'MODE="0666", GROUP="dialout", SYMLINK+="{symlink}"')


BOARD_NAMES = {"arduino-nano": "Arduino Nano", "teensy-lc": "Teensy LC", "u2d2": "U2D2"}


def stable_names(profiles) -> dict[str, list[tuple[str, str]]]:
    """Board kind -> [(the stable name doctor expects, what it is)] for each tool profile:
    ``hello-EFFECTOR-capacitance`` for its capacitance board, ``hello-EFFECTOR-u2d2`` for its motors."""
    names: dict[str, list[tuple[str, str]]] = {}
    for prof in profiles:
        names.setdefault(prof.capacitance.board, []).append(
            (f"hello-{prof.effector}-capacitance", f"the {prof.effector} tool's capacitance board"))
        if prof.motors is not None:
            names.setdefault("u2d2", []).append((f"hello-{prof.effector}-u2d2", f"the {prof.effector} tool's motors"))
    return names


def udev_rules(ports: list[dict], names: dict[str, list[tuple[str, str]]], robot_devices: set[str]) -> list[str]:
    """The udev rules (with a comment line each) that give the tool's boards among ``ports``
    stable names, dialout access and, for an FTDI adapter (the U2D2), a 1 ms latency timer.

    ``ports``: each USB serial device as ``{"device", "vid", "pid", "serial", "location"}``
    (pyserial's ``list_ports``); ``names``: :func:`stable_names`; ``robot_devices``: the devices
    the robot's own udev names (``/dev/hello-*``) point at, never given a rule here. A board
    without a serial number (a CH340 Nano clone) is matched by its USB port (``KERNELS``): keep
    it in that socket. Two boards of one kind for one name: each rule is given, commented out,
    to pick from."""
    kinds = {(v, p): (kind, what) for kind, ids in USB_IDS.items() for v, p, what in ids}
    found: dict[str, list[dict]] = {}
    for port in ports:
        if port.get("vid") is None or port["device"] in robot_devices:
            continue
        hit = kinds.get((f"{port['vid']:04x}", f"{port['pid']:04x}"))
        if hit and hit[0] in names:
            found.setdefault(hit[0], []).append({**port, "adapter": hit[1]})
    lines: list[str] = []
    for kind, boards in found.items():
        for i, board in enumerate(boards):
            link, what = names[kind][min(i, len(names[kind]) - 1)]
            serial = board.get("serial")
            match = (f'ATTRS{{serial}}=="{serial}", ' if serial else
                     f'KERNELS=="{str(board.get("location") or "").split(":")[0]}", ')
            rule = (f'SUBSYSTEM=="tty", ATTRS{{idVendor}}=="{board["vid"]:04x}", ATTRS{{idProduct}}=="{board["pid"]:04x}", '
                    f'{match}MODE="0660", GROUP="dialout", SYMLINK+="{link}"')
            ambiguous = len(boards) > len(names[kind])
            lines.append(f"# {BOARD_NAMES.get(kind, kind)} ({board['adapter']}) now at {board['device']}"
                         + ("" if serial else f", USB port {match.split(chr(34))[1]}: keep it in that socket")
                         + f": {what}, /dev/{link}" + (" -- more than one found: keep the right one" if ambiguous else ""))
            lines.append(("# " if ambiguous else "") + rule)
    if any(b["vid"] == 0x0403 for boards in found.values() for b in boards):
        lines += ["# FTDI adapters (the U2D2): a 1 ms USB latency timer (the motors' status in time for each tick)",
                  LATENCY_UDEV_RULE]
    return lines


def usb_serial_ports() -> list[dict]:
    """Every USB serial device this computer sees (pyserial's ``list_ports``), as plain data."""
    from serial.tools import list_ports

    return [{"device": i.device, "vid": i.vid, "pid": i.pid, "serial": i.serial_number, "location": i.location}
            for i in list_ports.comports()]


def robot_own_devices(dev: str | Path = "/dev") -> set[str]:
    """The devices the Stretch's own udev rules name (``/dev/hello-*``, the robot's boards),
    except the names this tool gives its own (``hello-EFFECTOR-...``)."""
    ours = ("hello-skingrip-", "hello-baseline-")
    return {os.path.realpath(p) for p in Path(dev).glob("hello-*") if not p.name.startswith(ours)}


@dataclass(frozen=True)
class Check:
    """One check's result."""

    part: str
    """What was checked, named for the operator: ``tendon motors (U2D2) /dev/ttyUSB1``."""
    name: str
    """Which check: port, permission, latency timer, motor 1, sensor rate, robot..."""
    status: str
    """pass, fail or skip."""
    detail: str
    fix: str | None = None

    @property
    def ok(self) -> bool:
        return self.status != FAIL

    def to_dict(self) -> dict:
        return asdict(self)


def all_passed(checks: list[Check]) -> bool:
    return all(c.ok for c in checks)


class DoctorFailed(FaultError):
    """Some checks failed (exit 1); the CLI has already shown which."""

    def __init__(self, checks: list[Check]):
        self.checks = checks
        failed = [c for c in checks if c.status == FAIL]
        parts = []
        for c in failed:
            if c.part not in parts:
                parts.append(c.part)
        super().__init__(f"{len(failed)} of {len(checks)} checks failed: {'; '.join(parts)}")


# ---------------------------------------------------------------- serial ports


def _usb_port(port: str):
    try:
        from serial.tools import list_ports
    except ImportError:  # pragma: no cover - pyserial is a dependency
        return None
    real = os.path.realpath(port)
    for info in list_ports.comports():
        if info.device in (port, real):
            return info
    return None


def check_port_present(part: str, port: str) -> Check:
    """The serial device exists (a USB serial port, or a pty from ``skingrip emulate``)."""
    info = _usb_port(port)
    if info is not None:
        desc = " ".join(x for x in (info.description, f"[{info.hwid}]" if info.hwid else "") if x and x != "n/a")
        return Check(part, "port", PASS, f"{port} present ({desc})" if desc else f"{port} present")
    if os.path.exists(port):
        kind = "pseudo-terminal (emulator)" if os.path.realpath(port).startswith("/dev/pts/") else "device"
        return Check(part, "port", PASS, f"{port} present ({kind})")
    try:
        from serial.tools import list_ports

        others = sorted(p.device for p in list_ports.comports())
    except Exception:
        others = []
    seen = f"; serial ports present: {', '.join(others)}" if others else "; no serial ports present"
    return Check(
        part, "port", FAIL, f"{port} not found{seen}",
        fix="plug the USB cable in and power the board; if it enumerated under another name, give that port "
            "(ls -l /dev/serial/by-id/ shows the stable names; a study records them with skingrip devices set)",
    )


def permission_fix(port: str, group: str = "dialout", *, board: str | None = None, symlink: str | None = None) -> str:
    """How to get read/write access to a serial port: the group, or a udev rule for its board
    (the USB ids of the plugged-in device when it is one, else those its board shows up as)."""
    if group in ("root", ""):  # never suggest joining root's group; serial devices belong to dialout
        group = "dialout"
    symlink = symlink or f"hello-{board or 'skingrip-serial'}"
    info = _usb_port(port)
    if info is not None and info.vid is not None and info.pid is not None:
        rules = [udev_rule(f"{info.vid:04x}", f"{info.pid:04x}", symlink, info.serial_number)]
    else:
        ids = USB_IDS.get(board or "") or [i for ids in USB_IDS.values() for i in ids]
        rules = [f"# {what}\n  " + udev_rule(v, p, symlink, "SERIAL") for v, p, what in ids]
    return (
        f"add yourself to the {group} group: sudo usermod -aG {group} $USER, then log out and back in; "
        "or give the device a udev rule (skingrip devices udev prints them for the boards plugged in): put the "
        f"line{'' if len(rules) == 1 else ' for your board'}\n"
        + "".join(f"  {r}\n" for r in rules)
        + f"into {SERIAL_RULE_FILE} (udevadm info -a -n {port} | grep -m1 'ATTRS{{serial}}' gives SERIAL: it keeps "
          f"the rule off the Stretch's own FTDI and Arduino boards; a CH340 clone has no serial: match its USB port "
          f"path instead, KERNELS==\"1-2.3\" from the same udevadm output), then "
          f"sudo udevadm control --reload-rules && sudo udevadm trigger; the port is then /dev/{symlink}"
    )


def check_port_access(part: str, port: str, *, board: str | None = None, symlink: str | None = None) -> Check:
    """Read and write permission on the device. ``board`` (``arduino-nano``, ``teensy-lc``,
    ``u2d2``) picks the USB ids of the udev rule the fix suggests; ``symlink`` its stable name."""
    if os.access(port, os.R_OK | os.W_OK):
        return Check(part, "permission", PASS, f"read/write access to {port}")
    try:
        st = os.stat(port)
        group = grp.getgrgid(st.st_gid).gr_name
        mode = stat.filemode(st.st_mode)
    except (OSError, KeyError):
        group, mode = "dialout", "?"
    return Check(
        part, "permission", FAIL, f"no read/write access to {port} ({mode}, group {group})",
        fix=permission_fix(port, group, board=board, symlink=symlink),
    )


def latency_timer_path(port: str, sysfs_root: str | Path = "/sys") -> Path:
    tty = os.path.basename(os.path.realpath(port))
    return Path(sysfs_root) / "bus" / "usb-serial" / "devices" / tty / "latency_timer"


def check_latency_timer(part: str, port: str, *, sysfs_root: str | Path = "/sys", max_ms: int = 1) -> Check:
    """An FTDI adapter's (U2D2's) USB latency timer is 1 ms (the default 16 ms slows every transaction)."""
    path = latency_timer_path(port, sysfs_root)
    if not path.exists():
        return Check(part, "latency timer", SKIP, f"{port} has no USB latency timer (not an FTDI adapter)")
    try:
        value = int(path.read_text().strip())
    except (OSError, ValueError) as exc:
        return Check(part, "latency timer", FAIL, f"cannot read {path}: {exc}",
                     fix=f"check that {path} is readable")
    if value <= max_ms:
        return Check(part, "latency timer", PASS, f"USB latency timer {value} ms")
    return Check(
        part, "latency timer", FAIL, f"USB latency timer is {value} ms (want {max_ms} ms)",
        fix=f"now: echo {max_ms} | sudo tee {path}; for good: put the line\n  {LATENCY_UDEV_RULE}\n"
            f"into {LATENCY_RULE_FILE}, then sudo udevadm control --reload-rules && sudo udevadm trigger",
    )


def check_serial_port(part: str, port: str, *, latency: bool = False, sysfs_root: str | Path = "/sys",
                      board: str | None = None, symlink: str | None = None) -> list[Check]:
    """Present, then (if present) permission and optionally the latency timer."""
    present = check_port_present(part, port)
    if present.status == FAIL:
        return [present]
    out = [present, check_port_access(part, port, board=board, symlink=symlink)]
    if latency:
        out.append(check_latency_timer(part, port, sysfs_root=sysfs_root))
    return out


# ---------------------------------------------------------------- motors, sensor, robot


def check_motors(part: str, port: str, *, ids: dict[str, int], baud: int, model_number: int = 1020) -> list[Check]:
    """Each motor answers a ping with the right model and no hardware error (changes nothing)."""
    from skingrip_cli.dynamixel_facts import decode_hardware_error
    from skingrip_cli.errors import MotorCommError
    from skingrip_cli.rig.dynamixel import probe

    try:
        results = probe(port, ids, baud=baud, model_number=model_number)
    except MotorCommError as exc:
        return [Check(part, "motors", FAIL, str(exc), fix="check the port name and that nothing else holds it open")]
    out = []
    for r in results:
        name = f"motor {r.motor_id} ({r.side})"
        if not r.answered:
            out.append(Check(part, name, FAIL, f"motor {r.motor_id} ({r.side}) does not answer at {baud} baud: {r.detail}",
                             fix=f"power the motors (12 V), check the cable, and that the motor has ID {r.motor_id} and "
                                 f"baud {baud} (Dynamixel Wizard 2.0 can scan for it)"))
        elif r.model_number != model_number:
            out.append(Check(part, name, FAIL, f"answers as model {r.model_number}, expected {model_number} (XM430-W350-T)",
                             fix="another motor model is on this ID: fix the wiring or the profile"))
        elif r.hardware_error:
            names = ", ".join(decode_hardware_error(r.hardware_error)) or f"0x{r.hardware_error:02X}"
            out.append(Check(part, name, FAIL, f"model {r.model_number} but hardware error: {names}",
                             fix="remove the cause (overload, overheating, supply voltage), then power-cycle the motors"))
        else:
            fw = f", firmware {r.firmware}" if r.firmware is not None else ""
            out.append(Check(part, name, PASS, f"answers: model {r.model_number} (XM430-W350-T){fw}, no hardware error"))
    return out


def check_sensor_rate(part: str, port: str, *, n_electrodes: int, baud: int, line_format: str = "skingrip-v1",
                      rate_hz: float = 10.0, seconds: float = 2.0, tolerance: float = 0.2,
                      first_line_timeout_s: float = 4.0, identity: dict | None = None) -> list[Check]:
    """Valid lines arrive, at ``rate_hz`` ± ``tolerance`` (relative). With ``identity``
    (``{"board": ..., "effector": ...}``), first a "board identity" check: the board answers the
    identity query as the board and firmware the profile expects
    (:func:`~skingrip_cli.rig.capboard.identity_problem`), on the same opening of the port."""
    from skingrip_cli.errors import SensorError
    from skingrip_cli.rig.capboard import CapBoardReader, identity_problem

    no_data = "flash the firmware in firmware/ and check the baud rate and line format in the profile"
    try:
        # the identity first: a board with other electrodes prints no line this reader accepts,
        # but its banner says what it is
        reader = CapBoardReader(port, n_electrodes, baud=baud, line_format=line_format, first_line_timeout_s=None)
    except SensorError as exc:
        return ([Check(part, "board identity", FAIL, f"not asked: {exc}")] if identity is not None else []) + [
            Check(part, "sensor rate", FAIL, str(exc), fix=no_data)]
    checks = []
    if identity is not None:
        try:
            who = reader.identify(timeout_s=first_line_timeout_s)
            problem = identity_problem(who, board=identity["board"], n_electrodes=n_electrodes,
                                       effector=identity["effector"], heard=reader.heard())
        except SensorError as exc:
            who, problem = None, str(exc)
        if problem or who is None:
            checks.append(Check(part, "board identity", FAIL, problem or "no answer"))
        else:
            checks.append(Check(part, "board identity", PASS, f"{who.board}, {who.firmware} {who.version}"))
    try:
        reader.wait_first(first_line_timeout_s)
    except SensorError as exc:
        return checks + [Check(part, "sensor rate", FAIL, str(exc), fix=no_data)]
    return checks + [_measured_rate(part, reader, n_electrodes=n_electrodes, rate_hz=rate_hz, seconds=seconds,
                                    tolerance=tolerance)]


def _measured_rate(part: str, reader, *, n_electrodes: int, rate_hz: float, seconds: float, tolerance: float) -> Check:
    from skingrip_cli.errors import SensorError

    try:
        t0 = time.monotonic()
        n0 = reader.samples
        time.sleep(seconds)
        n = reader.samples - n0
        span = time.monotonic() - t0
        rate = reader.rate_hz or (n / span if span > 0 else 0.0)
        stats = reader.stats()
        reader.read()  # raises if it disconnected meanwhile
    except SensorError as exc:
        return Check(part, "sensor rate", FAIL, str(exc), fix="check the USB cable")
    finally:
        reader.close()
    extra = []
    if stats["garbage_lines"]:
        extra.append(f"{stats['garbage_lines']} garbage lines")
    if stats["invalid_readings"]:
        extra.append(f"{stats['invalid_readings']} invalid (-2) readings")
    tail = f" ({', '.join(extra)})" if extra else ""
    if abs(rate - rate_hz) <= tolerance * rate_hz:
        return Check(part, "sensor rate", PASS, f"{rate:.1f} Hz, {n_electrodes} electrodes{tail}")
    return Check(part, "sensor rate", FAIL, f"{rate:.1f} Hz, expected {rate_hz:g} Hz{tail}",
                 fix="the firmware's sample interval or too many samples per electrode; reflash firmware/ (10 Hz)")


def check_robot(part: str, factory: Callable[[], Robot]) -> Check:
    """The robot starts up and is not runstopped. ``factory()`` returns a started ``Robot``."""
    from skingrip_cli.errors import SkingripError
    from skingrip_cli.rig.stretch import ROBOT_TAKEN_BY_ANOTHER, RobotConfigError, RobotStartError, fleet_problems

    try:
        robot = factory()
    except RobotConfigError as exc:  # the message names the fix (Dex Wrist, homing, migration, firmware)
        return Check(part, "robot", FAIL, str(exc))
    except SkingripError as exc:
        text = str(exc)
        if isinstance(exc, RobotStartError) and (fleet_problems() or "stretch_body is not installed" in text):
            fix = ("run on the robot's own computer as its user (whose ~/.bashrc sets HELLO_FLEET_PATH and "
                   "HELLO_FLEET_ID), with stretch_body installed (pip install 'skingrip-cli[stretch]'); "
                   "--no-robot leaves the robot out")
        elif text.startswith(ROBOT_TAKEN_BY_ANOTHER) or (isinstance(exc, RobotStartError) and "did not answer" not in text):
            fix = None  # the message says what to do, or what stretch_body said
        else:
            fix = ("power the Stretch, release the runstop, home it (stretch_robot_home.py) and check "
                   "stretch_robot_system_check.py")
        return Check(part, "robot", FAIL, text, fix=fix)
    try:
        if robot.runstopped():
            return Check(part, "robot", FAIL, "reachable but the runstop is pressed",
                         fix="release the runstop (press the glowing button on the head)")
        faults = robot.faults() if hasattr(robot, "faults") else []
        if faults:
            return Check(part, "robot", FAIL, "reachable, joint faults: " + "; ".join(faults),
                         fix="clear the fault (stretch_robot_system_check.py shows which joint)")
        tool = robot.tool_name() if hasattr(robot, "tool_name") else None
        joints = robot.end_of_arm_joints() if hasattr(robot, "end_of_arm_joints") else []
        return Check(part, "robot", PASS, "reachable, homed, not runstopped"
                     + (f"; end of arm {tool or 'tool unknown'} ({', '.join(joints)})" if joints else "")
                     + (robot_about_text(robot.about()) if hasattr(robot, "about") else ""))
    finally:
        try:
            robot.close()
        except Exception:
            pass


def robot_about_text(about: dict) -> str:
    """What the robot runs, for the robot's check: stretch_body and where it came from, the
    interpreter that runs it, each board's firmware and protocol (boards with the same firmware
    together), whether the parameters are migrated, and who holds the robot."""
    from skingrip_cli.stretch_facts import protocol_of

    by_fw: dict[str, list[str]] = {}
    for board, fw in (about.get("firmware") or {}).items():
        by_fw.setdefault(fw or "no answer", []).append(board.removeprefix("hello-"))
    firmware = "; ".join(f"{fw}{f' protocol {protocol_of(fw)}' if fw != 'no answer' else ''} ({', '.join(boards)})"
                         for fw, boards in by_fw.items())
    text = (f"; stretch_body {about.get('stretch_body') or 'version unknown'} from {about.get('stretch_body_path') or '?'}, "
            f"Python {about.get('python_version')} ({about.get('python')})" + (f"; firmware {firmware}" if firmware else ""))
    if "migrated" in about:
        text += ("; parameters migrated (stretch_configuration_params.yaml and stretch_user_params.yaml, the effort_pct "
                 "contact model)" if about["migrated"] else "; parameters NOT migrated (run RE1_migrate_contacts.py)")
    if "pid" in about:
        lock = about.get("lock_file")
        text += (f"; robot lock {lock} held by this check (pid {about['pid']}), no other holder" if lock else
                 f"; the boards' ports held by this check (pid {about['pid']}) alone (this stretch_body keeps no robot lock)")
    return text


# ---------------------------------------------------------------- all together


def run_doctor(
    profile,
    robot_profile=None,
    *,
    capacitance_port: str | None = None,
    motor_port: str | None = None,
    robot_factory: Callable[[], Robot] | None = None,
    check_robot_too: bool = True,
    sensor_seconds: float = 2.0,
    sysfs_root: str | Path = "/sys",
    robot_python: str | None = None,
) -> list[Check]:
    """Every check for one tool profile (``profiles.Profile``) and the robot (its process run by
    ``robot_python``, default this interpreter).

    Ports default to the profile's. ``robot_factory`` defaults to the real Stretch, in a process
    of its own (:class:`~skingrip_cli.rig.stretch_process.StretchProcess`); ``check_robot_too=False`` leaves it out.
    """
    checks: list[Check] = []
    board = profile.capacitance
    cport = capacitance_port or board.port
    cpart = f"capacitance board ({board.board}) {cport}"
    port_checks = check_serial_port(cpart, cport, board=board.board, symlink=f"hello-{profile.effector}-capacitance")
    checks += port_checks
    if all(c.status == PASS for c in port_checks):
        checks += check_sensor_rate(cpart, cport, n_electrodes=profile.n_electrodes, baud=board.baud,
                                    line_format=board.line_format, rate_hz=board.rate_hz, seconds=sensor_seconds,
                                    identity={"board": board.board, "effector": profile.effector})
    else:
        checks += [Check(cpart, "board identity", SKIP, "not asked: the port is not usable"),
                   Check(cpart, "sensor rate", SKIP, "not measured: the port is not usable")]

    if profile.motors is not None:
        m = profile.motors
        mport = motor_port or m.port
        mpart = f"tendon motors (U2D2) {mport}"
        port_checks = check_serial_port(mpart, mport, latency=True, sysfs_root=sysfs_root, board="u2d2",
                                        symlink=f"hello-{profile.effector}-u2d2")
        checks += port_checks
        if all(c.status != FAIL for c in port_checks):
            checks += check_motors(mpart, mport, ids={"left": m.ids.left, "right": m.ids.right}, baud=m.baud,
                                   model_number=m.model_number)
        else:
            checks.append(Check(mpart, "motors", SKIP, "not pinged: the port is not usable"))

    if check_robot_too:
        rpart = "Stretch RE1 robot"
        if robot_factory is None:
            from skingrip_cli.profiles import load_robot_profile
            from skingrip_cli.rig.stretch_process import StretchProcess

            rp = robot_profile or load_robot_profile()
            # as the hardware rig opens it: stretch_body's console output stays in its process's
            # file, and what it wrote when it could not start is in the check's message
            robot_factory = lambda: StretchProcess(rp, python=robot_python)  # noqa: E731
        checks.append(check_robot(rpart, robot_factory))
    return checks


def check_stable_names(study, configs, by_id_dir: str | Path = "/dev/serial/by-id") -> Check:
    """The stable ``/dev/serial/by-id/...`` names udev made, and which of them the study uses."""
    from skingrip_cli.study.devices import serial_by_id

    found = serial_by_id(by_id_dir)
    part = "USB serial devices"
    if not found:
        return Check(part, "stable names", SKIP, f"nothing in {by_id_dir} (no USB serial device plugged in)")
    uses: dict[str, list[tuple[str, str]]] = {}
    for c in configs:
        for what, port in (("capacitance board", c.capacitance_port), ("tendon motors", c.motor_port)):
            if port and port.startswith("/"):
                uses.setdefault(os.path.realpath(port), []).append((f"{c.effector} {what}", port))
    lines = []
    for name, target in found:
        used = uses.get(target, [])
        tag = "; ".join(f"{who}" + ("" if port == name else f", set as {port}: prefer this name") for who, port in used)
        lines.append(f"\n      {name} -> {target}" + (f" ({tag})" if tag else ""))
    return Check(part, "stable names", PASS, f"{len(found)} in {by_id_dir}:" + "".join(lines))


def _devices_check(study, config) -> Check:
    """Whether the effector's ports come from the study (``skingrip devices set``)."""
    from skingrip_cli.study.devices import STUDY, set_at

    part = f"{config.effector} devices"
    ports = [("capacitance board", "--capacitance-port", config.capacitance_port, config.capacitance_source)]
    if config.motor_port is not None:
        ports.append(("tendon motors", "--motor-port", config.motor_port, config.motor_source))
    unset = [(what, option, port) for what, option, port, source in ports if source != STUDY]
    listed = ", ".join(f"{what} {port}" for what, _, port, _ in ports)
    if not unset:
        return Check(part, "study devices", PASS, f"set in the study {set_at(study, config.effector)}: {listed}")
    options = " ".join(f"{option} /dev/serial/by-id/..." for _, option, _ in unset)
    defaults = ", ".join(f"{what} {port}" for what, _, port in unset)
    return Check(
        part, "study devices", FAIL,
        f"not set in this study: {', '.join(w for w, _, _ in unset)}; checking the profile's defaults ({defaults}), "
        "which may be another device after a reboot or replug",
        fix=f"skingrip --study {study.root} devices set --effector {config.effector} {options} "
            "(ls -l /dev/serial/by-id/ shows which name is which device)",
    )


def _port_fix(check: Check, study, config) -> Check:
    """A missing port's fix names the ``devices set`` command for this effector's port."""
    if check.status != FAIL or check.name != "port":
        return check
    option = "--motor-port" if check.part.startswith("tendon") else "--capacitance-port"
    return replace(check, fix=f"plug the USB cable in and power the board; if it enumerated under another name, record "
                              f"that name: skingrip --study {study.root} devices set --effector {config.effector} {option} "
                              "/dev/serial/by-id/... "
                              "(ls -l /dev/serial/by-id/ shows the stable names)")


# ---------------------------------------------------------------- cameras


def check_camera(handle, real: bool = True) -> Check:
    """One view's camera (:class:`skingrip_cli.usecases.camera_sources.CameraHandle`): it opened, and a
    grab delivers frames that are not black, saturated or frozen, and (``real``: a hardware
    study's camera, not one the simulation renders at its own size) of the size the study asks
    for. Part ``camera top (SOURCE)``."""
    from skingrip_cli.imaging.camera import CameraError

    part = f"camera {handle.view} ({handle.source_label})"
    fix = "skingrip devices set --camera {v}=SOURCE records another source".format(v=handle.view)
    if handle.error is not None:
        return Check(part, "camera", FAIL, handle.error.problem, fix=fix)
    try:
        frame = handle.grab()
    except CameraError as exc:
        return Check(part, "camera", FAIL, exc.problem, fix=fix)
    img = frame.image
    size = f"{img.shape[1]}x{img.shape[0]}"
    asked = f"{handle.settings.width}x{handle.settings.height}"
    rep = frame.reported.get("reported", {})
    note = ""
    if real and size != asked:  # the image's provenance would name a size it does not have
        return Check(part, "camera", FAIL, f"delivers {size} frames, but the study asks for {asked}: the camera does not "
                                           "take that size", fix=f"skingrip devices set --camera-size {size} records the size "
                                                                 "it delivers (or choose a camera that takes the size asked)")
    if handle.source_label.startswith("/dev/") or handle.source_label.isdigit():
        refused = [k for k, want in (("auto_exposure", 1.0), ("auto_wb", 0.0), ("autofocus", 0.0))
                   if rep.get(k) is not None and rep.get(k) != want]
        if refused:
            note += f"; reports {', '.join(f'{k} {rep[k]:g}' for k in refused)} (automatic mode not off?)"
    return Check(part, "camera", PASS, f"delivers {size} frames (mean intensity {float(img.mean()):.0f} of 255, "
                                       f"not black, saturated or frozen){note}")


def camera_checks(study, scene_fn=None, *, open_timeout_ms: int | None = None, read_timeout_ms: int | None = None) -> list[Check]:
    """A check per view of the study's rig's cameras (:func:`skingrip_cli.usecases.camera_sources.open_cameras`):
    the simulated cameras on sim, their MJPEG streams read through OpenCV on emulated, the
    study's configured cameras on hardware (none configured: one check naming ``skingrip devices
    set --camera``, failed when the protocol applies cream, skipped otherwise; some views only: a
    failed one). A camera whose frames are not the size the study asks for fails. ``scene_fn`` defaults to a
    neutral scene."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.devices import CAMERA_FIX, camera_config
    from skingrip_cli.usecases.camera_sources import open_cameras

    if study.rig == "hardware" and not camera_config(study):
        # the cleaning outcome comes from the cameras: a protocol that applies cream cannot run
        # its trials' images without them (the trial takes none and lists them as outstanding)
        status = FAIL if study.protocol.cream.sections else SKIP
        return [Check("cameras", "camera", status,
                      f"no cameras set in this study, so no images can be taken yet; set them with "
                      f"skingrip --study {study.root} {CAMERA_FIX[len('skingrip '):]}",
                      fix=f"skingrip --study {study.root} {CAMERA_FIX[len('skingrip '):]}")]
    try:
        with open_cameras(study, scene_fn, open_timeout_ms=open_timeout_ms, read_timeout_ms=read_timeout_ms) as cams:
            return [check_camera(h, real=study.rig == "hardware") for h in cams.values()]
    except UsageError as exc:  # some views set, others not
        return [Check("cameras", "camera", FAIL, str(exc), fix=f"skingrip --study {study.root} {CAMERA_FIX[len('skingrip '):]}")]


def space_check(study) -> Check:
    """The study's disk: free space against what a trial costs this study, and the trials that
    still fit (:mod:`~skingrip_cli.study.space`); fails when not even one more trial fits."""
    from skingrip_cli.study.space import more_room, study_room

    r = study_room(study)
    return Check(f"the study's disk ({study.root})", "free space", PASS if r.trials_that_fit >= 1 else FAIL, r.line(),
                 fix=None if r.trials_that_fit >= 1 else more_room(study))


def doctor_for_study(study, *, sensor_seconds: float = 2.0, check_robot_too: bool = True,
                     by_id_dir: str | Path = "/dev/serial/by-id", sysfs_root: str | Path = "/sys",
                     robot_factory: Callable[[], Robot] | None = None, cameras: bool = True,
                     scene_fn=None) -> list[Check]:
    """Every check for the study's rig, for each effector its protocol uses.

    ``hardware``: the study's devices (:func:`skingrip_cli.study.devices.device_config`: the ports
    set with ``skingrip devices set``, else the profile's defaults, which is a failed check), the
    stable names in ``by_id_dir``, and the real Stretch (or ``robot_factory``). ``emulated``: the emulators are started
    on pseudo-terminals and checked through the real drivers, as the trials will use them (the
    robot is the stand-in behind the real adapter). ``sim``: nothing physical to check.
    Before them, the study's disk (:func:`space_check`); after them (``cameras``) a check per
    camera view (:func:`camera_checks`; ``scene_fn`` what the simulated cameras photograph, a
    neutral scene by default).
    """
    checks = [space_check(study)]
    checks += _doctor_rig(study, sensor_seconds=sensor_seconds, check_robot_too=check_robot_too, by_id_dir=by_id_dir,
                          sysfs_root=sysfs_root, robot_factory=robot_factory)
    if cameras:
        checks += camera_checks(study, scene_fn)
    return checks


def _doctor_sim(study) -> list[Check]:
    """What the sim rig can check: the profiles its simulated tools and robot are built from
    (the cameras follow), and where the device checks are."""
    from skingrip_cli.errors import SkingripError
    from skingrip_cli.profiles import load_profile, load_robot_profile

    checks = [Check("sim rig", "hardware", PASS,
                    "the sim rig runs in process: nothing is plugged in. The device checks (ports, permissions, USB latency "
                    "timer, motor ping and model, sensor rate, robot) run on a study made with --rig emulated (the real "
                    "drivers against emulated boards) or --rig hardware (the devices themselves)")]
    for key, eff in study.protocol.effectors.items():
        try:
            prof = load_profile(eff.profile)
        except SkingripError as exc:
            checks.append(Check(f"{key} profile {eff.profile!r}", "profile", FAIL, str(exc)))
            continue
        motors = f", tendon motors IDs {prof.motors.ids.left} and {prof.motors.ids.right}" if prof.motors else ", no motors"
        checks.append(Check(f"{key} profile {eff.profile!r}", "profile", PASS,
                            f"valid: {prof.n_electrodes} electrodes at {prof.control.rate_hz:g} Hz{motors}"))
    try:
        robot = load_robot_profile()
        checks.append(Check(f"robot profile {robot.name!r}", "profile", PASS, "valid"))
    except SkingripError as exc:
        checks.append(Check("robot profile", "profile", FAIL, str(exc)))
    return checks


def _doctor_rig(study, *, sensor_seconds, check_robot_too, by_id_dir, sysfs_root, robot_factory) -> list[Check]:
    from skingrip_cli.profiles import load_profile, load_robot_profile

    if study.rig == "sim":
        return _doctor_sim(study)
    checks: list[Check] = []
    robot_profile = load_robot_profile()
    if study.rig == "hardware":
        from skingrip_cli.study.devices import device_config

        configs = [device_config(study, effector) for effector in study.protocol.effectors]
        checks.append(check_stable_names(study, configs, by_id_dir))
    for n, spec in enumerate(study.protocol.effectors.values()):
        profile = load_profile(spec.profile)
        robot_too = check_robot_too and n == 0
        if study.rig == "hardware":
            config = configs[n]
            checks.append(_devices_check(study, config))
            checks += [_port_fix(c, study, config) for c in run_doctor(
                profile, robot_profile, capacitance_port=config.capacitance_port, motor_port=config.motor_port,
                robot_factory=robot_factory, check_robot_too=robot_too, sensor_seconds=sensor_seconds,
                sysfs_root=sysfs_root, robot_python=config.robot_python)]
            continue
        from skingrip_cli.emulators.capboard import CapBoardEmulator, slow_counts
        from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator

        cap = CapBoardEmulator.from_profile(profile, slow_counts(profile.n_electrodes)).start()
        bus = DynamixelBusEmulator.from_profile(profile.motors).start() if profile.motors is not None else None
        try:
            def standin():
                from skingrip_cli.emulators.stretch_standin import StretchStandIn
                from skingrip_cli.rig.stretch import StretchRobot

                return StretchRobot(StretchStandIn(), robot_profile)

            checks += run_doctor(profile, robot_profile, capacitance_port=cap.path, motor_port=bus.path if bus else None,
                                 robot_factory=standin, check_robot_too=robot_too, sensor_seconds=sensor_seconds)
        finally:
            cap.stop()
            if bus is not None:
                bus.stop()
    return checks
