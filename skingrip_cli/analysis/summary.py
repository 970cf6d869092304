"""summary.json and summary.md: the paper's Section V computed from the exported tables.

``build_summary(tables, meta)`` takes the rows the export wrote (dicts keyed by column name)
and a ``meta`` dict (rig, protocol name and sha256, items, scale labels, effectors, limbs,
views, reasons) and returns a JSON-ready document; ``render_markdown`` turns it into prose and
tables. Which trials count, how they are paired, and the radar-area convention are described in
``skingrip_cli.analysis.statistics``.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

from skingrip_cli.analysis import statistics as S
from skingrip_cli.analysis.flow import flow_counts
from skingrip_cli.study.incidents import incident_counts
from skingrip_cli.study.scores import PREFERRED_SOURCE_ORDER


def _key(r: dict) -> tuple[str, int, int]:
    return (r["participant"], int(r["slot"]), int(r["attempt"]))


def _num(v):
    if v is None or v == "":
        return None
    return float(v)


REHEARSAL_KINDS = "sim, emulated, or the hardware rig with emulated devices: the emulated bench"


def data_label(rig: str, trials: list[dict] | None = None) -> str:
    """What the numbers are: a rehearsal study's, a hardware study's (its rehearsal attempts left
    out), or none yet when every attempt of a hardware study is a rehearsal."""
    if S.is_rehearsal(rig):
        return f"rehearsal data ({rig} rig): not study data"
    if trials and all(_rehearsal(t) for t in trials):
        return f"no study data: every attempt of this hardware study is a rehearsal ({REHEARSAL_KINDS})"
    return f"study data (hardware rig); rehearsal attempts ({REHEARSAL_KINDS}) are left out of every statistic"


def _rehearsal(trial: dict) -> bool:
    return S.is_rehearsal(trial.get("rig"), trial.get("emulated"))


def build_summary(tables: dict[str, list[dict]], meta: dict) -> dict:
    rig = meta["rig"]
    trials = tables.get("trials", [])
    likert = tables.get("likert", [])
    participants = tables.get("participants", [])
    prefs = tables.get("preferences", [])
    effectors = list(meta["effectors"])
    limbs = list(meta["limbs"])
    views = list(meta["views"])
    items = [i[0] for i in meta["items"]]
    keys = S.analysis_keys(trials, rig)
    counted = [t for t in trials if _key(t) in keys]

    rehearsal_excluded = sum(1 for t in trials if not S.is_rehearsal(rig) and _rehearsal(t))
    doc: dict = {
        "protocol": {"name": meta.get("protocol_name"), "sha256": meta.get("protocol_sha256")},
        "rig": rig,
        "rehearsal": S.is_rehearsal(rig),
        "data": data_label(rig, trials),
        "selection": {
            "rule": S.COUNTED_RULE + (" among hardware attempts" if not S.is_rehearsal(rig) else "")
                    + "; withdrawn participants are left out",
            "attempts": len(trials),
            "attempts_by_status": dict(sorted(Counter(t["status"] for t in trials).items())),
            "rehearsal_attempts_excluded": rehearsal_excluded,
            "slots_counted": len(keys),
            "participants_counted": len({k[0] for k in keys}),
            "abort_reasons": dict(sorted(Counter(t["abort_reason"] for t in trials if t.get("abort_reason")).items())),
        },
    }

    doc["flow"] = flow_counts(tables.get("allocation", []), participants, tables.get("withdrawals", []), trials, keys)
    doc["selection"]["participants_withdrawn"] = doc["flow"]["withdrawn"]["n"]
    doc["incidents"] = incident_counts(tables.get("incidents", []))

    # ---------------------------------------------------------------- cleaning (paper Fig. 5)
    by_view: dict = {}
    for eff in effectors:
        by_view[eff] = {}
        for limb in limbs + ["all"]:
            rows = [t for t in counted if t["effector"] == eff and (limb == "all" or t["limb"] == limb)]
            cell: dict[str, Any] = {v: S.mean_sd([_num(t.get(f"cleaning_{v}")) for t in rows]) for v in views}
            cell["all_views"] = S.mean_sd([_num(t.get("cleaning_mean")) for t in rows])
            cell["incomplete_trials"] = sum(1 for t in rows if t.get("status") == "completed" and not _bool(t.get("cleaning_complete")))
            by_view[eff][limb] = cell
    pinfo = {p["participant"]: p for p in participants}
    per_participant: dict = {}
    fits: dict = {"diameter": {}, "length": {}}
    for eff in effectors:
        per_participant[eff] = {}
        fits["diameter"][eff] = {}
        fits["length"][eff] = {}
        for limb in limbs:
            vals: dict[str, list[float]] = defaultdict(list)
            for t in counted:
                if t["effector"] == eff and t["limb"] == limb and _num(t.get("cleaning_mean")) is not None:
                    vals[t["participant"]].append(_num(t["cleaning_mean"]))
            points = []
            for pid in sorted(vals):
                p = pinfo.get(pid, {})
                points.append({
                    "participant": pid,
                    "cleaning_mean": sum(vals[pid]) / len(vals[pid]),
                    "n_trials": len(vals[pid]),
                    "diameter_mean_cm": _num(p.get(f"{limb}_diameter_mean_cm")),
                    "length_cm": _num(p.get(f"{limb}_length_cm")),
                })
            per_participant[eff][limb] = points
            fits["diameter"][eff][limb] = S.linear_fit([q["diameter_mean_cm"] for q in points], [q["cleaning_mean"] for q in points])
            fits["length"][eff][limb] = S.linear_fit([q["length_cm"] for q in points], [q["cleaning_mean"] for q in points])
    doc["cleaning"] = {
        "definition": "percent = (A_b - A_a) / A_b * 100 per camera view; all_views = mean of a trial's three views (only trials "
                      "with every view scored; incomplete_trials counts the others), then over trials",
        "units": "%",
        "sources_used": dict(sorted(Counter(t.get(f"cleaning_{v}_source") or "none" for t in counted for v in views).items())),
        "sources_used_counts": "counted trial views by the source their cleaning % came from",
        "source_rule": "per slot and view the first source that scored it of " + ", ".join(PREFERRED_SOURCE_ORDER)
                       + " (reviewed and imported: the primary reviewer's)",
        "by_view": by_view,
        "per_participant": per_participant,
        "fit_units": {"diameter": "% per cm of mean limb diameter", "length": "% per cm of limb length"},
        "fits": fits,
    }

    # ---------------------------------------------------------------- Likert (paper Figs. 6 and 7)
    counted_likert = [r for r in likert if _key(r) in keys]
    desc: dict = {}
    for item in items:
        desc[item] = {}
        for eff in effectors:
            desc[item][eff] = {}
            for limb in limbs + ["all"]:
                responses = [S.response_value(r) for r in counted_likert
                             if r["item"] == item and r["effector"] == eff and (limb == "all" or r["limb"] == limb)]
                cell = S.median_iqr(responses)
                cell["skipped"] = sum(1 for v in responses if v is None)
                desc[item][eff][limb] = cell
    radar: dict = {}
    for eff in effectors:
        radar[eff] = {}
        for limb in limbs + ["all"]:
            med = [desc[i][eff][limb]["median"] for i in items]
            area = S.radar_area(med) if all(m is not None for m in med) else {"paper_units2": None, "geometric_units2": None}
            radar[eff][limb] = {"medians": med, **area}
    tests = S.likert_tests(counted_likert, keys, items) if S.X_EFFECTOR in effectors and S.Y_EFFECTOR in effectors else {}
    doc["likert"] = {
        "scale": {"points": len(meta["scale_labels"]), "labels": {str(i + 1): name for i, name in enumerate(meta["scale_labels"])}},
        "items": [{"key": k, "label": label, "text": text} for k, label, text in meta["items"]],
        "answers_counted": sum(1 for r in counted_likert if S.response_value(r) is not None),
        "skips_counted": sum(1 for r in counted_likert if S.response_value(r) is None),
        "descriptives": desc,
        "tests": tests,
        "tests_note": (
            "scipy.stats.wilcoxon(skingrip, baseline, zero_method='wilcox', correction=False, method='auto'); "
            "'trials' pairs the k-th SkinGrip trial of a participant and limb with the k-th baseline trial (the paper's N = 48), "
            "dropping pairs with a skip; 'participants' pairs each participant's median per effector (N = 12)"
        ),
    }
    doc["radar"] = {
        "convention": "paper_units2 = sin(2*pi/n) * sum r_i r_(i+1) over the n item medians in order (for 4 items: sum r_i r_(i+1)), "
                      "which reproduces the paper's 156 / 120 / 162.5 / 99; it is twice the polygon's geometric area (geometric_units2)",
        "item_order": items,
        "areas": radar,
    }

    # ---------------------------------------------------------------- preferences
    reason_keys = [k for k, _ in meta["reasons"]]
    pref_counts = Counter(p.get("preferred") or "none" for p in prefs)
    reasons = {}
    for k, text in meta["reasons"]:
        chosen = [p for p in prefs if int(p.get(f"reason_{k}") or 0) == 1]
        reasons[k] = {"text": text, "n": len(chosen),
                      "by_preferred": dict(sorted(Counter(p.get("preferred") or "none" for p in chosen).items()))}
    doc["preferences"] = {
        "n_answered": len(prefs),
        "preferred": {e: pref_counts.get(e, 0) for e in effectors} | ({"none": pref_counts["none"]} if pref_counts.get("none") else {}),
        "reasons": reasons,
        "reason_order": reason_keys,
        "free_text": [{"participant": p["participant"], "preferred": p.get("preferred"), "text": p["free_text"]}
                      for p in prefs if p.get("free_text")],
    }
    return _finite(doc)


def _finite(x):
    """NaN/inf -> None, so summary.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


