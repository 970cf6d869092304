"""``skingrip emulate`` and ``skingrip doctor``.

Thin: parse, call one library function, render. Library modules are imported inside the
commands so ``skingrip --help`` stays fast (and never imports stretch_body).
"""

from __future__ import annotations

import enum
import json
import signal
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from skingrip_cli import effectors
from skingrip_cli.cli.options import JsonOpt, study_dir

# typer takes its choices from an Enum class; the members come from the effector registry at run
# time, which mypy cannot see
Effector = enum.Enum("Effector", {name: name for name in effectors.names()}, type=str)  # type: ignore[misc]
"""The --effector choices: the registered end effectors."""
DEFAULT_EFFECTOR = Effector("skingrip")


EffectorOpt = Annotated[Effector, typer.Option("--effector", help="Which end effector's devices.")]
ProfileOpt = Annotated[
    Optional[str], typer.Option("--profile", help="Tool profile name or YAML file (default: the effector's).", show_default=False)
]


def _emit(doc: dict) -> None:
    sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    sys.stdout.flush()


class RobotModel(str, enum.Enum):
    stretch_re1 = "stretch-re1"


def emulate(
    effector: Annotated[
        list[Effector], typer.Option("--effector", help="Which end effector's devices (repeat with --robot for both tools).")
    ] = [DEFAULT_EFFECTOR],  # noqa: B006
    profile: ProfileOpt = None,
    seed: Annotated[int, typer.Option(help="Seed of the built-in capacitance source.")] = 0,
    robot: Annotated[
        Optional[RobotModel],
        typer.Option(
            "--robot",
            help="Also serve the robot's own boards (for the real stretch_body), with every device coupled to one simulated participant.",
        ),
    ] = None,
    study: Annotated[Optional[str], typer.Option("--study", help="With --robot: the study whose participant lies in the bed.")] = None,
    participant: Annotated[Optional[str], typer.Option("--participant", help="With --robot: the simulated participant.")] = None,
    fleet: Annotated[
        Optional[str], typer.Option("--fleet", help="With --robot: directory for the fleet parameters (default: a new temporary one).")
    ] = None,
    stretch_body: Annotated[
        Optional[str],
        typer.Option("--stretch-body", metavar="VERSION",
                     help="With --robot: a robot as that stretch_body release has it: its fleet parameters' layout and "
                          "the newest board firmware it speaks (default: the stretch_body installed here, else 0.7.31)."),
    ] = None,
    firmware: Annotated[
        Optional[str],
        typer.Option("--firmware", metavar="p2|p3|p4|p5",
                     help="With --robot: the boards' firmware generation instead (older or newer than the release speaks)."),
    ] = None,
    capacitance_board: Annotated[
        str,
        typer.Option("--capacitance-board", metavar="emulator|firmware",
                     help="The SkinGrip's board as the Python emulator of its line format, or as its firmware "
                          "itself (built from firmware/ and run in simavr; needs gcc-avr, arduino-core-avr, libsimavr-dev)."),
    ] = "emulator",
    json_out: JsonOpt = False,
):
    """Run the emulated capacitance board and Dynamixel motors on pseudo-terminals until Ctrl-C (exit 0).

    Point pyserial, the Dynamixel SDK (its example programs too) or `skingrip doctor` at the
    printed device paths. With `--robot stretch-re1 --study DIR --participant ID` it also serves
    the Stretch's boards, writes a fleet directory for stretch_body (set the printed
    environment), and couples every device to that participant's simulated limbs. It prints the
    shell lines that point the study at it (the fleet's `export`, each `devices set`, the cameras'
    size) and where the limb lies in the robot's joint coordinates. Lines on stdin are the
    operator's hands: `mount E`, `place LIMB`, `cream`, `runstop press|release`, `unplug DEVICE`,
    `status`, `motion`, `help` (each answered with one JSON line).
    """
    if robot is not None:
        return _emulate_bench(
            ctx_study=study, participant=participant, effectors=[e.value for e in effector], fleet=fleet, json_out=json_out,
            stretch_body=stretch_body, firmware=firmware, capacitance_board=capacitance_board,
        )
    from skingrip_cli.errors import UsageError

    if len(effector) != 1:
        raise UsageError("give one --effector (several only with --robot)")
    (one,) = effector
    from skingrip_cli.emulators.capboard import CapBoardEmulator, slow_counts
    from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
    from skingrip_cli.profiles import load_profile

    prof = load_profile(profile or one.value)
    from skingrip_cli.usecases.bench import CAPACITANCE_BOARDS

    if capacitance_board not in CAPACITANCE_BOARDS:
        raise UsageError(f"--capacitance-board {capacitance_board!r}: one of {', '.join(CAPACITANCE_BOARDS)}")
    if capacitance_board == "firmware":
        from skingrip_cli.emulators.firmware_board import require_nano

        require_nano(prof)
    emulators: list = []

    def start():
        counts = slow_counts(prof.n_electrodes, seed=seed)
        cap: Any
        if capacitance_board == "firmware":
            from skingrip_cli.emulators.firmware_board import FirmwareBoard, built_harness, physics_pf

            cap = FirmwareBoard(physics_pf(counts), **built_harness()).start()
        else:
            cap = CapBoardEmulator.from_profile(prof, counts, seed=seed).start()
        doc: dict[str, Any] = {
            "effector": prof.effector,
            "profile": prof.name,
            "capacitance": {
                "port": cap.path,
                "board": prof.capacitance.board,
                "source": capacitance_board,
                "line_format": prof.capacitance.line_format,
                "baud": prof.capacitance.baud,
                "rate_hz": prof.capacitance.rate_hz,
                "n_electrodes": prof.n_electrodes,
            },
            "motors": None,
        }
        emulators.append(cap)
        if prof.motors is not None:
            m = prof.motors
            motors = DynamixelBusEmulator.from_profile(m).start()
            emulators.append(motors)
            doc["motors"] = {
                "port": motors.path,
                "baud": m.baud,
                "protocol": 2.0,
                "ids": {"left": m.ids.left, "right": m.ids.right},
                "model": m.model,
                "model_number": m.model_number,
            }
        if json_out:
            _emit(doc)
        else:
            c = doc["capacitance"]
            source = ", its firmware in simavr" if c["source"] == "firmware" else ""
            typer.echo(
                f"capacitance board ({c['board']}{source}, {c['n_electrodes']} electrodes, {c['line_format']} at "
                f"{c['rate_hz']:g} Hz, {c['baud']} baud): {c['port']}"
            )
            if doc["motors"]:
                mm = doc["motors"]
                typer.echo(
                    f"tendon motors ({mm['model']}, IDs {mm['ids']['left']} left / {mm['ids']['right']} right, "
                    f"Protocol 2.0, {mm['baud']} baud): {mm['port']}"
                )
            typer.echo("serving; Ctrl-C stops", err=True)
            sys.stdout.flush()

    _serve(start, lambda: [emu.stop() for emu in emulators])


