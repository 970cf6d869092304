"""skingrip's command line (typer + rich). Library modules are imported inside the commands
that need them, so ``skingrip --help`` stays fast."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from skingrip_cli import __version__
from skingrip_cli.resources import shipped

app = typer.Typer(
    name="skingrip",
    help="Run, calibrate and analyse the SkinGrip robot-assisted bed-bathing study.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
protocol_app = typer.Typer(help="Check a protocol file and preview its schedule.", no_args_is_help=True)
profile_app = typer.Typer(help="Check hardware and tuning profiles.", no_args_is_help=True)
study_app = typer.Typer(help="Create a study directory and see where it stands.", no_args_is_help=True)
participant_app = typer.Typer(help="Enroll participants and record their limb measurements.", no_args_is_help=True)
app.add_typer(protocol_app, name="protocol")
app.add_typer(profile_app, name="profile")
app.add_typer(study_app, name="study")
app.add_typer(participant_app, name="participant")

StudyOpt = Annotated[
    Optional[Path],
    typer.Option("--study", help="Study directory (else $SKINGRIP_STUDY, else the current directory).", show_default=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON (stable; see README).")]
OPERATOR_HELP = "Who runs this command (name or initials), recorded with what it writes (else $SKINGRIP_OPERATOR, else asked)."
# Commands that do long interactive work before their first write: the operator is settled before it starts.
ASK_OPERATOR_FIRST = {"calibrate", "run-trial", "session", "register"}


def _version(value: bool):
    if value:
        typer.echo(f"skingrip {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    study: StudyOpt = None,
    operator: Annotated[Optional[str], typer.Option("--operator", help=OPERATOR_HELP, show_default=False)] = None,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")] = False,
):
    ctx.obj = {"study": study}
    if operator is not None:
        _set_operator(operator)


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
    def _one(operator: Annotated[Optional[str], typer.Option("--operator", help=OPERATOR_HELP, callback=_leaf_operator,
                                                             show_default=False)] = None):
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


def study_dir(ctx: typer.Context, study: Optional[Path]) -> Optional[Path]:
    """--study given after the subcommand wins over one given before it."""
    if study is not None:
        return study
    root = ctx.find_root()
    return (root.obj or {}).get("study")


# ---------------------------------------------------------------- protocol


@protocol_app.command("validate")
def protocol_validate(file: Annotated[Path, typer.Argument(help="Protocol YAML file, or a shipped protocol by name (pilot, skingrip-study).")]):
    """Validate a protocol file: exit 0 if valid, 2 with file, line and key of each problem."""
    from skingrip_cli.protocol import load_protocol

    loaded = load_protocol(shipped(file, "protocols"))
    p = loaded.protocol
    n_slots = len(p.effectors) * len(p.limbs) * p.repetitions
    typer.echo(
        f"{file}: valid. {p.participants.count} participants x {n_slots} slots "
        f"({len(p.effectors)} effectors x {len(p.limbs)} limbs x {p.repetitions} repetitions); sha256 {loaded.sha256[:12]}"
    )


@protocol_app.command("schedule")
def protocol_schedule(
    file: Annotated[Path, typer.Argument(help="Protocol YAML file, or a shipped protocol by name (pilot, skingrip-study).")],
    seed: Annotated[Optional[int], typer.Option(help="Study seed (default: the protocol's randomization.seed, else 0).")] = None,
    json_out: JsonOpt = False,
):
    """Every participant's ordered slots, as a study created with this seed would plan them."""
    from skingrip_cli.cli import render
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.schedule_doc import schedule_document

    loaded = load_protocol(shipped(file, "protocols"))
    doc = schedule_document(loaded, seed)
    if json_out:
        render.print_json(doc)
    else:
        render.schedule(doc)


# ---------------------------------------------------------------- profile


@profile_app.command("validate")
def profile_validate(file: Annotated[Path, typer.Argument(help="Profile YAML file, or a shipped profile by name (skingrip, baseline, stretch-re1).")]):
    """Validate a tool or robot profile: exit 0 if valid, 2 with file, line and key of each problem."""
    from skingrip_cli.profiles import validate_any

    profile = validate_any(shipped(file, "profiles"))
    typer.echo(f"{file}: valid profile {profile.name!r}")


# ---------------------------------------------------------------- study


