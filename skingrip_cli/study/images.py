"""Images and masks in the study: files under ``images/`` and ``masks/`` with a row each.

Nothing is overwritten. A retake is a new image row (``take`` 2, 3...; the newest take of a
view counts); a corrected mask is a new mask row (``version`` 2, 3... per image) whose
``based_on`` names the mask it corrected. Every file's sha256 is stored with it, so an export or
``study verify`` can tell a file changed behind the tool's back. Paths in the rows are relative
to the study directory. Nothing here prints.

Mask sources:

* ``automatic`` - :func:`skingrip_cli.imaging.segment.segment`, computed at capture
* ``reviewed``  - saved on the review page (``skingrip label``) by a named reviewer
* ``imported``  - labels made elsewhere (labelme, COCO) imported by a named reviewer
* ``truth``     - the sim rig's own true cream mask (rehearsals only: checks the automatic one)
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.protocol import VIEWS
from skingrip_cli.quality import REVIEW_BELOW
from skingrip_cli.study.scores import REVIEWERS_SQL, check_view
from skingrip_cli.study.store import inserted_id, now
from skingrip_cli.study.study import Study

PHASES = ("before", "after")
"""A trial's images: with the cream on before it, and what it left after it."""
REFERENCE = "reference"
"""A view of the bare limb on its holder (no cream), taken before the participant's first cream
on that limb: stored with the slot it was taken for and attempt 0; the masks of every later image
of that limb and view are found against it."""
WHEN = (*PHASES, REFERENCE)
"""Every phase an image can be taken in (``capture --when``)."""
MASK_SOURCES = ("automatic", "reviewed", "imported", "truth")
REVIEWER_SOURCES = ("reviewed", "imported")
"""Sources whose masks belong to a reviewer (kept apart per reviewer)."""
IMAGES_DIR, MASKS_DIR = "images", "masks"
SIM_CREAM_DIR = "sim/cream"  # the sim rig's true cream per attempt (the simulator's, not a camera's)


@dataclass(frozen=True)
class ImageRow:
    id: int
    participant: str
    slot: int
    attempt: int
    view: str
    phase: str
    take: int
    path: str
    sha256: str
    width: int
    height: int
    captured_at: str
    rig: str
    camera_source: str
    camera_settings: dict


@dataclass(frozen=True)
class MaskRow:
    id: int
    image_id: int
    source: str
    reviewer: str | None
    version: int
    path: str
    sha256: str
    cream_px: int
    limb_px: int | None
    created_at: str
    based_on: int | None
    note: str | None
    confidence: float | None = None  # automatic masks: how far it can be trusted (segment.confidence)
    doubts: tuple[str, ...] = ()

    @property
    def doubtful(self) -> bool:
        """An automatic mask a person must review before its score counts."""
        return self.confidence is not None and self.confidence < REVIEW_BELOW


def _image(r) -> ImageRow:
    return ImageRow(r["id"], r["participant"], r["slot"], r["attempt"], r["view"], r["phase"], r["take"], r["path"],
                    r["sha256"], r["width"], r["height"], r["captured_at"], r["rig"], r["camera_source"],
                    json.loads(r["camera_settings"]))


def _mask(r) -> MaskRow:
    return MaskRow(r["id"], r["image_id"], r["source"], r["reviewer"], r["version"], r["path"], r["sha256"], r["cream_px"],
                   r["limb_px"], r["created_at"], r["based_on"], r["note"], r["confidence"],
                   tuple(json.loads(r["doubts"])) if r["doubts"] else ())


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def encode_png(array: np.ndarray) -> bytes:
    """Lossless PNG bytes of a BGR image or a mask (bool masks are stored 0/255)."""
    import cv2

    a = array.astype(np.uint8) * 255 if array.dtype == bool else array
    ok, buf = cv2.imencode(".png", a)
    if not ok:
        raise ValueError("could not encode the image as PNG")
    return buf.tobytes()


