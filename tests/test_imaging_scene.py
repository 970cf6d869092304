"""The sim rig's cameras (skingrip_cli.imaging.scene): geometry, the true masks, the cream's
coverage tracking the grid, per-frame variation and the VideoCapture-like SimCamera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skingrip_cli.imaging.scene import (
    DEFAULT_LOOK,
    FACTORS,
    HOLDERS,
    IMAGE_SIZE,
    LIGHTS,
    PX_PER_M,
    SHEETS,
    SKIN_TONES,
    Look,
    Scene,
    SimCamera,
    cream_coverage,
    look_for,
    render_view,
    scene_from_world,
    skin_tone_for,
    wipe_like,
)
from skingrip_cli.sim.cleaning import CreamGrid

L = 0.49
D = (0.062, 0.070, 0.078, 0.086, 0.094)
VIEWS = ("top", "side", "bottom")


def grid() -> CreamGrid:
    return CreamGrid(L, 5, [2, 3, 4])


def test_six_tones_light_to_dark_and_twelve_participants_cover_them_all():
    assert len(SKIN_TONES) == 6
    lum = [0.2126 * r + 0.7152 * g + 0.0722 * b for _, (r, g, b) in SKIN_TONES]
    assert lum == sorted(lum, reverse=True)
    assert {skin_tone_for(i) for i in range(1, 13)} == set(range(6))
    assert {skin_tone_for(i) for i in range(7, 13)} == set(range(6))


@pytest.mark.parametrize("view", VIEWS)
def test_image_and_masks_shapes_and_limb_inside_with_margins(view):
    r = render_view(Scene(L, D, grid().cream, 0, 1), view, 1)
    w, h = IMAGE_SIZE
    assert r.image.shape == (h, w, 3) and r.image.dtype == np.uint8
    assert r.cream.shape == r.limb.shape == (h, w) and r.cream.dtype == bool
    assert not np.any(r.cream & ~r.limb)
    rows, cols = np.nonzero(r.limb)
    assert rows.min() > 20 and rows.max() < h - 20 and cols.min() > 20 and cols.max() < w - 20
    # the fixed field of view: the limb's length in pixels is its length in metres times px/m
    assert abs((cols.max() - cols.min() + 1) - L * PX_PER_M) <= 3


def test_holder_occludes_the_limb_in_side_and_bottom_views_not_top():
    c = grid().cream
    limb_px = {v: int(render_view(Scene(L, D, c, 0, 1), v, 1).limb.sum()) for v in VIEWS}
    # the top view sees the whole silhouette; the holder hides part of it in the others
    assert limb_px["side"] < 0.97 * limb_px["top"]
    assert limb_px["bottom"] < 0.9 * limb_px["top"]


def test_true_cream_area_tracks_the_grids_amount():
    g = grid()
    g.cream[:] = 0.0
    g.cream[30:70, :] = 1.0
    full = render_view(Scene(L, D, g.cream.copy(), 2, 4), "top", 1).cream.sum()
    for amount in (0.25, 0.5, 0.75):
        g.cream[30:70, :] = amount
        sc = Scene(L, D, g.cream.copy(), 2, 4)
        got = render_view(sc, "top", 1).cream.sum()
        assert abs(got / full - amount) < 0.06, (amount, got / full)
        cov = cream_coverage(sc, "top")
        assert abs(cov.max() - amount) < 1e-5


def test_cream_shows_only_where_the_grid_has_it():
    g = grid()
    g.cream[:] = 0.0
    g.cream[:, 56:70] = 1.0  # phi in [280°, 350°) (bilinear: up to half a cell more): top-left
    side = render_view(Scene(L, D, g.cream.copy(), 0, 1), "side", 1)
    top = render_view(Scene(L, D, g.cream.copy(), 0, 1), "top", 1)
    assert side.cream.sum() == 0  # the side camera sees phi in (0, π): none of it
    rows = np.nonzero(top.cream)[0]
    assert rows.size > 1000 and rows.max() < IMAGE_SIZE[1] / 2  # phi = a + arcsin(u/r) < a: above the axis


def test_a_clean_limb_has_no_true_cream_and_the_initial_cream_sits_on_the_middle_fifths():
    assert render_view(Scene(L, D, np.zeros_like(grid().cream), 3, 1), "top", 1).cream.sum() == 0
    r = render_view(Scene(L, D, grid().cream, 3, 1), "top", 1)
    cols = np.nonzero(r.cream.any(axis=0))[0]
    x0 = IMAGE_SIZE[0] / 2 - L / 2 * PX_PER_M
    assert abs((cols.min() - x0) / PX_PER_M - L / 5) < 0.01
    assert abs((cols.max() - x0) / PX_PER_M - 4 * L / 5) < 0.01


def test_frames_differ_but_a_frame_seed_is_reproducible():
    sc = Scene(L, D, grid().cream, 1, 1)
    a, b, a2 = render_view(sc, "top", 1), render_view(sc, "top", 2), render_view(sc, "top", 1)
    assert np.array_equal(a.image, a2.image)
    assert not np.array_equal(a.image, b.image)
    assert np.array_equal(a.cream, b.cream)  # the scene, not the frame, decides the truth
    diff = np.abs(a.image.astype(int) - b.image.astype(int))
    assert 0.5 < diff.mean() < 12  # sensor noise and lighting jitter: a few DN, not a new picture


def test_texture_seed_changes_the_pattern_not_the_area():
    g = grid()
    g.cream[20:80] = 0.5
    m1 = render_view(Scene(L, D, g.cream.copy(), 0, 1), "top", 1).cream
    m2 = render_view(Scene(L, D, g.cream.copy(), 0, 2), "top", 1).cream
    assert not np.array_equal(m1, m2)
    assert abs(int(m1.sum()) - int(m2.sum())) < 0.08 * m1.sum()


def test_sim_camera_reads_like_a_video_capture_and_keeps_the_truth():
    g = grid()
    cam = SimCamera(lambda: Scene(L, D, g.cream.copy(), 4, 3), "side", seed=9)
    assert cam.isOpened() and cam.last_truth is None
    assert cam.set(3, 1280) is False and cam.get(3) == 0.0
    ok1, f1 = cam.read()
    ok2, f2 = cam.read()
    assert ok1 and ok2 and f1.shape == (IMAGE_SIZE[1], IMAGE_SIZE[0], 3)
    assert not np.array_equal(f1, f2)
    before = cam.last_truth.cream.sum()
    g.cream[:] = 0.0  # the scene is read at each frame
    cam.read()
    assert before > 0 and cam.last_truth.cream.sum() == 0
    cam.release()
    assert cam.read() == (False, None)


def test_scene_from_world_copies_the_cream():
    class W:
        pass

    from skingrip_cli.sim.limb import Limb

    w = W()
    w.limb = Limb(L, D)
    w.cream = grid()
    sc = scene_from_world(w, 2, 5)
    assert sc.length_m == L and sc.diameters_m == pytest.approx(D) and sc.tone == 2
    w.cream.cream[:] = 0.0
    assert sc.cream.sum() > 0


def test_wipe_patterns_leave_what_the_tools_leave():
    sk, bl = grid(), grid()
    wipe_like(sk, "skingrip", np.random.default_rng(1))
    wipe_like(bl, "baseline", np.random.default_rng(1))
    assert sk.percent("top") > 90 and sk.percent("bottom") < sk.percent("top")
    assert bl.percent("top") > 60 and bl.percent("bottom") < 20
    assert math.isfinite(sk.percent("side"))


def test_grid_scores_what_the_camera_sees_a_wider_section_counting_for_more():
    """The grid's view score weights each cell by the skin area the camera sees of it (radius ×
    foreshortening): wiping only the limb's thin half scores as the true masks do, well under the
    share a radius-blind count would give."""
    from skingrip_cli.sim.limb import Limb

    limb = Limb(L, np.asarray(D))
    g = CreamGrid(L, 5, [2, 3, 4], radius=limb.radius)
    before = render_view(Scene(L, D, g.cream.copy(), 0, 1), "bottom", 1).cream.sum()
    half = g.ny // 2
    g.cream[:half] *= 0.2  # the thinner (wrist) half mostly cleaned
    after = render_view(Scene(L, D, g.cream, 0, 1), "bottom", 1).cream.sum()
    camera = 100.0 * (before - after) / before
    blind = CreamGrid(L, 5, [2, 3, 4])
    blind.cream[:half] *= 0.2
    assert g.percent("bottom") == pytest.approx(camera, abs=1.0)
    assert blind.percent("bottom") > g.percent("bottom") + 1.5


# ---------------------------------------------------------------- rooms (issue 28, point 5)


def _sheet_pixel(r) -> np.ndarray:
    """The median colour (BGR) of the image's top band: sheet only, in every view."""
    return np.median(r.image[5:40].reshape(-1, 3), axis=0)