@study_app.command("init")
def study_init(
    ctx: typer.Context,
    directory: Annotated[Path, typer.Argument(help="New study directory.")],
    protocol: Annotated[Path, typer.Option("--protocol", help="Protocol YAML file to freeze into the study, or a shipped protocol by name (pilot, skingrip-study).")],
    rig: Annotated[str, typer.Option(help="sim (default), emulated or hardware.")] = "sim",
    seed: Annotated[Optional[int], typer.Option(help="Study seed (default: the protocol's, else random).")] = None,
):
    """Create a study: freeze the protocol, store the planned schedule. Refuses an existing study."""
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study.study import init_study

    loaded = load_protocol(shipped(protocol, "protocols"))
    if seed is None:
        seed = loaded.protocol.randomization.seed
    s = init_study(directory, loaded, rig=rig, seed=seed)
    typer.echo(
        f"Created study {directory} (rig {s.rig}, seed {s.seed}, protocol {loaded.sha256[:12]}): "
        f"{s.protocol.participants.count} participants planned. Next: skingrip --study {directory} participant add "
        f"{s.protocol.participants.ids()[0]}"
    )


@study_app.command("status")
def study_status(ctx: typer.Context, study: StudyOpt = None, json_out: JsonOpt = False):
    """Participants, each slot's state (planned, completed, aborted, interrupted) and the next slot."""
    from skingrip_cli.cli import render
    from skingrip_cli.study.status import study_status as status
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        doc = status(s)
    if json_out:
        render.print_json(doc)
    else:
        render.status(doc)


@study_app.command("verify")
def study_verify(ctx: typer.Context, study: StudyOpt = None, json_out: JsonOpt = False):
    """Check the audit chain, the frozen protocol, SQLite's integrity, every row and stored file
    against the log: exit 0 if all hold, 1 naming each table and row that was changed outside the tool."""
    from skingrip_cli.cli import render
    from skingrip_cli.study.study import find_study_dir
    from skingrip_cli.study.verify import verify_study

    doc = verify_study(find_study_dir(study_dir(ctx, study))).to_dict()
    render.print_json(doc) if json_out else render.verify_report(doc)
    if not doc["ok"]:
        raise typer.Exit(1)


@study_app.command("backup")
def study_backup(
    ctx: typer.Context,
    dest: Annotated[Path, typer.Argument(help="New directory for the copy (the study file, database, images, masks).")],
    study: StudyOpt = None,
):
    """Copy the study while it may be in use (SQLite's online backup API), verify the copy, log it.
    Restore by copying DEST back, or point --study at it."""
    from skingrip_cli.study.backup import backup_study
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        r = backup_study(s, dest)
    typer.echo(f"Backed up {s.root} to {r.dest} ({r.bytes} bytes of database, {r.files} image and mask files); "
               f"the copy verifies (audit chain of {r.report.audit_rows} rows, head {r.report.head_hash[:16]}).")


# ---------------------------------------------------------------- participant


