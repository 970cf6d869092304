"""The paper's statistics (Section V) as plain functions over plain rows (dicts of the exported
tables). Nothing here reads the database, writes files or prints.

Which trials count (``analysis_keys``)
    Per (participant, slot) one *completed* attempt: the one the operator chose (recorded as a
    deviation with its reason), else the first completed attempt that has its Likert answers,
    else the first completed. A repeat never silently replaces an answered attempt. Aborted,
    interrupted and running attempts never count. Sim and emulated attempts are rehearsal, and so are
    hardware attempts whose devices were emulated (the emulated bench: trials.emulated): in a ``hardware`` study they
    are left out of every statistic; in a sim or emulated study everything is rehearsal, so it is
    used and the summary says "rehearsal data".

Likert tests (``likert_tests``), both as the paper ran it and per participant:
    * ``trials`` (the paper's N = 48): the k-th SkinGrip trial of a participant and limb is paired
      with the k-th baseline trial of the same participant and limb (repetition k matched).
      A pair where either answer was skipped (or is missing) is dropped.
    * ``participants`` (N = 12, the independent unit): each participant's median per effector
      over all their counted, non-skipped answers to the item; a participant lacking either
      effector is dropped.
    Each runs ``scipy.stats.wilcoxon(skingrip, baseline, zero_method="wilcox", method="auto")``
    and reports W (the statistic scipy returns: min(R+, R-) two-sided), R+ and R-, the number of
    pairs used and of non-zero differences, the zero handling, the method scipy's "auto"
    resolved to (verified by recomputing p with that method explicitly), p, and the matched-pairs
    rank-biserial correlation r = (R+ - R-) / (R+ + R-) (positive: SkinGrip rated higher).

Radar-chart areas (``radar_area``)
    The paper's areas (Fig. 6: 156, 120, 162.5, 99 units²) are reproduced by
    ``sum_i r_i * r_(i+1) * sin(2*pi/n)`` over the n median responses taken cyclically — which for
    its 4 items is just ``sum r_i r_(i+1)``, twice the polygon's geometric area
    (``0.5 * sin(2*pi/n) * sum r_i r_(i+1)``). E.g. SkinGrip arm medians 7, 6.5, 6, 5.5 give
    7*6.5 + 6.5*6 + 6*5.5 + 5.5*7 = 156. Both conventions are reported.
"""

from __future__ import annotations

import math
import warnings
from collections import defaultdict
from typing import Any

import numpy as np

from skingrip_cli.rigs import REHEARSAL_RIGS

X_EFFECTOR, Y_EFFECTOR = "skingrip", "baseline"
"""The Wilcoxon tests compare x = SkinGrip against y = baseline: differences d = x - y."""


def is_rehearsal(rig: str | None, emulated: str | None = None) -> bool:
    """Rehearsal data: a sim or emulated rig's, or a hardware rig's whose devices were emulated
    (``emulated``: what showed it, e.g. the emulated bench's fleet directory; empty or None: real)."""
    return rig in REHEARSAL_RIGS or bool(emulated)


def counts_for_statistics(trial: dict, study_rig: str) -> bool:
    """Whether an attempt's rig (and its devices) lets it into the statistics of a study on ``study_rig``."""
    if not is_rehearsal(study_rig):
        return not is_rehearsal(trial.get("rig"), trial.get("emulated"))
    return True


COUNTED_RULE = ("per slot, the operator's choice (a deviation with its reason) if any, else the first completed attempt "
                "with Likert answers, else the first completed attempt")


def counted_attempts(trials: list[dict], study_rig: str) -> dict[tuple[str, int, int], str]:
    """{(participant, slot, attempt): why} of the attempt each slot contributes: the one the
    operator chose (``chosen``), else its first completed attempt with Likert answers
    (``answered``), else its first completed attempt; among the attempts whose rig counts (see
    module docstring); a withdrawn participant's attempts never count (trials.participant_withdrawn).
    Rows without ``answered``/``chosen`` count as neither."""
    by_slot: dict[tuple[str, int], list[dict]] = {}
    for t in trials:
        if t.get("status") == "completed" and not t.get("participant_withdrawn") and counts_for_statistics(t, study_rig):
            by_slot.setdefault((t["participant"], int(t["slot"])), []).append(t)
    out = {}
    for (pid, slot), ts in by_slot.items():
        ts.sort(key=lambda t: int(t["attempt"]))
        chosen = [t for t in ts if t.get("chosen")]
        answered = [t for t in ts if t.get("answered")]
        pick, why = ((chosen[0], "operator's choice") if chosen else (answered[0], "first completed with answers") if answered
                     else (ts[0], "first completed"))
        out[(pid, slot, int(pick["attempt"]))] = why
    return out