# ---------------------------------------------------------------- Markdown


def _f(v, nd=1) -> str:
    return "–" if v is None else f"{v:.{nd}f}"


def _p(p) -> str:
    if p is None:
        return "–"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _bool(v) -> bool:
    return v is True or str(v).lower() == "true"


def render_markdown(doc: dict, meta: dict) -> str:
    effectors = list(meta["effectors"])
    limbs = list(meta["limbs"])
    views = list(meta["views"])
    labels = {k: label for k, label, _ in meta["items"]}
    out = [f"# {doc['protocol']['name']} — summary", ""]
    if doc["rehearsal"]:
        out += [f"> **Rehearsal data** ({doc['rig']} rig): these numbers come from simulated or emulated trials, not from the study.", ""]
    else:
        n = doc["selection"]["rehearsal_attempts_excluded"]
        out += [f"> **No study data**: every attempt of this hardware study ({n}) is a rehearsal ({REHEARSAL_KINDS}); "
                "each is left out of every statistic." if doc["data"].startswith("no study data") else
                f"> Study data (hardware rig). {n} rehearsal attempts ({REHEARSAL_KINDS}) are left out.", ""]
    sel = doc["selection"]
    status = ", ".join(f"{k} {v}" for k, v in sel["attempts_by_status"].items()) or "none"
    out += [f"Protocol sha256 `{doc['protocol']['sha256']}`. {sel['attempts']} attempts ({status}); "
            f"{sel['slots_counted']} slots of {sel['participants_counted']} participants counted ({sel['rule']}).", ""]
    if sel["abort_reasons"]:
        out += ["Abort reasons: " + ", ".join(f"{k} ({v})" for k, v in sel["abort_reasons"].items()) + ".", ""]

    c = doc["cleaning"]
    out += ["## Cleaning (paper Fig. 5, fig:percentage)", "",
            f"Mean cleaning % (SD, n trials) per view; {c['definition']}. Trial views by source: "
            + ", ".join(f"{k} {v}" for k, v in c["sources_used"].items()) + f" ({c['source_rule']}).", "",
            "| effector | limb | " + " | ".join(views) + " | all views |", "|---|---|" + "---|" * (len(views) + 1)]
    for eff in effectors:
        for limb in limbs + ["all"]:
            cell = c["by_view"][eff][limb]
            out.append(f"| {eff} | {limb} | " + " | ".join(
                f"{_f(cell[v]['mean'])} ({_f(cell[v]['sd'])}, {cell[v]['n']})" for v in views + ["all_views"]) + " |")
    missing = sum(c["by_view"][e]["all"]["incomplete_trials"] for e in effectors)
    if missing:
        out += ["", f"{missing} counted trial{'s' if missing > 1 else ''} without a score for every view "
                "(left out of all views; see trials.cleaning_complete and study status)."]
    out += ["", "Least-squares fits of a participant's mean cleaning % against their limb size (slope, r²):", "",
            "| effector | limb | vs mean diameter (%/cm) | vs length (%/cm) |", "|---|---|---|---|"]
    for eff in effectors:
        for limb in limbs:
            d = c["fits"]["diameter"][eff][limb]
            ln = c["fits"]["length"][eff][limb]
            out.append(f"| {eff} | {limb} | {_f(d['slope'], 2)} (r² {_f(d['r2'], 2)}) | {_f(ln['slope'], 2)} (r² {_f(ln['r2'], 2)}) |")

    lk = doc["likert"]
    out += ["", "## Likert responses (paper Figs. 6 and 7)", "",
            f"Median [Q1, Q3] per item ({lk['answers_counted']} answers counted, {lk['skips_counted']} skips).", "",
            "| item | " + " | ".join(f"{e} {limb}" for e in effectors for limb in limbs + ["all"]) + " |",
            "|---|" + "---|" * (len(effectors) * (len(limbs) + 1))]
    for item, by_eff in lk["descriptives"].items():
        cells = []
        for e in effectors:
            for limb in limbs + ["all"]:
                d = by_eff[e][limb]
                cells.append(f"{_f(d['median'])} [{_f(d['q1'])}, {_f(d['q3'])}]")
        out.append(f"| {labels.get(item, item)} | " + " | ".join(cells) + " |")
    r = doc["radar"]
    out += ["", "Radar-chart areas of the medians (units², the paper's convention; geometric area in brackets): "
            + "; ".join(f"{e} {limb} {_f(r['areas'][e][limb]['paper_units2'])} ({_f(r['areas'][e][limb]['geometric_units2'])})"
                        for e in effectors for limb in limbs) + ".", "", f"_{r['convention']}._", ""]
    if lk["tests"]:
        out += ["### Wilcoxon signed-rank, SkinGrip vs baseline", "", lk["tests_note"] + ".", "",
                "| item | unit | n pairs | non-zero | W | method | p | rank-biserial r |", "|---|---|---|---|---|---|---|---|"]
        for item, t in lk["tests"].items():
            for unit in ("trials", "participants"):
                x = t[unit]
                es = x["effect_size"]["r"]
                few = str(x.get("note") or "").startswith("too few pairs")
                out.append(f"| {labels.get(item, item)} | {unit} | {x['n_pairs']} | {x['n_nonzero']} | {_f(x['W'])} | "
                           f"{'too few pairs: no test' if few else (x['method'] or '–')} | {_p(x['p'])} | {_f(es, 2)} |")
        out.append("")
    p = doc["preferences"]
    out += ["## Preferences", "", f"{p['n_answered']} participants answered. Preferred: "
            + ", ".join(f"{k} {v}" for k, v in p["preferred"].items()) + ".", "", "| reason | n |", "|---|---|"]
    for k in p["reason_order"]:
        out.append(f"| {p['reasons'][k]['text']} | {p['reasons'][k]['n']} |")
    if p["free_text"]:
        out += ["", "Own reasons:"] + [f"- {x['participant']}: {x['text']}" for x in p["free_text"]]
    out += _flow_lines(doc.get("flow"), doc.get("incidents"))
    out += _agreement_lines(doc.get("mask_agreement"))
    figs = doc.get("figures")
    if figs:
        out += ["", "## Figures", ""] + [f"- `{f['file']}`: {f['title']}" for f in figs]
    return "\n".join(out) + "\n"