def _write_new(path: Path, data: bytes) -> None:
    """Write a file that must not exist yet (images and masks are never overwritten), durably; a
    write the disk refuses part way (full) leaves no part of the file behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    f = open(path, "xb")  # FileExistsError before anything is written: the file there stays
    try:
        with f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        path.unlink(missing_ok=True)
        raise


def _file_and_row(study: Study, rel: str, data: bytes, sql: str, params: tuple) -> int:
    """Inside the caller's transaction: write the new file, then its row; if the row fails, the
    file goes too (a file without a row would be an orphan no export lists)."""
    _write_new(study.root / rel, data)
    try:
        return inserted_id(study.conn.execute(sql, params))
    except BaseException:
        (study.root / rel).unlink(missing_ok=True)
        raise


def check_phase(phase: str) -> str:
    p = str(phase or "").strip().lower()
    if p not in WHEN:
        raise UsageError(f"--when must be before, after or reference (got {phase!r})")
    return p


def image_name(pid: str, slot: int, attempt: int, view: str, phase: str, take: int) -> str:
    what = f"{pid}_slot-{slot}_{view}_reference" if phase == REFERENCE else f"{pid}_slot-{slot}_attempt-{attempt}_{view}_{phase}"
    return what + (f"_take-{take}" if take > 1 else "") + ".png"


def add_image(study: Study, pid: str, slot: int, attempt: int, view: str, phase: str, image: np.ndarray, *,
              camera_source: str, camera_settings: dict) -> ImageRow:
    """Store one captured image (a new take if the view already has one for this attempt and phase)."""
    view, phase = check_view(view), check_phase(phase)
    data = encode_png(image)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        take = conn.execute("SELECT COALESCE(MAX(take), 0) + 1 FROM images"
                            " WHERE participant=? AND slot=? AND attempt=? AND view=? AND phase=?",
                            (pid, slot, attempt, view, phase)).fetchone()[0]
        rel = f"{IMAGES_DIR}/{pid}/{image_name(pid, slot, attempt, view, phase, take)}"
        row_id = _file_and_row(study, rel, data,
                               "INSERT INTO images (participant, slot, attempt, view, phase, take, path, sha256, width, height,"
                               " captured_at, rig, camera_source, camera_settings) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                               (pid, slot, attempt, view, phase, take, rel, sha256_bytes(data), int(image.shape[1]), int(image.shape[0]),
                                now(), study.rig, camera_source, json.dumps(camera_settings, sort_keys=True)))
    return get_image(study, row_id)


def add_mask(study: Study, image_id: int, mask: np.ndarray, source: str, *, reviewer: str | None = None,
             limb: np.ndarray | None = None, based_on: int | None = None, note: str | None = None,
             confidence=None) -> MaskRow:
    """Store a new mask version for an image. Refuses a mask whose size is not the image's, an
    unknown source, and a reviewed or imported mask without a reviewer. ``confidence``: an
    automatic mask's :class:`~skingrip_cli.imaging.segment.Confidence`, stored with it."""
    if source not in MASK_SOURCES:
        raise UsageError(f"unknown mask source {source!r}: choose one of {', '.join(MASK_SOURCES)}")
    if source in REVIEWER_SOURCES and not (reviewer or "").strip():
        raise UsageError(f"a {source} mask needs the reviewer's name (--reviewer)")
    img = get_image(study, image_id)
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.shape != (img.height, img.width):
        got = "x".join(str(n) for n in reversed(mask.shape[:2])) if mask.ndim >= 2 else str(mask.shape)
        raise UsageError(f"the mask is {got} pixels but image {img.path} is {img.width}x{img.height}; nothing was stored")
    m = mask.astype(bool)
    data = encode_png(m)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        version = conn.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM masks WHERE image_id=?", (image_id,)).fetchone()[0]
        stem = Path(img.path).stem
        who = f"_{_safe(reviewer)}" if reviewer else ""
        rel = f"{MASKS_DIR}/{img.participant}/{stem}_mask-{version}_{source}{who}.png"
        row_id = _file_and_row(study, rel, data,
                               "INSERT INTO masks (image_id, source, reviewer, version, path, sha256, cream_px, limb_px, created_at,"
                               " based_on, note, operator, confidence, doubts) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                               (image_id, source, reviewer.strip() if reviewer else None, version, rel, sha256_bytes(data), int(m.sum()),
                                int(np.asarray(limb, bool).sum()) if limb is not None else None, now(), based_on, note,
                                study.operator, None if confidence is None else round(float(confidence.value), 3),
                                None if confidence is None else json.dumps(list(confidence.reasons))))
    return get_mask(study, row_id)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-." else "-" for c in name.strip())[:40]


def get_image(study: Study, image_id: int) -> ImageRow:
    r = study.conn.execute("SELECT * FROM images WHERE id=?", (image_id,)).fetchone()
    if r is None:
        raise StudyError(f"no image {image_id} in this study")
    return _image(r)


def get_mask(study: Study, mask_id: int) -> MaskRow:
    r = study.conn.execute("SELECT * FROM masks WHERE id=?", (mask_id,)).fetchone()
    if r is None:
        raise StudyError(f"no mask {mask_id} in this study")
    return _mask(r)


