"""The before and after images of a trial: capture, storage (lossless, sha256, never overwritten),
automatic masks, the scores they give, refusals and what is outstanding."""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest

from skingrip_cli.errors import UsageError
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.study import images as IS
from skingrip_cli.study.scoring import outstanding
from skingrip_cli.study.study import init_study, open_study
from skingrip_cli.usecases.simulated_participant import enroll_simulated
from skingrip_cli.usecases.trial import run_trial


def test_images_are_stored_losslessly_with_sha256_and_each_retake_is_a_new_take(calibrated_pilot):
    with open_study(calibrated_pilot) as s:
        rng = np.random.default_rng(0)
        pixels = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
        a = IS.add_image(s, "P01", 1, 1, "top", "before", pixels, camera_source="test", camera_settings={"w": 64})
        b = IS.add_image(s, "P01", 1, 1, "top", "before", pixels[::-1].copy(), camera_source="test", camera_settings={})
        assert (a.take, b.take) == (1, 2) and a.path != b.path
        data = (s.root / a.path).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and hashlib.sha256(data).hexdigest() == a.sha256
        assert np.array_equal(IS.load_image(s, a), pixels)  # lossless
        assert [i.take for i in IS.current_images(s, "P01", 1, 1)] == [2]  # the newest take counts
        # a mask of the wrong size is refused, nothing stored
        with pytest.raises(UsageError, match="the mask is 10x10 pixels but image .* is 64x48"):
            IS.add_mask(s, a.id, np.zeros((10, 10), bool), "automatic")
        with pytest.raises(UsageError, match="needs the reviewer"):
            IS.add_mask(s, a.id, np.zeros((48, 64), bool), "reviewed")
        assert s.conn.execute("SELECT COUNT(*) FROM masks").fetchone()[0] == 0
        assert not (s.root / "masks").exists()
        # a file changed behind the tool's back is noticed when read
        (s.root / a.path).write_bytes(data[:-1] + b"\x00")
        with pytest.raises(Exception, match="changed after it was stored"):
            IS.load_image(s, a)


def test_a_sim_trial_captured_before_and_after_is_scored_from_its_masks(calibrated_pilot, cli):
    # the bare limb first (the simulated room is whatever the study's seed gave P01)
    assert cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference").code == 0
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "before", "--json")
    assert r.code == 0, r.output
    before = json.loads(r.out)
    assert before["attempt"] == 1 and [i["view"] for i in before["images"]] == ["top", "side", "bottom"]
    assert all(i["cream_px"] > 1000 and i["limb_px"] > i["cream_px"] for i in before["images"])
    with open_study(calibrated_pilot) as s:
        result = run_trial(s, "P01", 1, realtime=False)
        assert result.status == "completed"
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "after")
    assert r.code == 0, r.output
    assert "top view:" in r.out and "% cleaned (automatic masks" in r.out
    with open_study(calibrated_pilot) as s:
        images = IS.current_images(s, "P01", 1, 1)
        assert [(i.view, i.phase) for i in images] == [(v, p) for v in ("top", "side", "bottom") for p in ("before", "after")]
        for im in images:
            assert hashlib.sha256((s.root / im.path).read_bytes()).hexdigest() == im.sha256
            sources = sorted(m.source for m in IS.masks_of(s, im.id))
            assert sources == ["automatic", "truth"]  # the sim rig also keeps its true mask
            # each automatic mask keeps how far it can be trusted (the renderer's never doubted)
            [auto_mask] = [m for m in IS.masks_of(s, im.id) if m.source == "automatic"]
            assert auto_mask.confidence == 1.0 and auto_mask.doubts == () and not auto_mask.doubtful
            assert im.camera_source == f"sim:{im.view}" and im.rig == "sim"
        rows = s.conn.execute("SELECT view, area_before, area_after, percent, mask_before, mask_after FROM cleaning_scores"
                              " WHERE source='automatic' ORDER BY view").fetchall()
        assert len(rows) == 3
        for _view, ab, aa, pct, mb, ma in rows:
            m_b, m_a = IS.load_mask(s, IS.get_mask(s, mb)), IS.load_mask(s, IS.get_mask(s, ma))
            assert (m_b.sum(), m_a.sum()) == (ab, aa)  # the areas are the masks' pixels
            assert pct == pytest.approx((ab - aa) / ab * 100)
            assert IS.get_image(s, IS.get_mask(s, mb).image_id).phase == "before"
        # the automatic scores follow the simulator's own (the true cream) within a few points
        sim = dict(s.conn.execute("SELECT view, percent FROM cleaning_scores WHERE source='simulator'").fetchall())
        auto = {v: p for v, _, _, p, _, _ in rows}
        assert all(abs(auto[v] - sim[v]) < 6 for v in sim), (auto, sim)
        assert outstanding(s, "P01") == []


