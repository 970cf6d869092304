"""skingrip's command line (typer + rich): the root command, the one place every command is
registered, and the console entry point :func:`main`.

The command modules hold plain functions (each parses, calls the library, renders) and import
nothing from here; library modules are imported inside the commands that need them, so
``skingrip --help`` stays fast."""

from __future__ import annotations

import sys
from typing import Annotated, Any, Optional

import typer

from skingrip_cli import __version__
from skingrip_cli.cli import (
    capture,
    devices,
    firmware,
    hardware,
    incidents,
    label,
    motors,
    records,
    register,
    results,
    segment,
    session,
    studies,
    trial,
)
from skingrip_cli.cli.options import StudyOpt

OPERATOR_HELP = "Who runs this command (name or initials), recorded with what it writes (else $SKINGRIP_OPERATOR, else asked)."
# Commands that do long interactive work before their first write: the operator is settled before it starts.
ASK_OPERATOR_FIRST = {"calibrate", "run-trial", "session", "register"}


def _version(value: bool):
    if value:
        typer.echo(f"skingrip {__version__}")
        raise typer.Exit()


def _root(
    ctx: typer.Context,
    study: StudyOpt = None,
    operator: Annotated[Optional[str], typer.Option("--operator", help=OPERATOR_HELP, show_default=False)] = None,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")] = False,
):
    ctx.obj = {"study": study}
    if operator is not None:
        _set_operator(operator)


def _group(parent: typer.Typer, name: str, help: str) -> typer.Typer:
    """A command group below ``parent``: its help, then its subcommands."""
    group = typer.Typer(help=help, no_args_is_help=True)
    parent.add_typer(group, name=name)
    return group


def _command_group(parent: typer.Typer, name: str, callback, help: str | None = None) -> typer.Typer:
    """A command with subcommands below ``parent``: ``callback`` runs when no subcommand is given
    (the help is ``help``, else its docstring)."""
    given: dict[str, Any] = {} if help is None else {"help": help}  # else typer takes the callback's docstring
    group = typer.Typer(invoke_without_command=True, no_args_is_help=False, **given)
    group.callback(invoke_without_command=True)(callback)
    parent.add_typer(group, name=name)
    return group


def _commands(group: typer.Typer, commands: dict) -> None:
    for name, function in commands.items():
        group.command(name)(function)


def build_app() -> typer.Typer:
    """The whole command tree, in the order ``skingrip --help`` lists it."""
    root = typer.Typer(name="skingrip", help="Run, calibrate and analyse the SkinGrip robot-assisted bed-bathing study.",
                       no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)
    root.callback()(_root)
    _commands(root, {
        "demo": studies.demo,
        "session": session.session,
        "calibrate": trial.calibrate,
        "run-trial": trial.run_trial_cmd,
        "back-away": trial.back_away_cmd,
        "note": records.note_cmd,
        "export": results.export,
        "emulate": hardware.emulate,
        "doctor": hardware.doctor,
        "register": register.register_cmd,
        "capture": capture.capture_cmd,
        "segment": segment.segment,
    })
    _commands(_group(root, "protocol", "Check a protocol file and preview its schedule."),
              {"validate": studies.protocol_validate, "schedule": studies.protocol_schedule})
    _commands(_group(root, "profile", "Check hardware and tuning profiles."), {"validate": studies.profile_validate})
    _commands(_group(root, "study", "Create a study directory and see where it stands."), {
        "init": studies.study_init, "status": studies.study_status, "verify": studies.study_verify, "backup": studies.study_backup})
    _commands(_group(root, "participant", "Enroll participants and record their limb measurements."), {
        "add": studies.participant_add, "withdraw": incidents.participant_withdraw, "amend": records.participant_amend,
        "consent": records.participant_consent})
    _commands(_group(root, "attempt", "Which attempt of a slot counts."), {"count": records.attempt_count})
    _commands(_command_group(root, "questionnaire", results.questionnaire), {"amend": results.questionnaire_amend})
    _commands(_command_group(root, "score", results.score), {"amend": results.score_amend})
    _commands(
        _group(root, "devices", "The study's serial ports for each end effector (instead of the profiles' defaults) and its cameras."),
        {"set": devices.devices_set, "show": devices.devices_show, "udev": devices.devices_udev},
    )
    _commands(
        _command_group(
            root,
            "label",
            label.label,
            "skingrip label --reviewer NAME serves the review page of the study's cream "
            "masks until Ctrl-C; label import brings in labelme/COCO labels; label agreement compares reviewers.",
        ),
        {"import": label.label_import, "agreement": label.label_agreement},
    )
    _commands(
        _group(root, "firmware",
               "The SkinGrip board's firmware: build it for the Arduino Nano, sweep it in the simulator, flash it with avrdude."),
        {"build": firmware.firmware_build, "flash": firmware.firmware_flash, "sweep": firmware.firmware_sweep},
    )
    _commands(
        _group(root, "motors", "The SkinGrip's tendon motors: set up new XM430s, one at a time, as the profile names them."),
        {"setup": motors.motors_setup},
    )
    _commands(
        _group(root, "incident", "Incidents and adverse events: record, list, complete or dismiss the drafts of safety stops."),
        {
            "add": incidents.incident_add,
            "list": incidents.incident_list,
            "complete": incidents.incident_complete,
            "dismiss": incidents.incident_dismiss,
        },
    )
    return root


