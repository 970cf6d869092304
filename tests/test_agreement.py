"""Reviewer agreement: ICC(2,1) against Shrout & Fleiss's published example, Dice per image between
reviewers' newest masks and the automatic ones, and ``skingrip label agreement``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skingrip_cli.analysis import agreement as AG
from skingrip_cli.study import images as IS
from skingrip_cli.study.scoring import rescore_image
from skingrip_cli.study.study import open_study
from test_label_import import VIEWS, draw, image_study, name_of

# Shrout & Fleiss (1979), Table 2: 6 targets rated by 4 judges
SHROUT_FLEISS = [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]]


def test_icc_shrout_fleiss_published_example():
    assert round(AG.icc(SHROUT_FLEISS, "2,1"), 2) == 0.29
    assert round(AG.icc(SHROUT_FLEISS, "3,1"), 2) == 0.71
    assert AG.icc(SHROUT_FLEISS, "2,1") == pytest.approx(0.2898, abs=5e-4)
    assert AG.icc(SHROUT_FLEISS, "3,1") == pytest.approx(0.7148, abs=5e-4)


def test_icc_absolute_agreement_penalises_an_offset():
    a = np.array([40.0, 55, 62, 70, 81, 90])
    assert AG.icc(np.c_[a, a]) == pytest.approx(1.0)
    shifted = np.c_[a, a + 10]
    assert AG.icc(shifted, "3,1") == pytest.approx(1.0)  # consistency ignores the offset
    assert 0.5 < AG.icc(shifted, "2,1") < 0.95            # absolute agreement does not
    with pytest.raises(ValueError, match="at least 2 targets"):
        AG.icc([[1, 2]])
    assert np.isnan(AG.icc([[5, 5], [5, 5]]))


def test_agreement_summary_dice_and_icc(tmp_path, cli):
    root = image_study(tmp_path / "s")
    expected_dice = {}
    with open_study(root) as s:
        for k, view in enumerate(VIEWS):
            for phase in ("before", "after"):
                img = IS.image_by_name(s, name_of(view, phase))
                auto = IS.latest_mask(s, img.id, "automatic")
                m = IS.load_mask(s, auto)
                ann = m.copy()
                bob = m.copy()
                if phase == "after":
                    ann[20:20 + 10 * (k + 1), 20:60] = True   # ann sees more cream left, the more the later the view
                    bob[20:30, 20:60] = True
                else:
                    bob[100:110, 60:80] = False
                a_row = IS.add_mask(s, img.id, ann, "reviewed", reviewer="ann", based_on=auto.id)
                IS.add_mask(s, img.id, np.zeros_like(m), "reviewed", reviewer="bob", based_on=auto.id)  # superseded
                b_row = IS.add_mask(s, img.id, bob, "reviewed", reviewer="bob", based_on=auto.id)
                rescore_image(s, img.id)
                expected_dice[img.id] = 2 * (ann & bob).sum() / (ann.sum() + bob.sum())
                assert b_row.version == a_row.version + 2
        doc = AG.agreement_summary(s)
    assert doc["reviewers"] == ["ann", "bob"] and doc["images"] == 6
    pairs = {(p["a"], p["b"]): p for p in doc["pairs"]}
    assert set(pairs) == {("ann", "bob"), ("automatic", "ann"), ("automatic", "bob")}
    ab = pairs[("ann", "bob")]
    got = {d["image_id"]: d["dice"] for d in ab["dice"]["per_image"]}
    assert got == pytest.approx(expected_dice, abs=1e-6)  # bob's newest mask, not his empty one
    assert ab["dice"]["n"] == 6
    assert ab["dice"]["min"] == pytest.approx(min(expected_dice.values()), abs=1e-6)
    assert ab["dice"]["min"] < 0.99
    assert ab["dice"]["median"] == pytest.approx(float(np.median(list(expected_dice.values()))), abs=1e-6)
    assert ab["icc"]["n"] == 3 and ab["icc"]["value"] is not None
    table = [[r["a"], r["b"]] for r in ab["icc"]["scores"]]
    assert ab["icc"]["value"] == pytest.approx(AG.icc(table), abs=1e-5)
    assert pairs[("automatic", "ann")]["dice"]["n"] == 6
    assert all(0 < d["dice"] <= 1 for d in pairs[("automatic", "bob")]["dice"]["per_image"])

    r = cli("label", "agreement", "--study", root, "--json")
    assert r.code == 0, r.output
    assert json.loads(r.out)["pairs"][0]["dice"]["median"] == ab["dice"]["median"]
    r = cli("label", "agreement", "--study", root)
    assert r.code == 0, r.output
    assert "ann vs bob: Dice median" in r.out and "ICC(2,1)" in r.out and "over 3 views" in r.out


def test_agreement_without_reviewers(tmp_path, cli):
    root = image_study(tmp_path / "s", views=("top",))
    r = cli("label", "agreement", "--study", root)
    assert r.code == 0, r.output
    assert "2 images; reviewers: none yet" in r.out and "nothing to compare" in r.out
    with open_study(root) as s:
        img = IS.image_by_name(s, name_of("top", "before"))
        IS.add_mask(s, img.id, draw("before", "top")[1], "reviewed", reviewer="ann")
        doc = AG.agreement_summary(s)
    (p,) = doc["pairs"]
    assert p["dice"]["per_image"][0]["dice"] == 1.0
    assert p["icc"]["value"] is None and "at least 2" in p["icc"]["note"]
