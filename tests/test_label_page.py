"""The review page in a real headless browser (Playwright driving Debian's Chromium): brush,
eraser, polygon, undo and save store new reviewed mask versions and rescore; a second reviewer;
the token; bad posts; ``skingrip label`` serving until Ctrl-C."""

from __future__ import annotations

import base64
import json
import math
import os
import signal
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import skingrip_executable
from skingrip_cli.analysis.agreement import agreement_summary
from skingrip_cli.study import images as IS
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.review import ReviewServer
from test_label_import import H, W, image_study, mask_files, mask_rows, name_of

CHROMIUM = "/usr/bin/chromium"
SCREENSHOT = "/tmp/label-page.png"
RADIUS = 12  # the page's default brush radius, image pixels


@pytest.fixture
def istudy(tmp_path) -> Path:
    return image_study(tmp_path / "study")


@pytest.fixture(scope="module")
def browser():
    assert os.path.exists(CHROMIUM), f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium; .ci/run does)"
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", state="attached", timeout=10_000)
    return page, errors


def saved(page, n):
    page.wait_for_selector(f"body[data-saves='{n}']", state="attached", timeout=10_000)


def shown(page, index):
    page.wait_for_selector(f"body[data-pair='{index}']", state="attached", timeout=10_000)


def to_screen(page, phase):
    box = page.locator(f"#canvas-{phase}").bounding_box()
    sx, sy = box["width"] / W, box["height"] / H
    return lambda x, y: (box["x"] + x * sx, box["y"] + y * sy)


def stroke(page, phase, x0, y0, x1, y1, steps=25):
    """A drag with the mouse from (x0, y0) to (x1, y1) in the image's pixels: a brush stroke, or a rectangle."""
    at = to_screen(page, phase)
    page.mouse.move(*at(x0, y0))
    page.mouse.down()
    page.mouse.move(*at(x1, y1), steps=steps)
    page.mouse.up()


def capsule(length):
    return 2 * RADIUS * length + math.pi * RADIUS ** 2


def newest(s, name):
    return IS.masks_of(s, IS.image_by_name(s, name).id)[-1]


