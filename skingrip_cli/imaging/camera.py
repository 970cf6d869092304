"""OpenCV capture with fixed settings, and the checks every frame passes before it is kept.

Before and after images of a trial are compared pixel for pixel (the cream's area), so a camera
must not adapt between them: automatic exposure, white balance and focus are switched off and
fixed values set (:class:`CameraSettings`, stored per study with ``skingrip devices set
--camera``). What OpenCV opens (:func:`open_capture`):

* all digits: a device index (``0`` is ``/dev/video0``), with the V4L2 backend on Linux;
* ``/dev/videoN`` (or ``/dev/v4l/by-id/...``): that device, V4L2;
* a URL (``http://camera/video.mjpg``, ``rtsp://...``): a network camera through the FFmpeg
  backend, with open and read timeouts (``CAP_PROP_OPEN_TIMEOUT_MSEC``,
  ``CAP_PROP_READ_TIMEOUT_MSEC`` in the constructor's params, OpenCV >= 4.6) so a dead stream
  fails within seconds instead of hanging (FFmpeg's own default is to wait for ever).

Device settings follow OpenCV's V4L2 backend, which passes the values to the kernel controls
(OpenCV ``videoio`` ``VideoCaptureProperties``; Linux "Camera Control Reference",
docs.kernel.org/userspace-api/media/v4l/ext-ctrls-camera.html):

* ``CAP_PROP_AUTO_EXPOSURE`` is ``V4L2_CID_EXPOSURE_AUTO``, a menu: 0 auto, **1 manual**
  (``V4L2_EXPOSURE_MANUAL``), 2 shutter priority, 3 aperture priority (most UVC webcams' default).
  (0.25/0.75 are the DirectShow-era values, not V4L2's.)
* ``CAP_PROP_EXPOSURE`` is ``V4L2_CID_EXPOSURE_ABSOLUTE`` in 100 µs units (156 = 15.6 ms);
  drivers ignore it while automatic exposure is on, so manual mode is set first.
* ``CAP_PROP_AUTO_WB`` 0 and ``CAP_PROP_WB_TEMPERATURE`` (kelvin) are
  ``V4L2_CID_AUTO_WHITE_BALANCE`` / ``V4L2_CID_WHITE_BALANCE_TEMPERATURE``.
* ``CAP_PROP_AUTOFOCUS`` 0 and ``CAP_PROP_FOCUS`` are ``V4L2_CID_FOCUS_AUTO`` /
  ``V4L2_CID_FOCUS_ABSOLUTE`` (units are the driver's own).

A camera may refuse or round any of them, so what it reports back (``get``) is recorded beside
what was asked (:attr:`Frame.reported`). A network camera's settings are its own configuration
(its web page); only the stream is read.

Frame checks (:func:`frame_problem`, pure): no frame at all, black, saturated, frozen (a real
sensor always has noise, so consecutive frames are never byte-identical). Every failure is one
:class:`CameraError` naming the view, the source and what to check. Nothing here prints.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from skingrip_cli.camera_settings import CameraSettings
from skingrip_cli.errors import FaultError

# FFmpeg (inside OpenCV) logs a refused or timed-out stream to stderr; the tool reports it itself.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET, read when the backend first opens

OPEN_TIMEOUT_MS = 3000
"""How long opening a network stream may take before it counts as dead."""
READ_TIMEOUT_MS = 3000
"""How long one frame of a network stream may take."""

BLACK_MEAN = 8.0
"""A frame whose mean intensity (0-255) is below this is black."""
SATURATED_LEVEL = 254
SATURATED_SHARE = 0.25
"""A frame with more than this share of pixels at SATURATED_LEVEL or above (all channels) is saturated."""
FROZEN_RUN = 3
"""This many consecutive identical frames (max abs diff 0) at the end of a grab mean frozen."""

V4L2_EXPOSURE_MANUAL = 1
"""``V4L2_CID_EXPOSURE_AUTO`` = ``V4L2_EXPOSURE_MANUAL`` (OpenCV's V4L2 backend passes it through)."""

_URL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*://")


def is_url(source: str) -> bool:
    return bool(_URL.match(source))


class Capture(Protocol):
    """What the capture code reads a camera through: the part of ``cv2.VideoCapture`` that the
    sim's cameras (:class:`~skingrip_cli.imaging.scene.SimCamera`) also have."""

    def read(self) -> tuple[bool, Any]: ...

    def release(self) -> None: ...


class CameraError(FaultError):
    """A camera failed: it did not open, delivered no frame, or a bad one (exit 1). The message
    always names the view and the source."""

    def __init__(self, view: str | None, source: str, problem: str):
        self.view = view
        self.source = source
        self.problem = problem
        super().__init__(f"camera {view or '?'} ({source}): {problem}")


@dataclass
class Frame:
    """One kept frame and what the camera reported while taking it."""

    image: np.ndarray
    """BGR uint8, as the camera delivered it."""
    reported: dict
    """``{"asked": settings, "reported": {property: value the camera gives back}, "backend": ...,
    "frame": {"width", "height"}, "frames_read": n}``: stored with the image."""


# ---------------------------------------------------------------- opening

# (settings key / fixed value, OpenCV property), in the order they are set: automatic modes off first.
def _device_props(settings: CameraSettings):
    import cv2

    return [
        ("width", cv2.CAP_PROP_FRAME_WIDTH, settings.width),
        ("height", cv2.CAP_PROP_FRAME_HEIGHT, settings.height),
        ("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_EXPOSURE_MANUAL),
        ("exposure", cv2.CAP_PROP_EXPOSURE, settings.exposure),
        ("auto_wb", cv2.CAP_PROP_AUTO_WB, 0),
        ("wb_temperature", cv2.CAP_PROP_WB_TEMPERATURE, settings.white_balance_k),
        ("autofocus", cv2.CAP_PROP_AUTOFOCUS, 0),
        ("focus", cv2.CAP_PROP_FOCUS, settings.focus),
    ]


def _reported_props():
    import cv2

    return [
        ("width", cv2.CAP_PROP_FRAME_WIDTH), ("height", cv2.CAP_PROP_FRAME_HEIGHT),
        ("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE), ("exposure", cv2.CAP_PROP_EXPOSURE),
        ("auto_wb", cv2.CAP_PROP_AUTO_WB), ("wb_temperature", cv2.CAP_PROP_WB_TEMPERATURE),
        ("autofocus", cv2.CAP_PROP_AUTOFOCUS), ("focus", cv2.CAP_PROP_FOCUS),
    ]


def _quiet_opencv() -> None:
    import cv2

    if "OPENCV_LOG_LEVEL" not in os.environ:  # OpenCV's own "can't open" warnings; the error says it
        try:
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        except Exception:  # pragma: no cover - older builds without utils.logging
            pass


def open_capture(source: str, settings: CameraSettings | None = None, *, view: str | None = None,
                 open_timeout_ms: int = OPEN_TIMEOUT_MS, read_timeout_ms: int = READ_TIMEOUT_MS):
    """Open ``source`` (a device index, a device path or a URL) with ``settings`` applied.

    Returns the opened ``cv2.VideoCapture``; what each property was set to is available through
    :func:`reported_settings`. A source that does not open raises :class:`CameraError` naming
    ``view`` and the source (a dead stream within ``open_timeout_ms``)."""
    import cv2

    settings = settings or CameraSettings()
    _quiet_opencv()
    source = str(source).strip()
    if not source:
        raise CameraError(view, source, "no source given")
    if is_url(source):
        cap = cv2.VideoCapture(source, cv2.CAP_FFMPEG,
                               [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(open_timeout_ms),
                                cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(read_timeout_ms)])
        if not cap.isOpened():
            cap.release()
            raise CameraError(view, source, f"the stream does not open (nothing within {open_timeout_ms / 1000:g} s): "
                                            "check that the camera is powered and on the network, and the URL "
                                            "(open it in a browser)")
        return cap
    api = cv2.CAP_V4L2 if os.name == "posix" and (source.isdigit() or source.startswith("/dev/")) else cv2.CAP_ANY
    cap = cv2.VideoCapture(int(source) if source.isdigit() else source, api)
    if not cap.isOpened():
        cap.release()
        where = f"/dev/video{source}" if source.isdigit() else source
        raise CameraError(view, source, f"the camera does not open: check that it is plugged in ({where} exists: "
                                        "v4l2-ctl --list-devices), that you may read it (the video group), and that "
                                        "no other program holds it")
    for _, prop, value in _device_props(settings):
        cap.set(prop, float(value))  # refusals show in what it reports back
    try:
        cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, float(read_timeout_ms))
    except Exception:  # pragma: no cover - a backend without read timeouts
        pass
    return cap


def reported_settings(capture, settings: CameraSettings) -> dict:
    """What was asked and what the capture reports back (``get``) for each property; a
    capture-like object without ``get`` reports nothing."""
    reported: dict[str, float | None] = {}
    get = getattr(capture, "get", None)
    if get is not None:
        for name, prop in _reported_props():
            try:
                reported[name] = float(get(prop))
            except Exception:
                reported[name] = None
    backend = None
    name_fn = getattr(capture, "getBackendName", None)
    if name_fn is not None:
        try:
            backend = name_fn()
        except Exception:
            backend = None
    return {"asked": settings.to_dict() | {"auto_exposure": "manual", "auto_wb": False, "autofocus": False},
            "reported": reported, "backend": backend or type(capture).__name__}


# ---------------------------------------------------------------- frame checks


def _share_saturated(image: np.ndarray) -> float:
    if image.ndim == 3:
        sat = np.all(image >= SATURATED_LEVEL, axis=2)
    else:
        sat = image >= SATURATED_LEVEL
    return float(sat.mean())


def frame_problem(frames) -> str | None:
    """What is wrong with a grab, or None. ``frames``: every frame read in order (warm-up frames
    then the kept one), None for a read that delivered nothing; the last is the one kept.

    The message says what is wrong and what to check; the caller names the camera."""
    frames = list(frames)
    got = [f for f in frames if f is not None and getattr(f, "size", 0) > 0]
    if not got:
        return ("delivers no frames (the stream is dead or the camera unplugged): check its cable and power, "
                "and that the source is right")
    last = frames[-1]
    if last is None or getattr(last, "size", 0) == 0:
        return (f"stopped delivering frames after {len(got)} of {len(frames)} (the stream dropped or the camera "
                "was unplugged): check its cable and power")
    mean = float(np.asarray(last).mean())
    if mean < BLACK_MEAN:
        return (f"the image is black (mean intensity {mean:.1f} of 255): check the lens cap, the room lights and "
                "the exposure (skingrip devices set --camera-exposure)")
    share = _share_saturated(np.asarray(last))
    if share > SATURATED_SHARE:
        return (f"the image is saturated ({share:.0%} of the pixels at full white): lower the exposure "
                "(skingrip devices set --camera-exposure) or the lights, and check for direct light into the lens")
    run = min(FROZEN_RUN, len(frames))
    if run >= 2:
        tail = frames[-run:]
        if all(f is not None and f.shape == last.shape for f in tail) and all(
                int(np.abs(tail[i].astype(np.int16) - tail[i + 1].astype(np.int16)).max()) == 0 for i in range(run - 1)):
            return (f"the image is frozen ({run} consecutive frames identical; a live camera always shows sensor "
                    "noise): the camera or its stream has hung: unplug and replug it (restart a network camera's "
                    "stream)")
    return None


DRAIN_MAX_S = 3.0
"""How long :func:`drain` may spend skipping the frames a stream buffered."""
LIVE_READ_S = 0.025
"""Two grabs in a row that each wait at least this long got frames the camera just sent (the
buffer is empty); a buffered frame takes a few ms (more on a busy machine, hence two)."""


def drain(capture, max_s: float = DRAIN_MAX_S) -> int:
    """Skip the frames a network stream has buffered (FFmpeg and the sockets hold seconds of
    them while nobody reads), so the next read is the camera's current picture: grab without
    decoding until two grabs in a row had to wait for the camera, at most ``max_s``. Returns how
    many were skipped; stops at a failed grab (the checks then report the dead stream)."""
    import time

    fn = getattr(capture, "grab", None)
    if fn is None:
        return 0
    skipped = slow = 0
    deadline = time.monotonic() + max_s
    while time.monotonic() < deadline:
        t = time.monotonic()
        if not fn():
            break
        skipped += 1
        slow = slow + 1 if time.monotonic() - t >= LIVE_READ_S else 0
        if slow >= 2:
            break
    return skipped


def grab(capture, view: str, source: str, settings: CameraSettings | None = None) -> Frame:
    """Read ``settings.warmup_frames`` frames and drop them, read the one to keep, check them
    (:func:`frame_problem`) and return it with what the camera reported. Works with any
    capture-like object (``cv2.VideoCapture``, the sim's cameras). A network stream (``source``
    a URL) is first drained of the frames it buffered (:func:`drain`), so the kept frame is the
    current one. A problem raises :class:`CameraError` naming ``view`` and ``source``."""
    settings = settings or CameraSettings()
    if capture is None or (hasattr(capture, "isOpened") and not capture.isOpened()):
        raise CameraError(view, source, "is not open: check its cable and power, and the source "
                                        "(skingrip devices set --camera)")
    skipped = drain(capture) if is_url(str(source)) else 0
    frames: list = []
    for _ in range(settings.warmup_frames + 1):
        try:
            ok, image = capture.read()
        except Exception as exc:  # a driver error is a dead camera, not a crash
            frames.append(None)
            problem = frame_problem(frames)
            raise CameraError(view, source, f"{problem} ({type(exc).__name__}: {exc})") from exc
        if not ok or image is None:
            frames.append(None)
            break  # a dead stream does not come back within a grab (and each read may wait its timeout)
        frames.append(image)
    problem = frame_problem(frames)
    if problem is not None:
        raise CameraError(view, source, problem)
    image = frames[-1]
    reported = reported_settings(capture, settings)
    reported["frame"] = {"width": int(image.shape[1]), "height": int(image.shape[0])}
    reported["frames_read"] = len(frames)
    reported["stale_frames_skipped"] = skipped
    return Frame(image=image, reported=reported)
