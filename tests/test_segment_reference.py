"""The cream found against a reference: a photo of the same view without cream (issue: cleaning
measured right on scenes our renderer never drew). Checked on the renderer's other rooms and on
photos drawn outside the renderer (tests/outside_scenes.py), against their true masks."""

from __future__ import annotations

import itertools
import json

import cv2
import numpy as np
import pytest

from outside_scenes import CASTS, HOLDERS, SHEETS, SKINS, photo
from skingrip_cli.imaging.scene import FACTORS, SKIN_TONES, Look, Scene, render_view, wipe_like
from skingrip_cli.imaging.segment import confidence_against, segment, segment_against
from skingrip_cli.quality import cleaning_percent, dice
from skingrip_cli.sim.cleaning import CreamGrid

ARM = (0.49, (0.062, 0.070, 0.078, 0.086, 0.094))


def _trial(look: Look, tone: int, view: str, n: int):
    """The bare limb (the reference), before and after one trial, in ``look``'s room."""
    length, diam = ARM
    g = CreamGrid(length, 5, [2, 3, 4])
    before = g.cream.copy()
    wipe_like(g, "skingrip", np.random.default_rng(n))
    frames = [render_view(Scene(length, diam, c, tone, n, look), view, 3 * n + k)
              for k, c in enumerate((np.zeros_like(before), before, g.cream.copy()))]
    return frames


def test_every_room_and_tone_is_segmented_against_its_reference():
    """One trial in each sheet x holder room (lights, shadows, tones and views in turn): the cream
    before and the cleaning % against the truth, where the method without a reference fails."""
    dices, errors, alone = [], [], []
    levels = list(itertools.product(FACTORS["sheet"], FACTORS["holder"]))
    for n, (sheet, holder) in enumerate(levels):
        look = Look(sheet, holder, FACTORS["light"][n % 3], FACTORS["shadow"][n % 2])
        ref, rb, ra = _trial(look, n % len(SKIN_TONES), ("top", "side", "bottom")[n % 3], n)
        sb = segment_against(rb.image, ref.image)
        sa = segment_against(ra.image, ref.image, white=sb.white)
        dices.append(dice(sb.cream, rb.cream))
        alone.append(dice(segment(rb.image).cream, rb.cream))
        truth = cleaning_percent(int(rb.cream.sum()), int(ra.cream.sum()))
        errors.append(abs(cleaning_percent(sb.cream_px, sa.cream_px) - truth))
        assert not confidence_against(rb.image, ref.image, sb).needs_review, look
    assert np.median(dices) >= 0.95 and min(dices) >= 0.8, np.round(dices, 3)
    assert np.mean(np.array(errors) <= 3.0) >= 0.9, np.round(errors, 1)
    assert np.median(alone) < 0.5  # without the reference these rooms defeat the method


def test_photos_drawn_outside_the_renderer_are_segmented_against_their_reference():
    """Every sheet, holder, tone and light cast of tests/outside_scenes.py, the reference a second
    photo of the same scene without cream (its own noise)."""
    worst = []
    for i, (sheet, holder, skin) in enumerate(itertools.product(SHEETS, HOLDERS, SKINS)):
        cast = list(CASTS)[i % len(CASTS)]
        p = photo(sheet, holder, skin, cast, seed=i)
        bare = photo(sheet, holder, skin, cast, seed=1000 + i, cream_left=0.0)
        seg = segment_against(p.image, bare.image)
        worst.append((dice(seg.cream, p.cream), sheet, holder, skin, cast))
        assert not confidence_against(p.image, bare.image, seg).needs_review
    assert min(worst)[0] >= 0.95, sorted(worst)[:3]


def test_a_limb_that_moved_across_since_the_reference_is_doubted():
    """A move across the limb uncovers sheet and covers skin: doubted. A move along it leaves skin
    over skin, and the cream is still measured (the top view: the limb lies along the x axis)."""
    look = Look("white", "grey", "neutral", "soft")
    ref, rb, _ = _trial(look, 2, "top", 1)
    for dy in (10, -6, 3):
        moved = np.roll(ref.image, dy, axis=0)
        conf = confidence_against(rb.image, moved, segment_against(rb.image, moved))
        assert conf.needs_review and "moved" in conf.reasons[0], (dy, conf)
    for dx in (-8, 20):
        moved = np.roll(ref.image, dx, axis=1)
        seg = segment_against(rb.image, moved)
        assert not confidence_against(rb.image, moved, seg).needs_review and dice(seg.cream, rb.cream) >= 0.9