def test_review_page_tools_save_and_second_reviewer(istudy, browser):
    with open_study(istudy) as s:
        auto_b = IS.latest_mask(s, IS.image_by_name(s, name_of("top", "before")).id, "automatic")
        auto_a = IS.latest_mask(s, IS.image_by_name(s, name_of("top", "after")).id, "automatic")
    with ReviewServer(istudy, "alice") as srv:
        assert srv.url.startswith("http://127.0.0.1:") and f"token={srv.token}" in srv.url
        page, errors = open_page(browser, srv.url)
        assert page.text_content("#progress") == "0 of 6 images reviewed"
        assert "pair 1 of 3" in page.text_content("#pair-title") and "top view" in page.text_content("#pair-title")
        keys = page.text_content("footer")
        for what in ("brush", "eraser", "polygon", "smaller / larger brush", "undo", "save the pair", "next pair", "previous pair"):
            assert what in keys
        assert "automatic 92.9 %" in page.text_content("#score")

        # brush: one stroke kept, a second one undone
        page.keyboard.press("e")
        page.keyboard.press("b")
        assert "active" in page.get_attribute("#tool-brush", "class")
        stroke(page, "after", 40, 30, 200, 30)
        stroke(page, "after", 40, 215, 200, 215)
        assert "unsaved" in page.text_content("#pair-title")
        page.keyboard.press("z")
        page.keyboard.press("s")
        saved(page, 1)
        with open_study(istudy) as s:
            mb, ma = newest(s, name_of("top", "before")), newest(s, name_of("top", "after"))
            assert (ma.source, ma.reviewer, ma.version, ma.based_on) == ("reviewed", "alice", 2, auto_a.id)
            assert (mb.source, mb.reviewer, mb.version, mb.based_on) == ("reviewed", "alice", 2, auto_b.id)
            assert mb.cream_px == auto_b.cream_px  # saved unchanged: the before is reviewed too
            grown = ma.cream_px - auto_a.cream_px
            assert abs(grown - capsule(160)) < 0.08 * capsule(160), grown
            m = IS.load_mask(s, ma)
            assert m[30, 120] and not m[215, 120]  # the undone stroke is not in it
            row = s.conn.execute("SELECT * FROM cleaning_scores WHERE source='reviewed' AND reviewer='alice' AND view='top'").fetchone()
            assert row["percent"] == pytest.approx((mb.cream_px - ma.cream_px) / mb.cream_px * 100)
            assert (row["mask_before"], row["mask_after"]) == (mb.id, ma.id)
        assert f"{row['percent']:.1f} %" in page.text_content("#score")
        assert f"{ma.cream_px} px cream" in page.text_content("#info-after")
        assert page.text_content("#progress") == "2 of 6 images reviewed"

        # eraser inside the painted band, then a polygon in an empty corner (Enter fills it)
        page.keyboard.press("e")
        stroke(page, "after", 70, 30, 130, 30)
        page.keyboard.press("p")
        at = to_screen(page, "after")
        for x, y in ((230, 190), (300, 190), (300, 230), (230, 230)):
            page.mouse.click(*at(x, y))
        page.keyboard.press("Enter")
        # an abandoned polygon (Esc) changes nothing
        page.mouse.click(*at(20, 200))
        page.mouse.click(*at(60, 200))
        page.keyboard.press("Escape")
        page.keyboard.press("s")
        saved(page, 2)
        with open_study(istudy) as s:
            v3 = newest(s, name_of("top", "after"))
            assert (v3.version, v3.based_on, v3.reviewer) == (3, ma.id, "alice")
            assert newest(s, name_of("top", "before")).id == mb.id  # the unchanged before is not saved again
            m3 = IS.load_mask(s, v3)
            assert m3[210, 265] and not m3[30, 100] and m3[30, 170] and not m3[200, 40]
            expected = ma.cream_px - capsule(60) + 70 * 40
            assert abs(v3.cream_px - expected) < 250, (v3.cream_px, expected)
            pct = s.conn.execute("SELECT percent FROM cleaning_scores"
                                 " WHERE source='reviewed' AND reviewer='alice' AND view='top'").fetchone()[0]
            assert pct == pytest.approx((mb.cream_px - v3.cream_px) / mb.cream_px * 100)
            assert IS.load_mask(s, ma)[30, 100]  # version 2 is still there, unchanged
        page.keyboard.press("s")
        assert page.text_content("#status") == "nothing to save: this pair is already saved"

        # the other pairs, saved as they are
        page.keyboard.press("n")
        shown(page, 1)
        assert "pair 2 of 3" in page.text_content("#pair-title")
        page.keyboard.press("s")
        saved(page, 3)
        page.keyboard.press("ArrowRight")
        shown(page, 2)
        page.keyboard.press("s")
        saved(page, 4)
        assert page.text_content("#progress") == "6 of 6 images reviewed"
        page.keyboard.press("ArrowLeft")
        page.keyboard.press("ArrowLeft")
        shown(page, 0)
        assert "pair 1 of 3" in page.text_content("#pair-title")
        page.keyboard.press("]")
        assert page.text_content("#size") == str(RADIUS + 2)
        page.mouse.move(*at(150, 120))
        page.screenshot(path=SCREENSHOT)
        assert errors == []
        page.close()

    # a second reviewer starts from the automatic masks, not from alice's
    with ReviewServer(istudy, "bob") as srv:
        page, errors = open_page(browser, srv.url)
        assert page.text_content("#progress") == "0 of 6 images reviewed"
        assert f"{auto_a.cream_px} px cream" in page.text_content("#info-after")
        stroke(page, "after", 40, 30, 120, 30)
        page.keyboard.press("s")
        saved(page, 1)
        page.keyboard.press("n")  # side view: a polygon closed by a double-click
        shown(page, 1)
        page.keyboard.press("p")
        at = to_screen(page, "after")
        for x, y in ((230, 190), (300, 190), (300, 230)):
            page.mouse.click(*at(x, y))
        page.mouse.dblclick(*at(230, 230))
        page.keyboard.press("s")
        saved(page, 2)
        page.keyboard.press("n")
        shown(page, 2)
        page.keyboard.press("s")
        saved(page, 3)
        assert page.text_content("#progress") == "6 of 6 images reviewed"
        assert errors == []
        page.close()
    with open_study(istudy) as s:
        side_auto = IS.latest_mask(s, IS.image_by_name(s, name_of("side", "after")).id, "automatic")
        side_bob = IS.latest_mask(s, side_auto.image_id, "reviewed", "bob")
        assert abs(side_bob.cream_px - side_auto.cream_px - 70 * 40) < 150, side_bob.cream_px - side_auto.cream_px
        assert IS.load_mask(s, side_bob)[210, 265]
        doc = agreement_summary(s)
    pair = next(p for p in doc["pairs"] if (p["a"], p["b"]) == ("alice", "bob"))
    assert pair["dice"]["n"] == 6 and 0 < pair["dice"]["min"] < 0.99 and pair["dice"]["median"] == 1.0
    assert sorted(d["dice"] < 1 for d in pair["dice"]["per_image"]) == [False] * 4 + [True] * 2
    assert pair["icc"]["n"] == 3 and isinstance(pair["icc"]["value"], float)
    assert Path(SCREENSHOT).stat().st_size > 10_000