def test_an_after_image_without_a_before_is_refused_with_nothing_stored(calibrated_pilot, cli):
    with open_study(calibrated_pilot) as s:
        assert run_trial(s, "P01", 1, realtime=False).status == "completed"
        missing = outstanding(s, "P01")
        assert {(o.view, o.what) for o in missing} == {(v, "before and after images") for v in ("top", "side", "bottom")}
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "after")
    assert r.code == 2
    assert r.err.count("\n") == 1 and "has no before images: an after image cannot be scored" in r.err
    with open_study(calibrated_pilot) as s:
        assert s.conn.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 0
    assert not (calibrated_pilot / "images").exists()


@pytest.mark.parametrize("args, message", [
    (["--slot", "1", "--when", "during"], "--when must be before, after or reference"),
    (["--slot", "9", "--when", "before"], "no slot 9"),
    (["--slot", "1", "--when", "before", "--view", "front"], "unknown view 'front'"),
])
def test_bad_capture_requests_exit_2_with_nothing_stored(calibrated_pilot, cli, args, message):
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", *args)
    assert r.code == 2 and message in r.err, r.output
    assert not (calibrated_pilot / "images").exists()


def _hardware_study(tmp_path):
    from skingrip_cli.study import participants as P

    root = tmp_path / "hw"
    with init_study(root, load_protocol(protocol_path("pilot")), rig="hardware", seed=2) as s:
        P.enroll(s, "P01", P.validate_demographics(30, "f", 70, 170),
                 [P.validate_limb(s, "arm", 50, "6,7,8,9,10"), P.validate_limb(s, "leg", 40, "8,9,10,11,11")])
    return root


def _streams():
    """Three network cameras of a plain scene (MJPEG on 127.0.0.1), read through OpenCV."""
    from skingrip_cli.imaging.mjpeg import MjpegServer

    rng = np.random.default_rng(1)

    def frame():
        img = np.full((240, 320, 3), 90, np.uint8)
        cv2.rectangle(img, (40, 90), (280, 150), (150, 170, 200), -1)
        return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)

    return MjpegServer({"top": frame, "side": frame, "bottom": frame})


def _set_cameras(cli, root, server):
    r = cli("--study", root, "devices", "set", "--camera", f"top={server.url('top')}", "--camera", f"side={server.url('side')}",
            "--camera", f"bottom={server.url('bottom')}", "--camera-size", "320x240")
    assert r.code == 0, r.output


def test_a_camera_that_fails_is_named_and_the_other_views_are_kept(tmp_path, cli):
    """On the hardware rig: two cameras stream (MJPEG, read through OpenCV), the bottom one is dead."""
    root = _hardware_study(tmp_path)
    with _streams() as server:
        server.set_fault("bottom", "dead")
        _set_cameras(cli, root, server)
        r = cli("--study", root, "capture", "--participant", "P01", "--slot", "1", "--when", "before")
    assert r.code == 1
    assert "bottom NO IMAGE" in r.out and "bottom" in r.out.split("NO IMAGE:")[1]
    assert "--view bottom" in r.err
    with open_study(root) as s:
        got = IS.current_images(s, "P01", 1, 1)
        assert sorted(i.view for i in got) == ["side", "top"]
        assert all(i.camera_source.startswith("http://127.0.0.1:") and i.width == 320 for i in got)


