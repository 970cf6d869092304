"""The review page (``skingrip label``): a reviewer corrects the cream masks in a local browser.

A Flask app served by werkzeug on 127.0.0.1 at a free port. Every route needs the random token
of the server (``?token=...`` or the ``X-Review-Token`` header); without it: 403. The page
(``review_page/``: plain HTML, JS and a canvas, nothing from the network) shows the study's
images per (participant, slot, attempt, view), before beside after, each with the mask it starts
from overlaid: the reviewer's newest ``reviewed`` mask, else the automatic one, and beside them
the view's reference of that limb (the bare limb, no cream, no mask: :func:`store.reference_for`)
when one was taken. The pairs whose automatic mask the segmentation doubts come first, with its
reasons (their scores wait for this review). The operator may draw a view's region of interest
on the page; it is stored with the study's cameras exactly as ``devices set --camera-roi`` stores it.

Routes (all GET unless said; all need the token):

* ``/``                           the page
* ``/static/<file>``              its script and style sheet
* ``/api/state``                  reviewer, progress, the cameras set (their size and region of
  interest) and every pair with its images, start masks and reference
* ``/api/image/<id>.png``         an image, a reference too (checked against its sha256)
* ``/api/mask/<id>.png``          a stored mask (0/255)
* ``POST /api/image/<id>/mask``   save a corrected mask: JSON ``{"mask": "data:image/png;base64,...",
  "based_on": mask id | null}``, or the raw PNG bytes (``Content-Type: image/png``, ``?based_on=``).
  Stores a new ``reviewed`` version (nothing is overwritten), rescores the view and answers
  with the mask's area and the view's scores. A bad post (not a PNG, a size that is not the
  image's, an unknown image, a ``based_on`` of another image) is a 400 with a message, and
  nothing is stored.
* ``POST /api/camera/<view>/roi`` store the view's region of interest: JSON ``{"roi": [x, y, w, h] | null,
  "image_id": the image it was drawn on | null}`` (null clears it), through
  :func:`~skingrip_cli.study.devices.set_study_devices` as ``devices set --camera-roi`` does (the
  same checks: a camera set for the view, the region within its image size; a new camera version,
  the earlier ones kept). The image it was drawn on must be of that view and of the camera's
  size. A refusal is a 400 with the library's message, and nothing is written.

One study connection serves all requests, behind a lock (werkzeug serves each in a thread).
Nothing here prints.
"""

from __future__ import annotations

import base64
import binascii
import secrets
import threading
from pathlib import Path

import numpy as np

from skingrip_cli.errors import SkingripError, UsageError
from skingrip_cli.study import images as IS

