"""The emulated rig's cameras: an MJPEG stream over HTTP on 127.0.0.1, one endpoint per view.

Network (IP) cameras serve "Motion JPEG over HTTP" as one endless HTTP response of type
``multipart/x-mixed-replace; boundary=...`` (Netscape's server-push convention, built on the
MIME multipart syntax of RFC 2046 section 5.1): every part is one complete JPEG with its own
``Content-Type: image/jpeg`` and ``Content-Length`` headers, and each part replaces the previous
one (Axis' VAPIX ``/axis-cgi/mjpg/video.cgi`` is the common example). FFmpeg's ``mpjpeg``
demuxer reads exactly that, so the real capture code (:func:`skingrip_cli.imaging.camera.open_capture`,
``cv2.VideoCapture(url)`` with the FFmpeg backend) reads this server as it reads a network
camera: tests/test_mjpeg.py checks it with the opencv-python-headless wheel.

The server is Flask's (a streaming response from a generator) run by werkzeug's ``make_server``
in a daemon thread, bound to 127.0.0.1 on a free port the OS picks. Frames are rendered on
demand, one per part, at a modest rate (``fps``, 10 by default), and JPEG-encoded with
``cv2.imencode`` (quality 95). Fault hooks for drills and tests (:meth:`MjpegServer.set_fault`):

* ``"dead"``: the endpoint answers 503 and open streams end (a camera that went away);
* ``"black"``: all-black frames (lens cap on, lights off);
* ``"frozen"``: the same JPEG bytes again and again (a hung camera that keeps sending its last
  frame);
* ``None``: normal again.

Nothing here prints (werkzeug's request log is silenced).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from werkzeug.serving import BaseWSGIServer

BOUNDARY = "skingripframe"
FAULTS = ("dead", "black", "frozen")


def _frame_source(source) -> Callable[[], np.ndarray]:
    """A callable returning one BGR frame: ``source`` itself, or a capture-like object's read()."""
    if hasattr(source, "read"):
        def read():
            ok, frame = source.read()
            if not ok or frame is None:
                raise RuntimeError("the source delivered no frame")
            return frame

        return read
    if callable(source):
        return source
    raise TypeError(f"an MJPEG source must be capture-like (read()) or a callable returning a frame, not {type(source).__name__}")


