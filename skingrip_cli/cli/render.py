"""Rendering for the terminal (rich) and JSON. Only the CLI prints."""

from __future__ import annotations

import json
import sys

from rich.console import Console
from rich.table import Table
from rich.text import Text

console = Console(highlight=False)

STATE_STYLE = {"planned": "dim", "running": "yellow", "completed": "green", "aborted": "red", "interrupted": "magenta", "cancelled": "dim"}


def print_json(doc) -> None:
    sys.stdout.write(json.dumps(doc, indent=2, sort_keys=False) + "\n")


def schedule(doc: dict) -> None:
    table = Table(title=f"{doc['protocol']} — seed {doc['seed']}")
    table.add_column("participant")
    table.add_column("order")
    n = max(len(p["slots"]) for p in doc["participants"])
    for i in range(1, n + 1):
        table.add_column(f"slot {i}")
    for p in doc["participants"]:
        cells = [f"{s['effector'][:4]} {s['limb']} r{s['repetition']}" for s in p["slots"]]
        table.add_row(p["id"], " → ".join(p["effector_order"]), *cells)
    console.print(table)


STATE_MARK = {"planned": "·", "running": "▶", "completed": "✓", "aborted": "✗", "interrupted": "!", "cancelled": "–"}


def slot_code(slot: dict) -> str:
    """S/B for the effector, A/L for the limb, the repetition: ``SA1`` is SkinGrip, arm, repetition 1."""
    return f"{slot['effector'][0].upper()}{slot['limb'][0].upper()}{slot['repetition']}"


def status(doc: dict) -> None:
    console.print(
        f"[bold]{doc['protocol']}[/] in {doc['study']}\nrig [bold]{doc['rig']}[/] · seed {doc['seed']} · "
        f"{doc['enrolled']}/{doc['planned_participants']} enrolled"
    )
    table = Table(box=None, padding=(0, 1))
    table.add_column("ID")
    table.add_column("measured")
    table.add_column("calibrated")
    table.add_column("slots in order")
    table.add_column("next")
    for p in doc["participants"]:
        cells = []
        for s in p["slots"]:
            style = STATE_STYLE.get(s["state"], "")
            cells.append(f"[{style}]{slot_code(s)}{STATE_MARK.get(s['state'], '?')}[/]")
        cal = ",".join(f"{e[0].upper()}v{v}" for e, v in p["calibrations"].items()) or "-"
        table.add_row(
            p["id"] if p["enrolled"] else f"[dim]{p['id']}[/]",
            ",".join(p["measured_limbs"]) or "-",
            cal,
            " ".join(cells),
            "withdrawn" if p.get("withdrawn") else str(p["next_slot"] or "done"),
        )
    console.print(table)
    _withdrawn_and_outstanding(doc)
    for eff, d in doc.get("devices", {}).items():
        ports = [f"capacitance {d['capacitance_port']} ({d['capacitance_source']})"]
        ports += [f"motors {d['motor_port']} ({d['motor_source']})"] if d["motor_port"] else []
        console.print(f"devices {eff}: " + ", ".join(ports), highlight=False, markup=False, soft_wrap=True)
    for p in doc["participants"]:  # which attempt counts, where a slot has more than one
        many = [f"slot {s['slot']}: attempt {s['counted_attempt']} ({s['counted_why']})" for s in p["slots"]
                if s["attempts"] > 1 and s.get("counted_attempt")]
        if many:
            console.print(f"counted {p['id']}: " + "; ".join(many), highlight=False, markup=False)
    c = doc["slot_counts"]
    console.print("slots: " + " · ".join(f"{k} {v}" for k, v in c.items()))
    im = doc.get("images") or {}
    if im.get("images") or im.get("outstanding"):  # the views outstanding are listed per participant above
        console.print(f"images: {im['images']} ({im['reviewed']} reviewed); {len(im['outstanding'])} views outstanding",
                      highlight=False)
    console.print("[dim]S/B SkinGrip/baseline · A/L arm/leg · digit = repetition · "
                  + " ".join(f"{m} {k}" for k, m in STATE_MARK.items()) + "[/]")


