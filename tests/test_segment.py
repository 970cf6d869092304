"""The automatic cream mask (skingrip_cli.imaging.segment) against the sim cameras' true masks,
for every skin tone and view, plus the mask files, Dice/cleaning helpers and ``skingrip segment``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from skingrip_cli.errors import UsageError
from skingrip_cli.imaging.scene import SKIN_TONES, Scene, render_view, wipe_like
from skingrip_cli.imaging.segment import read_image, read_mask, segment, write_mask
from skingrip_cli.quality import cleaning_percent, compare_pair, dice, evaluate
from skingrip_cli.sim.cleaning import CreamGrid

VIEWS = ("top", "side", "bottom")
LIMBS = {"arm": (0.49, (0.062, 0.070, 0.078, 0.086, 0.094)), "leg": (0.39, (0.078, 0.092, 0.105, 0.112, 0.113))}


def _pairs(tone: int):
    """Before/after pairs of one tone, every view: the arm (even tones) or the leg (odd tones),
    wiped like the SkinGrip and like the baseline."""
    out = []
    k = tone % 2
    for length, diam in [list(LIMBS.values())[k]]:
        for e, effector in enumerate(("skingrip", "baseline")):
            g = CreamGrid(length, 5, [2, 3, 4])
            before = g.cream.copy()
            wipe_like(g, effector, np.random.default_rng(100 * tone + 10 * k + e))
            seed = 1000 * tone + 10 * k + e
            for v in VIEWS:
                rb = render_view(Scene(length, diam, before, tone, seed), v, seed + 1)
                ra = render_view(Scene(length, diam, g.cream.copy(), tone, seed), v, seed + 2)
                out.append((effector, v, rb, ra, segment(rb.image), segment(ra.image)))
    return out


@pytest.fixture(scope="module")
def results():
    return {tone: _pairs(tone) for tone in range(len(SKIN_TONES))}


@pytest.mark.parametrize("tone", range(len(SKIN_TONES)), ids=[n for n, _ in SKIN_TONES])
def test_automatic_masks_match_the_truth_for_every_tone(results, tone):
    pairs = [compare_pair(sb.cream, rb.cream, sa.cream, ra.cream) for _, _, rb, ra, sb, sa in results[tone]]
    s = evaluate(pairs)
    assert s.dice_median >= 0.95, s
    assert s.error_median <= 2.0, s
    assert s.error_worst <= 3.5, s
    for _, v, rb, _ra, sb, _sa in results[tone]:
        assert dice(sb.limb, rb.limb) > 0.95, v  # the limb is found (against sheet and holder)
        assert dice(sb.cream, rb.cream) > 0.97, v  # a fully creamed limb: a large, easy mask


@pytest.mark.parametrize("tone", range(len(SKIN_TONES)), ids=[n for n, _ in SKIN_TONES])
@pytest.mark.parametrize("view", VIEWS)
def test_a_clean_limb_gets_no_invented_cream(tone, view):
    length, diam = LIMBS["arm"]
    r = render_view(Scene(length, diam, np.zeros((98, 72)), tone, 7 + tone), view, 3)
    s = segment(r.image)
    assert s.limb_px > 0.9 * r.limb.sum()
    assert s.cream_px <= 0.002 * s.limb_px, s.cream_px


def test_a_fully_creamed_visible_limb_is_all_cream():
    length, diam = LIMBS["leg"]
    r = render_view(Scene(length, diam, np.ones((78, 72)), 2, 1), "top", 1)
    s = segment(r.image)
    assert s.cream_px > 0.95 * r.cream.sum()


def test_no_limb_no_cream():
    sheet = np.full((480, 640, 3), (240, 222, 206), np.uint8)  # a pale blue sheet alone
    s = segment(sheet)
    assert s.limb_px == 0 and s.cream_px == 0


def test_dice_and_cleaning_percent():
    a = np.zeros((4, 4), bool)
    assert dice(a, a) == 1.0
    b = a.copy()
    b[0, :2] = True
    assert dice(a, b) == 0.0
    c = b.copy()
    c[1, :2] = True
    assert dice(b, c) == pytest.approx(2 * 2 / 6)
    assert cleaning_percent(200, 50) == 75.0
    assert np.isnan(cleaning_percent(0, 0))
    with pytest.raises(ValueError):
        dice(a, np.zeros((3, 3), bool))


def test_mask_files_round_trip_and_refuse_bad_ones(tmp_path):
    m = np.zeros((48, 64), bool)
    m[10:20, 5:30] = True
    write_mask(tmp_path / "m.png", m)
    raw = cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and set(np.unique(raw)) == {0, 255}
    assert np.array_equal(read_mask(tmp_path / "m.png", shape=(48, 64)), m)
    with pytest.raises(UsageError, match="48"):
        read_mask(tmp_path / "m.png", shape=(480, 640))
    (tmp_path / "bad.png").write_text("not a png")
    for bad in ("bad.png", "missing.png"):
        with pytest.raises(UsageError):
            read_mask(tmp_path / bad)
        with pytest.raises(UsageError):
            read_image(tmp_path / bad)


def test_segment_command_json_and_mask(cli, tmp_path):
    length, diam = LIMBS["arm"]
    r = render_view(Scene(length, diam, CreamGrid(length, 5, [2, 3, 4]).cream, 4, 2), "top", 5)
    cv2.imwrite(str(tmp_path / "top.png"), r.image)
    res = cli("segment", tmp_path / "top.png", "--json", "--mask-out", tmp_path / "mask.png")
    assert res.code == 0, res.output
    doc = json.loads(res.out)
    assert (doc["width"], doc["height"]) == (640, 480)
    assert abs(doc["cream_px"] - r.cream.sum()) < 0.03 * r.cream.sum()
    assert abs(doc["limb_px"] - r.limb.sum()) < 0.03 * r.limb.sum()
    assert read_mask(tmp_path / "mask.png", shape=(480, 640)).sum() == doc["cream_px"]
    assert (doc["confidence"], doc["needs_review"], doc["doubts"]) == (1.0, False, [])
    human = cli("segment", tmp_path / "top.png")
    assert human.code == 0 and str(doc["cream_px"]) in human.out and len(human.out.strip().splitlines()) == 1
    assert "DOUBTFUL" not in human.out


# ------------------------------------------------------------------ doubt (issue: cleaning on other scenes)


def test_no_mask_of_the_renderer_is_doubted(results):
    """Every before and after image of every tone and view: a mask the method gets right is scored."""
    from skingrip_cli.imaging.segment import confidence

    doubted = [(tone, v, confidence(r.image, sg).reasons) for tone, pairs in results.items()
               for _, v, rb, ra, sb, sa in pairs for r, sg in ((rb, sb), (ra, sa)) if confidence(r.image, sg).needs_review]
    assert doubted == []


def test_on_scenes_the_renderer_does_not_make_a_wrong_mask_is_sent_to_review():
    """Photos drawn outside the renderer (tests/outside_scenes.py): sheets white, pale blue, green
    and beige, holders of five colours, five skin tones, three light casts. Today's method gets
    most of them wrong; every mask whose cream is wrong (Dice < 0.9) must be doubted, and a right
    one on the scene the method was made for must not."""
    import itertools

    from outside_scenes import CASTS, HOLDERS, SHEETS, SKINS, photo
    from skingrip_cli.imaging.segment import confidence

    wrong, wrong_scored, right, right_doubted = 0, [], 0, []
    for i, (sheet, holder, skin) in enumerate(itertools.product(SHEETS, HOLDERS, SKINS)):
        cast = list(CASTS)[i % len(CASTS)]  # each cast with every sheet, holder and tone in turn
        p = photo(sheet, holder, skin, cast, seed=i)
        seg = segment(p.image)
        conf = confidence(p.image, seg)
        d = dice(seg.cream, p.cream)
        if d < 0.9:
            wrong += 1
            if not conf.needs_review:
                wrong_scored.append((sheet, holder, skin, cast, round(d, 2)))
        elif sheet == "pale blue" and holder == "none":
            right += 1
            if conf.needs_review:
                right_doubted.append((skin, cast, conf.reasons))
    assert wrong >= 50 and wrong_scored == []  # the method fails often here, and says so each time
    assert right >= 5 and right_doubted == []


def test_segment_command_says_a_doubtful_mask_is_doubtful(cli, tmp_path):
    from outside_scenes import photo

    cv2.imwrite(str(tmp_path / "white-sheet.png"), photo("white", "dark grey", "light").image)
    res = cli("segment", tmp_path / "white-sheet.png", "--json")
    assert res.code == 0, res.output
    doc = json.loads(res.out)
    assert doc["needs_review"] is True and doc["confidence"] < 0.5 and doc["doubts"], doc
    human = cli("segment", tmp_path / "white-sheet.png")
    assert "DOUBTFUL" in human.out and "have a person review it" in human.out


@pytest.mark.parametrize("content", [None, b"", b"GIF89a not really"])
def test_segment_command_refuses_bad_input_with_exit_2(cli, tmp_path, content):
    path = tmp_path / "x.png"
    if content is not None:
        path.write_bytes(content)
    res = cli("segment", path)
    assert res.code == 2
    assert res.err.count("error:") == 1 and "x.png" in res.err and "Traceback" not in res.output


def test_a_region_of_interest_leaves_a_bed_rail_out_of_the_limb(cli, tmp_path):
    """A grey bed rail along the top of the view is taken with the limb (and doubted); inside the
    view's region of interest the mask is right and trusted (segment --roi)."""
    from outside_scenes import photo

    p = photo("pale blue", "none", "medium", seed=3)
    img = p.image.copy()
    img[10:70, :] = (120, 120, 122)  # the rail
    cv2.imwrite(str(tmp_path / "rail.png"), img)
    whole = json.loads(cli("segment", tmp_path / "rail.png", "--json").out)
    assert whole["needs_review"] is True and whole["limb_px"] > 1.2 * p.limb.sum()
    r = cli("segment", tmp_path / "rail.png", "--json", "--roi", "0,100,640,280", "--mask-out", tmp_path / "m.png")
    assert r.code == 0, r.output
    doc = json.loads(r.out)
    assert doc["needs_review"] is False and abs(doc["limb_px"] - p.limb.sum()) < 0.03 * p.limb.sum()
    mask = read_mask(tmp_path / "m.png", shape=img.shape[:2])
    assert dice(mask, p.cream) > 0.95 and not mask[:100].any() and not mask[380:].any()
    for bad, said in [("1,2,3", "give x,y,w,h"), ("0,0,700,10", "reaches beyond the 640x480 image")]:
        r = cli("segment", tmp_path / "rail.png", "--roi", bad)
        assert r.code == 2 and said in r.err and r.err.count("error:") == 1
