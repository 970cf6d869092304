"""The simulator's washcloth mechanisms (skingrip_cli/sim/washcloth.py), one test each, and the
simulated study against the paper's cleaning results (issue 16)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skingrip_cli.effectors.geometry import BaselineGeometry
from skingrip_cli.interfaces import Pose
from skingrip_cli.profiles import Washcloth, load_profile
from skingrip_cli.sim import washcloth
from skingrip_cli.sim.cleaning import CreamGrid
from skingrip_cli.sim.limb import Limb

BARE = Washcloth()


def _top_pass(radius: float, cloth) -> dict:
    """One baseline pass along the top of a straight limb, the face on the skin."""
    limb = Limb(0.4, [2 * radius] * 5)
    grid = CreamGrid(limb.length, 5, [2, 3, 4])
    geom, load = BaselineGeometry(), 0.0
    for y in np.arange(0.0, limb.length, 0.004):
        pose = Pose(y=float(y), z=radius)
        load += washcloth.wipe(grid, cloth, pose, geom.wipe(pose, None, limb, 0.0), radius, load)
    return {v: grid.percent(v) for v in ("top", "side", "bottom")} | {"load": load}


def test_drape_cleans_past_the_tools_edges_and_less_far_around_a_thicker_limb():
    cloth = Washcloth(drape_m=0.08, drape_strength=0.6)
    bare, draped = _top_pass(0.039, BARE), _top_pass(0.039, cloth)
    assert draped["side"] > bare["side"] + 10 and draped["top"] >= bare["top"]
    rows = washcloth.drape(np.array([[-0.5, 0.0, 0.5], [0.1, 0.2, 0.3]]), np.array([[0.2, 1.0, 0.2], [0.0, 0.0, 0.0]]),
                           [0.04, 0.04], cloth)
    (ang, idle_ang), (st, idle_st) = rows
    assert math.isclose(ang.max(), 0.5 + 0.08 / 0.04) and math.isclose(ang.min(), -ang.max())  # drape_m / r radians on
    assert st[3] == pytest.approx(0.6 * (1 - 1 / 12))  # from the strongest contact, falling along the cloth
    assert not idle_st.any()  # a tick that wipes nowhere drags no cloth
    ang, _ = washcloth.drape(np.zeros((2, 1)), np.ones((2, 1)), [0.03, 0.05], cloth)
    assert ang[0].max() > ang[1].max()  # the same cloth reaches a smaller angle around a thicker limb


def test_foam_compliance_grips_light_contact_more_than_linearly():
    c = np.array([0.0, 0.25, 0.5, 1.0])
    soft = washcloth.foam_strength(c, Washcloth(foam_press_m=0.003))
    assert soft[0] == 0.0 and soft[-1] == pytest.approx(1.0) and soft[1] > 0.25 and np.all(np.diff(soft) > 0)
    assert np.array_equal(washcloth.foam_strength(c, BARE), c)  # without it: the geometry's linear strength
    assert _top_pass(0.039, Washcloth(foam_press_m=0.003))["side"] > _top_pass(0.039, BARE)["side"]


def test_a_loaded_cloth_takes_up_less():
    cloth = Washcloth(capacity_cm2=200)
    assert washcloth.pickup_share(0.0, cloth) == 1.0 and washcloth.pickup_share(200.0, cloth) == 0.5
    assert washcloth.pickup_share(1e6, BARE) == 1.0
    loaded, free = _top_pass(0.039, cloth), _top_pass(0.039, BARE)
    assert loaded["top"] < free["top"] - 5 and 0 < loaded["load"] < free["load"]


def test_the_profiles_carry_the_washcloth():
    for name in ("skingrip", "baseline"):
        cloth = load_profile(name).washcloth
        assert cloth is not None and cloth.drape_m > 0 and cloth.capacity_cm2


# The paper's Section V-A: mean cleaning % over all views, and the baseline's bottom view.
PAPER = {("skingrip", "arm", "all"): 88.8, ("skingrip", "leg", "all"): 81.4, ("baseline", "arm", "all"): 63.4,
         ("baseline", "leg", "all"): 55.4, ("baseline", "arm", "bottom"): 38.7, ("baseline", "leg", "bottom"): 34.7}


@pytest.mark.sim_study
def test_the_demos_twelve_participants_clean_as_in_the_paper(tmp_path):
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.resources import protocol_path
    from skingrip_cli.study.study import init_study
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.demo import cleaning_table
    from skingrip_cli.usecases.simulated_participant import enroll_simulated
    from skingrip_cli.usecases.trial import run_trial

    loaded = load_protocol(protocol_path("skingrip-study"))
    study = init_study(tmp_path / "s", loaded, seed=loaded.protocol.randomization.seed)
    per: dict = {}
    with study:
        for k in range(1, 13):
            pid = f"P{k:02d}"
            limbs = {m.limb: m for m in enroll_simulated(study, pid)}
            for e in ("skingrip", "baseline"):
                calibrate_auto(study, pid, e)
            for _ in range(8):
                r = run_trial(study, pid, realtime=False)
                assert r.status == "completed", r.reason
                m = limbs[r.limb]
                per.setdefault((r.effector, r.limb), []).append((np.mean(m.diameters_cm), m.length_cm, np.mean(list(r.cleaning.values()))))
        table = cleaning_table(study)
    for (eff, limb, view), paper in PAPER.items():
        assert abs(table[(eff, limb)][view] - paper) <= 5, (eff, limb, view, table[(eff, limb)][view], paper)
    for limb in ("arm", "leg"):
        b = table[("baseline", limb)]
        assert b["top"] > b["side"] > b["bottom"], b
        assert min(table[("skingrip", limb)][v] for v in ("top", "side", "bottom")) > (84 if limb == "arm" else 76)

    def slope(eff, limb, x):
        pts = np.array(per[(eff, limb)])
        return np.polyfit(pts[:, x], pts[:, 2], 1)[0]

    assert slope("baseline", "arm", 0) < -1.0  # the baseline falls as the arm's diameter grows (% per cm)
    assert abs(slope("skingrip", "arm", 0)) < abs(slope("baseline", "arm", 0))  # the SkinGrip's stays flatter
    assert abs(slope("skingrip", "arm", 0)) < 3.0 and abs(slope("skingrip", "leg", 0)) < 6.0
    assert -1.0 < slope("skingrip", "leg", 1) < 0.0  # a slight fall with leg length (% per cm)


@pytest.mark.parametrize("effector", ["skingrip", "baseline"])
def test_wipes_deferred_in_batches_leave_the_cream_and_cloth_of_tick_by_tick_bit_for_bit(effector):
    """World.defer_wipes (trials not paced to the clock) wipes a batch of ticks at once: the same
    cream, cloth load and cleaning figures as applying every tick's wipe at once."""
    from skingrip_cli.sim.world import WIPE_BATCH, World

    profile = load_profile(effector)
    worlds = [World(profile, 45.0, [6.1, 6.9, 7.6, 8.4, 9.1], [2, 3, 4], 5, seed=3) for _ in range(2)]
    worlds[1].defer_wipes()
    ticks = WIPE_BATCH + 150  # one full batch and a part
    for w in worlds:
        r = w.limb.radius(0.05)
        w.place(Pose(y=0.05, z=r - 0.004, gamma=0.02), theta=[3.0, 3.2] if profile.motors else None)
        for i in range(ticks):
            if i == ticks // 2:
                w.new_pass()  # a trajectory's end: the deferred wipes before it count in the pass before
            w.command(Pose(y=0.4, z=r - 0.004 + 0.003 * math.sin(i / 9), x=0.002 * math.cos(i / 7), alpha=0.01,
                           gamma=0.05 * math.sin(i / 11), beta=0.3 * (i > ticks // 2)), 0.04)
            w.advance(0.1)
    now, deferred = worlds
    assert deferred._wipes and len(deferred._wipes) < WIPE_BATCH  # some still pending until looked at
    assert np.array_equal(deferred.cream.cream, now.cream.cream) and np.array_equal(deferred.cream.touched, now.cream.touched)
    assert deferred.cloth_load == now.cloth_load > 0
    assert deferred.cleaning_percent() == now.cleaning_percent() and now.cleaning_percent()["top"] > 10