def _withdrawn_and_outstanding(doc: dict) -> None:
    """Below the table: each withdrawal, then what is outstanding per participant, then incidents."""
    for p in doc["participants"]:
        w = p.get("withdrawn")
        if w:
            console.print(f"withdrawn: {p['id']} on {w['at'][:10]} after {w['slots_completed']} slots: {w['reason']}"
                          + (" (data deleted)" if w["data_deleted"] else ""), highlight=False, markup=False, soft_wrap=True)
    for p in doc["participants"]:
        items = p.get("outstanding") or []
        if not items:
            continue
        console.print(f"outstanding {p['id']}: {len(items)}", highlight=False, markup=False)
        for o in items[:6]:
            console.print(f"  {o['what']}  ->  {o['command']}", highlight=False, markup=False, soft_wrap=True)
        if len(items) > 6:
            console.print(f"  ... and {len(items) - 6} more (study status --json)", highlight=False)
    inc = doc.get("incidents") or {}
    if inc.get("recorded") or inc.get("open_drafts"):
        sev = ", ".join(f"{k} {v}" for k, v in inc["by_severity"].items() if v)
        console.print(f"incidents: {inc['recorded']} recorded ({sev or 'none'}), {inc['open_drafts']} open drafts "
                      "(skingrip incident list)", highlight=False, markup=False)


def incidents(rows: list[dict]) -> None:
    """One line per incident (number, participant, slot, status, severity and category, when, who),
    its text indented below: whole at any width."""
    if not rows:
        console.print("no incidents")
        return
    for i in rows:
        head = (f"#{i['id']} {i['participant']}" + (f" slot {i['slot']}" if i["slot"] else "") + f" · {i['status']}"
                + (f" · {i['severity']} {i['category']}" if i["severity"] else "") + f" · {i['opened_at'][:16].replace('T', ' ')}"
                + (f" · {i['opened_by']}" if i["opened_by"] else ""))
        console.print(Text(head, style={"draft": "yellow", "dismissed": "dim"}.get(i["status"], "")))
        console.print(Text("    " + i["description"] + (f" (dismissed: {i['dismiss_reason']})" if i["dismiss_reason"] else "")))


def _effector_name(key: str) -> str:
    from skingrip_cli import effectors

    tool = effectors.find(key)
    return tool.short_name if tool else key


