"""OpenCV capture (skingrip_cli.imaging.camera): fixed settings asked in the right order and what
the camera reports back; the frame checks (no frame, black, saturated, frozen), each one message
naming the view and the source; bounded timeouts on dead and hung streams; which cameras a rig
opens (skingrip_cli.usecases.camera_sources)."""

from __future__ import annotations

import socket
import time

import cv2
import numpy as np
import pytest

from skingrip_cli.camera_settings import CameraSettings
from skingrip_cli.errors import FaultError, UsageError
from skingrip_cli.imaging import camera
from skingrip_cli.imaging.camera import CameraError, frame_problem, grab, open_capture

RNG = np.random.default_rng(5)


def live(level=120, shape=(48, 64, 3)):
    return np.clip(level + RNG.normal(0, 4, shape), 0, 255).astype(np.uint8)


class FakeCapture:
    """A capture-like object that plays back a list of frames (None: a failed read)."""

    def __init__(self, frames):
        self.frames = list(frames)
        self.reads = 0

    def isOpened(self):  # noqa: N802
        return True

    def read(self):
        self.reads += 1
        f = self.frames.pop(0) if self.frames else None
        return (f is not None), f

    def get(self, prop):
        return {cv2.CAP_PROP_FRAME_WIDTH: 64.0, cv2.CAP_PROP_AUTO_EXPOSURE: 1.0}.get(prop, 0.0)

    def release(self):
        pass


# ---------------------------------------------------------------- settings


def test_settings_defaults_round_trip_and_refusals():
    s = CameraSettings()
    assert (s.width, s.height, s.warmup_frames) == (1280, 720, 5)
    assert CameraSettings.from_dict(s.to_dict()) == s
    t = CameraSettings(640, 480, exposure=200, white_balance_k=5000, focus=0, warmup_frames=2)
    assert CameraSettings.from_dict(t.to_dict() | {"added_later": 1}) == t  # unknown keys ignored
    assert CameraSettings.from_dict({"exposure": 90}) == CameraSettings(exposure=90)
    for bad, what in [({"width": 0}, "size"), ({"exposure": -1}, "exposure"), ({"white_balance_k": 200}, "white balance"),
                      ({"focus": float("nan")}, "focus"), ({"warmup_frames": -1}, "warm-up")]:
        with pytest.raises(UsageError, match=what):
            CameraSettings(**bad)


# ---------------------------------------------------------------- frame checks


def test_frame_problem_names_each_failure():
    good = [live() for _ in range(4)]
    assert frame_problem(good) is None
    assert frame_problem([]).startswith("delivers no frames (the stream is dead or the camera unplugged)")
    assert frame_problem([None]).startswith("delivers no frames")
    assert frame_problem(good[:2] + [None]).startswith("stopped delivering frames after 2 of 3")
    black = [np.zeros((48, 64, 3), np.uint8) + 3 for _ in range(3)]
    assert frame_problem(black).startswith("the image is black (mean intensity 3.0 of 255): check the lens cap")
    white = live()
    white[:30] = 255
    assert frame_problem([live(), white]).startswith("the image is saturated (62% of the pixels at full white)")
    still = live()
    assert frame_problem([live(), still, still.copy(), still.copy()]).startswith("the image is frozen (3 consecutive frames identical")
    assert frame_problem([live(), still, still.copy(), live()]) is None  # one repeat then live: not frozen
    assert frame_problem([still, still.copy()]).startswith("the image is frozen (2 consecutive")
    assert frame_problem([still]) is None  # one frame cannot tell


def test_grab_reads_warmup_frames_then_keeps_one_and_reports():
    frames = [live(level=100 + i) for i in range(6)]
    cap = FakeCapture(frames)
    f = grab(cap, "top", "sim:top", CameraSettings(warmup_frames=5))
    assert cap.reads == 6 and f.image is frames[-1]
    assert f.reported["asked"]["width"] == 1280 and f.reported["asked"]["auto_exposure"] == "manual"
    assert f.reported["reported"]["width"] == 64.0 and f.reported["reported"]["auto_exposure"] == 1.0
    assert f.reported["frame"] == {"width": 64, "height": 48} and f.reported["backend"] == "FakeCapture"


