"""Cream masks labelled elsewhere, imported as source ``imported`` with the reviewer's name.

Two formats:

* **labelme** JSON: one file per image (or a directory of them): ``imagePath``, ``imageWidth``,
  ``imageHeight``, ``shapes[]`` with ``label``, ``points`` and ``shape_type`` (``polygon`` or
  ``rectangle``);
* **COCO** JSON (what CVAT exports): ``images[]`` (id, file_name, width, height),
  ``annotations[]`` (image_id, category_id, ``segmentation`` as polygons - a list of flat
  ``[x1, y1, x2, y2, ...]`` lists - or RLE ``{"counts", "size"}``; a bounding box alone is a
  rectangle) and ``categories[]`` (id, name).

Only shapes (categories) named ``label`` (default ``cream``, case-insensitive) count; their
union is the mask, rasterised with ``cv2.fillPoly``. An image listed without any such shape
is imported as an empty mask (no cream seen). Images are matched by base file name with the
study's stored images.

Everything is checked before anything is stored (all or nothing): a file that is not JSON or
neither format, an image the study does not hold, a size that differs from the stored image, an
image labelled twice, an unsupported shape, an after image whose attempt has no before image of
that view (its mask could never be scored) - each is a :class:`UsageError` with one message, and
nothing is written. Nothing here prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skingrip_cli.errors import UsageError
from skingrip_cli.study import images as IS
from skingrip_cli.study.study import Study

SHIFT = 4  # fillPoly's fractional bits: vertices to 1/16 pixel


@dataclass
class Planned:
    image: IS.ImageRow
    mask: np.ndarray
    origin: str  # "file.json" or "file.json: image 'x.png'"
    shapes: int


def _read_json(path: Path):
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not JSON (not UTF-8 text); nothing was imported") from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read it: {exc.strerror}; nothing was imported") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}: not JSON ({exc.msg} at line {exc.lineno}); nothing was imported") from None


def kind_of(doc) -> str | None:
    if isinstance(doc, dict) and "shapes" in doc and "imagePath" in doc:
        return "labelme"
    if isinstance(doc, dict) and isinstance(doc.get("images"), list) and "annotations" in doc:
        return "coco"
    return None


def _points(where: str, pts) -> np.ndarray:
    try:
        a = np.asarray(pts, dtype=float)
    except (TypeError, ValueError):
        raise UsageError(f"{where}: points are not numbers; nothing was imported") from None
    if a.ndim != 2 or a.shape[1] != 2 or not np.isfinite(a).all():
        raise UsageError(f"{where}: points must be [[x, y], ...] numbers; nothing was imported")
    return a


def _fill(mask: np.ndarray, polygon: np.ndarray) -> None:
    import cv2

    if len(polygon) < 3:
        return
    pts = np.round(polygon * (1 << SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=SHIFT)


def _rectangle(a: np.ndarray) -> np.ndarray:
    (x0, y0), (x1, y1) = a.min(axis=0), a.max(axis=0)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _same(label, want: str) -> bool:
    return isinstance(label, str) and label.strip().lower() == want


def _size(where: str, img: IS.ImageRow, width, height) -> None:
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError):
        raise UsageError(f"{where}: the image width/height are missing or not numbers; nothing was imported") from None
    if (w, h) != (img.width, img.height):
        raise UsageError(f"{where}: labelled at {w}x{h} pixels but the study's image {img.path} is {img.width}x{img.height};"
                         " nothing was imported")


def _image(study: Study, where: str, name) -> IS.ImageRow:
    if not isinstance(name, str) or not name.strip():
        raise UsageError(f"{where}: no image file name; nothing was imported")
    img = IS.image_by_name(study, name)
    if img is None:
        base = Path(name.replace("\\", "/")).name
        raise UsageError(f"{where}: the study has no image called {base!r} (images are matched by file name, e.g. "
                         f"{IS.image_name('P01', 1, 1, 'top', 'before', 1)}); nothing was imported")
    return img


def _labelme(study: Study, path: Path, doc: dict, label: str) -> tuple[Planned, set[str]]:
    where = str(path)
    img = _image(study, where, doc.get("imagePath"))
    _size(where, img, doc.get("imageWidth"), doc.get("imageHeight"))
    shapes = doc.get("shapes")
    if not isinstance(shapes, list):
        raise UsageError(f"{where}: 'shapes' is not a list; nothing was imported")
    mask = np.zeros((img.height, img.width), np.uint8)
    seen: set[str] = set()
    used = 0
    for i, s in enumerate(shapes):
        if not isinstance(s, dict):
            raise UsageError(f"{where}: shape {i + 1} is not an object; nothing was imported")
        if isinstance(s.get("label"), str):
            seen.add(s["label"])
        if not _same(s.get("label"), label):
            continue
        kind = s.get("shape_type") or "polygon"
        pts = _points(f"{where}: shape {i + 1}", s.get("points"))
        if kind == "polygon":
            if len(pts) < 3:
                raise UsageError(f"{where}: shape {i + 1} is a polygon with {len(pts)} points; nothing was imported")
            _fill(mask, pts)
        elif kind == "rectangle":
            if len(pts) != 2:
                raise UsageError(f"{where}: shape {i + 1} is a rectangle with {len(pts)} points (needs 2); nothing was imported")
            _fill(mask, _rectangle(pts))
        else:
            raise UsageError(f"{where}: shape {i + 1} ({label!r}) is a {kind}; only polygon and rectangle shapes can be "
                             "imported; nothing was imported")
        used += 1
    return Planned(img, mask.astype(bool), where, used), seen


def _rle(where: str, seg: dict, img: IS.ImageRow) -> np.ndarray:
    size, counts = seg.get("size"), seg.get("counts")
    if not (isinstance(size, list) and len(size) == 2):
        raise UsageError(f"{where}: RLE without a [height, width] size; nothing was imported")
    h, w = int(size[0]), int(size[1])
    if (w, h) != (img.width, img.height):
        raise UsageError(f"{where}: RLE of {w}x{h} pixels but the study's image {img.path} is {img.width}x{img.height};"
                         " nothing was imported")
    if isinstance(counts, (str, bytes)):
        try:
            from pycocotools import mask as cocomask
        except ImportError:
            raise UsageError(f"{where}: compressed RLE needs pycocotools (pip install pycocotools), or export the "
                             "annotations as polygons; nothing was imported") from None
        c = counts.encode() if isinstance(counts, str) else counts
        return cocomask.decode({"size": [h, w], "counts": c}).astype(bool)
    if not isinstance(counts, list) or not all(isinstance(c, int) and c >= 0 for c in counts):
        raise UsageError(f"{where}: RLE counts must be a list of non-negative integers; nothing was imported")
    if sum(counts) != h * w:
        raise UsageError(f"{where}: RLE counts add up to {sum(counts)} pixels, not {h}x{w}; nothing was imported")
    flat = np.repeat(np.arange(len(counts)) % 2, counts).astype(bool)
    return flat.reshape((w, h)).T  # column-major, runs starting with background


def _coco(study: Study, path: Path, doc: dict, label: str) -> list[Planned]:
    where = str(path)
    cats = doc.get("categories") or []
    if not isinstance(cats, list):
        raise UsageError(f"{where}: 'categories' is not a list; nothing was imported")
    wanted = {c.get("id") for c in cats if isinstance(c, dict) and _same(c.get("name"), label)}
    if not wanted:
        names = ", ".join(sorted(str(c.get("name")) for c in cats if isinstance(c, dict))) or "none"
        raise UsageError(f"{where}: no category named {label!r} (categories: {names}); give --label; nothing was imported")
    plans: dict = {}
    for i, e in enumerate(doc["images"]):
        if not isinstance(e, dict) or "id" not in e:
            raise UsageError(f"{where}: images[{i}] has no id; nothing was imported")
        w = f"{where}: image {e.get('file_name')!r}"
        img = _image(study, w, e.get("file_name"))
        _size(w, img, e.get("width"), e.get("height"))
        if e["id"] in plans:
            raise UsageError(f"{where}: image id {e['id']} is listed twice; nothing was imported")
        plans[e["id"]] = Planned(img, np.zeros((img.height, img.width), np.uint8), w, 0)
    anns = doc.get("annotations")
    if not isinstance(anns, list):
        raise UsageError(f"{where}: 'annotations' is not a list; nothing was imported")
    for i, a in enumerate(anns):
        if not isinstance(a, dict):
            raise UsageError(f"{where}: annotation {i + 1} is not an object; nothing was imported")
        if a.get("category_id") not in wanted:
            continue
        p = plans.get(a.get("image_id"))
        w = f"{where}: annotation {a.get('id', i + 1)}"
        if p is None:
            raise UsageError(f"{w}: its image_id {a.get('image_id')!r} is not in images[]; nothing was imported")
        seg = a.get("segmentation")
        if isinstance(seg, dict):
            p.mask |= _rle(w, seg, p.image).astype(np.uint8)
        elif isinstance(seg, list) and seg:
            for poly in seg:
                if not isinstance(poly, list) or len(poly) % 2 or len(poly) < 6:
                    raise UsageError(f"{w}: a polygon must be a flat list [x1, y1, x2, y2, ...] of at least 3 points;"
                                     " nothing was imported")
                _fill(p.mask, _points(w, [poly[j:j + 2] for j in range(0, len(poly), 2)]))
        elif isinstance(a.get("bbox"), list) and len(a["bbox"]) == 4:
            x, y, bw, bh = (float(v) for v in a["bbox"])
            _fill(p.mask, np.array([[x, y], [x + bw, y], [x + bw, y + bh], [x, y + bh]]))
        else:
            raise UsageError(f"{w}: no segmentation (polygons or RLE) and no bbox; nothing was imported")
        p.shapes += 1
    out = list(plans.values())
    for p in out:
        p.mask = p.mask.astype(bool)
    return out


def plan_import(study: Study, path: str | Path, label: str = "cream") -> list[Planned]:
    """Read and check every file; the masks that would be stored (nothing is stored)."""
    path = Path(path)
    label = (label or "").strip().lower()
    if not label:
        raise UsageError("--label must not be empty")
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".json" and p.is_file())
        if not files:
            raise UsageError(f"{path}: no .json files in this directory; nothing was imported")
    elif path.is_file():
        files = [path]
    else:
        raise UsageError(f"{path}: no such file or directory")
    plans: list[Planned] = []
    labels_seen: set[str] = set()
    labelme_files = 0
    for f in files:
        doc = _read_json(f)
        kind = kind_of(doc)
        if kind == "labelme":
            p, seen = _labelme(study, f, doc, label)
            plans.append(p)
            labels_seen |= seen
            labelme_files += 1
        elif kind == "coco":
            plans.extend(_coco(study, f, doc, label))
        else:
            raise UsageError(f"{f}: neither labelme JSON (imagePath, shapes) nor COCO JSON (images, annotations, "
                             "categories); nothing was imported")
    if labelme_files and not any(p.shapes for p in plans) and labels_seen:
        raise UsageError(f"{path}: no shape is labelled {label!r} (labels found: {', '.join(sorted(labels_seen))}); give --label;"
                         " nothing was imported")
    by_image: dict[int, Planned] = {}
    for p in plans:
        if p.image.id in by_image:
            raise UsageError(f"{p.image.path} is labelled twice ({by_image[p.image.id].origin} and {p.origin}); nothing was imported")
        by_image[p.image.id] = p
    from skingrip_cli.study.scoring import pair

    for p in plans:
        if p.image.phase == "after":
            before, _ = pair(study, p.image.participant, p.image.slot, p.image.attempt, p.image.view)
            if before is None:
                raise UsageError(f"{p.origin}: {p.image.path} is an after image but {p.image.participant} slot {p.image.slot} "
                                 f"attempt {p.image.attempt} has no before image of the {p.image.view} view, so its cream "
                                 "could never be scored; nothing was imported")
    return plans


def import_labels(study: Study, path: str | Path, reviewer: str, label: str = "cream") -> dict:
    """Import labelme or COCO labels as ``imported`` masks of ``reviewer`` and rescore the views
    they touch. All checks happen before the first mask is stored. Returns what was stored."""
    from skingrip_cli.study.scoring import rescore

    reviewer = (reviewer or "").strip()
    if not reviewer:
        raise UsageError("give the reviewer's name: --reviewer NAME (or set $SKINGRIP_OPERATOR)")
    plans = plan_import(study, path, label)
    stored = []
    for p in plans:
        m = IS.add_mask(study, p.image.id, p.mask, "imported", reviewer=reviewer,
                        note=f"imported from {Path(p.origin.split(': ')[0]).name}")
        stored.append({"image_id": p.image.id, "image": Path(p.image.path).name, "mask_id": m.id, "version": m.version,
                       "cream_px": m.cream_px, "shapes": p.shapes})
    views = sorted({(p.image.participant, p.image.slot, p.image.attempt, p.image.view) for p in plans})
    scores, unscored = [], []
    for pid, slot, attempt, view in views:
        got, missing = rescore(study, pid, slot, attempt, views=(view,))
        scores += [{"participant": pid, "slot": slot, "attempt": attempt, "view": s.view, "percent": round(s.percent, 4),
                    "before_px": s.before_px, "after_px": s.after_px}
                   for s in got if s.source == "imported" and s.reviewer == reviewer]
        unscored += [{"participant": pid, "slot": slot, "attempt": attempt, "view": u.view, "reason": u.reason}
                     for u in missing if u.source == "imported" and u.reviewer == reviewer]
        if not any(s.source == "imported" and s.reviewer == reviewer for s in got) and \
                not any(u.source == "imported" and u.reviewer == reviewer for u in missing):
            unscored.append({"participant": pid, "slot": slot, "attempt": attempt, "view": view,
                             "reason": f"the {view} view needs {reviewer}'s imported masks of both its before and after images"})
    return {"reviewer": reviewer, "label": label, "path": str(path), "masks": stored, "scores": scores, "unscored": unscored}
