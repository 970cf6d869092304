"""The summary statistics, recomputed independently from the EXPORTED tables with scipy."""

from __future__ import annotations

import json
import math
from collections import defaultdict

import numpy as np
import pytest
from scipy import stats

from helpers_fakestudy import make_fake_study, read_csv, shared_export
from skingrip_cli.analysis import statistics as S
from skingrip_cli.export import export_study
from skingrip_cli.study.study import open_study

ITEMS = ["safety", "comfort", "cleaning_area", "reasonable_time"]


@pytest.fixture(scope="module")
def shared():
    fake, out = shared_export(plots=True)
    summary = json.loads((out / "summary" / "summary.json").read_text())
    return fake, out, summary


def counted_keys_from_trials(trials, study_rig, out):
    """The selection rule, written again here from the export: per slot, among its completed
    attempts (hardware only in a hardware study), the operator's latest choice (deviations of kind
    counted_attempt), else the first with a Likert answer, else the first."""
    key = lambda r: (r["participant"], int(r["slot"]), int(r["attempt"]))  # noqa: E731
    answered = {key(r) for r in read_csv(out / "likert.csv") if r["skipped"] == "false"}
    chosen = {}
    for d in read_csv(out / "deviations.csv"):
        if d["kind"] == "counted_attempt":
            chosen[(d["participant"], int(d["slot"]))] = int(d["attempt"])
    slots = defaultdict(list)
    for t in trials:
        if t["status"] == "completed" and not (study_rig == "hardware" and t["rig"] != "hardware"):
            slots[(t["participant"], int(t["slot"]))].append(int(t["attempt"]))
    keys = set()
    for (p, s), attempts in slots.items():
        attempts.sort()
        with_answers = [a for a in attempts if (p, s, a) in answered]
        pick = chosen.get((p, s)) if chosen.get((p, s)) in attempts else (with_answers or attempts)[0]
        keys.add((p, s, pick))
    return keys


def recompute_tests(out, study_rig):
    trials = read_csv(out / "trials.csv")
    likert = read_csv(out / "likert.csv")
    keys = counted_keys_from_trials(trials, study_rig, out)
    res = {}
    for item in ITEMS:
        cells = defaultdict(dict)
        per_p = defaultdict(lambda: defaultdict(list))
        for r in likert:
            if r["item"] != item or (r["participant"], int(r["slot"]), int(r["attempt"])) not in keys:
                continue
            v = None if r["skipped"] == "true" else int(r["response"])
            cells[(r["participant"], r["limb"], int(r["repetition"]))][r["effector"]] = v
            if v is not None:
                per_p[r["participant"]][r["effector"]].append(v)
        pairs = [(c["skingrip"], c["baseline"]) for k, c in sorted(cells.items())
                 if c.get("skingrip") is not None and c.get("baseline") is not None]
        med = [(np.median(e["skingrip"]), np.median(e["baseline"])) for p, e in sorted(per_p.items()) if e["skingrip"] and e["baseline"]]
        res[item] = {}
        for unit, pr in (("trials", pairs), ("participants", med)):
            x = np.array([a for a, _ in pr], dtype=float)
            y = np.array([b for _, b in pr], dtype=float)
            w = stats.wilcoxon(x, y, zero_method="wilcox", method="auto")  # exactly as scipy chooses
            d = x - y
            d = d[d != 0]
            r = stats.rankdata(np.abs(d))
            rp, rm = r[d > 0].sum(), r[d < 0].sum()
            res[item][unit] = {"n": len(pr), "nonzero": len(d), "W": float(w.statistic), "p": float(w.pvalue), "r": (rp - rm) / (rp + rm)}
    return res


def test_every_wilcoxon_result_recomputed_from_the_exported_likert_table(shared):
    fake, out, summary = shared
    want = recompute_tests(out, "sim")
    tests = summary["likert"]["tests"]
    assert set(tests) == set(ITEMS)
    for item in ITEMS:
        for unit in ("trials", "participants"):
            got, exp = tests[item][unit], want[item][unit]
            assert got["n_pairs"] == exp["n"], (item, unit)
            assert got["n_nonzero"] == exp["nonzero"]
            assert got["W"] == exp["W"], (item, unit)
            assert math.isclose(got["p"], exp["p"], rel_tol=1e-12), (item, unit, got["p"], exp["p"])
            assert math.isclose(got["effect_size"]["r"], exp["r"], rel_tol=1e-12)
            assert got["zero_method"] == "wilcox" and got["method_requested"] == "auto"
            assert min(got["r_plus"], got["r_minus"]) == got["W"]
    # the paper's N = 48 (minus the pair with a skip), and N = 12
    assert [tests[i]["trials"]["n_pairs"] for i in ITEMS] == [48, 47, 48, 47]
    assert [tests[i]["participants"]["n_pairs"] for i in ITEMS] == [12, 12, 12, 12]
    # with Likert ties: asymptotic for 48 pairs, the exhaustive permutation test for 12
    assert {tests[i]["trials"]["method"] for i in ITEMS} == {"asymptotic"}
    assert {tests[i]["participants"]["method"] for i in ITEMS} == {"permutation"}
    assert tests["cleaning_area"]["trials"]["p"] < 0.001 and tests["cleaning_area"]["trials"]["effect_size"]["r"] > 0.9