def image_by_name(study: Study, name: str) -> ImageRow | None:
    """The image whose stored file is called ``name`` (a base name, as labelling tools record it)."""
    base = Path(str(name).replace("\\", "/")).name
    for r in study.conn.execute("SELECT * FROM images WHERE path LIKE ?", (f"%/{base}",)):
        if Path(r["path"]).name == base:
            return _image(r)
    return None


def current_images(study: Study, pid: str | None = None, slot: int | None = None, attempt: int | None = None,
                   phases: tuple[str, ...] = PHASES) -> list[ImageRow]:
    """The newest take of every (participant, slot, attempt, view, phase), in study order: the
    trials' images (``phases``), unless the references are asked for."""
    q = ("SELECT i.* FROM images i WHERE i.take = (SELECT MAX(take) FROM images j WHERE j.participant=i.participant"
         " AND j.slot=i.slot AND j.attempt=i.attempt AND j.view=i.view AND j.phase=i.phase)"
         f" AND i.phase IN ({','.join('?' * len(phases))})")
    args: list = list(phases)
    for col, v in (("participant", pid), ("slot", slot), ("attempt", attempt)):
        if v is not None:
            q += f" AND i.{col}=?"
            args.append(v)
    rows = [_image(r) for r in study.conn.execute(q, args)]
    order = {v: k for k, v in enumerate(VIEWS)}
    return sorted(rows, key=lambda i: (i.participant, i.slot, i.attempt, order.get(i.view, 9), i.phase != "before"))


def reference_for(study: Study, pid: str, slot: int, view: str) -> ImageRow | None:
    """The newest reference of ``pid``'s limb in ``slot`` (taken for any slot on that limb) in ``view``."""
    r = study.conn.execute(
        "SELECT i.* FROM images i JOIN schedule s ON s.participant = i.participant AND s.slot = i.slot"
        " WHERE i.participant=? AND i.view=? AND i.phase=? AND s.limb = (SELECT limb FROM schedule WHERE participant=? AND slot=?)"
        " ORDER BY i.captured_at DESC, i.id DESC LIMIT 1", (pid, view, REFERENCE, pid, slot)).fetchone()
    return _image(r) if r else None


def masks_of(study: Study, image_id: int) -> list[MaskRow]:
    return [_mask(r) for r in study.conn.execute("SELECT * FROM masks WHERE image_id=? ORDER BY version", (image_id,))]


def latest_mask(study: Study, image_id: int, source: str, reviewer: str | None = None) -> MaskRow | None:
    """The newest mask of ``source`` for an image (of that reviewer, for reviewed and imported)."""
    q, args = "SELECT * FROM masks WHERE image_id=? AND source=?", [image_id, source]
    if source in REVIEWER_SOURCES:
        q += " AND reviewer=?"
        args.append((reviewer or "").strip())
    r = study.conn.execute(q + " ORDER BY version DESC LIMIT 1", args).fetchone()
    return _mask(r) if r else None


def reviewers(study: Study) -> list[str]:
    """Everyone who reviewed or imported masks, first reviewer first (the primary reviewer)."""
    return [r[0] for r in study.conn.execute(REVIEWERS_SQL)]


def _verified(study: Study, rel: str, sha256: str) -> np.ndarray:
    """A stored file's bytes, refused if they no longer match the sha256 stored with its row."""
    data = (study.root / rel).read_bytes()
    if sha256_bytes(data) != sha256:
        raise StudyError(f"{rel} changed after it was stored (sha256 differs); restore it from a backup")
    return np.frombuffer(data, np.uint8)


def _decoded(study: Study, rel: str, sha256: str, flags: int) -> np.ndarray:
    """A stored image file decoded (``cv2.imdecode`` with ``flags``), refused if it is no image."""
    import cv2

    decoded = cv2.imdecode(_verified(study, rel, sha256), flags)
    if decoded is None:
        raise StudyError(f"{rel} is not an image OpenCV can read; restore it from a backup")
    return np.asarray(decoded)


def load_mask(study: Study, mask: MaskRow) -> np.ndarray:
    """The stored mask as a bool array (checks the file's sha256 against its row)."""
    import cv2

    return _decoded(study, mask.path, mask.sha256, cv2.IMREAD_GRAYSCALE) > 127


def load_image(study: Study, image: ImageRow) -> np.ndarray:
    """The stored image, BGR (checks the file's sha256 against its row)."""
    import cv2

    return _decoded(study, image.path, image.sha256, cv2.IMREAD_COLOR)