def _serve(start, stop) -> None:
    """``start()``, then serve until Ctrl-C or SIGTERM (how ``emulate`` ends: exit 0), then ``stop()``."""

    def _term(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _term)
    try:
        start()
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        stop()
    typer.echo("emulators stopped", err=True)


def _emulate_bench(ctx_study, participant, effectors, fleet, json_out, stretch_body=None, firmware=None,
                   capacitance_board="emulator"):
    """``emulate --robot``: the bench until Ctrl-C or SIGTERM."""
    import tempfile
    import threading
    from pathlib import Path

    from skingrip_cli import stretch_facts
    from skingrip_cli.errors import SkingripError, UsageError
    from skingrip_cli.study.study import find_study_dir, open_study
    from skingrip_cli.usecases.bench import Bench, finite

    if not participant:
        raise UsageError("--robot needs --participant ID (and --study DIR): the simulated participant in the bed")
    try:
        layout = stretch_facts.parse_version(stretch_body or stretch_facts.installed_version() or "0.7.31")
    except ValueError as exc:
        raise UsageError(f"--stretch-body: {exc} (e.g. 0.6.8)") from None
    if firmware is not None and firmware not in stretch_facts.BOARD_FIRMWARE:
        raise UsageError(f"--firmware {firmware!r}: one of {', '.join(stretch_facts.BOARD_FIRMWARE)}")
    root = Path(fleet).absolute() if fleet else Path(tempfile.mkdtemp(prefix="skingrip-fleet-"))
    with open_study(find_study_dir(ctx_study)) as s:
        bench = Bench(root, s, participant, effectors, stretch_body=layout, firmware=firmware,
                      capacitance_board=capacitance_board)

        def start():
            bench.start()
            doc = bench.document()
            if json_out:
                _emit(doc)
            else:
                for e, d in doc["effectors"].items():
                    typer.echo(
                        f"{e}: capacitance board {d['capacitance']['port']}"
                        + (" (its firmware in simavr)" if d["capacitance"]["board"] == "firmware" else "")
                        + (f", tendon motors {d['motors']['port']}" if d["motors"] else "")
                    )
                r = doc["robot"]
                typer.echo(f"Stretch RE1 (Dex Wrist) as stretch_body {r['stretch_body_layout']} has it, firmware "
                           f"{r['firmware']['steppers']} / {r['firmware']['pimu']} / {r['firmware']['wacc']}; boards: "
                           + ", ".join(f"{k} {v}" for k, v in r["ports"].items()))
                typer.echo(_bench_where(doc["where"]))
                typer.echo("Ready to paste, in the shell that runs skingrip against this bench:")
                for line in doc["commands"]:
                    typer.echo(f"  {line}")
                typer.echo("serving; control lines on stdin (" + ", ".join(Bench.COMMANDS) + "); Ctrl-C stops", err=True)
                sys.stdout.flush()

            def control():  # until stdin ends; serving goes on until Ctrl-C or SIGTERM
                for line in sys.stdin:
                    try:
                        answer = bench.command(line.strip())
                    except SkingripError as exc:
                        answer = {"ok": False, "error": str(exc)}
                    sys.stdout.write(json.dumps(finite(answer)) + "\n")
                    sys.stdout.flush()

            threading.Thread(target=control, name="bench-control", daemon=True).start()

        _serve(start, bench.stop)