class MjpegServer:
    """``MjpegServer({view: capture-like or callable() -> BGR uint8 frame})``: one MJPEG endpoint
    per view at :meth:`url` once :meth:`start` ed; :meth:`stop` (or the ``with`` block's end)
    shuts it down. Each client gets its own stream; frames come from the view's source, one call
    per part (under a per-view lock, so a capture is never read by two clients at once)."""

    def __init__(self, sources: dict, *, fps: float = 10.0, quality: int = 95, host: str = "127.0.0.1"):
        if not sources:
            raise ValueError("MjpegServer needs at least one view")
        self._sources = {view: _frame_source(src) for view, src in sources.items()}
        self._locks = {view: threading.Lock() for view in sources}
        self._faults: dict[str, str | None] = {view: None for view in sources}
        self._frozen: dict[str, bytes | None] = {view: None for view in sources}
        self._last: dict[str, bytes | None] = {view: None for view in sources}
        self._last_frame: dict[str, np.ndarray | None] = {view: None for view in sources}
        self.fps = float(fps)
        self.quality = int(quality)
        self.host = host
        self.frames_served = {view: 0 for view in sources}
        self._server: BaseWSGIServer | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._active = 0  # streams being served now
        self._idle = threading.Condition()
        self.port: int | None = None

    # ------------------------------------------------------------ lifecycle

    def start(self) -> "MjpegServer":
        if self._server is not None:
            return self
        from werkzeug.serving import ThreadedWSGIServer, make_server

        logging.getLogger("werkzeug").setLevel(logging.ERROR)
        self._stopping.clear()
        server = make_server(self.host, 0, self._app(), threaded=True)
        assert isinstance(server, ThreadedWSGIServer)  # what threaded=True makes
        server.daemon_threads = True  # a client still streaming never blocks stop()
        self._server = server
        self.port = server.server_port
        self._thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name=f"mjpeg-{self.port}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is None:
            return
        self._stopping.set()  # open streams end at their next frame
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5)
        # wait for the streams' threads to leave OpenCV (a daemon thread still rendering or encoding
        # when the interpreter exits aborts the process from OpenCV's C++ runtime)
        with self._idle:
            self._idle.wait_for(lambda: self._active == 0, timeout=5)
        self._server.server_close()
        self._server = None
        self._thread = None

    def __enter__(self) -> "MjpegServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------ addresses and faults

    @property
    def views(self) -> tuple[str, ...]:
        return tuple(self._sources)

    def url(self, view: str) -> str:
        if view not in self._sources:
            raise KeyError(f"no MJPEG stream for view {view!r} (views: {', '.join(self._sources)})")
        if self.port is None:
            raise RuntimeError("the MJPEG server is not started")
        return f"http://{self.host}:{self.port}/{view}.mjpg"

    def set_fault(self, view: str, fault: str | None) -> None:
        """From now on ``view`` is ``"dead"`` (503; open streams end), ``"black"``, ``"frozen"``
        (its current JPEG repeated byte for byte) or normal (None)."""
        if view not in self._sources:
            raise KeyError(f"no MJPEG stream for view {view!r}")
        if fault is not None and fault not in FAULTS:
            raise ValueError(f"unknown camera fault {fault!r}: choose one of {', '.join(FAULTS)} or None")
        with self._locks[view]:
            self._faults[view] = fault
            self._frozen[view] = self._last[view] if fault == "frozen" else None

    def fault(self, view: str) -> str | None:
        return self._faults[view]

    def last_frame(self, view: str) -> np.ndarray | None:
        """The BGR frame behind the JPEG most recently served for ``view`` (None: none yet)."""
        return self._last_frame[view]

    # ------------------------------------------------------------ frames

    def jpeg(self, view: str) -> bytes | None:
        """The next JPEG of ``view``, with its fault applied; None when it is dead."""
        import cv2

        with self._locks[view]:
            fault = self._faults[view]
            if fault == "dead":
                return None
            if fault == "frozen" and self._frozen[view] is not None:
                return self._frozen[view]
            frame = self._sources[view]()
            if fault == "black":
                frame = np.zeros_like(frame)
            ok, buf = cv2.imencode(".jpg", frame, [int(cv2.IMWRITE_JPEG_QUALITY), self.quality])
            if not ok:  # pragma: no cover - a uint8 BGR frame always encodes
                raise RuntimeError("cv2.imencode failed")
            data = buf.tobytes()
            if fault == "frozen":
                self._frozen[view] = data
            self._last[view] = data
            self._last_frame[view] = frame
            self.frames_served[view] += 1
            return data

    def _stream(self, view: str):
        with self._idle:
            self._active += 1
        try:
            yield from self._frames(view)
        finally:
            with self._idle:
                self._active -= 1
                self._idle.notify_all()

    def _frames(self, view: str):
        period = 1.0 / self.fps if self.fps > 0 else 0.0
        next_t = time.monotonic()
        while not self._stopping.is_set():
            data = self.jpeg(view)
            if data is None:  # went dead mid-stream: end the response, as an unplugged camera's would
                return
            yield (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n").encode("ascii")
            yield data
            yield b"\r\n"
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stopping.wait(delay)
            else:
                next_t = time.monotonic()

    def _app(self):
        from flask import Flask, Response

        app = Flask(f"skingrip-mjpeg-{id(self)}")

        @app.get("/<view>.mjpg")
        def stream(view: str):
            if view not in self._sources:
                return Response(f"no camera {view!r}\n", status=404, mimetype="text/plain")
            if self._faults[view] == "dead":
                return Response(f"camera {view} is not available\n", status=503, mimetype="text/plain")
            return Response(self._stream(view), mimetype=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
                            headers={"Cache-Control": "no-cache, no-store", "Pragma": "no-cache"},
                            direct_passthrough=True)

        @app.get("/")
        def index():
            return {"views": {v: f"/{v}.mjpg" for v in self._sources}, "faults": dict(self._faults)}

        return app
