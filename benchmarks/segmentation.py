"""How well the automatic cream masks match the truth, per skin tone and overall.

    python benchmarks/segmentation.py [--json] [--seed N] [--rooms] [--reference] [--participants N]
    python benchmarks/segmentation.py --study DIR [--json]

Without ``--study``: the demo's 12 simulated participants (``simulated_participant(pid, index,
seed)``, tone ``skin_tone_for(index)``; with ``--rooms`` each also in the room
``look_for(seed, index)`` gives: the sheet, the holder's pads, the light and the shadow, and the
report is grouped by each of those factors as well as by tone), each limb (arm, leg) rendered in every view before a
trial (the initial cream) and after one wiped like the SkinGrip (most cream gone, some left near
the bottom) and like the rigid baseline (the top wiped, the sides and bottom mostly left); the
automatic masks (``segment``) against the sim cameras' true masks. With ``--reference`` each view
is also rendered without cream (another frame: its own noise and light) and the masks are found
against it (``segment_against``; the after image with its before image's cream colour). Prints, per
tone and overall, the median and worst Dice (over every image), the median and worst cleaning %
error (over every before/after pair, points) and the share of pairs within 3 points, and the time
to render and to segment one image.

With ``--study DIR``: the automatic and 'truth' masks already stored in a study (tables
``images`` and ``masks``, schema 4; the newest take of each image, the newest mask of each
source), by tone, by each factor of the room the sim cameras drew each participant in
(``look_for(the study's seed, index)``) and by whether the limb's view had a reference, and overall.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from skingrip_cli.imaging.scene import (  # noqa: E402
    DEFAULT_LOOK,
    FACTORS,
    SKIN_TONES,
    Scene,
    look_for,
    render_view,
    skin_tone_for,
    wipe_like,
)
from skingrip_cli.imaging.segment import read_mask, segment, segment_against  # noqa: E402
from skingrip_cli.quality import compare_pair, evaluate  # noqa: E402

VIEWS = ("top", "side", "bottom")
DEMO_SEED = 20250


def simulated(seed: int, participants: int = 12, rooms: bool = False, reference: bool = False):
    """Returns ({dimension: {level: pairs}}, timing): the dimension ``tone`` always, and with
    ``rooms`` also each scene factor; with ``reference``, the masks found against the bare view."""
    from skingrip_cli.sim.cleaning import CreamGrid
    from skingrip_cli.sim.population import simulated_participant

    groups: dict[str, dict[str, list]] = {"tone": {}, **({f: {} for f in FACTORS} if rooms else {})}
    t_render, t_seg = [], []
    for index in range(1, participants + 1):
        pid = f"P{index:02d}"
        sp = simulated_participant(pid, index, seed=seed)
        tone = skin_tone_for(index)
        look = look_for(seed, index) if rooms else DEFAULT_LOOK
        for k, (_limb, (length_cm, diam_cm)) in enumerate(sorted(sp.limbs.items())):
            length, diam = length_cm / 100.0, tuple(d / 100.0 for d in diam_cm)
            texture = seed * 100 + index * 10 + k
            for e, effector in enumerate(("skingrip", "baseline")):
                g = CreamGrid(length, 5, [2, 3, 4])
                before = g.cream.copy()
                wipe_like(g, effector, np.random.default_rng([seed, index, k, e]))
                for v, view in enumerate(VIEWS):
                    fs = texture * 100 + e * 10 + v
                    rb = render_view(Scene(length, diam, before, tone, texture, look), view, 2 * fs)
                    t1 = time.perf_counter()
                    ra = render_view(Scene(length, diam, g.cream.copy(), tone, texture, look), view, 2 * fs + 1)
                    bare = render_view(Scene(length, diam, np.zeros_like(before), tone, texture, look), view,
                                       2 * fs + 10**6).image if reference else None
                    t2 = time.perf_counter()
                    sb = segment(rb.image) if bare is None else segment_against(rb.image, bare)
                    t3 = time.perf_counter()
                    sa = segment(ra.image) if bare is None else segment_against(ra.image, bare, white=sb.white)
                    t4 = time.perf_counter()
                    t_render.append(t2 - t1)  # a cached view (the first render of a view builds it)
                    t_seg += [t3 - t2, t4 - t3]
                    pair = compare_pair(sb.cream, rb.cream, sa.cream, ra.cream)
                    levels = {"tone": SKIN_TONES[tone][0], **look.as_dict()}
                    for dimension, by_level in groups.items():
                        by_level.setdefault(levels[dimension], []).append(pair)
    timing = {"render_ms_median": 1000 * statistics.median(t_render), "segment_ms_median": 1000 * statistics.median(t_seg)}
    return groups, timing


def from_study(study: Path):
    from skingrip_cli.study.study import DB_FILE

    db = study / DB_FILE
    if not db.is_file():
        raise SystemExit(f"{study}: no study database ({DB_FILE})")
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    con.row_factory = sqlite3.Row
    rows = con.execute(
        """SELECT i.id, i.participant, i.slot, i.attempt, i.view, i.phase, i.take, m.source, m.path, m.version,
                  i.width, i.height
           FROM images i JOIN masks m ON m.image_id = i.id
           WHERE m.source IN ('automatic', 'truth')
           ORDER BY i.participant, i.slot, i.attempt, i.view, i.phase, i.take, m.version"""
    ).fetchall()
    tone_of, room_of = _participants(study)
    limb_of = {(r["participant"], r["slot"]): r["limb"] for r in con.execute("SELECT participant, slot, limb FROM schedule")}
    referenced = {(r["participant"], limb_of.get((r["participant"], r["slot"])), r["view"])
                  for r in con.execute("SELECT participant, slot, view FROM images WHERE phase = 'reference'")}
    newest: dict[tuple, dict] = {}  # (participant, slot, attempt, view, phase) -> newest take's masks
    takes: dict[tuple, int] = {}
    for r in rows:
        key = (r["participant"], r["slot"], r["attempt"], r["view"], r["phase"])
        if r["take"] < takes.get(key, 0):
            continue
        if r["take"] > takes.get(key, 0):
            takes[key] = r["take"]
            newest[key] = {}
        newest[key][r["source"]] = (study / r["path"], (r["height"], r["width"]))  # rows by version: the last wins
    groups: dict[str, dict[str, list]] = {"tone": {}, **{f: {} for f in FACTORS}, "reference": {}}
    for (pid, slot, attempt, view, phase), masks in sorted(newest.items()):
        if phase != "before":
            continue
        after = newest.get((pid, slot, attempt, view, "after"))
        if not after or not {"automatic", "truth"} <= masks.keys() or not {"automatic", "truth"} <= after.keys():
            continue
        m = {src: read_mask(*masks[src]) for src in ("automatic", "truth")}
        a = {src: read_mask(*after[src]) for src in ("automatic", "truth")}
        pair = compare_pair(m["automatic"], m["truth"], a["automatic"], a["truth"])
        with_reference = (pid, limb_of.get((pid, slot)), view) in referenced
        levels = {"tone": tone_of.get(pid, pid), **room_of.get(pid, {}), "reference": "with" if with_reference else "without"}
        for dimension, by_level in groups.items():
            if dimension in levels:
                by_level.setdefault(levels[dimension], []).append(pair)
    return {d: levels for d, levels in groups.items() if levels or d == "tone"}


def _participants(study: Path) -> tuple[dict[str, str], dict[str, dict[str, str]]]:
    """Each simulated participant's skin tone and room: the sim's cameras render participant k
    in tone skin_tone_for(k), in the room look_for(the study's seed, k)."""
    from skingrip_cli.imaging.scene import SKIN_TONES, look_for, skin_tone_for
    from skingrip_cli.study.study import open_study

    with open_study(study) as s:
        ids, seed = s.protocol.participants.ids(), s.seed
    return ({pid: SKIN_TONES[skin_tone_for(k)][0] for k, pid in enumerate(ids, start=1)},
            {pid: look_for(seed, k).as_dict() for k, pid in enumerate(ids, start=1)})


def report(groups: dict[str, list]) -> dict:
    out = {name: evaluate(pairs).as_dict() for name, pairs in groups.items()}
    out["overall"] = evaluate([p for pairs in groups.values() for p in pairs]).as_dict()
    return out


def report_all(by_dimension: dict[str, dict[str, list]]) -> dict:
    """The report per level of each dimension (``groups``: the tones, as before; ``factors``: the
    scene's factors, where the run varied them)."""
    doc = {"groups": report(by_dimension["tone"])}
    factors = {d: report(levels) for d, levels in by_dimension.items() if d != "tone"}
    if factors:
        doc["factors"] = factors
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", type=Path, help="evaluate the masks stored in this study instead")
    ap.add_argument("--seed", type=int, default=DEMO_SEED, help="the simulated cohort's seed")
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--rooms", action="store_true", help="vary the sheet, holder, light and shadow per participant")
    ap.add_argument("--reference", action="store_true", help="segment against a render of each view without cream")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    timing = {}
    if args.study:
        groups = from_study(args.study)
        if not groups["tone"]:
            print(f"{args.study}: no before/after pairs with both automatic and truth masks", file=sys.stderr)
            return 1
    else:
        groups, timing = simulated(args.seed, args.participants, rooms=args.rooms, reference=args.reference)
    doc = {"mode": "study" if args.study else "simulated", "reference": bool(args.reference and not args.study),
           **report_all(groups), **timing}
    if args.json:
        print(json.dumps(doc))
        return 0
    tables = {"tone": doc["groups"], **doc.get("factors", {})}
    for dimension, table in tables.items():
        print(f"{dimension:<10} {'pairs':>5} {'Dice med':>9} {'Dice min':>9} {'err med':>8} {'err worst':>9} {'<=3 pts':>7}"
              "  (cleaning % error in points)")
        for name, s in table.items():
            print(f"{name:<10} {s['pairs']:>5} {s['dice_median']:>9.3f} {s['dice_min']:>9.3f} "
                  f"{s['cleaning_error_median']:>8.2f} {s['cleaning_error_worst']:>9.2f} {s['within_3_points']:>7.0%}")
    for k, v in timing.items():
        print(f"{k}: {v:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