def http(url, data=None, headers=None):
    req = urllib.request.Request(url, data=data, headers=headers or {}, method="POST" if data is not None else "GET")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def png(a) -> bytes:
    return IS.encode_png(a)


def test_token_is_required_on_every_route(istudy):
    with ReviewServer(istudy, "alice") as srv:
        b = srv.base_url
        body = json.dumps({"mask": "data:image/png;base64," + base64.b64encode(png(np.zeros((H, W), bool))).decode()}).encode()
        for path in ("/", "/static/review.js", "/api/state", "/api/image/1.png", "/api/mask/1.png"):
            assert http(b + path)[0] == 403, path
            assert http(b + path + "?token=wrong")[0] == 403, path
            assert http(b + path + "?token=" + srv.token)[0] == 200, path
        code, text = http(b + "/api/image/1/mask", body, {"Content-Type": "application/json"})
        assert code == 403 and b"token" in text
        assert http(b + "/api/state", headers={"X-Review-Token": srv.token})[0] == 200
        html = http(srv.url)[1].decode()
        assert "https://" not in html and "http://" not in html  # nothing from the network
    assert [r[2] for r in mask_rows(istudy)] == ["automatic"] * 6


def test_bad_posts_are_refused_and_store_nothing(istudy):
    rows, files = mask_rows(istudy), mask_files(istudy)
    with ReviewServer(istudy, "alice") as srv:
        def post(image_id, payload, based_on=None):
            url = f"{srv.base_url}/api/image/{image_id}/mask?token={srv.token}"
            if isinstance(payload, bytes):
                return http(url + (f"&based_on={based_on}" if based_on else ""), payload, {"Content-Type": "image/png"})
            return http(url, json.dumps(payload).encode(), {"Content-Type": "application/json"})

        def data_url(b):
            return "data:image/png;base64," + base64.b64encode(b).decode()

        good = png(np.zeros((H, W), bool))
        cases = [
            (post(1, {"mask": data_url(png(np.zeros((H, W + 1), bool)))}), "the mask is 321x240 pixels but the image is 320x240"),
            (post(1, png(np.zeros((100, 100), bool))), "the mask is 100x100 pixels"),
            (post(999, {"mask": data_url(good)}), "no image 999"),
            (post(1, {"mask": data_url(b"GIF89a....")}), "not a PNG"),
            (post(1, b"\xff\xd8\xff\xe0 jpeg"), "not a PNG"),
            (post(1, {"mask": "data:image/png;base64,@@@"}), "not valid base64"),
            (post(1, {"mask": "hello"}), "expected a data URL"),
            (post(1, {"mask": data_url(good), "based_on": 2}), "mask 2 belongs to another image"),
            (post(1, {"mask": data_url(good), "based_on": 777}), "no mask 777"),
            (post(1, good, based_on="x"), "based_on must be a mask id"),
        ]
        for (code, body), message in cases:
            assert code == 400, (code, body)
            assert message in json.loads(body)["error"], body
        assert mask_rows(istudy) == rows and mask_files(istudy) == files
        # a good raw-bytes post is stored (RGBA PNGs count opaque bright pixels)
        rgba = np.zeros((H, W, 4), np.uint8)
        rgba[10:20, 10:30] = (255, 255, 255, 255)
        rgba[30:40, 10:30] = (255, 255, 255, 0)  # transparent: not cream
        ok, buf = cv2.imencode(".png", rgba)
        code, body = post(1, buf.tobytes(), based_on=1)
        assert code == 200, body
        doc = json.loads(body)
        assert (doc["cream_px"], doc["based_on"], doc["version"], doc["reviewer"]) == (200, 1, 2, "alice")
        assert doc["progress"]["text"] == "1 of 6 images reviewed"
    assert len(mask_rows(istudy)) == len(rows) + 1