@pytest.mark.parametrize("frames, problem", [
    ([], "delivers no frames"),
    ([live(), live(), None], "stopped delivering frames after 2 of 3"),
    ([np.zeros((48, 64, 3), np.uint8)] * 3, "the image is black"),
    ([np.full((48, 64, 3), 255, np.uint8)] * 3, "the image is saturated"),
])
def test_grab_failures_name_the_view_and_source(frames, problem):
    cap = FakeCapture(frames)
    with pytest.raises(CameraError) as err:
        grab(cap, "side", "/dev/video4", CameraSettings(warmup_frames=2))
    assert str(err.value).startswith(f"camera side (/dev/video4): {problem}")
    assert isinstance(err.value, FaultError) and err.value.exit_code == 1
    assert err.value.view == "side" and err.value.source == "/dev/video4"
    assert cap.reads <= 3  # a dead stream is not read again and again


def test_frozen_through_grab():
    still = live()
    with pytest.raises(CameraError, match=r"^camera bottom \(2\): the image is frozen"):
        grab(FakeCapture([live(), still, still, still]), "bottom", "2", CameraSettings(warmup_frames=3))


# ---------------------------------------------------------------- opening


class RecordingCapture:
    instances: list = []

    def __init__(self, *args):
        self.args = args
        self.sets = []
        RecordingCapture.instances.append(self)

    def isOpened(self):  # noqa: N802
        return True

    def set(self, prop, value):
        self.sets.append((prop, value))
        return True

    def release(self):
        pass


def test_device_settings_turn_automatic_modes_off_before_the_fixed_values(monkeypatch):
    RecordingCapture.instances = []
    monkeypatch.setattr(cv2, "VideoCapture", RecordingCapture)
    st = CameraSettings(1920, 1080, exposure=300, white_balance_k=5200, focus=12)
    cap = open_capture("2", st, view="top")
    assert cap.args == (2, cv2.CAP_V4L2)  # digits: a device index through V4L2
    props = [p for p, _ in cap.sets]
    values = dict(cap.sets)
    assert values[cv2.CAP_PROP_FRAME_WIDTH] == 1920 and values[cv2.CAP_PROP_FRAME_HEIGHT] == 1080
    assert values[cv2.CAP_PROP_AUTO_EXPOSURE] == camera.V4L2_EXPOSURE_MANUAL == 1  # V4L2_EXPOSURE_MANUAL
    assert values[cv2.CAP_PROP_EXPOSURE] == 300 and values[cv2.CAP_PROP_WB_TEMPERATURE] == 5200
    assert values[cv2.CAP_PROP_AUTO_WB] == 0 and values[cv2.CAP_PROP_AUTOFOCUS] == 0 and values[cv2.CAP_PROP_FOCUS] == 12
    assert props.index(cv2.CAP_PROP_AUTO_EXPOSURE) < props.index(cv2.CAP_PROP_EXPOSURE)
    assert props.index(cv2.CAP_PROP_AUTO_WB) < props.index(cv2.CAP_PROP_WB_TEMPERATURE)
    assert props.index(cv2.CAP_PROP_AUTOFOCUS) < props.index(cv2.CAP_PROP_FOCUS)

    assert open_capture("/dev/video3", st).args == ("/dev/video3", cv2.CAP_V4L2)
    url = open_capture("http://cam.local/video.mjpg", st, open_timeout_ms=1500, read_timeout_ms=2500)
    assert url.args == ("http://cam.local/video.mjpg", cv2.CAP_FFMPEG,
                        [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, 1500, cv2.CAP_PROP_READ_TIMEOUT_MSEC, 2500])
    assert url.sets == []  # a network camera's settings are its own


def test_a_missing_device_fails_at_once_naming_view_and_source():
    t = time.monotonic()
    with pytest.raises(CameraError) as err:
        open_capture("/dev/video97", view="side")
    assert time.monotonic() - t < 3
    assert str(err.value).startswith("camera side (/dev/video97): the camera does not open: check that it is plugged in")


