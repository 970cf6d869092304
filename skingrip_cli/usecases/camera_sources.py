"""Which cameras a rig uses (:attr:`skingrip_cli.rig.registry.RigBackend.cameras`):

* ``"simulated"`` (sim): a :class:`~skingrip_cli.imaging.scene.SimCamera` per view, in process,
  labelled ``sim:<view>``;
* ``"mjpeg"`` (emulated): the same simulated cameras served as MJPEG streams on 127.0.0.1
  (:class:`~skingrip_cli.imaging.mjpeg.MjpegServer`) and read back by the real capture code
  (:func:`~skingrip_cli.imaging.camera.open_capture`, ``cv2.VideoCapture(url)`` as a network
  camera is read), labelled with the URL;
* ``"devices"`` (hardware): the study's camera configuration
  (:func:`skingrip_cli.study.devices.camera_config`, ``skingrip devices set --camera``).

A camera that fails to open does not stop the others: its :class:`CameraHandle` carries the
:class:`~skingrip_cli.imaging.camera.CameraError` (``error``), so the caller can say which view
failed and go on without it if the operator confirms. Nothing here prints.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from skingrip_cli.camera_settings import CameraSettings
from skingrip_cli.errors import UsageError
from skingrip_cli.imaging.camera import CameraError, Capture, Frame, grab, open_capture

if TYPE_CHECKING:
    from skingrip_cli.imaging.mjpeg import MjpegServer


@dataclass
class CameraHandle:
    """One view's camera, opened (``capture``) or not (``error``)."""

    view: str
    source_label: str
    """Where its images come from, as stored with them: ``sim:top``, a URL, ``/dev/video0``..."""
    capture: Capture | None
    settings: CameraSettings
    error: CameraError | None = None

    @property
    def ok(self) -> bool:
        return self.error is None and self.capture is not None

    def grab(self) -> Frame:
        """One checked frame (:func:`~skingrip_cli.imaging.camera.grab`); the open error if it
        did not open."""
        if self.error is not None:
            raise self.error
        return grab(self.capture, self.view, self.source_label, self.settings)

    def release(self) -> None:
        if self.capture is not None:
            try:
                self.capture.release()
            except Exception:  # releasing must never mask the reason we are closing
                pass


class Cameras(dict):
    """``{view: CameraHandle}``; ``server`` is the emulated rig's MJPEG server (for drills:
    ``server.set_fault(view, "dead")``), None on the other rigs."""

    server: MjpegServer | None = None

    @property
    def failed(self) -> dict:
        return {v: h.error for v, h in self.items() if h.error is not None}


def default_scene():
    """A neutral scene for checks that have no participant (the doctor): the scene module's
    default if it has one, else an arm of the paper's cohort means (49.4 cm; diameters 6.2 to
    9.4 cm), cream on its middle three of five sections, a mid skin tone."""
    from skingrip_cli.imaging import scene as scene_mod

    fn = getattr(scene_mod, "default_scene", None)
    if callable(fn):
        return fn()
    from skingrip_cli.sim.cleaning import CreamGrid

    length = 0.494
    grid = CreamGrid(length, 5, [2, 3, 4])
    return scene_mod.Scene(length, (0.062, 0.070, 0.078, 0.086, 0.094), grid.cream.copy(), 2, 0)


def _sim_cameras(scene_fn, views, seed):
    from skingrip_cli.imaging.scene import SimCamera

    return {view: SimCamera(scene_fn, view, seed) for view in views}


def _settings_for(study) -> dict:
    from skingrip_cli.study.devices import camera_config

    try:
        return {v: c.settings for v, c in camera_config(study).items()}
    except Exception:  # an older study without the cameras table: defaults
        return {}


@contextmanager
def open_cameras(study, scene_fn: Callable | None = None, *, views=None, seed: int | None = None,
                 open_timeout_ms: int | None = None, read_timeout_ms: int | None = None):
    """The study's rig's cameras as ``Cameras({view: CameraHandle})``, released at the end.

    ``scene_fn()`` returns the :class:`~skingrip_cli.imaging.scene.Scene` the simulated cameras
    photograph now (sim and emulated; None: :func:`default_scene`). ``seed`` seeds their noise
    (default: the study's seed). Hardware without a camera configured for every view raises
    :class:`UsageError` naming ``skingrip devices set --camera``."""
    from skingrip_cli.protocol import VIEWS
    from skingrip_cli.rig.registry import backend
    from skingrip_cli.study.devices import CAMERA_FIX, camera_config

    views = tuple(views or VIEWS)
    kind = backend(study.rig).cameras
    seed = int(getattr(study, "seed", 0) if seed is None else seed)
    timeouts = {k: v for k, v in (("open_timeout_ms", open_timeout_ms), ("read_timeout_ms", read_timeout_ms)) if v is not None}
    out = Cameras()
    server = None
    try:
        if kind == "devices":
            configs = camera_config(study)
            missing = [v for v in views if v not in configs]
            if missing:
                raise UsageError(f"no camera is set in study {study.root} for {', '.join(missing)}: record them with "
                                 f"{CAMERA_FIX} (SOURCE: a device index, /dev/videoN or a URL)")
            for view in views:
                c = configs[view]
                try:
                    cap = open_capture(c.source, c.settings, view=view, **timeouts)
                    out[view] = CameraHandle(view, c.source, cap, c.settings)
                except CameraError as exc:
                    out[view] = CameraHandle(view, c.source, None, c.settings, exc)
        else:
            if scene_fn is None:
                fixed = default_scene()
                scene_fn = lambda: fixed  # noqa: E731
            settings = _settings_for(study)
            sims = _sim_cameras(scene_fn, views, seed)
            if kind == "simulated":
                for view in views:
                    out[view] = CameraHandle(view, f"sim:{view}", sims[view], settings.get(view, CameraSettings()))
            elif kind == "mjpeg":
                from skingrip_cli.imaging.mjpeg import MjpegServer

                server = MjpegServer(sims).start()
                out.server = server
                for view in views:
                    url = server.url(view)
                    st = settings.get(view, CameraSettings())
                    try:
                        out[view] = CameraHandle(view, url, open_capture(url, st, view=view, **timeouts), st)
                    except CameraError as exc:
                        out[view] = CameraHandle(view, url, None, st, exc)
            else:  # pragma: no cover - a new backend kind without cameras
                raise UsageError(f"the {study.rig} rig has no cameras this tool knows ({kind!r})")
        yield out
    finally:
        for h in out.values():
            h.release()
        if server is not None:
            server.stop()
