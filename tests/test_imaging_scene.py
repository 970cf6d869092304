"""The sim rig's cameras (skingrip_cli.imaging.scene): geometry, the true masks, the cream's
coverage tracking the grid, per-frame variation and the VideoCapture-like SimCamera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skingrip_cli.imaging.scene import (
    IMAGE_SIZE,
    PX_PER_M,
    SKIN_TONES,
    Scene,
    SimCamera,
    cream_coverage,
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
