"""The emulated rig's cameras: MJPEG over HTTP on 127.0.0.1 (Flask + werkzeug), read by the real
capture code through OpenCV's FFmpeg backend; the fault hooks (dead, black, frozen) each give one
clear message naming the view and the source; the emulated rig's cameras in open_cameras."""

from __future__ import annotations

import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from skingrip_cli.camera_settings import CameraSettings
from skingrip_cli.imaging.camera import CameraError, grab, open_capture
from skingrip_cli.imaging.mjpeg import BOUNDARY, MjpegServer

FAST = CameraSettings(warmup_frames=3)
H, W = 128, 160


class Indexed:
    """A frame source whose every frame is a different random mosaic (16 px tiles, JPEG's chroma
    blocks) with its index in a bar code of 8 blocks along the top, and which keeps what it served."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.served: dict[int, np.ndarray] = {}
        self.n = 0
        self.lock = threading.Lock()

    def __call__(self) -> np.ndarray:
        with self.lock:
            i = self.n = self.n + 1
            tiles = self.rng.integers(30, 226, (H // 16, W // 16, 3)).astype(np.uint8)
            img = np.repeat(np.repeat(tiles, 16, axis=0), 16, axis=1)
            img[:20] = 128
            for bit in range(8):
                img[:20, bit * 20:(bit + 1) * 20] = 230 if (i >> bit) & 1 else 25
            self.served[i] = img
            return img

    @staticmethod
    def index(img: np.ndarray) -> int:
        return sum(1 << bit for bit in range(8) if img[4:16, bit * 20 + 4:bit * 20 + 16].mean() > 128)


def noisy(seed: int = 1, level: int = 120):
    rng = np.random.default_rng(seed)
    return lambda: np.clip(level + rng.normal(0, 6, (H, W, 3)), 0, 255).astype(np.uint8)


@pytest.fixture
def indexed_server():
    src = Indexed()
    with MjpegServer({"top": src, "side": noisy(2), "bottom": noisy(3)}) as server:
        yield server, src


def test_opencv_reads_the_served_frames_up_to_jpeg_loss(indexed_server):
    server, src = indexed_server
    url = server.url("top")
    assert url == f"http://127.0.0.1:{server.port}/top.mjpg"
    cap = open_capture(url, FAST, view="top", open_timeout_ms=2000, read_timeout_ms=2000)
    try:
        assert cap.getBackendName() == "FFMPEG"  # the network-camera path, not a fake
        frame = grab(cap, "top", url, FAST)
    finally:
        cap.release()
    img = frame.image
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    i = Indexed.index(img)
    assert i in src.served, (i, sorted(src.served)[-5:])
    diff = np.abs(img.astype(int) - src.served[i].astype(int))[20:]
    other = np.abs(img.astype(int) - src.served[i + 1 if i + 1 in src.served else i - 1].astype(int))[20:]
    assert diff.mean() < 4, diff.mean()  # JPEG quality 95
    assert other.mean() > 5 * diff.mean()  # and it is that frame, not just any frame
    assert frame.reported["backend"] == "FFMPEG" and frame.reported["frame"] == {"width": W, "height": H}
    assert frame.reported["asked"]["exposure"] == FAST.exposure and frame.reported["frames_read"] == 4


def test_the_stream_is_multipart_x_mixed_replace_of_jpegs(indexed_server):
    server, _ = indexed_server
    with urllib.request.urlopen(server.url("side"), timeout=5) as r:
        assert r.status == 200
        assert r.headers["Content-Type"] == f"multipart/x-mixed-replace; boundary={BOUNDARY}"
        head = r.read(200)
    assert head.startswith(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: ".encode())
    length = int(head.split(b"Content-Length: ")[1].split(b"\r\n")[0])
    body = head.split(b"\r\n\r\n", 1)[1]
    assert body[:3] == b"\xff\xd8\xff" and 1000 < length < 200_000  # a JPEG's start-of-image marker
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"http://127.0.0.1:{server.port}/left.mjpg", timeout=5)
    assert err.value.code == 404


def test_dead_black_and_frozen_each_give_one_clear_message(indexed_server):
    server, _ = indexed_server
    url = server.url("bottom")

    server.set_fault("bottom", "black")
    cap = open_capture(url, FAST, view="bottom")
    try:
        with pytest.raises(CameraError) as err:
            grab(cap, "bottom", url, FAST)
        assert str(err.value).startswith(f"camera bottom ({url}): the image is black")
        assert "lens cap" in str(err.value)

        server.set_fault("bottom", None)  # live again: passes
        assert grab(cap, "bottom", url, FAST).image.mean() > 100

        server.set_fault("bottom", "frozen")
        with pytest.raises(CameraError) as err:
            grab(cap, "bottom", url, FAST)
        assert str(err.value).startswith(f"camera bottom ({url}): the image is frozen")
        assert "replug" in str(err.value)

        server.set_fault("bottom", "dead")  # the open stream ends
        t = time.monotonic()
        with pytest.raises(CameraError) as err:
            grab(cap, "bottom", url, FAST)
        assert time.monotonic() - t < 5
        assert str(err.value).startswith(f"camera bottom ({url}): ")
        assert "stopped delivering frames" in str(err.value) or "delivers no frames" in str(err.value)
    finally:
        cap.release()

    # and a new connection to a dead camera is refused at once (503)
    t = time.monotonic()
    with pytest.raises(CameraError) as err:
        open_capture(url, FAST, view="bottom", open_timeout_ms=2000)
    assert time.monotonic() - t < 3
    assert str(err.value) == (f"camera bottom ({url}): the stream does not open (nothing within 2 s): check that the "
                              "camera is powered and on the network, and the URL (open it in a browser)")
    with pytest.raises(urllib.error.HTTPError) as http:
        urllib.request.urlopen(url, timeout=5)
    assert http.value.code == 503
    assert server.fault("bottom") == "dead" and server.fault("top") is None  # one view only


def test_a_stopped_server_is_a_dead_camera_within_a_second():
    with MjpegServer({"top": noisy()}) as server:
        url = server.url("top")
    t = time.monotonic()
    with pytest.raises(CameraError, match=r"^camera top \(http://127\.0\.0\.1:\d+/top\.mjpg\): the stream does not open"):
        open_capture(url, FAST, view="top", open_timeout_ms=2000)
    assert time.monotonic() - t < 1.0  # connection refused: no need to wait for the timeout


def test_capture_like_sources_and_hooks():
    from skingrip_cli.imaging.scene import SimCamera
    from skingrip_cli.usecases.camera_sources import default_scene

    scene = default_scene()
    cam = SimCamera(lambda: scene, "side", 7)
    server = MjpegServer({"side": cam}, fps=20)
    with pytest.raises(RuntimeError):
        server.url("side")  # not started
    with server:
        url = server.url("side")
        cap = open_capture(url, FAST, view="side")
        try:
            frame = grab(cap, "side", url, FAST)
        finally:
            cap.release()
        assert frame.image.shape == (480, 640, 3)
        last = server.last_frame("side")
        assert last is not None and np.abs(frame.image.astype(int) - last.astype(int)).mean() < 8  # the limb, not black
        assert server.frames_served["side"] >= 4
        with pytest.raises(ValueError, match="unknown camera fault"):
            server.set_fault("side", "smoke")
        with pytest.raises(KeyError):
            server.url("top")
    with pytest.raises(TypeError):
        MjpegServer({"top": 42})


def test_emulated_rig_cameras_go_through_opencv(tmp_path):
    from conftest import PILOT_PROTOCOL
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study.study import init_study
    from skingrip_cli.usecases.camera_sources import open_cameras

    s = init_study(tmp_path / "em", load_protocol(PILOT_PROTOCOL), rig="emulated", seed=3)
    try:
        with open_cameras(s) as cams:
            assert list(cams) == ["top", "side", "bottom"] and cams.server is not None
            for view, h in cams.items():
                assert h.ok and h.source_label == cams.server.url(view)
                assert h.capture.getBackendName() == "FFMPEG"
            assert cams["top"].grab().image.shape == (480, 640, 3)
            cams.server.set_fault("side", "black")
            with pytest.raises(CameraError, match=r"^camera side \(http://127\.0\.0\.1:\d+/side\.mjpg\): the image is black"):
                cams["side"].grab()
            assert cams["bottom"].grab().image.mean() > 50  # the others go on
            server = cams.server
        assert server._server is None  # stopped with the block
    finally:
        s.close()
