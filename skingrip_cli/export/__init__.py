"""``skingrip export``: analysis-ready data, BIDS-inspired.

Layout of an export directory::

    dataset_description.json          tool version, protocol name + sha256, seed, rig, export time
    participants.csv / .json          one table + JSON sidecar each (column descriptions, units, levels)
    trials.csv, likert.csv, preferences.csv, calibrations.csv, events.csv, cleaning_scores.csv (+ .json)
    withdrawals.csv, incidents.csv (+ .json)   who withdrew (the tombstones of deleted data), incidents and adverse events
    images.csv, masks.csv (+ .json)   every camera image and cream mask, files under images/ and masks/
    images/<P>/..., masks/<P>/...     the PNG files themselves (hard links where the file system allows)
    samples/<P>/<P>_slot-<N>_attempt-<K>_samples.csv (+ .json: SamplingFrequency, units, protocol hash)
    summary/summary.json, summary/summary.md, summary/figures/*.png
    summary/audit.json                the audit log at a glance (rows, operators, chain head) and study verify's result

The export is written into a hidden temporary directory beside ``out`` and renamed into place
at the end, so a failure (or Ctrl-C) leaves no half-written export. ``out`` may be missing, an
empty directory, or a previous export of the *same study* (its dataset_description.json names
this study's protocol sha256, seed and creation time), which is then replaced whole; anything
else is refused. The database is read through its own read-only connection inside one read
transaction, so the export is a consistent snapshot even while a trial is being recorded.
``write_atomically`` and ``snapshot`` do both for the REDCap export too (``redcap.py``,
``--format redcap``), which writes REDCap's import files instead of this layout.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import sqlite3
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from skingrip_cli import __version__
from skingrip_cli.analysis.statistics import is_rehearsal
from skingrip_cli.errors import UsageError
from skingrip_cli.export import tables as T
from skingrip_cli.export.samples import write_attempt_samples
from skingrip_cli.export.writers import check_format, table_sidecar, write_json, write_table
from skingrip_cli.study.store import now

DESCRIPTION_FILE = "dataset_description.json"


@dataclass
class ExportResult:
    out: Path
    format: str
    tables: dict[str, int]  # name -> rows
    samples_files: int
    figures: list[str] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    replaced_previous: bool = False


def study_identity(study) -> dict:
    return {"ProtocolSHA256": study.protocol_sha256, "Seed": study.seed, "StudyCreatedAt": study.created_at}


def _check_out(out: Path, study, description_file: str = DESCRIPTION_FILE) -> bool:
    """True if ``out`` holds a previous export of this study (to be replaced); False if it is
    missing or empty; refuses anything else."""
    if not out.exists():
        return False
    if not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory; nothing was written")
    if not any(out.iterdir()):
        return False
    desc = out / description_file
    try:
        doc = json.loads(desc.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        doc = None
    try:
        ours = doc["GeneratedBy"][0]["Name"] == "skingrip" and all(doc["Study"][k] == v for k, v in study_identity(study).items())
    except (TypeError, KeyError, IndexError):
        ours = False
    if ours:
        return True
    raise UsageError(
        f"--out {out} is not empty and is not a previous export of this study; nothing was written "
        "(choose a new directory, or remove it)"
    )


def _meta(study, ctx: T.ExportContext) -> dict:
    return {
        "rig": study.rig,
        "protocol_name": ctx.protocol_name,
        "protocol_sha256": ctx.protocol_sha256,
        "items": ctx.items,
        "scale_labels": ctx.scale_labels,
        "effectors": list(ctx.effectors),
        "limbs": ctx.limbs,
        "views": list(ctx.views),
        "reasons": ctx.reasons,
    }


def _pick_traces(conn, ctx: T.ExportContext, trials: list[dict]) -> list[dict]:
    """One trial per effector for the capacitance figure: the first counted trial with samples
    (arm first), else the first trial with samples."""
    out = []
    for eff in ctx.effectors:
        cands = [t for t in trials if t["effector"] == eff and t["n_samples"]]
        cands.sort(key=lambda t: (not t["counted"], t["limb"] != "arm", ctx.pid_rank(t["participant"]), t["slot"], t["attempt"]))
        if not cands:
            continue
        t = cands[0]
        n = ctx.effectors[eff].n_electrodes
        rows = conn.execute(
            f"SELECT t_s, phase, trajectory, {', '.join(f'norm_{i}' for i in range(1, n + 1))} FROM samples"
            " WHERE attempt_id=? ORDER BY tick",
            (t["attempt_id"],),
        ).fetchall()
        out.append({
            "participant": t["participant"], "slot": t["slot"], "attempt": t["attempt"], "effector": eff, "limb": t["limb"],
            "status": t["status"], "t": [r[0] for r in rows], "phase": [r[1] for r in rows],
            "trajectory": [r[2] for r in rows], "norm": {i: [r[2 + i] for r in rows] for i in range(1, n + 1)},
        })
    return out


def _link_files(src_root: Path, dst_root: Path, rels: list[str]) -> int:
    """Put the study's image and mask files into the export (hard links when the file system
    allows, else copies): they are never changed in place, so a link is as good as a copy."""
    n = 0
    for rel in dict.fromkeys(r for r in rels if r):
        src, dst = src_root / rel, dst_root / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)
        n += 1
    return n


def _pick_examples(images: list[dict], trials: list[dict], ctx: T.ExportContext) -> list[dict]:
    """For the before/after figure (paper Fig. 4b): per effector, the first counted trial (arm
    first) that has a current image of every view before and after it."""
    have: dict = {}
    for im in images:
        if im["current"]:
            have.setdefault((im["participant"], im["slot"], im["attempt"]), {})[(im["view"], im["when"])] = im
    out = []
    for eff in ctx.effectors:
        cands = [t for t in trials
                 if t["effector"] == eff and len(have.get((t["participant"], t["slot"], t["attempt"]), {})) == 2 * len(ctx.views)]
        cands.sort(key=lambda t: (not t["counted"], t["limb"] != "arm", ctx.pid_rank(t["participant"]), t["slot"], t["attempt"]))
        if cands:
            t = cands[0]
            out.append({"effector": eff, "participant": t["participant"], "slot": t["slot"], "attempt": t["attempt"], "limb": t["limb"],
                        "cleaning": {v: t.get(f"cleaning_{v}") for v in ctx.views},
                        "sources": {v: t.get(f"cleaning_{v}_source") for v in ctx.views},
                        "images": have[(t["participant"], t["slot"], t["attempt"])]})
    return out


def export_study(study, out, fmt: str = "csv", plots: bool = True, *, progress=None) -> ExportResult:
    """Write the export of ``study`` to ``out`` (see module doc). ``progress(message)`` is called
    as each part is done, if given. Returns what was written."""
    fmt = check_format(fmt)  # refuses parquet without pyarrow before anything is written
    say = progress or (lambda message: None)
    result, replaced = write_atomically(study, out, lambda tmp: _write_export(study, tmp, fmt, plots, say))
    result.out = Path(out)
    result.replaced_previous = replaced
    return result


def write_atomically(study, out, write, description_file: str = DESCRIPTION_FILE):
    """Run ``write(tmp)`` on a new hidden directory beside ``out`` and rename it to ``out`` at the
    end (replacing a previous export of this study, named by ``description_file`` in it), so a
    failure or Ctrl-C leaves nothing half-written. Returns ``(write's result, replaced)``. A
    directory that cannot be written is a UsageError, nothing written."""
    from skingrip_cli.study.attempts import mark_interrupted

    mark_interrupted(study)  # an attempt cut short by a killed process is exported as interrupted
    out = Path(out)
    replace = _check_out(out, study, description_file)
    parent = out.absolute().parent
    made_parents = []
    p = parent
    while not p.exists():
        made_parents.append(p)
        p = p.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = parent / f".{out.name}.partial-{os.getpid()}-{secrets.token_hex(4)}"
        tmp.mkdir()
    except OSError as exc:
        _remove_empty(made_parents)
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc}); nothing was written") from None
    try:
        result = write(tmp)
        if replace or out.exists():
            old = parent / f".{out.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
            out.rename(old)
            try:
                tmp.rename(out)
            except BaseException:
                old.rename(out)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_empty(made_parents)
        raise
    return result, replace


def _remove_empty(made_parents: list[Path]) -> None:
    for p in made_parents:
        try:
            p.rmdir()
        except OSError:
            break


@contextmanager
def snapshot(study):
    """A read-only connection to the study's database inside one read transaction: a consistent
    snapshot of the whole study even while a trial is being recorded."""
    conn = sqlite3.connect(f"file:{study.db_path.absolute()}?mode=ro", uri=True, isolation_level=None)
    try:
        conn.execute("BEGIN")
        yield conn
        conn.execute("COMMIT")
    finally:
        conn.close()


def _write_export(study, root: Path, fmt: str, plots: bool, say) -> ExportResult:
    ctx = T.context_for(study)
    with snapshot(study) as conn:
        data: dict[str, list[dict]] = {}
        counts: dict[str, int] = {}
        files: dict[str, dict] = {}
        for name, build in T.TABLES:
            description, cols, rows = build(conn, ctx)
            data[name] = rows
            counts[name] = write_table(root / name, cols, rows, fmt)
            write_json(root / f"{name}.json", table_sidecar(description, cols))
            files[name] = {"data": f"{name}.{fmt}", "sidecar": f"{name}.json", "rows": counts[name]}
        say(f"tables written: {', '.join(f'{k} ({v})' for k, v in counts.items())}")
        n_samples = 0
        for trial in data["trials"]:
            if write_attempt_samples(conn, root, ctx, trial, fmt):
                n_samples += 1
        say(f"samples written for {n_samples} attempts")
        n_files = _link_files(study.root, root, [r["image"] for r in data["images"]] + [r["mask"] for r in data["masks"]])
        if n_files:
            say(f"{n_files} image and mask files")
        data["allocation"] = T.allocation_rows(conn)  # not a table of its own: the flow counts it
        examples = _pick_examples(data["images"], data["trials"], ctx) if plots else []
        traces = _pick_traces(conn, ctx, data["trials"]) if plots else []
        schema_version = conn.execute("PRAGMA user_version").fetchone()[0]

    write_json(root / DESCRIPTION_FILE, {
        "Name": ctx.protocol_name,
        "DatasetType": "raw",
        "GeneratedBy": [{"Name": "skingrip", "Version": __version__, "Description": "skingrip export"}],
        "ToolVersion": __version__,
        "Study": {**study_identity(study), "Rig": study.rig, "ToolVersionAtCreation": study.tool_version, "SchemaVersion": schema_version},
        "Protocol": {"Name": ctx.protocol_name, "Version": study.protocol.version, "SHA256": ctx.protocol_sha256},
        "Seed": study.seed,
        "Rig": study.rig,
        "Rehearsal": is_rehearsal(study.rig),
        "RehearsalNote": "sim and emulated attempts, and hardware attempts whose devices were emulated (the emulated bench: "
                         "trials.emulated), are rehearsal data (trials.rehearsal); "
                         + ("this is a rehearsal study" if is_rehearsal(study.rig) else "they are left out of the summary statistics"),
        "ExportedAt": now(),
        "Format": fmt,
        "Tables": files,
        "SamplesFiles": n_samples,
    })

    from skingrip_cli.analysis.agreement import agreement_summary
    from skingrip_cli.analysis.summary import build_summary, render_markdown

    meta = _meta(study, ctx)
    doc = build_summary(data, meta)
    doc["mask_agreement"] = agreement_summary(study)
    sdir = root / "summary"
    sdir.mkdir()
    figures = []
    if plots:
        from skingrip_cli.analysis.figures import render_all

        counted_likert = [r for r in data["likert"] if r["counted"]]
        figures = render_all(doc, meta, counted_likert, traces, sdir / "figures", examples=examples, root=root)
        doc["figures"] = figures
        say(f"{len(figures)} figures drawn")
    from skingrip_cli.study.verify import audit_summary

    write_json(sdir / "audit.json", audit_summary(study.root))
    write_json(sdir / "summary.json", doc)
    (sdir / "summary.md").write_text(render_markdown(doc, meta), encoding="utf-8")
    return ExportResult(out=root, format=fmt, tables=counts, samples_files=n_samples, figures=[f["file"] for f in figures], summary=doc)