PAGE_DIR = Path(__file__).with_name("review_page")
STATIC_FILES = {"review.js": "text/javascript; charset=utf-8", "review.css": "text/css; charset=utf-8"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MAX_UPLOAD = 64 * 1024 * 1024


class BadRequest(Exception):
    """A refused post: answered with 400 and this message."""


def decode_mask_png(data: bytes, width: int, height: int) -> np.ndarray:
    """A posted mask PNG as a bool array: a pixel is cream when it is bright (> 127) and, with an
    alpha channel, opaque (> 127). Refuses what is not a PNG and a size other than the image's."""
    import cv2

    if not data.startswith(PNG_MAGIC):
        raise BadRequest("the mask is not a PNG image")
    a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise BadRequest("the mask PNG cannot be decoded")
    h, w = a.shape[:2]
    if (w, h) != (width, height):
        raise BadRequest(f"the mask is {w}x{h} pixels but the image is {width}x{height}; nothing was stored")
    if a.ndim == 2:
        return a > 127
    if a.dtype != np.uint8:
        a = (a / 257).astype(np.uint8)
    bright = a[:, :, :3].max(axis=2) > 127 if a.shape[2] >= 3 else a[:, :, 0] > 127
    if a.shape[2] in (2, 4):
        bright &= a[:, :, -1] > 127
    return bright


def _score_doc(s) -> dict | None:
    from skingrip_cli.study.scoring import Unscored, ViewScore

    if isinstance(s, ViewScore):
        return {"percent": round(s.percent, 4), "before_px": s.before_px, "after_px": s.after_px,
                "mask_before": s.mask_before, "mask_after": s.mask_after, "source": s.source, "reviewer": s.reviewer}
    if isinstance(s, Unscored):
        return {"percent": None, "reason": s.reason, "source": s.source, "reviewer": s.reviewer}
    return None


class ReviewSession:
    """The library behind the routes: one study, one reviewer, one lock."""

    def __init__(self, study_dir: str | Path, reviewer: str):
        from skingrip_cli.study.study import open_study

        self.reviewer = (reviewer or "").strip()
        if not self.reviewer:
            raise UsageError("give the reviewer's name: --reviewer NAME (or set $SKINGRIP_OPERATOR)")
        self.study = open_study(study_dir)
        self.lock = threading.Lock()

    def close(self) -> None:
        with self.lock:
            self.study.close()

    # -- reading

    def progress(self, images=None) -> dict:
        images = IS.current_images(self.study) if images is None else images
        done = sum(1 for i in images if IS.latest_mask(self.study, i.id, "reviewed", self.reviewer) is not None)
        return {"reviewed": done, "total": len(images), "text": f"{done} of {len(images)} images reviewed"}

    def _image_doc(self, img: IS.ImageRow) -> dict:
        mine = IS.latest_mask(self.study, img.id, "reviewed", self.reviewer)
        auto = IS.latest_mask(self.study, img.id, "automatic")
        m = mine or auto  # what the page starts from: this reviewer's newest reviewed mask, else the automatic one
        return {"id": img.id, "name": Path(img.path).name, "view": img.view, "phase": img.phase, "take": img.take, "width": img.width,
                "height": img.height, "mask_id": m.id if m else None, "mask_source": m.source if m else None,
                "mask_version": m.version if m else None, "cream_px": m.cream_px if m else 0, "reviewed": mine is not None,
                "doubtful": bool(auto and auto.doubtful), "doubts": list(auto.doubts) if auto else []}

    def _reference_doc(self, pid: str, slot: int, view: str) -> dict | None:
        """The view's reference of the slot's limb (the newest): shown beside the pair, no mask."""
        ref = IS.reference_for(self.study, pid, slot, view)
        if ref is None:
            return None
        return {"id": ref.id, "name": Path(ref.path).name, "view": ref.view, "phase": ref.phase, "take": ref.take,
                "slot": ref.slot, "width": ref.width, "height": ref.height, "captured_at": ref.captured_at}

    def _cameras(self) -> dict:
        """The cameras set in the study, by view: their image size and region of interest."""
        from skingrip_cli.study.devices import camera_config

        return {view: {"width": c.settings.width, "height": c.settings.height,
                       "roi": list(c.settings.roi) if c.settings.roi else None, "version": c.version}
                for view, c in camera_config(self.study).items()}

    def _scores(self, pid, slot, attempt, view) -> dict:
        from skingrip_cli.study.scoring import view_score

        return {"reviewed": _score_doc(view_score(self.study, pid, slot, attempt, view, "reviewed", self.reviewer)),
                "automatic": _score_doc(view_score(self.study, pid, slot, attempt, view, "automatic"))}

    def state(self) -> dict:
        with self.lock:
            images = IS.current_images(self.study)
            groups: dict[tuple, dict] = {}
            for img in images:
                key = (img.participant, img.slot, img.attempt, img.view)
                g = groups.setdefault(key, {"participant": img.participant, "slot": img.slot, "attempt": img.attempt,
                                            "view": img.view, "before": None, "after": None})
                g[img.phase] = self._image_doc(img)
            pairs = list(groups.values())
            for g in pairs:
                g["scores"] = self._scores(g["participant"], g["slot"], g["attempt"], g["view"])
                g["doubtful"] = any(g[ph] and g[ph]["doubtful"] for ph in ("before", "after"))
                g["reference"] = self._reference_doc(g["participant"], g["slot"], g["view"])
            pairs.sort(key=lambda g: not g["doubtful"])  # the doubtful masks first (a stable sort: else in order)
            return {"reviewer": self.reviewer, "study": self.study.root.name, "progress": self.progress(images),
                    "cameras": self._cameras(), "pairs": pairs}

    def image_png(self, image_id: int) -> bytes:
        with self.lock:
            img = self._get_image(image_id)
            data = (self.study.root / img.path).read_bytes()
            if IS.sha256_bytes(data) != img.sha256:
                raise BadRequest(f"{img.path} changed after it was stored (sha256 differs)")
            return data

    def mask_png(self, mask_id: int) -> bytes:
        with self.lock:
            try:
                m = IS.get_mask(self.study, mask_id)
            except SkingripError:
                raise BadRequest(f"no mask {mask_id} in this study") from None
            return IS.encode_png(IS.load_mask(self.study, m))

    def _get_image(self, image_id: int) -> IS.ImageRow:
        try:
            return IS.get_image(self.study, image_id)
        except SkingripError:
            raise BadRequest(f"no image {image_id} in this study; nothing was stored") from None

    # -- saving

    def save(self, image_id: int, png: bytes, based_on: int | None) -> dict:
        """Store a reviewed mask (a new version) and rescore the image's view."""
        from skingrip_cli.study.scoring import rescore_image

        with self.lock:
            img = self._get_image(image_id)
            mask = decode_mask_png(png, img.width, img.height)
            if based_on is not None:
                try:
                    base = IS.get_mask(self.study, based_on)
                except SkingripError:
                    raise BadRequest(f"based_on: no mask {based_on} in this study; nothing was stored") from None
                if base.image_id != img.id:
                    raise BadRequest(f"based_on: mask {based_on} belongs to another image; nothing was stored")
            try:
                m = IS.add_mask(self.study, img.id, mask, "reviewed", reviewer=self.reviewer, based_on=based_on)
            except UsageError as exc:
                raise BadRequest(str(exc)) from None
            rescore_image(self.study, img.id)
            return {"image_id": img.id, "mask_id": m.id, "version": m.version, "based_on": m.based_on, "cream_px": m.cream_px,
                    "source": m.source, "reviewer": m.reviewer, "view": img.view, "phase": img.phase,
                    "scores": self._scores(img.participant, img.slot, img.attempt, img.view), "progress": self.progress(),
                    "image": self._image_doc(img)}

    def set_roi(self, view: str, roi, image_id: int | None = None) -> dict:
        """Store ``view``'s region of interest ``[x, y, w, h]`` (None clears it) as ``devices set
        --camera-roi`` does; ``image_id``: the image it was drawn on (of that view and the camera's
        size). Refused (:class:`BadRequest`, nothing written) as the library refuses it."""
        from skingrip_cli.study.devices import set_study_devices

        region = _roi(roi)
        with self.lock:
            if image_id is not None:
                self._check_drawn_on(view, image_id)
            try:
                set_study_devices(self.study, rois={view: region})
            except UsageError as exc:
                raise BadRequest(str(exc)) from None
            cameras = self._cameras()
            return {"view": view, "roi": cameras[view]["roi"], "cameras": cameras}

    def _check_drawn_on(self, view: str, image_id: int) -> None:
        """The image a region was drawn on must be of ``view`` and of its camera's size (else the
        region's pixels are not the camera's)."""
        from skingrip_cli.study.devices import camera_config

        img = self._get_image(image_id)
        if img.view != view:
            raise BadRequest(f"image {image_id} is of the {img.view} view, not the {view} view; nothing was changed")
        cam = camera_config(self.study).get(view)
        if cam is not None and (img.width, img.height) != (cam.settings.width, cam.settings.height):
            raise BadRequest(f"the region was drawn on a {img.width}x{img.height} image but the {view} camera captures "
                             f"{cam.settings.width}x{cam.settings.height} (devices show); nothing was changed")


def _roi(value) -> tuple[int, int, int, int] | None:
    """A posted region of interest: four whole numbers of pixels, or null (clear it)."""
    if value is None:
        return None
    if (not isinstance(value, list) or len(value) != 4
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise BadRequest(f"roi: expected [x, y, w, h] in whole pixels or null (got {value!r}); nothing was changed")
    x, y, w, h = value
    return x, y, w, h


def create_app(session: ReviewSession, token: str):
    """The Flask app of the review page for one session and token."""
    from flask import Flask, Response, jsonify, request

    app = Flask("skingrip-review", static_folder=None)
    app.config["MAX_CONTENT_LENGTH"] = MAX_UPLOAD

    @app.before_request
    def _token():
        given = request.args.get("token") or request.headers.get("X-Review-Token") or ""
        if not secrets.compare_digest(given.encode(), token.encode()):
            return jsonify(error="this page needs the token of the review server: open the URL skingrip label printed"), 403
        return None

    @app.errorhandler(BadRequest)
    def _bad(exc):
        return jsonify(error=str(exc)), 400

    @app.errorhandler(413)
    def _too_big(exc):
        return jsonify(error=f"the upload is larger than {MAX_UPLOAD // (1024 * 1024)} MB; nothing was stored"), 413

    @app.after_request
    def _headers(resp):
        resp.headers["Cache-Control"] = "no-store"
        resp.headers["X-Content-Type-Options"] = "nosniff"
        resp.headers["Referrer-Policy"] = "no-referrer"
        resp.headers["Content-Security-Policy"] = ("default-src 'self'; img-src 'self' data: blob:; "
                                                   "connect-src 'self'; style-src 'self'; script-src 'self'")
        return resp

    @app.get("/")
    def index():
        html = (PAGE_DIR / "index.html").read_text(encoding="utf-8").replace("{{TOKEN}}", token)
        return Response(html, mimetype="text/html")

    @app.get("/static/<name>")
    def static_file(name):
        if name not in STATIC_FILES:
            return jsonify(error=f"no file {name}"), 404
        return Response((PAGE_DIR / name).read_bytes(), content_type=STATIC_FILES[name])

    @app.get("/api/state")
    def state():
        return jsonify(session.state())

    @app.get("/api/image/<int:image_id>.png")
    def image(image_id):
        return Response(session.image_png(image_id), mimetype="image/png")

    @app.get("/api/mask/<int:mask_id>.png")
    def mask(mask_id):
        return Response(session.mask_png(mask_id), mimetype="image/png")

    @app.post("/api/image/<int:image_id>/mask")
    def save(image_id):
        based_on = None
        if request.mimetype == "image/png":
            png = request.get_data()
            raw = request.args.get("based_on")
        else:
            doc = request.get_json(silent=True)
            if not isinstance(doc, dict):
                raise BadRequest('post JSON {"mask": "data:image/png;base64,...", "based_on": id} or the PNG bytes '
                                 "(Content-Type: image/png); nothing was stored")
            png = _data_url(doc.get("mask"))
            raw = doc.get("based_on")
        if raw not in (None, "", "null"):
            try:
                based_on = int(raw)
            except (TypeError, ValueError):
                raise BadRequest(f"based_on must be a mask id (got {raw!r}); nothing was stored") from None
        return jsonify(session.save(image_id, png, based_on))

    @app.post("/api/camera/<view>/roi")
    def camera_roi(view):
        doc = request.get_json(silent=True)
        if not isinstance(doc, dict) or "roi" not in doc:
            raise BadRequest('post JSON {"roi": [x, y, w, h] | null, "image_id": id}; nothing was changed')
        image_id = doc.get("image_id")
        if image_id is not None and (not isinstance(image_id, int) or isinstance(image_id, bool)):
            raise BadRequest(f"image_id must be an image id (got {image_id!r}); nothing was changed")
        return jsonify(session.set_roi(view, doc["roi"], image_id))

    return app


def _data_url(value) -> bytes:
    if not isinstance(value, str) or not value.startswith("data:"):
        raise BadRequest("mask: expected a data URL (data:image/png;base64,...); nothing was stored")
    head, _, body = value.partition(",")
    if not head.startswith("data:image/png") or ";base64" not in head:
        raise BadRequest("mask: the data URL is not a base64 PNG (data:image/png;base64,...); nothing was stored")
    try:
        return base64.b64decode(body, validate=True)
    except (binascii.Error, ValueError):
        raise BadRequest("mask: the data URL is not valid base64; nothing was stored") from None


class ReviewServer:
    """The review page of ``study_dir`` for ``reviewer`` on 127.0.0.1 (``port`` 0: a free one).

    ``start()`` serves in a background thread (tests), ``serve()`` in the calling one until
    Ctrl-C (the CLI); ``url`` carries the token; ``stop()`` shuts it down and closes the study."""

    def __init__(self, study_dir: str | Path, reviewer: str, *, port: int = 0, host: str = "127.0.0.1"):
        from werkzeug.serving import WSGIRequestHandler, make_server

        class _Quiet(WSGIRequestHandler):
            def log_request(self, *args, **kwargs):  # no line per request (the library never prints)
                pass

        if not (0 <= int(port) <= 65535):
            raise UsageError(f"--port must be 0 (a free port) or 1-65535 (got {port})")
        self.token = secrets.token_urlsafe(24)
        self.session = ReviewSession(study_dir, reviewer)
        self.app = create_app(self.session, self.token)
        try:
            self._server = make_server(host, int(port), self.app, threaded=True, request_handler=_Quiet)
        except OSError as exc:
            self.session.close()
            raise UsageError(f"cannot serve the review page on {host}:{port}: {exc.strerror}") from None
        self.host, self.port = host, self._server.server_port
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/?token={self.token}"

    @property
    def base_url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> "ReviewServer":
        self._thread = threading.Thread(target=self._server.serve_forever, name="skingrip-review", daemon=True)
        self._thread.start()
        return self

    def serve(self) -> None:
        """Serve until interrupted (KeyboardInterrupt propagates); then close."""
        try:
            self._server.serve_forever()
        finally:
            self._close()

    def stop(self) -> None:
        if self._thread is not None:
            self._server.shutdown()
            self._thread.join(5)
            self._thread = None
        self._close()

    def _close(self) -> None:
        self._server.server_close()
        self.session.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