app = build_app()


def _set_operator(name: str) -> None:
    from skingrip_cli.study import audit

    audit.invocation().operator = audit.check_operator(name)


def _leaf_operator(ctx, param, value):
    """The --operator every command takes after its name (it wins over one given before it)."""
    from skingrip_cli.study import audit

    inv = audit.invocation()
    inv.command = ctx.command_path.removeprefix("skingrip ").strip() or inv.command
    if value is not None:
        _set_operator(value)
    if ctx.info_name in ASK_OPERATOR_FIRST:
        audit.require_operator()


def _operator_param():
    """The ``--operator`` parameter as typer builds it (from a one-option command)."""
    one = typer.Typer()

    @one.command()
    def _one(
        operator: Annotated[
            Optional[str], typer.Option("--operator", help=OPERATOR_HELP, callback=_leaf_operator, show_default=False)
        ] = None,
    ):
        pass  # pragma: no cover - never run; only its parameter is used

    param = next(p for p in typer.main.get_command(one).params if p.name == "operator")
    param.expose_value = False  # the commands never see it: its callback records it
    return param


def _add_operator_option(command, param=None) -> None:
    """Give every command and group below the root ``--operator`` (not passed to the function:
    see :func:`_leaf_operator`); the root has its own."""
    root, param = param is None, param or _operator_param()
    for sub in getattr(command, "commands", {}).values():
        _add_operator_option(sub, param)
    if not root and not any(p.name == "operator" for p in command.params):
        command.params.append(param)


def _ask_operator() -> str:
    return typer.prompt("Operator (your name or initials; recorded with what this command writes)")


def main(argv: list[str] | None = None) -> None:
    """Console entry point: maps expected errors to one message and the exit codes in errors.py.

    Without standalone mode typer does not raise ``typer.Exit`` (nor the ``Exit(130)`` it makes
    of Ctrl-C) but returns its exit code, so commands must not return integers."""
    import signal

    from skingrip_cli.study import audit

    if sys.stdin.isatty() and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        # started with SIGINT ignored (a background job of a shell without job control) yet at a
        # terminal: Python then raises no KeyboardInterrupt, and Ctrl-C, one of the safe stop's
        # keys every moving screen promises, would do nothing
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _main(argv)
    finally:
        audit.set_invocation(None)  # a test's next in-process command starts afresh


def _command_words(group) -> frozenset[str]:
    """Every command and group name of the CLI (the audit log keeps them in its command lines)."""
    words = set()
    for name, sub in getattr(group, "commands", {}).items():
        words.add(name)
        words |= _command_words(sub)
    return frozenset(words)


def _main(argv: list[str] | None) -> None:
    from skingrip_cli.errors import SkingripError, disk_trouble
    from skingrip_cli.study import audit

    command = typer.main.get_command(app)
    _add_operator_option(command)
    args = list(sys.argv[1:] if argv is None else argv)
    audit.set_invocation(
        audit.Invocation(
            command="skingrip",
            arguments=audit.redact_arguments(args, _command_words(command)),
            ask=_ask_operator if sys.stdin.isatty() else None,
        )
    )
    try:
        rv = command.main(args=args, prog_name="skingrip", standalone_mode=False)
    except SkingripError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.TyperException as exc:  # usage errors (exit 2) and other parser errors
        show = getattr(exc, "show", None)
        show() if show else typer.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt, EOFError):
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # last: the disk's refusal of a write, whichever write it was
        why = disk_trouble(exc)
        if why is None:
            raise
        typer.echo(f"error: the study's disk refused a write ({why}); what was written before it is kept. "
                   "Free space on that disk (skingrip doctor shows it), then run the command again", err=True)
        sys.exit(1)
    if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
        if rv == 130:
            typer.echo("interrupted", err=True)
        sys.exit(rv)
    sys.exit(0)