def _flow_lines(flow: dict | None, incidents: dict | None) -> list[str]:
    """Participant flow (CONSORT style, figures/flow.png) and the incidents."""
    if not flow:
        return []
    tr = flow["trials"]
    out = ["", "## Participant flow", "",
           f"{flow['allocated_ids']} IDs allocated, {flow['enrolled']} enrolled, {flow['withdrawn']['n']} withdrawn "
           f"({flow['withdrawn']['data_deleted']} with their data deleted), {flow['analysed']} analysed.", "",
           "| effector order | allocated | withdrawn | completed | in progress | analysed |", "|---|---|---|---|---|---|"]
    for label, o in flow["orders"].items():
        out.append(f"| {label} | {o['allocated']} | {o['withdrawn']} | {o['completed']} | {o['in_progress']} | {o['analysed']} |")
    if flow["withdrawn"]["reasons"]:
        out += ["", "Withdrawal reasons: " + "; ".join(f"{k} ({v})" for k, v in flow["withdrawn"]["reasons"].items()) + "."]
    stops = ", ".join(f"{k} {v}" for k, v in tr["stopped_by_kind"].items()) or "none"
    out += ["", f"Trial attempts: {tr['attempts']} ({tr['completed']} completed, {tr['aborted']} aborted, {tr['interrupted']} interrupted; "
            f"stopped by kind: {stops})" + (f"; {tr['deleted_with_withdrawn_data']} deleted with withdrawn participants' data"
                                             if tr["deleted_with_withdrawn_data"] else "") + "."]
    if incidents:
        sev = ", ".join(f"{k} {v}" for k, v in incidents["by_severity"].items())
        cat = ", ".join(f"{k} {v}" for k, v in incidents["by_category"].items()) or "none"
        out += ["", "## Incidents and adverse events", "",
                f"{incidents['recorded']} recorded ({sev}; by category: {cat}) in {incidents['participants_with_incidents']} participants; "
                f"{incidents['open_drafts']} drafts of safety stops still open, {incidents['dismissed']} dismissed."]
    return out


def _agreement_lines(ag: dict | None) -> list[str]:
    """The cream masks' agreement (skingrip label agreement): between reviewers and against the
    automatic masks, Dice per image and ICC(2,1) on cleaning %."""
    if not ag or not ag.get("pairs"):
        return []
    out = ["", "## Cream masks: agreement", "",
           f"Reviewers: {', '.join(ag['reviewers'])}; {ag['images']} images. Dice per image (median, min, n) and "
           "ICC(2,1) (two-way random, absolute agreement, single rater) on cleaning % over the views both scored.", "",
           "| masks | Dice median | Dice min | images | ICC(2,1) | views |", "|---|---|---|---|---|---|"]

    def fmt(x) -> str:
        return "-" if x is None else f"{x:.3f}"

    for pr in ag["pairs"]:
        d, c = pr["dice"], pr["icc"]
        out.append(f"| {pr['a']} vs {pr['b']} | {fmt(d.get('median'))} | {fmt(d.get('min'))} | {d.get('n', 0)} | "
                   f"{fmt(c.get('value'))} | {c.get('n', 0)} |")
    return out