def test_skipped_answers_drop_their_pair(shared):
    fake, out, summary = shared
    t = summary["likert"]["tests"]
    (dropped,) = t["comfort"]["trials"]["dropped_pairs"]  # P03's slot 2 comfort answer was skipped
    likert = read_csv(out / "likert.csv")
    skipped = next(r for r in likert if r["participant"] == "P03" and r["slot"] == "2" and r["item"] == "comfort")
    assert dropped == ["P03", skipped["limb"], int(skipped["repetition"])]
    assert t["reasonable_time"]["trials"]["dropped_pairs"][0][0] == "P07" and t["safety"]["trials"]["dropped_pairs"] == []
    assert summary["likert"]["skips_counted"] == 2
    # aborted/interrupted attempts and the superseded completed attempt are not counted:
    # 96 counted slots x 4 items, 2 of them skipped
    assert summary["likert"]["answers_counted"] == 96 * 4 - 2
    assert summary["selection"]["slots_counted"] == 96
    assert summary["selection"]["attempts_by_status"] == {"aborted": 2, "completed": 97, "interrupted": 1}


def test_likert_descriptives_recomputed(shared):
    fake, out, summary = shared
    keys = counted_keys_from_trials(read_csv(out / "trials.csv"), "sim", out)
    likert = [r for r in read_csv(out / "likert.csv")
              if (r["participant"], int(r["slot"]), int(r["attempt"])) in keys and r["skipped"] == "false"]
    for item in ITEMS:
        for eff in ("skingrip", "baseline"):
            for limb in ("arm", "leg", "all"):
                v = [int(r["response"]) for r in likert if r["item"] == item and r["effector"] == eff and limb in ("all", r["limb"])]
                d = summary["likert"]["descriptives"][item][eff][limb]
                q1, med, q3 = np.percentile(v, [25, 50, 75])
                assert (d["n"], d["median"], d["q1"], d["q3"], d["iqr"]) == (len(v), med, q1, q3, q3 - q1)
    # radar areas from those medians (paper convention)
    for eff in ("skingrip", "baseline"):
        for limb in ("arm", "leg"):
            m = [summary["likert"]["descriptives"][i][eff][limb]["median"] for i in ITEMS]
            a = summary["radar"]["areas"][eff][limb]
            assert a["medians"] == m
            assert math.isclose(a["paper_units2"], sum(m[i] * m[(i + 1) % 4] for i in range(4)))
            assert math.isclose(a["geometric_units2"], a["paper_units2"] / 2)


def test_cleaning_means_recomputed(shared):
    fake, out, summary = shared
    trials = read_csv(out / "trials.csv")
    keys = counted_keys_from_trials(trials, "sim", out)
    counted = [t for t in trials if (t["participant"], int(t["slot"]), int(t["attempt"])) in keys]
    for eff in ("skingrip", "baseline"):
        for limb in ("arm", "leg"):
            rows = [t for t in counted if t["effector"] == eff and t["limb"] == limb]
            for v in ("top", "side", "bottom"):
                vals = [float(t[f"cleaning_{v}"]) for t in rows if t[f"cleaning_{v}"] != ""]
                cell = summary["cleaning"]["by_view"][eff][limb][v]
                assert cell["n"] == len(vals) and math.isclose(cell["mean"], np.mean(vals))
                assert math.isclose(cell["sd"], np.std(vals, ddof=1))
            allv = [float(t["cleaning_mean"]) for t in rows if t["cleaning_complete"] == "true"]
            assert math.isclose(summary["cleaning"]["by_view"][eff][limb]["all_views"]["mean"], np.mean(allv))
            assert summary["cleaning"]["by_view"][eff][limb]["incomplete_trials"] == sum(
                1 for t in rows if t["status"] == "completed" and t["cleaning_complete"] == "false")
    bv = summary["cleaning"]["by_view"]
    assert bv["skingrip"]["arm"]["bottom"]["mean"] > bv["baseline"]["arm"]["bottom"]["mean"] + 30
    assert summary["cleaning"]["sources_used"]["typed"] >= 8 and summary["cleaning"]["sources_used"]["simulator"] > 80
    # least-squares fits against the exported participant table
    parts = {p["participant"]: p for p in read_csv(out / "participants.csv")}
    pts = summary["cleaning"]["per_participant"]["baseline"]["arm"]
    x = [float(parts[p["participant"]]["arm_diameter_mean_cm"]) for p in pts]
    y = [p["cleaning_mean"] for p in pts]
    slope, intercept = np.polyfit(x, y, 1)
    fit = summary["cleaning"]["fits"]["diameter"]["baseline"]["arm"]
    assert math.isclose(fit["slope"], slope) and math.isclose(fit["intercept"], intercept) and fit["slope"] < 0