@participant_app.command("add")
def participant_add(
    ctx: typer.Context,
    participant_id: Annotated[str, typer.Argument(metavar="ID", help="Pseudonym from the protocol (P01...); never a name.")],
    age: Annotated[Optional[str], typer.Option(help="Age, years.")] = None,
    sex: Annotated[Optional[str], typer.Option(help="female, male, other or undisclosed.")] = None,
    weight: Annotated[Optional[str], typer.Option(help="Weight, kg.")] = None,
    height: Annotated[Optional[str], typer.Option(help="Height, cm.")] = None,
    arm_length: Annotated[Optional[str], typer.Option(help="Arm length wrist to shoulder, cm.")] = None,
    arm_diameters: Annotated[Optional[str], typer.Option(help="Five section diameters wrist to shoulder, cm: d1,..,d5.")] = None,
    leg_length: Annotated[Optional[str], typer.Option(help="Lower-leg length ankle to knee, cm.")] = None,
    leg_diameters: Annotated[Optional[str], typer.Option(help="Five section diameters ankle to knee, cm: d1,..,d5.")] = None,
    consent_date: Annotated[Optional[str], typer.Option("--consent-date", help="Date informed consent was given, YYYY-MM-DD.")] = None,
    consent_form: Annotated[Optional[str], typer.Option("--consent-form", help="Consent form version (default: the protocol's consent.form_version).")] = None,
    interactive: Annotated[
        Optional[bool], typer.Option("--prompt/--no-prompt", help="Ask for missing values (default: when at a terminal).")
    ] = None,
    study: StudyOpt = None,
):
    """Enroll a participant with demographics, limb measurements and consent; asks for what is missing."""
    from skingrip_cli.cli import prompts
    from skingrip_cli.study import participants as P
    from skingrip_cli.study.study import open_study

    with open_study(study_dir(ctx, study)) as s:
        P.check_participant_id(s, participant_id)
        P.refuse_enrolled(s, participant_id)
        ask = sys.stdin.isatty() if interactive is None else interactive
        given = {"age": age, "sex": sex, "weight": weight, "height": height}
        limbs_given = {"arm": (arm_length, arm_diameters), "leg": (leg_length, leg_diameters)}
        demographics, limbs = prompts.enrollment(s, given, limbs_given, ask)
        consent = prompts.consent(s, consent_date, consent_form, ask)
        if ask and not prompts.review_enrollment(participant_id, demographics, limbs, consent):
            typer.echo(f"Nothing was saved; enroll {participant_id} again with `skingrip participant add {participant_id}`.")
            return
        P.enroll(s, participant_id, demographics, limbs, consent)
        measured = ", ".join(m.limb for m in limbs) or "no limbs yet"
        typer.echo(f"Enrolled {participant_id} ({measured} measured; "
                   + (f"consent {consent.date}" if consent else "no consent recorded") + ").")


# ---------------------------------------------------------------- demo


@app.command("demo")
def demo(
    out: Annotated[Optional[Path], typer.Option(help="Study directory to create (default: a new folder here).")] = None,
    participants: Annotated[Optional[int], typer.Option(help="How many simulated participants (default: the protocol's).")] = None,
    protocol: Annotated[str, typer.Option(help="Protocol file or shipped name.")] = "skingrip-study",
    seed: Annotated[Optional[int], typer.Option(help="Study seed (default: the protocol's).")] = None,
    rig: Annotated[str, typer.Option(help="sim (default), or emulated: the real drivers over emulated devices.")] = "sim",
    workers: Annotated[Optional[int], typer.Option(help="Processes to run the participants in (default: one per core; sim rig only).")] = None,
):
    """Run a whole simulated study unattended (calibration, every trial, questionnaires, export,
    statistics) and show what it did beside the paper's results."""
    from skingrip_cli.cli import render
    from skingrip_cli.demo import run_demo

    render.demo(run_demo(out=out, participants=participants, protocol=protocol, seed=seed, rig=rig, workers=workers))


# ---------------------------------------------------------------- commands in other modules

from skingrip_cli.cli import devices, hardware, register, results, session, trial  # noqa: E402,F401  (calibrate, run-trial, session; questionnaire, score, export)
from skingrip_cli.cli import capture, incidents, label, segment  # noqa: E402
from skingrip_cli.cli import records  # noqa: E402,F401  (note, participant amend/consent, attempt count)

results.register(app)
hardware.register(app)  # emulate, doctor
devices.register(app)  # devices set, show
register.register(app)  # register
capture.register(app)  # capture
segment.register(app)  # segment
label.register(app)  # label, label import
incidents.register(app)  # incident add, list, complete, dismiss (participant withdraw joins participant_app)

# ---------------------------------------------------------------- entry point


def main(argv: list[str] | None = None) -> None:
    """Console entry point: maps expected errors to one message and the exit codes of DESIGN.md.

    Without standalone mode typer does not raise ``typer.Exit`` (nor the ``Exit(130)`` it makes
    of Ctrl-C) but returns its exit code, so commands must not return integers."""
    from skingrip_cli.study import audit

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
    from skingrip_cli.errors import SkingripError
    from skingrip_cli.study import audit

    command = typer.main.get_command(app)
    _add_operator_option(command)
    args = list(sys.argv[1:] if argv is None else argv)
    audit.set_invocation(audit.Invocation(command="skingrip", arguments=audit.redact_arguments(args, _command_words(command)),
                                          ask=_ask_operator if sys.stdin.isatty() else None))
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
    if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
        if rv == 130:
            typer.echo("interrupted", err=True)
        sys.exit(rv)
    sys.exit(0)