def analysis_keys(trials: list[dict], study_rig: str) -> set[tuple[str, int, int]]:
    """(participant, slot, attempt) of the attempt each slot contributes (``counted_attempts``)."""
    return set(counted_attempts(trials, study_rig))


def _clean(values) -> list[float]:
    return [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]


def mean_sd(values) -> dict:
    v = _clean(values)
    if not v:
        return {"n": 0, "mean": None, "sd": None}
    return {"n": len(v), "mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)) if len(v) > 1 else None}


def median_iqr(values) -> dict:
    """Median, quartiles (numpy's linear interpolation) and IQR of the non-missing values."""
    v = _clean(values)
    if not v:
        return {"n": 0, "median": None, "q1": None, "q3": None, "iqr": None}
    q1, med, q3 = (float(x) for x in np.percentile(v, [25, 50, 75]))
    return {"n": len(v), "median": med, "q1": q1, "q3": q3, "iqr": q3 - q1}


def linear_fit(x, y) -> dict:
    """Least-squares line y = slope * x + intercept, with r²."""
    pts = [(float(a), float(b)) for a, b in zip(x, y) if a is not None and b is not None]
    if len(pts) < 2 or len({a for a, _ in pts}) < 2:
        return {"n": len(pts), "slope": None, "intercept": None, "r2": None}
    xa = np.array([a for a, _ in pts])
    ya = np.array([b for _, b in pts])
    slope, intercept = np.polyfit(xa, ya, 1)
    resid = ya - (slope * xa + intercept)
    ss_tot = float(np.sum((ya - ya.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else None
    return {"n": len(pts), "slope": float(slope), "intercept": float(intercept), "r2": r2}


def radar_area(values) -> dict:
    """Area of a radar chart whose n axes are equally spaced, from its n radii (see module doc)."""
    r = [float(v) for v in values]
    n = len(r)
    if n < 3 or any(v is None for v in values):
        return {"paper_units2": None, "geometric_units2": None}
    s = sum(r[i] * r[(i + 1) % n] for i in range(n))
    k = math.sin(2 * math.pi / n)
    return {"paper_units2": s * k, "geometric_units2": 0.5 * s * k}


# ---------------------------------------------------------------- Wilcoxon signed-rank


ZERO_HANDLING = {
    "wilcox": "zero differences (equal answers for both effectors) are dropped before ranking (Wilcoxon's method)",
    "pratt": "zero differences are ranked, then their ranks dropped (Pratt)",
    "zsplit": "zero differences are ranked and their ranks split between R+ and R-",
}


def auto_method(d, zero_method: str = "wilcox") -> str:
    """What scipy.stats.wilcoxon(method="auto") uses for differences ``d`` (scipy >= 1.15):
    asymptotic when len(d) > 50; else exact when there are no ties and no zeros; else an
    exhaustive permutation test when len(d) <= 13; else asymptotic."""
    d = np.asarray(d, dtype=float)
    n = len(d)
    if n > 50:
        return "asymptotic"
    nz = np.abs(d[d != 0]) if zero_method == "wilcox" else np.abs(d)
    ties = len(np.unique(nz)) < len(nz)
    if not ties and not np.any(d == 0):
        return "exact"
    if n <= 13:
        return "permutation"
    return "asymptotic"


def _scipy_method(name: str):
    from scipy import stats

    return stats.PermutationMethod() if name == "permutation" else name


def signed_rank_sums(d, zero_method: str = "wilcox") -> tuple[float, float]:
    """(R+, R-): sums of the ranks of |d| for positive and negative differences."""
    from scipy.stats import rankdata

    d = np.asarray(d, dtype=float)
    if zero_method == "wilcox":
        d = d[d != 0]
    if len(d) == 0:
        return 0.0, 0.0
    r = rankdata(np.abs(d))
    r_plus = float(r[d > 0].sum())
    r_minus = float(r[d < 0].sum())
    if zero_method == "zsplit":
        z = float(r[d == 0].sum()) / 2
        r_plus += z
        r_minus += z
    return r_plus, r_minus


def wilcoxon_signed_rank(x, y, *, zero_method: str = "wilcox") -> dict:
    """Wilcoxon signed-rank test of paired x (SkinGrip) and y (baseline), two-sided, as
    ``scipy.stats.wilcoxon(x, y, zero_method=zero_method, method="auto")``; see module doc."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    d = x - y
    n = len(d)
    n_zero = int(np.sum(d == 0))
    out: dict[str, Any] = {
        "n_pairs": n,
        "n_nonzero": n - n_zero,
        "n_zero": n_zero,
        "zero_method": zero_method,
        "zero_handling": ZERO_HANDLING[zero_method],
        "correction": False,
        "alternative": "two-sided",
        "method_requested": "auto",
        "method": None,
        "method_verified": None,
        "W": None,
        "r_plus": None,
        "r_minus": None,
        "z": None,
        "p": None,
        "effect_size": {"name": "matched-pairs rank-biserial correlation", "r": None,
                        "direction": f"positive: {X_EFFECTOR} rated higher than {Y_EFFECTOR}"},
        "median_x": float(np.median(x)) if n else None,
        "median_y": float(np.median(y)) if n else None,
        "median_difference": float(np.median(d)) if n else None,
        "note": None,
    }
    if n == 0:
        out["note"] = "no pairs"
        return out
    r_plus, r_minus = signed_rank_sums(d, zero_method)
    out["r_plus"], out["r_minus"] = r_plus, r_minus
    if (zero_method == "wilcox" and n_zero == n) or r_plus + r_minus == 0:
        out["note"] = "every difference is zero: the test is undefined"
        return out
    out["effect_size"]["r"] = (r_plus - r_minus) / (r_plus + r_minus)
    predicted = auto_method(d, zero_method)
    kw = dict(zero_method=zero_method, correction=False, alternative="two-sided")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if predicted == "permutation":
            # What method="auto" does here: an exhaustive permutation test over the 2^n sign
            # flips of d with the statistic R+. scipy runs it unvectorized (~0.5 s per call);
            # the same scipy permutation_test with a vectorized R+ gives the identical p.
            res = stats.wilcoxon(x, y, method="asymptotic", **kw)  # W does not depend on the method
            out["W"] = float(res.statistic)
            out["p"] = permutation_p(d, zero_method)
            out["method"] = "permutation"
            out["method_verified"] = ("p from scipy.stats.permutation_test over all sign flips (vectorized R+), "
                                      "as wilcoxon(method='auto') computes it")
        else:
            res = stats.wilcoxon(x, y, method="auto", **kw)
            out["W"] = float(res.statistic)
            out["p"] = float(res.pvalue)
            check = stats.wilcoxon(x, y, method=predicted, **kw)
            same = bool(np.isclose(float(check.pvalue), out["p"], rtol=1e-9, atol=0))
            out["method"] = predicted if same else "auto (unresolved)"
            out["method_verified"] = f"p recomputed with method={predicted!r}: " + ("identical" if same else "different")
            if predicted == "asymptotic":
                out["z"] = float(getattr(check, "zstatistic", float("nan")))
    out["method_description"] = METHODS.get(out["method"], "")
    return out


METHODS = {
    "exact": "exact null distribution of the signed-rank statistic (no ties, no zeros, n <= 50)",
    "asymptotic": "normal approximation with tie correction (approx; n > 50, or ties/zeros with n > 13)",
    "permutation": "exact permutation distribution over all 2^n sign flips (ties or zeros, n <= 13)",
}


def permutation_p(d, zero_method: str = "wilcox") -> float:
    """Two-sided p of the exhaustive sign-flip permutation test with statistic R+, via
    scipy.stats.permutation_test (vectorized), equal to wilcoxon(method='auto') for n <= 13."""
    from scipy import stats
    from scipy.stats import rankdata

    d = np.asarray(d, dtype=float)
    nz = d != 0 if zero_method == "wilcox" else np.ones(len(d), dtype=bool)
    ranks = np.zeros(len(d))
    ranks[nz] = rankdata(np.abs(d[nz]))

    def r_plus(dd, axis=-1):
        return np.sum((dd > 0) * ranks, axis=axis)

    res = stats.permutation_test((d,), r_plus, permutation_type="samples", vectorized=True, alternative="two-sided", n_resamples=9999)
    return float(res.pvalue)


# ---------------------------------------------------------------- Likert selection and pairing


def likert_responses(likert: list[dict], keys: set, item: str) -> list[dict]:
    """The counted rows of one item (see ``analysis_keys``), skips included."""
    return [r for r in likert if r["item"] == item and (r["participant"], int(r["slot"]), int(r["attempt"])) in keys]


def response_value(r: dict) -> float | None:
    if r.get("skipped") in (True, 1, "1", "true") or r.get("response") in (None, ""):
        return None
    return float(r["response"])


def paired_trials(likert: list[dict], keys: set, item: str) -> dict:
    """Pairs (the paper's N = 48): per (participant, limb, repetition), the SkinGrip answer and the
    baseline answer. Pairs with a skipped or missing answer are dropped and counted."""
    cells: dict[tuple, dict[str, float | None]] = defaultdict(dict)
    for r in likert_responses(likert, keys, item):
        cells[(r["participant"], r["limb"], int(r["repetition"]))][r["effector"]] = response_value(r)
    pairs, dropped = [], []
    for k in sorted(cells):
        c = cells[k]
        if X_EFFECTOR in c and Y_EFFECTOR in c and c[X_EFFECTOR] is not None and c[Y_EFFECTOR] is not None:
            pairs.append((k, c[X_EFFECTOR], c[Y_EFFECTOR]))
        else:
            dropped.append(k)
    return {"pairs": pairs, "dropped": dropped}


def participant_medians(likert: list[dict], keys: set, item: str) -> dict:
    """Per participant (N = 12): the median of their non-skipped counted answers per effector."""
    vals: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in likert_responses(likert, keys, item):
        v = response_value(r)
        vals[r["participant"]][r["effector"]]  # record that the participant has rows
        if v is not None:
            vals[r["participant"]][r["effector"]].append(v)
    pairs, dropped = [], []
    for pid in sorted(vals):
        e = vals[pid]
        if e.get(X_EFFECTOR) and e.get(Y_EFFECTOR):
            pairs.append((pid, float(np.median(e[X_EFFECTOR])), float(np.median(e[Y_EFFECTOR]))))
        else:
            dropped.append(pid)
    return {"pairs": pairs, "dropped": dropped}


MIN_PAIRS = 6
"""Below this many pairs no signed-rank test is run: with N <= 5 no two-sided p can fall below
0.05 (the smallest exact p is 2 / 2^N), so a p would only mislead; the summary and the figure
say "too few pairs" instead."""


def paired_test(x, y) -> dict:
    """:func:`wilcoxon_signed_rank`, run only with at least MIN_PAIRS pairs; below that the
    medians and counts are reported with W and p empty and the note "too few pairs"."""
    t = wilcoxon_signed_rank(x, y)
    if t["n_pairs"] < MIN_PAIRS:
        t.update(W=None, p=None, z=None, method=None, method_verified=None, r_plus=None, r_minus=None,
                 note=f"too few pairs (N = {t['n_pairs']}, fewer than {MIN_PAIRS}): no test run")
        t["effect_size"]["r"] = None
    return t


def likert_tests(likert: list[dict], keys: set, items: list[str]) -> dict:
    """{item: {"trials": test, "participants": test}} (see module doc)."""
    out = {}
    for item in items:
        pt = paired_trials(likert, keys, item)
        pm = participant_medians(likert, keys, item)
        t = paired_test([p[1] for p in pt["pairs"]], [p[2] for p in pt["pairs"]])
        t["unit"] = "trial pairs (participant, limb, repetition)"
        t["dropped_pairs"] = [list(k) for k in pt["dropped"]]
        m = paired_test([p[1] for p in pm["pairs"]], [p[2] for p in pm["pairs"]])
        m["unit"] = "participants (median over each participant's trials per effector)"
        m["dropped_participants"] = pm["dropped"]
        out[item] = {"trials": t, "participants": m}
    return out
