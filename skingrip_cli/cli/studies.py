"""Setting a study up and looking at it: ``protocol validate|schedule``, ``profile validate``,
``study init|status|verify|backup``, ``participant add`` and ``demo``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import (
    AgeOpt,
    ArmDiametersOpt,
    ArmLengthOpt,
    HeightOpt,
    JsonOpt,
    LegDiametersOpt,
    LegLengthOpt,
    SexOpt,
    StudyOpt,
    WeightOpt,
    study_dir,
)
from skingrip_cli.resources import shipped

# ---------------------------------------------------------------- protocol


def protocol_validate(
    file: Annotated[Path, typer.Argument(help="Protocol YAML file, or a shipped protocol by name (pilot, skingrip-study).")],
):
    """Validate a protocol file: exit 0 if valid, 2 with file, line and key of each problem."""
    from skingrip_cli.protocol import load_protocol

    loaded = load_protocol(shipped(file, "protocols"))
    p = loaded.protocol
    n_slots = len(p.effectors) * len(p.limbs) * p.repetitions
    typer.echo(
        f"{file}: valid. {p.participants.count} participants x {n_slots} slots "
        f"({len(p.effectors)} effectors x {len(p.limbs)} limbs x {p.repetitions} repetitions); sha256 {loaded.sha256[:12]}"
    )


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


def profile_validate(
    file: Annotated[Path, typer.Argument(help="Profile YAML file, or a shipped profile by name (skingrip, baseline, stretch-re1).")],
):
    """Validate a tool or robot profile: exit 0 if valid, 2 with file, line and key of each problem."""
    from skingrip_cli.profiles import validate_any

    profile = validate_any(shipped(file, "profiles"))
    typer.echo(f"{file}: valid profile {profile.name!r}")


# ---------------------------------------------------------------- study


def study_init(
    ctx: typer.Context,
    directory: Annotated[Path, typer.Argument(help="New study directory.")],
    protocol: Annotated[
        Path,
        typer.Option(
            "--protocol", help="Protocol YAML file to freeze into the study, or a shipped protocol by name (pilot, skingrip-study)."
        ),
    ],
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
    typer.echo(
        f"Backed up {s.root} to {r.dest} ({r.bytes} bytes of database, {r.files} image and mask files); "
        f"the copy verifies (audit chain of {r.report.audit_rows} rows, head {r.report.head_hash[:16]})."
    )


# ---------------------------------------------------------------- participant


def participant_add(
    ctx: typer.Context,
    participant_id: Annotated[str, typer.Argument(metavar="ID", help="Pseudonym from the protocol (P01...); never a name.")],
    age: AgeOpt = None,
    sex: SexOpt = None,
    weight: WeightOpt = None,
    height: HeightOpt = None,
    arm_length: ArmLengthOpt = None,
    arm_diameters: ArmDiametersOpt = None,
    leg_length: LegLengthOpt = None,
    leg_diameters: LegDiametersOpt = None,
    consent_date: Annotated[Optional[str], typer.Option("--consent-date", help="Date informed consent was given, YYYY-MM-DD.")] = None,
    consent_form: Annotated[
        Optional[str], typer.Option("--consent-form", help="Consent form version (default: the protocol's consent.form_version).")
    ] = None,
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
        typer.echo(
            f"Enrolled {participant_id} ({measured} measured; " + (f"consent {consent.date}" if consent else "no consent recorded") + ")."
        )


# ---------------------------------------------------------------- demo


def demo(
    out: Annotated[Optional[Path], typer.Option(help="Study directory to create (default: a new folder here).")] = None,
    participants: Annotated[Optional[int], typer.Option(help="How many simulated participants (default: the protocol's).")] = None,
    protocol: Annotated[str, typer.Option(help="Protocol file or shipped name.")] = "skingrip-study",
    seed: Annotated[Optional[int], typer.Option(help="Study seed (default: the protocol's).")] = None,
    rig: Annotated[str, typer.Option(help="sim (default), or emulated: the real drivers over emulated devices.")] = "sim",
    workers: Annotated[
        Optional[int], typer.Option(help="Processes to run the participants in (default: one per core; sim rig only).")
    ] = None,
):
    """Run a whole simulated study unattended (calibration, every trial, questionnaires, export,
    statistics) and show what it did beside the paper's results."""
    from skingrip_cli.cli import render
    from skingrip_cli.usecases.demo import run_demo

    render.demo(run_demo(out=out, participants=participants, protocol=protocol, seed=seed, rig=rig, workers=workers))