def test_label_serves_until_ctrl_c(istudy, cli, monkeypatch):
    env = {k: v for k, v in os.environ.items() if k not in ("SKINGRIP_STUDY", "SKINGRIP_OPERATOR")}
    proc = subprocess.Popen([skingrip_executable(), "label", "--study", str(istudy), "--reviewer", "alice", "--no-browser",
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("Review page for alice: http://127.0.0.1:"), line + proc.stderr.read()
        url = line.split(": ", 1)[1].strip()
        code, body = http(url)
        assert code == 200 and b"Cream mask review" in body
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out.strip().endswith("review server stopped") and "Traceback" not in err
    monkeypatch.delenv("SKINGRIP_OPERATOR")  # the test session's operator would be the reviewer
    r = cli("label", "--study", istudy, "--no-browser")
    assert r.code == 2 and "--reviewer" in r.err


def test_a_doubted_mask_comes_first_on_the_page_with_its_reasons(tmp_path, browser):
    from test_label_import import image_study as make
    from test_mask_doubt import DOUBT, _after_images

    root = make(tmp_path / "study", after=False)
    _after_images(root, "bottom")
    with ReviewServer(root, "alice") as srv:
        page, errors = open_page(browser, srv.url)
        assert "bottom view" in page.text_content("#pair-title") and "pair 1 of 3" in page.text_content("#pair-title")
        info = page.text_content("#info-after")
        assert "automatic mask doubtful" in info and DOUBT.reasons[0] in info and "waits for your review" in info
        assert "doubtful" not in page.text_content("#info-before")  # the before mask was trusted
        assert "automatic: not scored (the automatic mask of the bottom view is doubtful" in page.text_content("#score")
        page.screenshot(path="/tmp/label-page-doubt.png")
        page.keyboard.press("n")  # the next pair: trusted, no doubt shown
        assert "top view" in page.text_content("#pair-title") and "doubtful" not in page.text_content("#info-after")
        assert errors == []


# ---------------------------------------------------------------- the reference beside each pair


def reference_study(root: Path, cli) -> Path:
    """The calibrated pilot study with the bare arm's reference views (slot 1, taken twice: the
    newest take counts), the before images of slot 1 (arm) and of slot 2 (leg: no reference)."""
    for when in ("reference", "reference", "before"):
        r = cli("--study", root, "capture", "--participant", "P01", "--slot", "1", "--when", when)
        assert r.code == 0, r.output
    r = cli("--study", root, "capture", "--participant", "P01", "--slot", "2", "--when", "before")
    assert r.code == 0, r.output
    with open_study(root) as s:
        assert [row[0] for row in s.conn.execute("SELECT limb FROM schedule WHERE participant='P01' AND slot IN (1, 2)"
                                                 " ORDER BY slot")] == ["arm", "leg"]
    return root


def newest_references(root: Path) -> dict:
    with open_study(root) as s:
        return {i.view: i for i in IS.current_images(s, "P01", 1, 0, phases=(IS.REFERENCE,))}


def test_state_carries_each_pairs_reference_and_serves_it(calibrated_pilot, cli):
    from skingrip_cli.usecases.review import ReviewSession

    root = reference_study(calibrated_pilot, cli)
    refs = newest_references(root)
    assert {i.take for i in refs.values()} == {2}
    session = ReviewSession(root, "alice")
    try:
        st = session.state()
        pairs = {(p["slot"], p["view"]): p for p in st["pairs"]}
        assert set(pairs) == {(slot, v) for slot in (1, 2) for v in ("top", "side", "bottom")}
        for view, ref in refs.items():
            doc = pairs[(1, view)]["reference"]
            assert doc == {"id": ref.id, "name": f"P01_slot-1_{view}_reference_take-2.png", "view": view, "phase": "reference",
                           "take": 2, "slot": 1, "width": ref.width, "height": ref.height, "captured_at": ref.captured_at}
            assert pairs[(2, view)]["reference"] is None  # the leg has no reference
            assert session.image_png(ref.id) == (root / ref.path).read_bytes()  # the image route serves references
        assert st["progress"]["total"] == 6  # the references are no images to review
        assert all(p["reference"] is None or "mask_id" not in p["reference"] for p in st["pairs"])
        flags = [p["doubtful"] for p in st["pairs"]]
        assert flags == sorted(flags, reverse=True)  # the doubtful pairs first
        assert st["cameras"] == {}  # the sim rig's cameras are not set in the study
    finally:
        session.close()


def test_the_reference_is_shown_beside_each_pair(calibrated_pilot, cli, browser):
    root = reference_study(calibrated_pilot, cli)
    refs = newest_references(root)
    r = cli("--study", root, "devices", "set", "--camera", "top=0", "--camera-size", "640x480", "--camera-roi", "top=96,120,448,240")
    assert r.code == 0, r.output
    with ReviewServer(root, "alice") as srv:
        pairs = srv.session.state()["pairs"]
        page, errors = open_page(browser, srv.url)
        assert page.text_content("#panel-reference h3") == "Reference (bare limb, no cream)"
        seen = set()
        for index, pair in enumerate(pairs):
            if index:
                page.keyboard.press("n")  # the keys still move between pairs
                shown(page, index)
            title = page.text_content("#pair-title")
            assert f"slot {pair['slot']}" in title and f"{pair['view']} view" in title
            box = page.text_content("#box-reference")
            if pair["slot"] == 2:
                assert page.locator("#reference-img").count() == 0
                assert f"no reference taken of this limb's {pair['view']} view" in box
                continue
            ref = refs[pair["view"]]
            img = page.locator("#reference-img")
            img.wait_for(state="visible")
            page.wait_for_function("document.getElementById('reference-img').complete")
            assert img.evaluate("i => i.naturalWidth") == ref.width and img.evaluate("i => i.naturalHeight") == ref.height
            assert img.get_attribute("src").startswith(f"/api/image/{ref.id}.png?token=")
            assert "no reference" not in box and ref.path.endswith(page.text_content("#info-reference").split(" · ")[0])
            # beside the pair: right of the after panel, on the same row as the before image, all within the window
            before, after, shot = (page.locator(sel).bounding_box() for sel in ("#canvas-before", "#panel-after", "#reference-img"))
            assert shot["x"] > after["x"] + after["width"] and abs(shot["y"] - before["y"]) < 2
            assert shot["x"] + shot["width"] <= 1280 and shot["width"] > 300
            outline = page.locator("#box-reference .roi-outline")
            assert outline.is_visible() == (pair["view"] == "top")  # the view's region of interest, where one is set
            seen.add(pair["view"])
            if pair["view"] == "top":
                assert outline.evaluate("o => [o.style.left, o.style.top, o.style.width, o.style.height]") == ["15%", "25%", "70%", "50%"]
                page.screenshot(path="/tmp/review_ref.png")
        assert seen == {"top", "side", "bottom"}
        assert errors == []
        page.close()


# ---------------------------------------------------------------- the region of interest


def cameras_set(root: Path, cli, views=("top", "side")) -> None:
    """The study's cameras for ``views`` (the test images' size, 320x240); the others stay unset."""
    args = [a for k, v in enumerate(views) for a in ("--camera", f"{v}={k}")]
    r = cli("--study", root, "devices", "set", *args, "--camera-size", f"{W}x{H}")
    assert r.code == 0, r.output


def rois(root: Path) -> dict:
    """Each view's region of interest as ``devices show`` has it, and the cameras' row count."""
    from skingrip_cli.study.devices import devices_document

    with open_study(root) as s:
        cams = devices_document(s)["cameras"]
        n = s.conn.execute("SELECT COUNT(*) FROM cameras").fetchone()[0]
    return {v: c["settings"].get("roi") for v, c in cams.items()} | {"rows": n}


def test_a_region_of_interest_drawn_on_the_page_is_stored_with_the_cameras(istudy, cli, browser):
    cameras_set(istudy, cli)
    before = rois(istudy)
    assert before == {"top": None, "side": None, "rows": 2}
    with ReviewServer(istudy, "alice") as srv:
        page, errors = open_page(browser, srv.url)
        assert "r" in page.locator("footer dt").all_text_contents()
        assert "region of interest of this view" in page.text_content("footer")
        assert "top view" in page.text_content("#pair-title")
        assert "no region of interest for the top view" in page.text_content("#roi")
        assert "no reference taken of this limb's top view" in page.text_content("#box-reference")

        # Esc drops a drawn region: nothing is stored
        page.keyboard.press("r")
        stroke(page, "before", 10, 10, 100, 100, steps=10)
        page.keyboard.press("Escape")
        assert page.text_content("#status") == "region of interest not changed"
        assert rois(istudy) == before

        # r, a drag on the after image (ending beyond it: clamped to the image), Enter stores it
        page.keyboard.press("r")
        assert "active" in page.get_attribute("#roi-draw", "class")
        stroke(page, "after", 40, 50, 280, 200, steps=10)
        drawing = page.text_content("#roi")
        assert drawing.startswith("drawing the top view's region of interest ") and drawing.endswith("Enter saves it, Esc cancels")
        page.keyboard.press("Enter")
        page.wait_for_selector("body[data-roi-saves='1']", state="attached", timeout=10_000)
        got = rois(istudy)
        assert got["side"] is None and got["rows"] == 3
        assert all(abs(a - b) <= 1 for a, b in zip(got["top"], (40, 50, 240, 150), strict=True)), got
        roi_text = ",".join(map(str, got["top"]))
        assert page.text_content("#status") == f"saved the top view's region of interest: {roi_text} (x,y,w,h px)"
        assert f"top view's region of interest: {roi_text}" in page.text_content("#roi")
        assert "active" not in page.get_attribute("#roi-draw", "class")
        page.screenshot(path="/tmp/review_roi.png")
        # its outline is drawn on both images of the view (the stored colour, #ff8c1a, on its left edge)
        x, y, _, h = got["top"]
        for phase in ("before", "after"):
            rgb = page.evaluate("([id, x, y]) => Array.from(document.getElementById(id).getContext('2d')"
                                ".getImageData(x, y, 1, 1).data)", [f"canvas-{phase}", x, y + h // 2])
            assert rgb[0] > 200 and 100 < rgb[1] < 180 and rgb[2] < 80, (phase, rgb)

        # the tools work again after it: a stroke saves a mask
        stroke(page, "after", 40, 30, 120, 30)
        page.keyboard.press("s")
        saved(page, 1)

        # the bottom view has no camera set: refused with the library's message, nothing written
        page.keyboard.press("n")
        page.keyboard.press("n")
        shown(page, 2)
        assert "bottom view" in page.text_content("#pair-title")
        assert "no bottom camera is set in this study" in page.text_content("#roi")
        page.keyboard.press("r")
        stroke(page, "before", 20, 20, 200, 150, steps=10)
        page.keyboard.press("Enter")
        page.wait_for_selector("#status.error", timeout=10_000)
        status = page.text_content("#status")
        assert status.startswith("region of interest not saved: ") and "no bottom camera is set" in status, status
        assert rois(istudy) == got
        page.screenshot(path="/tmp/review_roi_refused.png")
        page.keyboard.press("Escape")
        assert errors == ["Failed to load resource: the server responded with a status of 400 (BAD REQUEST)"]  # the refusal
        page.close()


def test_a_region_of_interest_the_library_refuses_is_a_400_and_writes_nothing(istudy, cli):
    cameras_set(istudy, cli)
    before = rois(istudy)
    with open_study(istudy) as s:
        top = next(i for i in IS.current_images(s) if i.view == "top")
        side = next(i for i in IS.current_images(s) if i.view == "side")
    with ReviewServer(istudy, "alice") as srv:
        def post(view, doc, token=srv.token):
            code, body = http(f"{srv.base_url}/api/camera/{view}/roi?token={token}", json.dumps(doc).encode(),
                              {"Content-Type": "application/json"})
            return code, json.loads(body)

        code, body = post("top", {"roi": [40, 50, 240, 150]}, token="wrong")
        assert code == 403 and "token" in body["error"]
        cases = [
            (post("top", {"roi": [300, 200, 100, 100], "image_id": top.id}),
             "region of interest 300,200,100,100 reaches beyond the 320x240 image"),
            (post("top", {"roi": [0, 0, 0, 10]}), "w and h > 0"),
            (post("top", {"roi": [1, 2, 3]}), "expected [x, y, w, h] in whole pixels"),
            (post("top", {"roi": [1.5, 2, 3, 4]}), "expected [x, y, w, h] in whole pixels"),
            (post("top", {"roi": "40,50,240,150"}), "expected [x, y, w, h] in whole pixels"),
            (post("top", {"area": [1, 2, 3, 4]}), 'post JSON {"roi"'),
            (post("front", {"roi": [1, 2, 3, 4]}), "unknown camera view 'front'"),
            (post("bottom", {"roi": [1, 2, 3, 4]}), "no bottom camera is set"),
            (post("top", {"roi": [1, 2, 3, 4], "image_id": side.id}), "is of the side view, not the top view"),
            (post("top", {"roi": [1, 2, 3, 4], "image_id": 999}), "no image 999"),
        ]
        for (code, body), message in cases:
            assert code == 400 and message in body["error"], (code, body, message)
            assert body["error"].endswith("nothing was changed") or "nothing was stored" in body["error"], body
        assert rois(istudy) == before
        code, body = post("top", {"roi": [40, 50, 240, 150], "image_id": top.id})
        assert code == 200 and body["roi"] == [40, 50, 240, 150] and body["cameras"]["top"]["roi"] == [40, 50, 240, 150]
        assert rois(istudy) == {"top": [40, 50, 240, 150], "side": None, "rows": 3}
        assert srv.session.state()["cameras"]["top"] == {"width": W, "height": H, "roi": [40, 50, 240, 150], "version": 2}
        code, body = post("top", {"roi": None})  # null clears it, as --camera-roi top=none does
        assert code == 200 and body["roi"] is None
    assert rois(istudy) == {"top": None, "side": None, "rows": 4}
