"""The reference views of the bare limb (issue: cleaning measured right on scenes our renderer
never drew): taken with ``capture --when reference`` before the limb's first cream, stored and
exported like every image, and the automatic masks of that limb found against them."""

from __future__ import annotations

import csv
import json

import pytest

from skingrip_cli.quality import cleaning_percent, dice
from skingrip_cli.study import images as IS
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.trial import run_trial


def _limb_of(root, slot):
    with open_study(root) as s:
        return s.conn.execute("SELECT limb FROM schedule WHERE participant='P01' AND slot=?", (slot,)).fetchone()[0]


@pytest.fixture
def white_room(monkeypatch):
    """The sim cameras in a room the method alone fails in: a white sheet, grey pads, a warm lamp."""
    from skingrip_cli.imaging.scene import Look
    from skingrip_cli.usecases import capture

    params = capture.scene_params
    monkeypatch.setattr(capture, "scene_params", lambda *a: {**params(*a), "look": Look("white", "grey", "warm", "soft")})


def _trial_images(root, cli, slot):
    """Before images, the simulated trial, after images; returns the after capture's output."""
    r = cli("--study", root, "capture", "--participant", "P01", "--slot", str(slot), "--when", "before", "--json")
    assert r.code == 0, r.output
    with open_study(root) as s:
        assert run_trial(s, "P01", slot, realtime=False, reason="the same limb again (a test)").status == "completed"
    r = cli("--study", root, "capture", "--participant", "P01", "--slot", str(slot), "--when", "after")
    assert r.code == 0, r.output
    return json.loads(r.out) if r.out.startswith("{") else r.out


def _masks_against_truth(root, slot):
    """Per view: (automatic mask doubted?, Dice before, Dice after, |cleaning % error|) against the sim's truth."""
    out = {}
    with open_study(root) as s:
        for view in ("top", "side", "bottom"):
            pair = {i.phase: i for i in IS.current_images(s, "P01", slot, 1) if i.view == view}
            masks = {ph: {m.source: m for m in IS.masks_of(s, im.id)} for ph, im in pair.items()}
            got = {ph: {k: IS.load_mask(s, m[k]) for k in ("automatic", "truth")} for ph, m in masks.items()}
            err = abs(cleaning_percent(got["before"]["automatic"].sum(), got["after"]["automatic"].sum())
                      - cleaning_percent(got["before"]["truth"].sum(), got["after"]["truth"].sum()))
            out[view] = (masks["before"]["automatic"].doubtful or masks["after"]["automatic"].doubtful,
                         dice(got["before"]["automatic"], got["before"]["truth"]),
                         dice(got["after"]["automatic"], got["after"]["truth"]), err)
    return out


def test_the_reference_is_stored_apart_from_the_trials_images(calibrated_pilot, cli):
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference", "--json")
    assert r.code == 0, r.output
    ref = json.loads(r.out)
    assert ref["when"] == "reference" and ref["attempt"] == 0 and ref["scores"] == []
    assert [(i["view"], i["cream_px"]) for i in ref["images"]] == [("top", None), ("side", None), ("bottom", None)]
    assert all(i["path"].endswith(f"P01_slot-1_{i['view']}_reference.png") for i in ref["images"])
    human = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference")
    assert human.code == 0 and human.out.count("reference (the bare limb)") == 3 and "_reference_take-2.png" in human.out
    assert f"Reference images of P01's bare {_limb_of(calibrated_pilot, 1)} (taken for slot 1):" in human.out
    with open_study(calibrated_pilot) as s:
        assert IS.current_images(s, "P01") == []  # what the review and the scores see: the trials' images
        refs = IS.current_images(s, "P01", phases=(IS.REFERENCE,))
        assert [(i.view, i.take, i.attempt) for i in refs] == [(v, 2, 0) for v in ("top", "side", "bottom")]
        assert s.conn.execute("SELECT COUNT(*) FROM masks").fetchone()[0] == 0
    # the trial's images are found against them, and the line says so
    out = _trial_images(calibrated_pilot, cli, 1)
    assert out.count("(automatic mask) against the reference") == 3, out
    assert "on a limb of" not in out  # against a reference the cream is what changed: no limb is measured, none is claimed
    assert all(not doubted and db >= 0.95 and err <= 3.0 for doubted, db, _, err in _masks_against_truth(calibrated_pilot, 1).values())


def test_in_another_room_the_masks_are_found_against_the_reference(calibrated_pilot, cli, white_room, tmp_path):
    # without a reference the white sheet defeats the method, and it says so: every view doubted
    assert "without a reference" in _trial_images(calibrated_pilot, cli, 1)
    assert all(doubted for doubted, *_ in _masks_against_truth(calibrated_pilot, 1).values())
    # the next slot on the same limb after its reference views: found against them, trusted and right
    slot = next(k for k in (2, 3, 4) if _limb_of(calibrated_pilot, k) == _limb_of(calibrated_pilot, 1))
    assert cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", str(slot), "--when", "reference").code == 0
    out = _trial_images(calibrated_pilot, cli, slot)
    assert out.count("(automatic mask) against the reference") == 3 and "% cleaned (automatic masks" in out, out
    got = _masks_against_truth(calibrated_pilot, slot)  # P01 has the lightest tone (MST-1), the method's hardest
    assert all(not doubted and db >= 0.95 and err <= 3.0 for doubted, db, _, err in got.values()), got
    # a slot on the other limb has no reference of its own
    other = next(k for k in (2, 3, 4) if _limb_of(calibrated_pilot, k) != _limb_of(calibrated_pilot, 1))
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", str(other), "--when", "before")
    assert r.code == 0 and r.out.count("(automatic mask) without a reference") == 3, r.output

    # exported with every image, checked by verify, deleted with the participant's data
    out = tmp_path / "export"
    assert cli("--study", calibrated_pilot, "export", "--out", out, "--no-plots").code == 0
    rows = [row for row in csv.DictReader(open(out / "images.csv")) if row["when"] == "reference"]
    assert len(rows) == 3 and all(row["mask"] == "" and row["attempt"] == "0" for row in rows)
    assert all((out / row["image"]).exists() for row in rows)
    v = cli("--study", calibrated_pilot, "study", "verify")
    assert v.code == 0, v.output
    paths = [calibrated_pilot / row["image"] for row in rows]
    assert all(p.exists() for p in paths)
    w = cli("--study", calibrated_pilot, "participant", "withdraw", "P01", "--reason", "asked for the data to be deleted",
            "--delete-data", "--yes")
    assert w.code == 0, w.output
    assert not any(p.exists() for p in paths)


def test_a_reference_of_a_withdrawn_participant_is_refused(calibrated_pilot, cli):
    assert cli("--study", calibrated_pilot, "participant", "withdraw", "P01", "--reason", "no longer wishes to take part").code == 0
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference")
    assert r.code == 2 and "Traceback" not in r.output
    with open_study(calibrated_pilot) as s:
        assert s.conn.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 0


def test_when_must_be_one_of_the_three(calibrated_pilot, cli):
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "during")
    assert r.code == 2 and "--when must be before, after or reference" in r.err
