"""skingrip label import: labelme and COCO labels become ``imported`` masks of a reviewer, all or
nothing. Also holds :func:`image_study`, the small study with synthetic images the review page
and agreement tests build on."""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pytest

from skingrip_cli import resources
from skingrip_cli.protocol import load_protocol
from skingrip_cli.study import images as IS
from skingrip_cli.study import participants as P
from skingrip_cli.study.attempts import finish_attempt, start_attempt
from skingrip_cli.study.study import init_study, open_study

W, H = 320, 240
VIEWS = ("top", "side", "bottom")
# cream blobs (centre x, centre y, radius x, radius y) per phase; the after keeps fewer, smaller ones
BLOBS = {
    "before": [(90, 120, 34, 26), (170, 110, 30, 22), (245, 128, 26, 20)],
    "after": [(170, 112, 14, 10)],
}


def draw(phase: str, view: str) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic camera image (a skin-coloured limb with white cream blobs) and its cream mask."""
    img = np.full((H, W, 3), (40, 38, 36), np.uint8)
    cv2.rectangle(img, (20, 70), (300, 170), (120, 150, 205), -1)  # limb (BGR skin)
    mask = np.zeros((H, W), np.uint8)
    shift = {"top": 0, "side": 6, "bottom": -6}[view]
    for cx, cy, rx, ry in BLOBS[phase]:
        cv2.ellipse(mask, (cx + shift, cy), (rx, ry), 15, 0, 360, 1, -1)
    img[mask > 0] = (245, 248, 250)
    return img, mask.astype(bool)


def image_study(root: Path, views=VIEWS, *, after: bool = True, attempts: int = 1) -> Path:
    """A pilot study with P01 enrolled, ``attempts`` completed attempts of slot 1, a before and an
    after image per view (a limb with cream blobs) and their automatic masks (the true blobs)."""
    loaded = load_protocol(resources.protocol_path("pilot"))
    with init_study(root, loaded, seed=7) as s:
        P.enroll(s, "P01", P.validate_demographics(30, "female", 70, 170),
                 [P.validate_limb(s, "arm", 49.4, [6.2, 7.0, 7.8, 8.6, 9.4]),
                  P.validate_limb(s, "leg", 38.9, [7.8, 9.2, 10.5, 11.2, 11.3])])
        for _ in range(attempts):
            aid, number = start_attempt(s, "P01", 1, None)
            finish_attempt(s, aid, "completed", 30.0)
            for view in views:
                for phase in ("before", "after") if after else ("before",):
                    img, mask = draw(phase, view)
                    row = IS.add_image(s, "P01", 1, number, view, phase, img, camera_source=f"test:{view}",
                                       camera_settings={"width": W, "height": H})
                    IS.add_mask(s, row.id, mask, "automatic")
        from skingrip_cli.study.scoring import rescore

        for number in range(1, attempts + 1):
            rescore(s, "P01", 1, number)
    return root


def mask_rows(root: Path) -> list[tuple]:
    conn = sqlite3.connect(f"file:{root / 'study.sqlite'}?mode=ro", uri=True)
    try:
        return conn.execute("SELECT id, image_id, source, reviewer, version, cream_px FROM masks ORDER BY id").fetchall()
    finally:
        conn.close()


def mask_files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in (root / "masks").rglob("*") if p.is_file())


def contours(mask: np.ndarray) -> list[np.ndarray]:
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return [c.reshape(-1, 2) for c in cs]


def labelme_doc(name: str, mask: np.ndarray, *, label="cream", extra_shapes=(), width=W, height=H) -> dict:
    shapes = [{"label": label, "points": c.astype(float).tolist(), "shape_type": "polygon", "group_id": None, "flags": {}}
              for c in contours(mask)]
    return {"version": "5.4.1", "flags": {}, "shapes": shapes + list(extra_shapes), "imagePath": f"..\\photos\\{name}",
            "imageData": None, "imageHeight": height, "imageWidth": width}


def coco_doc(items: list[tuple[str, np.ndarray]], *, width=W, height=H, rle_for: set[str] = frozenset()) -> dict:
    images, anns = [], []
    for k, (name, mask) in enumerate(items, 1):
        images.append({"id": k, "file_name": name, "width": width, "height": height})
        if name in rle_for:  # uncompressed RLE, column-major, runs starting with background
            flat = mask.T.reshape(-1).astype(np.uint8)
            change = np.flatnonzero(np.diff(flat)) + 1
            edges = np.concatenate([[0], change, [flat.size]])
            counts = np.diff(edges).tolist()
            if flat[0] == 1:
                counts = [0] + counts
            anns.append({"id": len(anns) + 1, "image_id": k, "category_id": 2, "iscrowd": 1,
                         "segmentation": {"counts": counts, "size": [height, width]}})
            continue
        for c in contours(mask):
            anns.append({"id": len(anns) + 1, "image_id": k, "category_id": 2, "iscrowd": 0,
                         "segmentation": [c.astype(float).reshape(-1).tolist()], "area": float(cv2.contourArea(c)),
                         "bbox": list(map(float, cv2.boundingRect(c)))})
        # a shape of another category that must not count
        anns.append({"id": len(anns) + 1, "image_id": k, "category_id": 1, "iscrowd": 0,
                     "segmentation": [[20.0, 70.0, 300.0, 70.0, 300.0, 170.0, 20.0, 170.0]]})
    return {"info": {"description": "CVAT export"}, "licenses": [], "images": images, "annotations": anns,
            "categories": [{"id": 1, "name": "limb", "supercategory": ""}, {"id": 2, "name": "cream", "supercategory": ""}]}


def name_of(view: str, phase: str) -> str:
    return IS.image_name("P01", 1, 1, view, phase, 1)


@pytest.fixture
def istudy(tmp_path) -> Path:
    return image_study(tmp_path / "study")


def test_labelme_directory_imports_within_1_percent(istudy, tmp_path, cli):
    d = tmp_path / "labelme"
    d.mkdir()
    known = {}
    for view in VIEWS:
        for phase in ("before", "after"):
            _, mask = draw(phase, view)
            mask = mask.copy()
            if phase == "after":
                mask[60:80, 40:90] = True  # differs from the automatic mask, so the import is seen
            known[(view, phase)] = mask
            (d / f"{view}-{phase}.json").write_text(json.dumps(labelme_doc(name_of(view, phase), mask, extra_shapes=[
                {"label": "limb", "points": [[20, 70], [300, 170]], "shape_type": "rectangle"}])))
    r = cli("label", "import", d, "--reviewer", "carol", "--study", istudy, "--json")
    assert r.code == 0, r.output
    doc = json.loads(r.out)
    assert len(doc["masks"]) == 6 and len(doc["scores"]) == 3 and doc["unscored"] == []
    with open_study(istudy) as s:
        for view in VIEWS:
            for phase in ("before", "after"):
                img = IS.image_by_name(s, name_of(view, phase))
                m = IS.latest_mask(s, img.id, "imported", "carol")
                assert m is not None and m.reviewer == "carol" and m.version == 2
                got = IS.load_mask(s, m)
                ref = known[(view, phase)]
                assert abs(int(got.sum()) - int(ref.sum())) <= 0.01 * ref.sum(), (view, phase, got.sum(), ref.sum())
                assert (got & ref).sum() / ref.sum() > 0.98
        # the score stored for carol is (A_b - A_a) / A_b of her stored masks
        row = s.conn.execute("SELECT * FROM cleaning_scores WHERE source='imported' AND reviewer='carol' AND view='top'").fetchone()
        b = IS.latest_mask(s, IS.image_by_name(s, name_of("top", "before")).id, "imported", "carol")
        a = IS.latest_mask(s, IS.image_by_name(s, name_of("top", "after")).id, "imported", "carol")
        assert row["percent"] == pytest.approx((b.cream_px - a.cream_px) / b.cream_px * 100)
        assert (row["mask_before"], row["mask_after"]) == (b.id, a.id)
        auto = s.conn.execute("SELECT percent FROM cleaning_scores WHERE source='automatic' AND view='top'").fetchone()[0]
        assert row["percent"] < auto - 1  # the added after cream shows


def test_coco_polygons_and_uncompressed_rle(istudy, tmp_path, cli):
    items = [(name_of(v, ph), draw(ph, v)[1]) for v in ("top", "side") for ph in ("before", "after")]
    f = tmp_path / "instances_default.json"
    f.write_text(json.dumps(coco_doc(items, rle_for={name_of("side", "before")})))
    r = cli("label", "import", f, "--reviewer", "dan", "--study", istudy)
    assert r.code == 0, r.output
    assert "4 masks" in r.out and "dan" in r.out
    with open_study(istudy) as s:
        for name, ref in items:
            m = IS.latest_mask(s, IS.image_by_name(s, name).id, "imported", "dan")
            got = IS.load_mask(s, m)
            assert abs(int(got.sum()) - int(ref.sum())) <= 0.01 * ref.sum(), (name, got.sum(), ref.sum())
            if name == name_of("side", "before"):
                assert (got == ref).all()  # RLE is exact
        n = s.conn.execute("SELECT COUNT(*) FROM cleaning_scores WHERE source='imported' AND reviewer='dan'").fetchone()[0]
        assert n == 2


def test_label_option_and_reviewer_from_environment(istudy, tmp_path, cli, monkeypatch):
    _, mask = draw("before", "top")
    f = tmp_path / "one.json"
    f.write_text(json.dumps(labelme_doc(name_of("top", "before"), mask, label="Schaum")))
    monkeypatch.setenv("SKINGRIP_OPERATOR", "erin")
    r = cli("label", "import", f, "--label", "schaum", "--study", istudy)
    assert r.code == 0, r.output
    assert mask_rows(istudy)[-1][2:4] == ("imported", "erin")


def compressed_rle_doc():
    d = coco_doc([(name_of("top", "before"), draw("before", "top")[1])])
    d["annotations"] = [{"id": 1, "image_id": 1, "category_id": 2, "iscrowd": 1,
                         "segmentation": {"counts": "PPc04N2M3N1O", "size": [H, W]}}]
    return d


BAD = {
    "unknown image": (lambda: labelme_doc("P01_slot-1_attempt-9_top_before.png", draw("before", "top")[1]),
                      "no image called 'P01_slot-1_attempt-9_top_before.png'"),
    "wrong size": (lambda: labelme_doc(name_of("top", "before"), draw("before", "top")[1], width=640, height=480),
                   "labelled at 640x480 pixels but the study's image"),
    "coco wrong size": (lambda: coco_doc([(name_of("top", "before"), draw("before", "top")[1])], width=321),
                        "labelled at 321x240 pixels"),
    "neither format": (lambda: {"hello": "world"}, "neither labelme JSON"),
    "no cream category": (lambda: {**coco_doc([(name_of("top", "before"), draw("before", "top")[1])]),
                                   "categories": [{"id": 1, "name": "limb"}]}, "no category named 'cream'"),
    "circle": (lambda: {**labelme_doc(name_of("top", "before"), draw("before", "top")[1]),
                        "shapes": [{"label": "cream", "points": [[10, 10], [20, 20]], "shape_type": "circle"}]},
               "is a circle; only polygon and rectangle"),
}


def _compressed_message():
    try:
        import pycocotools  # noqa: F401
    except ImportError:
        return "compressed RLE needs pycocotools"
    return None


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_inputs_store_nothing(istudy, tmp_path, cli, case):
    make, message = BAD[case]
    before_rows, before_files = mask_rows(istudy), mask_files(istudy)
    d = tmp_path / "in"
    d.mkdir()
    # a good file beside the bad one: it must not be stored either (all or nothing)
    (d / "a-good.json").write_text(json.dumps(labelme_doc(name_of("side", "before"), draw("before", "side")[1])))
    (d / "b-bad.json").write_text(json.dumps(make()))
    r = cli("label", "import", d, "--reviewer", "carol", "--study", istudy)
    assert r.code == 2, r.output
    assert message in r.err, r.err
    assert len([line for line in r.err.splitlines() if line.strip()]) == 1, r.err
    assert r.out == ""
    assert mask_rows(istudy) == before_rows and mask_files(istudy) == before_files


def test_not_json_twice_labelled_wrong_label_and_compressed_rle(istudy, tmp_path, cli, monkeypatch):
    before_rows, before_files = mask_rows(istudy), mask_files(istudy)
    junk = tmp_path / "junk.json"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00binary")
    r = cli("label", "import", junk, "--reviewer", "carol", "--study", istudy)
    assert r.code == 2 and "not JSON" in r.err, r.output
    text = tmp_path / "labels.json"
    text.write_text("{'shapes': []")
    r = cli("label", "import", text, "--reviewer", "carol", "--study", istudy)
    assert r.code == 2 and "not JSON" in r.err, r.output
    d = tmp_path / "twice"
    d.mkdir()
    for k in (1, 2):
        (d / f"{k}.json").write_text(json.dumps(labelme_doc(name_of("top", "before"), draw("before", "top")[1])))
    r = cli("label", "import", d, "--reviewer", "carol", "--study", istudy)
    assert r.code == 2 and "labelled twice" in r.err, r.output
    foam = tmp_path / "foam.json"  # every shape has another label: a wrong --label, not an image without cream
    foam.write_text(json.dumps(labelme_doc(name_of("top", "before"), draw("before", "top")[1], label="foam")))
    r = cli("label", "import", foam, "--reviewer", "carol", "--study", istudy)
    assert r.code == 2 and "no shape is labelled 'cream' (labels found: foam); give --label" in r.err, r.output
    expected = _compressed_message()
    if expected:
        f = tmp_path / "rle.json"
        f.write_text(json.dumps(compressed_rle_doc()))
        r = cli("label", "import", f, "--reviewer", "carol", "--study", istudy)
        assert r.code == 2 and expected in r.err, r.output
    monkeypatch.delenv("SKINGRIP_OPERATOR")  # the test session's operator would be the reviewer
    r = cli("label", "import", junk, "--study", istudy)
    assert r.code == 2 and "--reviewer" in r.err, r.output
    assert mask_rows(istudy) == before_rows and mask_files(istudy) == before_files


def test_after_without_a_before_is_refused(tmp_path, cli):
    root = image_study(tmp_path / "s", views=("top",))
    with open_study(root) as s:  # attempt 2 has only an after image of the top view
        aid, number = start_attempt(s, "P01", 1, None)
        finish_attempt(s, aid, "completed", 30.0)
        img, _ = draw("after", "top")
        IS.add_image(s, "P01", 1, number, "top", "after", img, camera_source="test:top", camera_settings={})
    before_rows, before_files = mask_rows(root), mask_files(root)
    f = tmp_path / "after.json"
    f.write_text(json.dumps(labelme_doc(IS.image_name("P01", 1, 2, "top", "after", 1), draw("after", "top")[1])))
    r = cli("label", "import", f, "--reviewer", "carol", "--study", root)
    assert r.code == 2, r.output
    assert "is an after image but P01 slot 1 attempt 2 has no before image of the top view" in r.err
    assert mask_rows(root) == before_rows and mask_files(root) == before_files
    # with a before image it imports (and says the view is not scored until its before is imported too)
    with open_study(root) as s:
        IS.add_image(s, "P01", 1, 2, "top", "before", draw("before", "top")[0], camera_source="test:top", camera_settings={})
    r = cli("label", "import", f, "--reviewer", "carol", "--study", root, "--json")
    assert r.code == 0, r.output
    doc = json.loads(r.out)
    assert len(doc["masks"]) == 1 and doc["scores"] == [] and "before and after" in doc["unscored"][0]["reason"]


def test_empty_labelme_file_is_an_empty_mask(istudy, tmp_path, cli):
    f = tmp_path / "clean.json"
    doc = labelme_doc(name_of("top", "after"), np.zeros((H, W), bool))
    assert doc["shapes"] == []
    f.write_text(json.dumps(doc))
    r = cli("label", "import", f, "--reviewer", "carol", "--study", istudy)
    assert r.code == 0, r.output
    assert mask_rows(istudy)[-1][2:] == ("imported", "carol", 2, 0)
    assert os.path.exists(istudy / "masks")