def test_preference_counts(shared):
    fake, out, summary = shared
    p = summary["preferences"]
    assert p["n_answered"] == 12 and p["preferred"] == {"skingrip": 12, "baseline": 0}
    assert (p["reasons"]["larger_area"]["n"], p["reasons"]["more_comfortable"]["n"], p["reasons"]["safer"]["n"]) == (12, 7, 5)
    assert p["free_text"] == [{"participant": "P03", "preferred": "skingrip", "text": "the fingers hugged my arm"}]


def test_sim_study_is_labelled_rehearsal(shared):
    fake, out, summary = shared
    assert summary["rehearsal"] is True and summary["data"].startswith("rehearsal data")
    assert "**Rehearsal data**" in (out / "summary" / "summary.md").read_text()


def test_hardware_study_leaves_rehearsal_attempts_out(tmp_path):
    reh = {("P01", 1), ("P02", 2), ("P03", 5), ("P04", 6)}
    fake = make_fake_study(tmp_path / "hw", rig="hardware", ticks=8, rehearsal_slots=reh)
    with open_study(fake.root) as s:
        export_study(s, tmp_path / "exp", "csv", False)
    out = tmp_path / "exp"
    summary = json.loads((out / "summary" / "summary.json").read_text())
    assert summary["rehearsal"] is False and summary["data"].startswith("study data")
    assert summary["selection"]["rehearsal_attempts_excluded"] == 4
    trials = read_csv(out / "trials.csv")
    sims = [t for t in trials if t["rig"] == "sim"]
    assert len(sims) == 4 and all(t["rehearsal"] == "true" and t["counted"] == "false" for t in sims)
    assert all(t["rehearsal"] == "false" for t in trials if t["rig"] == "hardware")
    want = recompute_tests(out, "hardware")
    for item in ITEMS:
        for unit in ("trials", "participants"):
            got = summary["likert"]["tests"][item][unit]
            assert got["W"] == want[item][unit]["W"] and math.isclose(got["p"], want[item][unit]["p"], rel_tol=1e-12)
    # had the (latest) sim attempts been counted, SkinGrip safety would have collapsed to 1 there
    assert summary["likert"]["descriptives"]["safety"]["skingrip"]["all"]["median"] >= 6
    assert summary["cleaning"]["by_view"]["skingrip"]["arm"]["top"]["mean"] > 80
    assert "Study data (hardware rig). 4 rehearsal attempts" in (out / "summary" / "summary.md").read_text()


# ---------------------------------------------------------------- the pure functions


def test_radar_area_convention_reproduces_the_paper():
    # Fig. 6: SkinGrip arm 156 units² with medians safety 7, comfort 6.5, cleaning area 6, reasonable time 5.5
    assert S.radar_area([7, 6.5, 6, 5.5])["paper_units2"] == pytest.approx(156)
    assert S.radar_area([7, 7, 6, 5.5])["paper_units2"] == pytest.approx(162.5)
    assert S.radar_area([6, 6, 4, 6])["paper_units2"] == pytest.approx(120)
    assert S.radar_area([6, 6, 3, 5])["paper_units2"] == pytest.approx(99)
    # the geometric polygon area is half of it; a regular polygon of radius 1 has area n/2 sin(2pi/n)
    assert S.radar_area([1, 1, 1, 1])["geometric_units2"] == pytest.approx(2.0)
    assert S.radar_area([1] * 6)["geometric_units2"] == pytest.approx(3 * math.sin(math.pi / 3))


@pytest.mark.parametrize(
    "d, method",
    [
        ([1, -2, 3, 4, -5, 6, 7, 8, 9, 10], "exact"),
        ([1, 1, 2, 3, -1, 2, 2, 1, 3, 1], "permutation"),
        ([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11], "permutation"),
        ([1, 2] * 15, "asymptotic"),
        (list(range(1, 61)), "asymptotic"),
        (list(range(1, 41)), "exact"),
    ],
)
def test_auto_method_is_what_scipy_does(d, method):
    d = np.array(d, dtype=float)
    y = np.zeros_like(d)
    assert S.auto_method(d) == method
    res = S.wilcoxon_signed_rank(d, y)
    ref = stats.wilcoxon(d, y, method="auto")
    assert res["method"] == method and res["W"] == float(ref.statistic)
    assert math.isclose(res["p"], float(ref.pvalue), rel_tol=1e-12)


