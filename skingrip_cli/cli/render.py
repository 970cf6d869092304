"""Rendering for the terminal (rich) and JSON. Only the CLI prints."""

from __future__ import annotations

import json
import sys

from rich.console import Console
from rich.table import Table

console = Console(highlight=False)

STATE_STYLE = {"planned": "dim", "running": "yellow", "completed": "green", "aborted": "red", "interrupted": "magenta"}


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


STATE_MARK = {"planned": "·", "running": "▶", "completed": "✓", "aborted": "✗", "interrupted": "!"}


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
            str(p["next_slot"] or "done"),
        )
    console.print(table)
    c = doc["slot_counts"]
    console.print("slots: " + " · ".join(f"{k} {v}" for k, v in c.items()))
    console.print("[dim]S/B SkinGrip/baseline · A/L arm/leg · digit = repetition · "
                  + " ".join(f"{m} {k}" for k, m in STATE_MARK.items()) + "[/]")


def demo_step(message) -> None:
    if isinstance(message, dict) and "slot_counts" in message:
        status(message)  # the demo's closing study status document
    else:
        console.print(message)