def demo(events) -> None:
    """Render the demo's progress events with a progress bar over the trials."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from skingrip_cli.usecases.demo import PAPER_CLEANING

    progress = None
    task = None
    try:
        for ev in events:
            if ev.kind == "created":
                console.print(ev.message)
                progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                    console=console)
                progress.start()
                task = progress.add_task("trials", total=ev.total)
            elif ev.kind == "trial":
                assert progress is not None and task is not None, "the demo's events start with created"
                progress.update(task, advance=1, description=ev.message)
                if ev.data.status != "completed":
                    progress.console.print(f"[red]{ev.message}: {ev.data.reason}[/]")
            elif ev.kind in ("enrolled", "calibrated"):
                assert progress is not None and task is not None, "the demo's events start with created"
                progress.update(task, description=ev.message)
            elif ev.kind == "summary":
                assert progress is not None, "the demo's events start with created"
                progress.stop()
                table = Table(title=ev.message)
                for col in ("effector", "limb", "top", "side", "bottom", "all views", "paper (all / bottom)"):
                    table.add_column(col, justify="right" if col not in ("effector", "limb") else "left")
                for (eff, limb), v in sorted(ev.data.items()):
                    paper = PAPER_CLEANING.get((eff, limb), {})
                    ref = f"{paper.get('all', float('nan')):.1f}" + (f" / {paper['bottom']:.1f}" if "bottom" in paper else "")
                    table.add_row(eff, limb, *(f"{v.get(k, float('nan')):.1f}" for k in ("top", "side", "bottom", "all")), ref)
                console.print(table)
            elif ev.kind == "statistics":
                likert_summary(ev.message, ev.data)
            else:
                console.print(ev.message)
    finally:
        if progress is not None:
            progress.stop()


def _median(descriptives: dict, effector: str):
    return descriptives.get(effector, {}).get("all", {}).get("median")


def likert_summary(title: str, doc: dict) -> None:
    """Likert medians and Wilcoxon tests (N = 48 trials, N = 12 participants) beside the paper."""
    from skingrip_cli.usecases.demo import PAPER_LIKERT_MEDIANS, PAPER_PREFERENCE, PAPER_RADAR

    lk = doc.get("likert", {})
    table = Table(title=title)
    for col in ("item", "SkinGrip", "baseline", "paper", "paired trials (paper: N=48)", "per participant (N=12)"):
        table.add_column(col)
    for item in lk.get("items", []):
        key = item["key"]
        d = lk["descriptives"][key]
        paper = f"{PAPER_LIKERT_MEDIANS['skingrip'].get(key, '-')} vs {PAPER_LIKERT_MEDIANS['baseline'].get(key, '-')}"
        if key == "reasonable_time":
            paper = "5.5 vs 6 (arm)"
        cells = []
        for level in ("trials", "participants"):
            t = lk.get("tests", {}).get(key, {}).get(level) or {}
            if t.get("p") is None:
                cells.append(f"too few pairs (N={t['n_pairs']})" if str(t.get("note") or "").startswith("too few") else "-")
            else:
                r = (t.get("effect_size") or {}).get("r")
                cells.append(f"W={t.get('W'):g} n={t.get('n_nonzero')}\np={t['p']:.2g} r={r if r is None else format(r, '+.2f')}")
        table.add_row(item["label"], f"{_median(d, 'skingrip')}", f"{_median(d, 'baseline')}", paper, *cells)
    console.print(table)
    radar = doc.get("radar", {}).get("areas", {})
    parts = []
    for (eff, limb), ref in PAPER_RADAR.items():
        a = radar.get(eff, {}).get(limb, {}).get("paper_units2")
        parts.append(f"{eff} {limb} {a if a is not None else '-'} (paper {ref})")
    console.print("Radar areas, units²: " + "; ".join(parts))
    pref = doc.get("preferences", {})
    preferred = ", ".join(f"{_effector_name(k)} {v}" for k, v in (pref.get("preferred") or {}).items()) or "none"
    reasons = ", ".join(f"{v.get('text', k).lower()} {v['n']}" for k, v in pref.get("reasons", {}).items() if v["n"]) or "none"
    console.print(f"Preferences of {pref.get('n_answered')} participants: {preferred}; reasons: {reasons} — paper: {PAPER_PREFERENCE}",
                  highlight=False)
    if doc.get("rehearsal"):
        console.print(f"[dim]Rehearsal data: simulated participants on the {doc.get('rig', 'sim')} rig, not study results.[/]")


def verify_report(doc: dict) -> None:
    """``study verify``: a summary when the study holds, else each problem on its own line."""
    head = doc["head_hash"][:16]
    checked = sum(doc["rows_checked"].values())
    if doc["ok"]:
        extra = ""
        if doc["pending_changes"]:
            extra = f"; {doc['pending_changes']} changes of a command still open (audit row {', '.join(map(str, doc['open_commands']))})"
        console.print(f"Study {doc['study']} verifies: audit chain of {doc['audit_rows']} rows intact (head {head}), "
                      f"integrity ok, {checked} rows of {len(doc['rows_checked'])} tables and {doc['files_checked']} files "
                      f"match the log; protocol unchanged{extra}.", markup=False)
        if doc["interrupted"]:
            console.print(f"{doc['interrupted']} command(s) were interrupted (see the audit log).", markup=False)
        return
    err = Console(stderr=True, highlight=False)
    err.print(f"Study {doc['study']} does NOT verify ({len(doc['findings'])} problem(s)):", markup=False)
    for f in doc["findings"]:
        err.print(f"  {f['message']}", markup=False)
