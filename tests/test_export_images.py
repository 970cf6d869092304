"""The demo's images in the export: images/ and masks/ files, the images and masks tables, mask-based
scores that can be recomputed from the exported masks, and the before/after figure (Fig. 4b)."""

from __future__ import annotations

import csv
import hashlib
import json

import cv2
import pytest

from skingrip_cli.usecases.demo import run_demo


def _csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "study"
    for _ in run_demo(out=out, participants=1):
        pass
    return out / "export"


def test_every_image_and_mask_is_exported_with_its_sha256(demo):
    images = _csv(demo / "images.csv")
    # one participant, eight trials, three views, before and after; each limb's three reference views (no mask)
    assert len([i for i in images if i["current"] == "true"]) == 8 * 3 * 2 + 2 * 3
    references = [i for i in images if i["when"] == "reference"]
    assert sorted((i["limb"], i["view"]) for i in references) == sorted((k, v) for k in ("arm", "leg") for v in ("top", "side", "bottom"))
    for im in images:
        data = (demo / im["image"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == im["sha256"]
        if im["when"] == "reference":
            assert im["mask"] == "" and im["attempt"] == "0"
            continue
        assert im["mask"] and (demo / im["mask"]).exists() and im["mask_source"] == "automatic"
        mask = cv2.imread(str(demo / im["mask"]), cv2.IMREAD_GRAYSCALE)
        assert mask.shape == (int(im["height"]), int(im["width"])) and int((mask > 127).sum()) == int(im["cream_px"])
    masks = _csv(demo / "masks.csv")
    assert {m["source"] for m in masks} == {"automatic", "truth"}
    for m in masks:
        assert hashlib.sha256((demo / m["mask"]).read_bytes()).hexdigest() == m["sha256"]
        # how far each automatic mask is trusted, as made (the renderer's: fully, no doubt)
        assert (m["confidence"], m["doubts"]) == (("1.0", "[]") if m["source"] == "automatic" else ("", "")), m
    sidecar = json.loads((demo / "images.json").read_text())
    assert {"image", "mask", "sha256", "mask_source", "mask_version", "when"} <= set(sidecar)


def test_each_mask_based_score_is_recomputed_from_the_exported_masks(demo):
    scores = [s for s in _csv(demo / "cleaning_scores.csv") if s["source"] == "automatic"]
    assert len(scores) == 8 * 3
    for s in scores:
        a_b = int((cv2.imread(str(demo / s["mask_before"]), cv2.IMREAD_GRAYSCALE) > 127).sum())
        a_a = int((cv2.imread(str(demo / s["mask_after"]), cv2.IMREAD_GRAYSCALE) > 127).sum())
        assert float(s["percent"]) == pytest.approx((a_b - a_a) / a_b * 100, abs=1e-9)
    trials = [t for t in _csv(demo / "trials.csv") if t["counted"] == "true"]
    assert trials and all(t[f"cleaning_{v}_source"] == "automatic" for t in trials for v in ("top", "side", "bottom"))
    summary = json.loads((demo / "summary" / "summary.json").read_text())
    assert summary["cleaning"]["sources_used"] == {"automatic": len(trials) * 3}


def test_the_before_and_after_figure_is_drawn(demo):
    fig = demo / "summary" / "figures" / "cleaning_images.png"
    img = cv2.imread(str(fig))
    assert img is not None and img.shape[0] > 600 and img.shape[1] > 800
    summary = json.loads((demo / "summary" / "summary.json").read_text())
    assert any(f["file"] == "figures/cleaning_images.png" and "Fig. 4b" in f["title"] for f in summary["figures"])


def test_the_automatic_masks_match_the_simulated_truth(demo):
    """On the sim rig the true cream is known: per image Dice, per view the cleaning % error."""
    import numpy as np

    from skingrip_cli.quality import dice

    masks = _csv(demo / "masks.csv")
    by_image = {}
    for m in masks:
        by_image.setdefault(m["image"], {})[m["source"]] = (cv2.imread(str(demo / m["mask"]), cv2.IMREAD_GRAYSCALE) > 127)
    dices = [dice(d["automatic"], d["truth"]) for d in by_image.values()]
    assert np.median(dices) >= 0.95
    errors = []
    for im in _csv(demo / "images.csv"):
        if im["when"] != "before":
            continue
        before = by_image[im["image"]]
        after = by_image[im["image"].replace("_before", "_after")]
        pct = {k: (before[k].sum() - after[k].sum()) / before[k].sum() * 100 for k in ("automatic", "truth")}
        errors.append(abs(pct["automatic"] - pct["truth"]))
    assert len(errors) == 24 and np.median(errors) <= 2.0 and max(errors) <= 5.0, sorted(errors)


def test_a_reviewers_masks_are_scored_and_their_agreement_reported(demo, tmp_path):
    from skingrip_cli.export import export_study
    from skingrip_cli.study import images as IS
    from skingrip_cli.study.scoring import rescore
    from skingrip_cli.study.study import open_study

    with open_study(demo.parent) as s:
        images = IS.current_images(s, "P01", 1, 1)
        for im in images:  # alice confirms every image of slot 1, and adds a patch of cream to the top view after
            auto = IS.latest_mask(s, im.id, "automatic")
            m = IS.load_mask(s, auto)
            if (im.view, im.phase) == ("top", "after"):
                m[200:220, 300:340] = True
            IS.add_mask(s, im.id, m, "reviewed", reviewer="alice", based_on=auto.id)
        rescore(s, "P01", 1, 1)
        export_study(s, tmp_path / "export", plots=False)
    summary = json.loads((tmp_path / "export" / "summary" / "summary.json").read_text())
    [pair] = summary["mask_agreement"]["pairs"]
    assert (pair["a"], pair["b"]) == ("automatic", "alice") and pair["dice"]["n"] == 6
    assert pair["dice"]["min"] < 1.0 and pair["dice"]["median"] == 1.0
    assert "| automatic vs alice |" in (tmp_path / "export" / "summary" / "summary.md").read_text()
    trial = next(t for t in _csv(tmp_path / "export" / "trials.csv") if t["slot"] == "1")
    assert trial["cleaning_top_source"] == "reviewed" and trial["cleaning_side_source"] == "reviewed"
    top = next(r for r in _csv(tmp_path / "export" / "cleaning_scores.csv")
               if r["slot"] == "1" and r["view"] == "top" and r["source"] == "reviewed")
    assert top["reviewer"] == "alice" and float(trial["cleaning_top"]) == pytest.approx(float(top["percent"]))
    auto = next(r for r in _csv(tmp_path / "export" / "cleaning_scores.csv")
                if r["slot"] == "1" and r["view"] == "top" and r["source"] == "automatic")
    assert float(top["area_after"]) == float(auto["area_after"]) + 20 * 40 - _overlap(tmp_path / "export", auto)


def _overlap(root, automatic):
    """Pixels of the added patch the automatic mask already had."""
    a = cv2.imread(str(root / automatic["mask_after"]), cv2.IMREAD_GRAYSCALE) > 127
    return int(a[200:220, 300:340].sum())
