"""The paper's figures as PNG files (matplotlib, Agg backend; imported only here, only when plotting).

* ``cleaning_by_view.png``       — Fig. 5a (fig:percentage a): mean cleaning % per camera view and
                                   over all views, per effector, arm and leg panels, SD error bars.
* ``cleaning_vs_diameter.png``   — Fig. 5b-c: each participant's mean cleaning % against their mean
                                   limb diameter, least-squares line per effector, arm and leg.
* ``cleaning_vs_length.png``     — Fig. 5d-e: the same against limb length.
* ``likert_radar.png``           — Fig. 6 (radarchart): median Likert responses per item, arm and
                                   leg, both effectors, with the radar areas (paper convention).
* ``likert_boxplot.png``         — Fig. 7 (boxplot): every counted answer per item and effector,
                                   with the Wilcoxon p of the paired trials (N pairs).
* ``capacitance_traces.png``     — Fig. 3c-d (fig:cap): normalized electrodes over time of one
                                   SkinGrip and one baseline trial, controller phases shaded.
* ``flow.png``                   — the participant flow, CONSORT 2010 style: enrolled, allocated to
                                   each effector order, withdrawn (reasons), completed, analysed;
                                   trial attempts completed and stopped early by kind.
* ``cleaning_images.png``        — Fig. 4b (fig:setup b): one trial per effector, top, side and
                                   bottom views before and after, the cream masks outlined.

The cleaning figures name the score sources they use (per trial view, see trials.cleaning_*_source).
"""

from __future__ import annotations

import math
from pathlib import Path

from skingrip_cli import effectors

PHASE_COLORS = {"approach": "#dddddd", "closure": "#ffe8b0", "cleaning": "#d8f0d8", "rotate": "#dde6f7", "retract": "#f3dcef"}
"""One colour per phase of the trial loop (skingrip_cli.trial.loop): none shares the grey."""
LIMB_NAMES = {"arm": "Arm", "leg": "Lower leg"}
ORDER_NAME_SEP = " then "


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _name(eff: str) -> str:
    """The effector's name in figures (its record's display name)."""
    tool = effectors.find(eff)
    return tool.display_name if tool else eff


def _colour(eff: str) -> str | None:
    """The effector's colour in figures (its record's), None (matplotlib's next) for an unknown one."""
    tool = effectors.find(eff)
    return tool.colour if tool else None


def _subtitle(doc: dict) -> str:
    return "REHEARSAL DATA (" + doc["rig"] + " rig)" if doc.get("rehearsal") else "study data (hardware)"


def _sources(doc: dict) -> str:
    used = doc.get("cleaning", {}).get("sources_used", {})
    return "scores: " + (", ".join(f"{k} {v}" for k, v in used.items() if k != "none") or "none") + " trial views"


def _no_data(ax, text="no counted data"):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="grey")