def test_a_clean_limb_gets_no_cream_against_its_reference():
    for n, tone in enumerate(range(len(SKIN_TONES))):
        look = Look(FACTORS["sheet"][n % 4], FACTORS["holder"][n % 4], FACTORS["light"][n % 3], "soft")
        length, diam = ARM
        bare = [render_view(Scene(length, diam, np.zeros((5, 8)), tone, n, look), "side", k) for k in (1, 2)]
        assert segment_against(bare[0].image, bare[1].image).cream_px < 50


def test_segment_command_with_a_reference(cli, tmp_path):
    p = photo("white", "black", "tan", "warm", seed=3)
    bare = photo("white", "black", "tan", "warm", seed=4, cream_left=0.0)
    cv2.imwrite(str(tmp_path / "before.png"), p.image)
    cv2.imwrite(str(tmp_path / "bare.png"), bare.image)
    alone = json.loads(cli("segment", tmp_path / "before.png", "--json").out)
    res = cli("segment", tmp_path / "before.png", "--reference", tmp_path / "bare.png", "--json")
    assert res.code == 0, res.output
    doc = json.loads(res.out)
    assert doc["reference"] == str(tmp_path / "bare.png") and alone["reference"] is None
    assert abs(doc["cream_px"] - int(p.cream.sum())) <= 0.03 * p.cream.sum()
    assert abs(alone["cream_px"] - int(p.cream.sum())) > 0.1 * p.cream.sum()  # the white sheet defeats it alone
    assert doc["needs_review"] is False
    human = cli("segment", tmp_path / "before.png", "--reference", tmp_path / "bare.png")
    assert human.code == 0 and f"against the reference {tmp_path / 'bare.png'}" in human.out and "on a limb of" not in human.out
    assert "no reference: the limb found against the sheet" in cli("segment", tmp_path / "before.png").out


@pytest.mark.parametrize("make", ["smaller", "missing"])
def test_segment_command_refuses_a_reference_it_cannot_use(cli, tmp_path, make):
    p = photo(seed=1)
    cv2.imwrite(str(tmp_path / "before.png"), p.image)
    if make == "smaller":
        cv2.imwrite(str(tmp_path / "bare.png"), p.image[:240, :320])
    r = cli("segment", tmp_path / "before.png", "--reference", tmp_path / "bare.png")
    assert r.code == 2 and "Traceback" not in r.output and len(r.err.strip().splitlines()) == 1, r.output
    assert "bare.png" in r.err


def test_a_view_that_holds_still_to_the_last_level_is_not_doubted_for_its_sensor_noise():
    """8-bit frames of a steady view: most pixels read the reference's exact values and the rest
    one level off (a camera's rounding; the bench's MJPEG after images did this). The median
    difference's spread is then 0, and a flicker of one level must not read as a change, nor
    the limb as moved; a real move is still seen."""
    look = Look("green", "grey", "neutral", "soft")
    ref, rb, ra = _trial(look, 2, "bottom", 4)
    rng = np.random.default_rng(0)
    steady = ref.image.copy()
    flicker = rng.random(steady.shape[:2]) < 0.3
    steady[..., 2][flicker] = np.clip(steady[..., 2][flicker].astype(int) + rng.choice([-1, 1], flicker.sum()), 0, 255)
    seg = segment_against(steady, ref.image)
    assert seg.cream_px == 0
    conf = confidence_against(steady, ref.image, seg)
    assert not conf.needs_review, conf
    sb = segment_against(rb.image, ref.image)
    sa = segment_against(ra.image, ref.image, white=sb.white)
    assert not confidence_against(ra.image, ref.image, sa).needs_review
    moved = np.roll(ref.image, 8, axis=0)
    assert confidence_against(steady, moved, segment_against(steady, moved)).needs_review