def test_at_the_terminal_a_failed_camera_is_retaken_or_gone_without_only_when_the_operator_says(tmp_path, cli, monkeypatch, capsys):
    from skingrip_cli.cli.capture import take_images
    from skingrip_cli.errors import OperatorAbort

    root = _hardware_study(tmp_path)
    asked = []
    answers = iter(["r", "y", "q"])
    monkeypatch.setattr("builtins.input", lambda prompt="": asked.append(prompt) or next(answers))
    with _streams() as server:
        server.set_fault("bottom", "black")
        _set_cameras(cli, root, server)
        with open_study(root) as s:
            report = take_images(s, "P01", 1, "before", True)  # r: the bottom view again (still black), then y
            assert list(report.failed) == ["bottom"] and "black" in report.failed["bottom"]
            with pytest.raises(OperatorAbort, match="the bottom camera gave no image"):
                take_images(s, "P01", 1, "before", True)  # q: the operator stops
            takes = s.conn.execute("SELECT view, COUNT(*) FROM images GROUP BY view ORDER BY view").fetchall()
    assert asked[0] == "The bottom camera gave no image. [r = retake bottom, y = go on without the bottom view, q = stop] "
    assert len(asked) == 3
    # the retake asked for the bottom view only; the second call took top and side again (take 2)
    assert [tuple(t) for t in takes] == [("side", 2), ("top", 2)]
    out = capsys.readouterr().out
    assert out.count("bottom NO IMAGE") == 3


def test_on_the_emulated_rig_the_images_come_through_opencv_from_an_mjpeg_stream(tmp_path, cli):
    root = tmp_path / "emu"
    with init_study(root, load_protocol(protocol_path("pilot")), rig="emulated", seed=5) as s:
        enroll_simulated(s, "P01")
    assert cli("--study", root, "capture", "--participant", "P01", "--slot", "1", "--when", "reference").code == 0
    r = cli("--study", root, "capture", "--participant", "P01", "--slot", "1", "--when", "before", "--json")
    assert r.code == 0, r.output
    got = json.loads(r.out)["images"]
    assert [i["view"] for i in got] == ["top", "side", "bottom"]
    with open_study(root) as s:
        for im in IS.current_images(s, "P01", 1, 1):
            assert im.camera_source.startswith("http://127.0.0.1:") and im.camera_source.endswith(f"/{im.view}.mjpg")
            assert im.camera_settings["reported"]["backend"] != "SimCamera"
            auto, truth = (IS.latest_mask(s, im.id, k) for k in ("automatic", "truth"))
            # through JPEG the automatic mask (against the JPEG reference) still finds the simulated cream
            from skingrip_cli.quality import dice

            assert dice(IS.load_mask(s, auto), IS.load_mask(s, truth)) > 0.9


def test_a_views_region_of_interest_bounds_its_masks_and_is_in_the_images_provenance(calibrated_pilot, cli):
    """devices set --camera-roi top=...: nothing outside it is limb or cream; the image records it."""
    from skingrip_cli.study.devices import set_study_devices

    roi = (0, 0, 320, 480)  # the left half of the top view: the limb goes on beyond it
    with open_study(calibrated_pilot) as s:
        set_study_devices(s, cameras={"top": "0", "side": "1", "bottom": "2"}, camera_settings={"width": 640, "height": 480},
                          rois={"top": roi})
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "before", "--json")
    assert r.code == 0, r.output
    with open_study(calibrated_pilot) as s:
        by_view = {i.view: i for i in IS.current_images(s, "P01", 1, 1)}
        top = by_view["top"]
        assert top.camera_settings["asked"]["roi"] == list(roi)
        assert "roi" not in by_view["side"].camera_settings["asked"]
        [auto] = [m for m in IS.masks_of(s, top.id) if m.source == "automatic"]
        [truth] = [m for m in IS.masks_of(s, top.id) if m.source == "truth"]
        cream, true_cream = IS.load_mask(s, auto), IS.load_mask(s, truth)
        assert cream[:, 320:].sum() == 0 and true_cream[:, 320:].sum() > 1000  # cream beyond it: not counted
        assert cream[:, :320].sum() > 1000 and 0 < auto.limb_px <= 320 * 480