def _bench_where(where: dict) -> str:
    axis, top = where["limb_axis"], where["start_top"]
    return (f"bench: the {where['limb']} in the holder, its axis at lift {axis['lift_m']:.3f} m, arm {axis['arm_m']:.3f} m; "
            f"its start's top line at lift {top['lift_m']:.3f} m, base {top['base_x_m']:+.3f} m; {where['mounted']} mounted")


_MARK = {"pass": "PASS", "fail": "FAIL", "skip": "skip"}


def doctor(
    ctx: typer.Context,
    effector: EffectorOpt = DEFAULT_EFFECTOR,
    profile: ProfileOpt = None,
    robot_profile: Annotated[Optional[str], typer.Option("--robot-profile", help="Robot profile name or file.")] = None,
    capacitance_port: Annotated[Optional[str], typer.Option("--capacitance-port", help="Override the profile's board port.")] = None,
    motor_port: Annotated[Optional[str], typer.Option("--motor-port", help="Override the profile's motor port.")] = None,
    robot: Annotated[bool, typer.Option("--robot/--no-robot", help="Check the Stretch too.")] = True,
    sensor_seconds: Annotated[float, typer.Option(help="How long to measure the sensor rate, s.")] = 2.0,
    json_out: JsonOpt = False,
    study: Annotated[
        Optional[str],
        typer.Option("--study", help="Check this study's rig (else $SKINGRIP_STUDY, else the current directory, if it holds a study)."),
    ] = None,
):
    """Check ports, permissions, the USB latency timer, motor ping/model, sensor rate and the robot.

    With a study (and no --profile/--effector/ports given) it checks that study's rig: the
    emulators through the real drivers on the emulated rig, the real devices on the hardware rig.
    Exit 0 when every check passes, 1 otherwise; each failure says how to fix it.
    """
    from skingrip_cli.profiles import load_profile, load_robot_profile
    from skingrip_cli.study.study import STUDY_FILE, find_study_dir, open_study
    from skingrip_cli.usecases.doctor import all_passed, doctor_for_study, run_doctor

    study_path = study_dir(ctx, Path(study) if study is not None else None)
    explicit = profile or capacitance_port or motor_port or robot_profile or effector != DEFAULT_EFFECTOR
    root = find_study_dir(study_path)
    if study_path or (not explicit and (root / STUDY_FILE).is_file()):
        with open_study(root) as s:
            target = f"study {s.root} (rig {s.rig})"
            checks = doctor_for_study(s, sensor_seconds=sensor_seconds, check_robot_too=robot)
    else:
        prof = load_profile(profile or effector.value)
        target = f"profile {prof.name}"
        rprof = load_robot_profile(robot_profile) if robot_profile else None
        checks = run_doctor(
            prof, rprof, capacitance_port=capacitance_port, motor_port=motor_port, check_robot_too=robot, sensor_seconds=sensor_seconds
        )
    ok = all_passed(checks)
    import platform
    import sys

    from skingrip_cli import __version__

    tool = f"skingrip {__version__} (Python {platform.python_version()}, {sys.executable})"
    if json_out:
        _emit({"ok": ok, "target": target, "skingrip": __version__, "python": sys.executable,
               "checks": [c.to_dict() for c in checks]})
    else:
        for c in checks:
            detail = c.detail.replace("\n", "\n      ")  # a detail's further lines under its first
            typer.echo(f"{_MARK[c.status]}  {c.part}: {c.name}: {detail}")
            if c.status == "fail" and c.fix:
                typer.echo(f"      fix: {c.fix}")
        n_fail = sum(c.status == "fail" for c in checks)
        n_pass = sum(c.status == "pass" for c in checks)
        typer.echo(f"{target}, checked by {tool}: {n_pass} passed, {n_fail} failed, "
                   f"{len(checks) - n_pass - n_fail} skipped")
    if not ok:
        from skingrip_cli.usecases.doctor import DoctorFailed

        raise DoctorFailed(checks)