def test_permutation_p_equals_scipy_auto_on_likert_like_data():
    rng = np.random.default_rng(3)
    for _ in range(2):
        x = rng.integers(3, 8, 12).astype(float)
        y = rng.integers(1, 7, 12).astype(float)
        if np.all(x == y):
            continue
        assert math.isclose(S.wilcoxon_signed_rank(x, y)["p"], stats.wilcoxon(x, y, method="auto").pvalue, rel_tol=1e-12)


def test_rank_biserial_and_degenerate_cases():
    r = S.wilcoxon_signed_rank([5, 6, 7, 4], [3, 3, 3, 5])  # d = 2, 3, 4, -1: ranks 2, 3, 4, 1
    assert (r["r_plus"], r["r_minus"], r["W"]) == (9.0, 1.0, 1.0)
    assert r["effect_size"]["r"] == pytest.approx(0.8)
    z = S.wilcoxon_signed_rank([5, 5], [5, 5])
    assert z["p"] is None and z["W"] is None and "zero" in z["note"] and z["n_zero"] == 2
    e = S.wilcoxon_signed_rank([], [])
    assert e["n_pairs"] == 0 and e["p"] is None


def test_analysis_keys_rule():
    trials = [
        {"participant": "P01", "slot": 1, "attempt": 1, "status": "completed", "rig": "hardware"},
        {"participant": "P01", "slot": 1, "attempt": 2, "status": "completed", "rig": "hardware"},
        {"participant": "P01", "slot": 1, "attempt": 3, "status": "aborted", "rig": "hardware"},
        {"participant": "P01", "slot": 2, "attempt": 1, "status": "completed", "rig": "hardware"},
        {"participant": "P01", "slot": 2, "attempt": 2, "status": "completed", "rig": "emulated"},
        {"participant": "P01", "slot": 3, "attempt": 1, "status": "interrupted", "rig": "hardware"},
    ]
    # no answers known: the first completed attempt of each slot (hardware only in a hardware study)
    assert S.analysis_keys(trials, "hardware") == {("P01", 1, 1), ("P01", 2, 1)}
    assert S.analysis_keys(trials, "sim") == {("P01", 1, 1), ("P01", 2, 1)}
    trials[1]["answered"] = True  # only the repeat has its answers: it counts
    assert S.analysis_keys(trials, "hardware") == {("P01", 1, 2), ("P01", 2, 1)}
    trials[0]["answered"] = True  # both answered: the first again
    assert S.analysis_keys(trials, "hardware") == {("P01", 1, 1), ("P01", 2, 1)}
    trials[4]["chosen"] = True  # the operator chose an emulated attempt: counts on a sim study only
    assert S.analysis_keys(trials, "sim") == {("P01", 1, 1), ("P01", 2, 2)}
    assert S.analysis_keys(trials, "hardware") == {("P01", 1, 1), ("P01", 2, 1)}


def test_empty_study_exports_a_summary(tmp_path):
    fake = make_fake_study(tmp_path / "e", n_participants=1, ticks=5, slots_run=0, preferences=False)
    with open_study(fake.root) as s:
        r = export_study(s, tmp_path / "exp", "csv", False)
    assert r.tables["trials"] == 0
    summ = json.loads((tmp_path / "exp" / "summary" / "summary.json").read_text())
    assert summ["likert"]["tests"]["safety"]["trials"]["n_pairs"] == 0
    assert summ["cleaning"]["by_view"]["skingrip"]["arm"]["top"]["mean"] is None


def test_too_few_pairs_run_no_test_and_say_so():
    few = S.paired_test([7, 6, 7, 7, 6], [5, 5, 6, 4, 5])
    assert few["p"] is None and few["W"] is None and few["effect_size"]["r"] is None
    assert few["note"] == "too few pairs (N = 5, fewer than 6): no test run" and few["median_x"] == 7.0
    enough = S.paired_test([7, 6, 7, 7, 6, 7], [5, 5, 6, 4, 5, 5])
    assert enough["p"] is not None and enough["note"] is None


def test_the_box_plot_and_summary_say_too_few_pairs(tmp_path):
    """One participant: N = 1 pair per item at the participant level and 4 trial pairs: no p anywhere."""
    from skingrip_cli.usecases.demo import run_demo

    for _ in run_demo(out=tmp_path / "d", participants=1):
        pass
    summary = json.loads((tmp_path / "d" / "export" / "summary" / "summary.json").read_text())
    for t in summary["likert"]["tests"].values():
        assert t["participants"]["n_pairs"] == 1 and t["participants"]["p"] is None
        assert t["participants"]["note"].startswith("too few pairs")
        assert t["trials"]["p"] is None and t["trials"]["n_pairs"] == 4
    md = (tmp_path / "d" / "export" / "summary" / "summary.md").read_text()
    assert "too few pairs: no test" in md and "p = 1.000" not in md