def test_a_hung_stream_fails_within_the_open_timeout():
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)  # accepts connections (the kernel does) but never answers
    url = f"http://127.0.0.1:{listener.getsockname()[1]}/video.mjpg"
    try:
        t = time.monotonic()
        with pytest.raises(CameraError, match=r"^camera top \(http://127\.0\.0\.1:\d+/video\.mjpg\): "
                                              r"the stream does not open \(nothing within 1 s\)"):
            open_capture(url, view="top", open_timeout_ms=1000)
        took = time.monotonic() - t
    finally:
        listener.close()
    assert 0.8 < took < 3.0, took


def test_a_stream_that_stops_sending_fails_within_the_read_timeout():
    """The server sends the HTTP header and one JPEG, then nothing (a hung camera that keeps the
    connection): the next read gives up after the read timeout."""
    import threading

    ok, jpg = cv2.imencode(".jpg", live(shape=(64, 64, 3)))
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    conns = []

    def serve():
        c, _ = listener.accept()
        conns.append(c)
        c.recv(4096)
        part = b"--b\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpg) + jpg.tobytes() + b"\r\n"
        c.sendall(b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=b\r\n\r\n" + part * 2)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    url = f"http://127.0.0.1:{listener.getsockname()[1]}/v.mjpg"
    try:
        cap = open_capture(url, view="side", open_timeout_ms=2000, read_timeout_ms=1000)
        t = time.monotonic()
        with pytest.raises(CameraError, match=r"^camera side \(.*\): (delivers no|stopped delivering) frames"):
            grab(cap, "side", url, CameraSettings(warmup_frames=4))
        took = time.monotonic() - t
        cap.release()
    finally:
        for c in conns:
            c.close()
        listener.close()
    assert 0.8 < took < 5.0, took  # the read timeout, not for ever


# ---------------------------------------------------------------- which cameras a rig opens


def _study(tmp_path, rig):
    from conftest import PILOT_PROTOCOL
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study.study import init_study

    return init_study(tmp_path / rig, load_protocol(PILOT_PROTOCOL), rig=rig, seed=2)


def test_sim_rig_cameras(tmp_path):
    from skingrip_cli.imaging.scene import SimCamera
    from skingrip_cli.usecases.camera_sources import open_cameras

    s = _study(tmp_path, "sim")
    try:
        with open_cameras(s) as cams:
            assert [(v, h.source_label, type(h.capture)) for v, h in cams.items()] == [
                ("top", "sim:top", SimCamera), ("side", "sim:side", SimCamera), ("bottom", "sim:bottom", SimCamera)]
            assert cams.server is None and cams.failed == {}
            f = cams["side"].grab()
            assert f.image.shape == (480, 640, 3) and cams["side"].capture.last_truth is not None
    finally:
        s.close()


def test_hardware_rig_cameras_come_from_the_study(tmp_path):
    from skingrip_cli.imaging.mjpeg import MjpegServer
    from skingrip_cli.study.devices import set_cameras
    from skingrip_cli.usecases.camera_sources import open_cameras

    s = _study(tmp_path, "hardware")
    try:
        with pytest.raises(UsageError, match=r"no camera is set in study .* for top, side, bottom: record them with "
                                             r"skingrip devices set --camera top=SOURCE"):
            with open_cameras(s):
                pass
        with MjpegServer({"top": lambda: live(), "side": lambda: live()}) as server:
            gone = f"http://127.0.0.1:{server.port}/bottom.mjpg"  # 404: no such camera
            set_cameras(s, {"top": server.url("top"), "side": server.url("side"), "bottom": gone},
                        CameraSettings(warmup_frames=2))
            with open_cameras(s, open_timeout_ms=1500) as cams:
                assert cams["top"].ok and cams["side"].ok and not cams["bottom"].ok
                assert list(cams.failed) == ["bottom"]
                assert str(cams.failed["bottom"]).startswith(f"camera bottom ({gone}): the stream does not open")
                assert cams["top"].grab().image.shape == (48, 64, 3)  # the others go on
                with pytest.raises(CameraError, match="camera bottom"):
                    cams["bottom"].grab()
    finally:
        s.close()
