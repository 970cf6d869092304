"""``skingrip demo``: a whole simulated study, unattended, on the sim rig.

A generator of progress events, so the library never prints; the CLI renders them.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from skingrip_cli import resources
from skingrip_cli.errors import UsageError
from skingrip_cli.protocol import load_protocol
from skingrip_cli.study.study import init_study

# The paper's results: cleaning (Section V-A), mean % over all views and the baseline's bottom view;
# Likert medians per item over all trials and the radar areas (Section V-B, Figs. 6-7).
PAPER_CLEANING = {
    ("skingrip", "arm"): {"all": 88.8},
    ("skingrip", "leg"): {"all": 81.4},
    ("baseline", "arm"): {"all": 63.4, "bottom": 38.7},
    ("baseline", "leg"): {"all": 55.4, "bottom": 34.7},
}


PAPER_LIKERT_MEDIANS = {
    "skingrip": {"safety": 7, "comfort": 7, "cleaning_area": 6},
    "baseline": {"safety": 6, "comfort": 6, "cleaning_area": 3},
}
PAPER_RADAR = {("skingrip", "arm"): 156, ("baseline", "arm"): 120, ("skingrip", "leg"): 162.5, ("baseline", "leg"): 99}
DEMO_OPERATOR = "demo (simulated)"  # whom the demo's rows name, unless --operator says otherwise
PAPER_PREFERENCE = "12/12 preferred the SkinGrip; reasons: larger area 12, more comfortable 7, safer 5"


@dataclass(frozen=True)
class Event:
    kind: str  # created, enrolled, calibrated, trial, summary
    message: str
    data: object = None
    total: int = 0


def cleaning_table(study) -> dict:
    """Mean simulated cleaning % per (effector, limb) and view, over completed attempts."""
    rows = study.conn.execute(
        "SELECT s.effector, s.limb, c.view, AVG(c.percent) AS pct FROM cleaning_scores c"
        " JOIN schedule s ON s.participant=c.participant AND s.slot=c.slot"
        " JOIN attempts a ON a.participant=c.participant AND a.slot=c.slot AND a.attempt=c.attempt AND a.status='completed'"
        " WHERE c.source='simulator' GROUP BY s.effector, s.limb, c.view"
    ).fetchall()
    out: dict = {}
    for r in rows:
        out.setdefault((r["effector"], r["limb"]), {})[r["view"]] = r["pct"]
    for views in out.values():
        seen = [v for v in ("top", "side", "bottom") if v in views]
        views["all"] = sum(views[v] for v in seen) / len(seen)
    return out


def participant_steps(study, pid: str):
    """Everything the demo does with one participant, as progress events: enrollment, a
    calibration per effector, every slot (with the before and after images and the answers;
    before a limb's first cream, its reference views), the final preference."""
    from skingrip_cli.study.attempts import next_slot
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.capture import capture, needs_reference
    from skingrip_cli.usecases.simulated_participant import answer_likert, answer_preference, enroll_simulated
    from skingrip_cli.usecases.trial import run_trial

    p = study.protocol
    limbs = enroll_simulated(study, pid)
    yield Event("enrolled", f"{pid}: enrolled (" + ", ".join(f"{m.limb} {m.length_cm:.1f} cm" for m in limbs) + ")")
    for effector in p.effectors:
        cal = calibrate_auto(study, pid, effector)
        yield Event("calibrated", f"{pid}: {effector} calibrated (v{cal.version}, simulated participant)")
    for _ in range(len(p.effectors) * len(p.limbs) * p.repetitions):
        slot = next_slot(study, pid)
        if slot is None:  # every slot completed
            break
        if needs_reference(study, pid, slot):  # the bare limb, before its first cream
            capture(study, pid, slot, "reference")
        if p.cream.sections:
            capture(study, pid, slot, "before")
        result = run_trial(study, pid, slot, realtime=False)
        if p.cream.sections:
            capture(study, pid, slot, "after", attempt=result.attempt)
        if result.status == "completed":
            answer_likert(study, pid, result.slot, result.attempt, result.effector, result.cleaning)
        yield Event("trial", f"{pid} slot {result.slot}: {result.effector} {result.limb} {result.status}", result)
    answer_preference(study, pid)


def _participant_in_copy(template: str, pid: str, operator: str, work: str) -> tuple[str, list[Event]]:
    """A worker: ``pid``'s steps in a copy of the study's ``template`` (under ``work``), a scratch
    study (no log of its own: the parent's log records the merge); the copy's directory and the
    events, for the parent to merge and show."""
    import shutil

    from skingrip_cli.study.study import open_study

    copy = Path(work) / pid
    shutil.copytree(template, copy)
    study = open_study(copy, scratch=True)
    study.operator = operator
    with study:
        events = list(participant_steps(study, pid))
    return str(copy), events


def _parallel_steps(study, pids: list[str], workers: int):
    """The participants' steps in ``workers`` processes, each in a copy of the study as it is now,
    merged back in participant order: the same study, id for id, as :func:`participant_steps` one
    after the other."""
    import shutil
    import tempfile

    from skingrip_cli.study.merge import merge_copy
    from skingrip_cli.usecases.parallel_sim import process_pool

    work = Path(tempfile.mkdtemp(prefix="skingrip-demo-"))
    try:
        template = work / "template"
        study.close()  # nothing written yet: the directory is the study as created
        shutil.copytree(study.root, template)
        with process_pool(workers) as pool:
            futures = [pool.submit(_participant_in_copy, str(template), pid, study.operator, str(work)) for pid in pids]
            for future in futures:
                copy, events = future.result()
                merge_copy(study.conn, study.root, Path(copy), template)
                shutil.rmtree(copy, ignore_errors=True)
                yield from events
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_demo(out: Path | None = None, participants: int | None = None, protocol: str = "skingrip-study", seed: int | None = None,
             rig: str = "sim", workers: int | None = None):
    """The demo's events. ``workers``: processes to run the participants in (default one per core;
    1: one after the other in this process; the emulated rig always runs them here)."""
    from skingrip_cli.export import export_study
    from skingrip_cli.usecases.parallel_sim import default_workers

    loaded = load_protocol(resources.protocol_path(protocol))
    ids = loaded.protocol.participants.ids()
    n = len(ids) if participants is None else participants
    if not 1 <= n <= len(ids):
        raise UsageError(f"--participants must be between 1 and {len(ids)} for this protocol")
    if workers is not None and workers < 1:
        raise UsageError("--workers must be at least 1")
    if out is None:
        out = Path.cwd() / f"skingrip-demo-{datetime.now():%Y%m%d-%H%M%S}"
    if seed is None:
        seed = loaded.protocol.randomization.seed or 0
    from skingrip_cli.rig.registry import backend

    if not backend(rig).simulated_world:
        raise UsageError("the demo runs on the sim or emulated rig (it has simulated participants)")
    from skingrip_cli.study import audit

    study = init_study(out, loaded, rig=rig, seed=seed, operator=audit.invocation().operator or DEMO_OPERATOR)
    p = loaded.protocol
    total = n * len(p.effectors) * len(p.limbs) * p.repetitions
    yield Event("created", f"Created study {out} on the {rig} rig (protocol {p.name!r}, seed {seed}).", out, total)
    workers = min(workers or default_workers(), n) if rig == "sim" else 1
    with study:
        if workers > 1:
            yield from _parallel_steps(study, ids[:n], workers)
        else:
            for pid in ids[:n]:
                yield from participant_steps(study, pid)
        yield Event("summary", "Simulated cleaning % (mean over completed trials) beside the paper", cleaning_table(study))
        exported = export_study(study, out / "export", "csv", plots=True)
        yield Event("export", f"Exported to {exported.out}: " + ", ".join(f"{k} {v}" for k, v in exported.tables.items())
                    + f"; {exported.samples_files} sample files; {len(exported.figures)} figures", exported)
        yield Event("statistics", "Likert answers of the simulated participants beside the paper", exported.summary)
        yield Event("done", f"Study kept in {out}; analysis in {exported.out / 'summary'} (summary.md, figures/).", out)