def cleaning_by_view(doc: dict, meta: dict, path: Path) -> str:
    plt = _plt()
    import numpy as np

    limbs = list(meta["limbs"])
    views = list(meta["views"]) + ["all_views"]
    effs = list(meta["effectors"])
    fig, axes = plt.subplots(1, len(limbs), figsize=(5.2 * len(limbs), 4.4), sharey=True, squeeze=False)
    width = 0.8 / max(len(effs), 1)
    x = np.arange(len(views))
    for ax, limb in zip(axes[0], limbs):
        any_data = False
        for j, eff in enumerate(effs):
            cells = [doc["cleaning"]["by_view"][eff][limb][v] for v in views]
            means = [c["mean"] if c["mean"] is not None else 0.0 for c in cells]
            sds = [c["sd"] or 0.0 for c in cells]
            any_data |= any(c["mean"] is not None for c in cells)
            pos = x - 0.4 + width * (j + 0.5)
            bars = ax.bar(pos, means, width, yerr=sds, capsize=3, color=_colour(eff), label=_name(eff), edgecolor="black", linewidth=0.5)
            for b, c in zip(bars, cells):
                if c["mean"] is not None:
                    ax.text(b.get_x() + b.get_width() / 2, 2, f"{c['mean']:.1f}", ha="center", va="bottom", fontsize=7,
                            color="white", rotation=90)
        if not any_data:
            _no_data(ax)
        ax.set_xticks(x, [v.replace("all_views", "all views").capitalize() for v in views])
        left_out = sum(doc["cleaning"]["by_view"][eff][limb].get("incomplete_trials", 0) for eff in effs)
        if left_out:
            ax.text(len(views) - 1, 104, f"{left_out} incomplete trial{'s' if left_out > 1 else ''} left out", ha="center", fontsize=7,
                    color="grey")
        ax.set_title(LIMB_NAMES.get(limb, limb))
        ax.set_xlabel("camera view")
        ax.set_ylim(0, 110)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("cleaning (%)  mean ± SD over trials")
    axes[0][-1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Cleaning % per view (paper Fig. 5a, fig:percentage) — {_subtitle(doc)}\n{_sources(doc)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return "Cleaning % per camera view per effector and limb (paper Fig. 5a)"


def cleaning_vs(doc: dict, meta: dict, path: Path, what: str) -> str:
    plt = _plt()
    import numpy as np

    key = {"diameter": "diameter_mean_cm", "length": "length_cm"}[what]
    xlabel = {"diameter": "mean limb diameter (cm)", "length": "limb length (cm)"}[what]
    fig_ref = {"diameter": "Fig. 5b-c", "length": "Fig. 5d-e"}[what]
    limbs = list(meta["limbs"])
    effs = list(meta["effectors"])
    fig, axes = plt.subplots(1, len(limbs), figsize=(5.2 * len(limbs), 4.2), sharey=True, squeeze=False)
    for ax, limb in zip(axes[0], limbs):
        any_data = False
        for eff in effs:
            pts = [p for p in doc["cleaning"]["per_participant"][eff][limb] if p[key] is not None]
            if not pts:
                continue
            any_data = True
            xs = np.array([p[key] for p in pts])
            ys = np.array([p["cleaning_mean"] for p in pts])
            ax.scatter(xs, ys, color=_colour(eff), s=22, zorder=3, label=f"{_name(eff)} (participants)")
            fit = doc["cleaning"]["fits"][what][eff][limb]
            if fit["slope"] is not None:
                gx = np.linspace(xs.min(), xs.max(), 20)
                ax.plot(gx, fit["slope"] * gx + fit["intercept"], color=_colour(eff), lw=1.5,
                        label=(f"{_name(eff)} fit: {round(fit['slope'], 1) + 0.0:+.1f} %/cm, r² {fit['r2']:.2f}"
                               if fit["r2"] is not None else f"{_name(eff)} fit"))
        if not any_data:
            _no_data(ax)
        ax.set_title(LIMB_NAMES.get(limb, limb))
        ax.set_xlabel(xlabel)
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
        if any_data:
            ax.legend(fontsize=7, loc="lower left")
    axes[0][0].set_ylabel("cleaning over all views (%)\nparticipant mean")
    fig.suptitle(f"Cleaning % vs limb {what} with least-squares fits (paper {fig_ref}, fig:percentage) — {_subtitle(doc)}\n{_sources(doc)}",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return f"Cleaning % vs limb {what}, least-squares line per effector (paper {fig_ref})"


def likert_radar(doc: dict, meta: dict, path: Path) -> str:
    plt = _plt()
    limbs = list(meta["limbs"])
    effs = list(meta["effectors"])
    items = [i[1] for i in meta["items"]]
    n = len(items)
    points = len(meta["scale_labels"])
    angles = [2 * math.pi * k / n for k in range(n)]  # first item on top, then clockwise (offset/direction below)
    fig, axes = plt.subplots(1, len(limbs), figsize=(5.6 * len(limbs), 5.4), subplot_kw={"projection": "polar"}, squeeze=False)
    for ax, limb in zip(axes[0], limbs):
        drawn = False
        for eff in effs:
            r = doc["radar"]["areas"][eff][limb]
            if any(m is None for m in r["medians"]):
                continue
            drawn = True
            a = angles + angles[:1]
            v = list(r["medians"]) + r["medians"][:1]
            medians = " / ".join(f"{m:g}" for m in r["medians"])
            ax.plot(a, v, color=_colour(eff), lw=2, marker="o", ms=4,
                    label=f"{_name(eff)}: medians {medians}; area {r['paper_units2']:.1f} units²")
            ax.fill(a, v, color=_colour(eff), alpha=0.2)
        ax.set_theta_offset(math.pi / 2)
        ax.set_theta_direction(-1)
        ax.set_xticks(angles, items, fontsize=8)
        ax.set_ylim(0, points)
        ax.set_yticks(range(1, points + 1))
        ax.set_rlabel_position(180 / n)  # radial labels between the first two axes
        ax.tick_params(axis="y", labelsize=6, colors="grey")
        ax.tick_params(axis="x", pad=10)
        ax.set_title(f"{LIMB_NAMES.get(limb, limb)}: median responses (1-{points})", fontsize=9, pad=18)
        if drawn:
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=8)
        else:
            _no_data(ax)
    fig.suptitle(f"Likert radar charts with areas (paper Fig. 6, radarchart) — {_subtitle(doc)}", fontsize=10)
    fig.text(0.5, 0.01, "medians in item order (clockwise from the top); area = Σ r_i·r_(i+1)·sin(360°/n), "
             "the paper's convention (2 × geometric polygon area)", ha="center", fontsize=7, color="grey")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return "Median Likert responses as radar charts with their areas (paper Fig. 6)"


def likert_boxplot(doc: dict, meta: dict, likert_counted: list[dict], path: Path) -> str:
    plt = _plt()
    import numpy as np

    effs = list(meta["effectors"])
    items = meta["items"]
    points = len(meta["scale_labels"])
    fig, ax = plt.subplots(figsize=(8.5, 4.6))
    width = 0.8 / max(len(effs), 1)
    handles = []
    for j, eff in enumerate(effs):
        data = []
        for key, _, _ in items:
            data.append([float(r["response"]) for r in likert_counted
                         if r["item"] == key and r["effector"] == eff and not r["skipped"] and r["response"] is not None])
        pos = np.arange(len(items)) - 0.4 + width * (j + 0.5)
        nonempty = [(p, d) for p, d in zip(pos, data) if d]
        if nonempty:
            bp = ax.boxplot([d for _, d in nonempty], positions=[p for p, _ in nonempty], widths=width * 0.85, patch_artist=True,
                            medianprops={"color": "black", "lw": 1.5}, flierprops={"markersize": 3})
            for b in bp["boxes"]:
                b.set_facecolor(_colour(eff))
                b.set_alpha(0.75)
            handles.append(bp["boxes"][0])
    ax.legend(handles, [_name(e) for e in effs][: len(handles)], loc="lower left", fontsize=8)
    tests = doc["likert"].get("tests", {})
    for k, (key, _, _) in enumerate(items):
        t = tests.get(key, {}).get("trials")
        if t and t.get("p") is not None:
            p = t["p"]
            ptxt = "p < 0.001" if p < 0.001 else f"p = {p:.3f}"
            ax.text(k, points + 0.35, f"{ptxt}\n(N = {t['n_pairs']} pairs)", ha="center", fontsize=7)
        elif t and str(t.get("note") or "").startswith("too few pairs"):
            ax.text(k, points + 0.35, f"too few pairs\n(N = {t['n_pairs']}): no test", ha="center", fontsize=7, color="grey")
    ax.set_xticks(range(len(items)), [label for _, label, _ in items])
    ax.set_ylim(0.5, points + 1.3)
    ax.set_yticks(range(1, points + 1), [f"{i} {name}" for i, name in enumerate(meta["scale_labels"], 1)], fontsize=7)
    ax.set_ylabel("Likert response (1-%d)" % points)
    ax.set_xlabel("Likert item (all counted trials)")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("Likert responses per item (paper Fig. 7, boxplot) — Wilcoxon signed-rank over paired trials\n"
                 f"{_subtitle(doc)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return "Box plots of the Likert responses per item and effector with Wilcoxon p (paper Fig. 7)"


def capacitance_traces(doc: dict, traces: list[dict], path: Path) -> str:
    plt = _plt()
    import numpy as np

    n = max(len(traces), 1)
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.3 * n), squeeze=False)
    for ax, tr in zip(axes[:, 0], traces):
        t = np.asarray(tr["t"], dtype=float)
        phases = tr["phase"]
        # shade phases as contiguous runs
        start = 0
        seen = set()
        for i in range(1, len(phases) + 1):
            if i == len(phases) or phases[i] != phases[start]:
                ph = phases[start]
                t0 = t[start]
                t1 = t[i] if i < len(phases) else t[-1]
                ax.axvspan(t0, t1, color=PHASE_COLORS.get(ph, "#eeeeee"), alpha=0.6, lw=0,
                           label=f"phase: {ph}" if ph not in seen else None)
                seen.add(ph)
                start = i
        cmap = plt.get_cmap("tab10")
        for k, (idx, vals) in enumerate(sorted(tr["norm"].items())):
            v = np.array([np.nan if x is None else x for x in vals], dtype=float)
            ax.plot(t, v, lw=1.0, color=cmap(k % 10), label=f"electrode {idx}")
        traj = tr.get("trajectory") or []
        for i in range(len(traj)):
            if i == 0 or traj[i] != traj[i - 1]:
                if i:
                    ax.axvline(t[i], color="black", ls="--", lw=0.8)
                ax.text(t[i], 1.22, f" #{traj[i]}", fontsize=7, va="center")
        ax.set_xlim(t[0], t[-1])
        ax.set_ylim(-0.1, 1.3)
        ax.set_ylabel("C_norm (normalized, 1)")
        ax.set_xlabel("trial time (s)")
        ax.set_title(f"{_name(tr['effector'])}: {tr['participant']} slot {tr['slot']} attempt {tr['attempt']} "
                     f"({LIMB_NAMES.get(tr['limb'], tr['limb'])}, {tr['status']})", fontsize=9)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7)
        ax.grid(alpha=0.3)
    if not traces:
        _no_data(axes[0, 0], "no trial with samples")
    fig.suptitle(f"Normalized capacitance during a trial (paper Fig. 3c-d, fig:cap) — {_subtitle(doc)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return "Normalized capacitance of every electrode over one SkinGrip and one baseline trial, phases shaded (paper Fig. 3c-d)"


def cleaning_images(doc: dict, meta: dict, examples: list[dict], root: Path, path: Path) -> str:
    """Paper Fig. 4b: per effector one trial's six images (views × before/after), masks outlined."""
    plt = _plt()
    import cv2
    import numpy as np

    views = list(meta["views"])
    rows = [(ex, phase) for ex in examples for phase in ("before", "after")]
    fig, axes = plt.subplots(max(len(rows), 1), len(views), figsize=(3.3 * len(views), 2.0 * max(len(rows), 1) + 0.6), squeeze=False)
    for r, (ex, phase) in enumerate(rows):
        for c, view in enumerate(views):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            im = ex["images"].get((view, phase))
            if im is None:
                _no_data(ax, "no image")
                continue
            img = cv2.imread(str(root / im["image"]), cv2.IMREAD_COLOR)
            if img is None:
                _no_data(ax, "image unreadable")
                continue
            mask = cv2.imread(str(root / im["mask"]), cv2.IMREAD_GRAYSCALE) if im.get("mask") else None
            if mask is not None:
                contours, _ = cv2.findContours((mask > 127).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                cv2.drawContours(img, contours, -1, (255, 0, 255), 2)
            ax.imshow(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            title = f"{view} {phase}"
            if phase == "after" and ex["cleaning"].get(view) is not None:
                title += f": {ex['cleaning'][view]:.1f} % cleaned ({ex['sources'][view]})"
            ax.set_title(title, fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{_name(ex['effector'])}\n{ex['participant']} slot {ex['slot']} ({ex['limb']})", fontsize=8)
    if not rows:
        _no_data(axes[0][0], "no trial with all six images")
    fig.suptitle(f"Before and after cleaning, three views, cream outlined (paper Fig. 4b, fig:setup) — {_subtitle(doc)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return "Before and after images of one trial per effector, top, side and bottom views, cream masks outlined (paper Fig. 4b)"


def _flow_box(ax, x, y, text, width=0.26, align="center"):
    """A CONSORT box centred at (x, y) in axes coordinates; returns the text artist."""
    import textwrap

    lines = []
    for line in text.split("\n"):
        lines += textwrap.wrap(line, width=int(width * 120), subsequent_indent="    " if line.startswith("  ") else "") or [""]
    return ax.text(x, y, "\n".join(lines), ha="center", va="center", multialignment=align, fontsize=8.5, transform=ax.transAxes,
                   bbox={"boxstyle": "square,pad=0.5", "facecolor": "white", "edgecolor": "black", "linewidth": 0.8})


def _flow_arrow(ax, xy_from, xy_to):
    ax.annotate("", xy=xy_to, xytext=xy_from, xycoords="axes fraction", textcoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "color": "black", "linewidth": 0.8, "shrinkA": 0, "shrinkB": 0})


def flow_figure(doc: dict, path: Path) -> str:
    """CONSORT 2010-style participant flow: enrolment, allocation to each effector order,
    follow-up (withdrawn with reasons; completed; in progress), analysis; the trials below."""
    plt = _plt()
    flow = doc["flow"]
    orders = list(flow["orders"].items()) or [("no participant enrolled", None)]
    n = len(orders)
    fig, ax = plt.subplots(figsize=(max(8.0, 3.6 * n + 1.5), 9.0))
    ax.axis("off")
    xs = [(i + 0.5) / n for i in range(n)]
    width = min(0.9 / n, 0.42)
    _flow_box(ax, 0.5, 0.93, f"Enrolled (n = {flow['enrolled']})\nof {flow['allocated_ids']} allocated IDs; "
                             f"not enrolled: {flow['not_enrolled']}", 0.5)
    for (label, o), x in zip(orders, xs):
        _flow_arrow(ax, (0.5, 0.89), (x, 0.81))
        if o is None:
            _flow_box(ax, x, 0.77, label, width)
            continue
        order = ORDER_NAME_SEP.join(_name(e) for e in o["order"])
        _flow_box(ax, x, 0.77, f"Allocated to {order}\n(n = {o['allocated']})", width)
        reasons = "".join(f"\n  – {k if len(k) <= 40 else k[:39] + '…'} ({v})" for k, v in list(o["withdrawal_reasons"].items())[:3])
        more = len(o["withdrawal_reasons"]) - 3
        deleted = f", {o['data_deleted']} with their data deleted" if o["data_deleted"] else ""
        _flow_arrow(ax, (x, 0.73), (x, 0.61))
        _flow_box(ax, x, 0.50, f"Withdrawn (n = {o['withdrawn']}{deleted})" + reasons + (f"\n  ... {more} more reasons" if more > 0 else "")
                  + f"\nCompleted every slot (n = {o['completed']})\nIn progress (n = {o['in_progress']})", width, "left")
        _flow_arrow(ax, (x, 0.39), (x, 0.27))
        _flow_box(ax, x, 0.23, f"Analysed (n = {o['analysed']})\nwithdrawn participants left out", width)
    for y, stage in ((0.93, "Enrolment"), (0.77, "Allocation"), (0.50, "Follow-up"), (0.23, "Analysis")):
        ax.text(0.0, y, stage, transform=ax.transAxes, fontsize=9, fontweight="bold", va="center", rotation=90, color="#335")
    tr = flow["trials"]
    stops = ", ".join(f"{k} {v}" for k, v in tr["stopped_by_kind"].items()) or "none"
    deleted = (f"; {tr['deleted_with_withdrawn_data']} deleted with withdrawn participants' data"
               if tr["deleted_with_withdrawn_data"] else "")
    _flow_box(ax, 0.5, 0.06, f"Trial attempts: {tr['attempts']} — completed {tr['completed']}, aborted {tr['aborted']}, "
                             f"interrupted {tr['interrupted']}{deleted}\nstopped early, by kind: {stops}", 0.9)
    title = "Participant flow (CONSORT 2010 style)"
    ax.set_title(f"{title}\n{_subtitle(doc)}", fontsize=11)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return title


def render_all(doc: dict, meta: dict, likert_counted: list[dict], traces: list[dict], outdir: Path, *,
               examples: list[dict] | None = None, root: Path | None = None) -> list[dict]:
    """Draw every figure into ``outdir``; returns [{"file", "title"}] in order. ``examples``
    (trials with images, files under ``root``) add the before/after figure."""
    outdir.mkdir(parents=True, exist_ok=True)
    made = []

    def add(name, fn, *args):
        title = fn(*args, outdir / name)
        made.append({"file": f"figures/{name}", "title": title})

    add("cleaning_by_view.png", cleaning_by_view, doc, meta)
    add("cleaning_vs_diameter.png", lambda d, m, p: cleaning_vs(d, m, p, "diameter"), doc, meta)
    add("cleaning_vs_length.png", lambda d, m, p: cleaning_vs(d, m, p, "length"), doc, meta)
    add("likert_radar.png", likert_radar, doc, meta)
    add("likert_boxplot.png", likert_boxplot, doc, meta, likert_counted)
    add("capacitance_traces.png", capacitance_traces, doc, traces)
    if doc.get("flow"):
        add("flow.png", flow_figure, doc)
    if examples:
        add("cleaning_images.png", cleaning_images, doc, meta, examples, root)
    return made


FIGURE_FILES = ("cleaning_by_view.png", "cleaning_vs_diameter.png", "cleaning_vs_length.png",
                "likert_radar.png", "likert_boxplot.png", "capacitance_traces.png", "flow.png")