def test_a_room_changes_the_sheet_the_pads_and_the_light_never_the_truth():
    base = render_view(Scene(L, D, grid().cream, 2, 1), "top", 1)
    assert Scene(L, D, grid().cream, 2, 1).look == DEFAULT_LOOK == Look("pale blue", "blue", "neutral", "soft")
    for sheet, rgb in SHEETS.items():
        r = render_view(Scene(L, D, grid().cream, 2, 1, Look(sheet=sheet)), "top", 1)
        b, g, red = _sheet_pixel(r)
        # the sheet's own colour, shaded by its wrinkles (0.74-0.98 of it) and nothing else
        assert all(0.7 * want <= got <= 1.02 * want for got, want in zip((red, g, b), rgb)), (sheet, (red, g, b))
        assert np.array_equal(r.limb, base.limb) and np.array_equal(r.cream, base.cream)
    # the pads: beside the limb in the top view, near its ends (10 % and 90 % of its length)
    x = int(round(IMAGE_SIZE[0] / 2 + (0.10 - 0.5) * L * PX_PER_M))
    y = int(round(IMAGE_SIZE[1] / 2 + (D[0] / 2 + 0.015) * PX_PER_M))  # 1.5 cm beside the limb, within the pad's 3 cm
    for holder, rgb in HOLDERS.items():
        r = render_view(Scene(L, D, grid().cream, 2, 1, Look(holder=holder)), "top", 1)
        b, g, red = r.image[y - 2:y + 3, x - 2:x + 3].reshape(-1, 3).mean(axis=0)
        hue = np.array([red, g, b]) / max(red + g + b, 1.0)
        want = np.array(rgb, float) / sum(rgb)
        assert np.abs(hue - want).max() < 0.03, (holder, (red, g, b))  # its colour's chromaticity, whatever its shading
    # the light: a warm lamp is redder and less blue on the sheet, cool daylight the reverse
    neutral = _sheet_pixel(render_view(Scene(L, D, grid().cream, 2, 1, Look(sheet="white")), "top", 1))
    for light in ("warm", "cool"):
        lit = _sheet_pixel(render_view(Scene(L, D, grid().cream, 2, 1, Look(sheet="white", light=light)), "top", 1))
        red_gain, _, blue_gain = LIGHTS[light]
        assert np.sign(lit[2] - neutral[2]) == np.sign(red_gain - 1) and np.sign(lit[0] - neutral[0]) == np.sign(blue_gain - 1)
    # the deep shadow darkens the sheet just below the limb more than the soft one
    edge = int(np.flatnonzero(base.limb[:, IMAGE_SIZE[0] // 2]).max())  # the limb's lower edge, mid-length
    below = (slice(edge + 3, edge + 15), slice(IMAGE_SIZE[0] // 2 - 20, IMAGE_SIZE[0] // 2 + 20))
    soft, deep = (render_view(Scene(L, D, grid().cream, 2, 1, Look(shadow=sh)), "top", 1).image[below].mean() for sh in ("soft", "deep"))
    assert deep < soft - 5, (soft, deep)
    with pytest.raises(ValueError, match="unknown scene factor 'plaid'"):
        Look(sheet="plaid")


def test_rooms_per_participant_meet_every_sheet_with_every_holder_and_every_light():
    for seed in (1, 20250):
        looks = [look_for(seed, i) for i in range(1, 17)]
        assert {(lk.sheet, lk.holder) for lk in looks} == {(s, h) for s in FACTORS["sheet"] for h in FACTORS["holder"]}
        assert {lk.light for lk in looks[:3]} == set(FACTORS["light"]) and {lk.shadow for lk in looks[:4]} == set(FACTORS["shadow"])
        assert [look_for(seed, i) for i in range(1, 17)] == looks  # the study's seed fixes them
    assert [look_for(1, i) for i in range(1, 17)] != [look_for(20250, i) for i in range(1, 17)]
