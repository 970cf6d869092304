"""The sim rig's cameras: images of the simulated limb and its cream, with the true masks.

Each view (top, side, bottom; :data:`skingrip_cli.sim.cleaning.VIEW_ANGLE`) is an orthographic
camera looking at the limb from that direction: the limb lies horizontally across the image
(its start, the wrist or ankle, on the left), centred, with a fixed field of view
(:data:`FOV_M` wide) so the pixels per metre are the same for every participant.

A pixel at lateral offset ``u`` from the limb's axis (``|u| < r(y)``) sees the surface at
``phi = a + arcsin(u / r)``. The cream on a cell with amount ``c`` (0..1) covers a fraction ``c``
of it: a smooth random field ``n(y, phi)`` on the skin, fixed per scene by ``texture_seed``,
rank-normalised to uniform 0..1, with a correlation length of about 7 mm, and the cream is drawn
where ``n < c`` (``c`` interpolated bilinearly over the grid, wrapping around the limb). The
masked area therefore tracks the grid's amount.

What else is in the picture, so the segmentation has to earn its result: the skin shaded by an
ambient + diffuse light across the cylinder, with a slight mottling; the cream bright,
near-neutral white with a slight texture; a bed sheet with wrinkle shading and the limb's
shadow; the limb holder (two padded supports near the limb's ends: beside the limb in the top
view, occluding its lower part in the side view and the whole limb over their width in the
bottom view; occluded pixels are neither limb nor cream in the truth); and per frame
(``frame_seed``) a global gain and colour-temperature jitter of a few %, sensor noise and a mild
optical blur. The truth masks are exact per pixel (before the blur and noise).

The room varies (:class:`Look`, per simulated participant from the study's seed,
:func:`look_for`): the sheet (pale blue, white, green, beige), the holder's pads (blue foam, grey,
black, white), the room's light against the camera's fixed white balance (neutral, a warm lamp,
cool daylight: linear gains on everything in view, the brightest cream clipping as a real sensor
does) and the shadow's depth (soft, deep).

Skin tones (:data:`SKIN_TONES`) are six swatches of the Monk Skin Tone (MST) scale (Ellis Monk,
2019; the sRGB values Google published with it, skintone.google): MST 1, 3, 5, 6, 8 and 10,
from very light to very dark.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from skingrip_cli import effectors
from skingrip_cli.sim.cleaning import VIEW_ANGLE
from skingrip_cli.sim.limb import Limb

# (name, sRGB) from very light to very dark: Monk Skin Tone scale swatches (skintone.google).
SKIN_TONES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("MST-1", (0xF6, 0xED, 0xE4)),
    ("MST-3", (0xF7, 0xEA, 0xD0)),
    ("MST-5", (0xD7, 0xBD, 0x96)),
    ("MST-6", (0xA0, 0x7E, 0x56)),
    ("MST-8", (0x60, 0x41, 0x34)),
    ("MST-10", (0x29, 0x24, 0x20)),
)

IMAGE_SIZE = (640, 480)  # width, height (px)
FOV_M = 0.70  # field of view across the image (m): the same px/m for every participant
PX_PER_M = IMAGE_SIZE[0] / FOV_M

CREAM_RGB = (250, 250, 246)  # shaving cream: bright, near-neutral white (sRGB)

SHEETS: dict[str, tuple[int, int, int]] = {  # bed sheets (sRGB)
    "pale blue": (206, 222, 240),
    "white": (236, 236, 231),
    "green": (168, 204, 178),
    "beige": (228, 211, 182),
}
HOLDERS: dict[str, tuple[int, int, int]] = {  # limb-holder pads (sRGB)
    "blue": (62, 96, 150),
    "grey": (118, 118, 120),
    "black": (40, 40, 42),
    "white": (226, 226, 222),
}
LIGHTS: dict[str, tuple[float, float, float]] = {  # the room's light against the camera's fixed white balance (linear R, G, B gains)
    "neutral": (1.0, 1.0, 1.0),
    "warm": (1.10, 1.0, 0.84),  # a warm lamp (about 3000 K) under a white balance set for daylight
    "cool": (0.88, 1.0, 1.14),  # daylight from a window under a white balance set for a lamp
}
SHADOWS: dict[str, float] = {"soft": 0.18, "deep": 0.38}  # how much of the light the limb's shadow on the sheet takes


@dataclass(frozen=True)
class Look:
    """What is around the limb and the light on it: the factors a real room varies."""

    sheet: str = "pale blue"
    holder: str = "blue"
    light: str = "neutral"
    shadow: str = "soft"

    def __post_init__(self):
        for value, table in ((self.sheet, SHEETS), (self.holder, HOLDERS), (self.light, LIGHTS), (self.shadow, SHADOWS)):
            if value not in table:
                raise ValueError(f"unknown scene factor {value!r} (one of {', '.join(table)})")

    def as_dict(self) -> dict[str, str]:
        return {"sheet": self.sheet, "holder": self.holder, "light": self.light, "shadow": self.shadow}


DEFAULT_LOOK = Look()
FACTORS = {"sheet": tuple(SHEETS), "holder": tuple(HOLDERS), "light": tuple(LIGHTS), "shadow": tuple(SHADOWS)}


def look_for(seed: int, index: int) -> Look:
    """The room of simulated participant ``index`` (1-based) in a study seeded ``seed``. Each factor
    steps through its levels with the participants, from offsets the seed picks: any 16
    consecutive participants meet every pair of sheet and holder, any 3 every light, any 4 both
    shadows."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 19]))
    o_sheet, o_holder, o_light, o_shadow = (int(rng.integers(0, len(levels))) for levels in FACTORS.values())
    i = int(index) - 1
    return Look(sheet=FACTORS["sheet"][(o_sheet + i) % 4], holder=FACTORS["holder"][(o_holder + i + i // 4) % 4],
                light=FACTORS["light"][(o_light + i) % 3], shadow=FACTORS["shadow"][(o_shadow + i // 2) % 2])

TEXTURE_MM = 1.0  # texture grid step on the skin (mm)
TEXTURE_CORR_MM = 7.0  # correlation length of the cream's coverage field (mm)
SUPPORT_AT = (0.10, 0.90)  # supports' centres as a share of the limb's length
SUPPORT_HALF_M = 0.025  # half their width along the limb (m)
SUPPORT_MARGIN_M = 0.03  # how far they reach beyond the limb's sides (m)
SUPPORT_RISE = 0.30  # side view: they cover the limb's lower 35 % (u > 0.3 r)

GAIN_SD = 0.03  # per-frame global gain jitter (SD)
TEMP_SD = 0.01  # per-frame colour-temperature jitter (SD of the red/blue gain shift)
NOISE_SD = 2.0  # sensor noise (DN, SD)
BLUR_SIGMA = 0.8  # optical blur (px)

_CACHE_SIZE = 8


def skin_tone_for(index: int) -> int:
    """The tone (0-based index into :data:`SKIN_TONES`) of participant ``index`` (1-based): any six
    consecutive participants cover all six tones."""
    return (int(index) - 1) % len(SKIN_TONES)


@dataclass(frozen=True, eq=False)
class Scene:
    """What a sim camera photographs: the limb's shape, the cream on it, the participant's tone."""

    length_m: float
    diameters_m: tuple[float, ...]
    cream: np.ndarray  # (ny, n_phi) cream left 0..1, CreamGrid's convention
    tone: int
    texture_seed: int
    look: Look = DEFAULT_LOOK


def scene_from_world(world, tone: int, texture_seed: int, look: Look = DEFAULT_LOOK) -> Scene:
    """A snapshot of a simulated world's limb and cream (the cream array is copied)."""
    limb = world.limb
    diameters = tuple(float(2 * r) for r in limb._r)  # the section diameters the limb was built from
    return Scene(limb.length, diameters, np.array(world.cream.cream, dtype=float, copy=True), int(tone), int(texture_seed),
                 look)


@dataclass
class Rendered:
    image: np.ndarray  # H×W×3 uint8 BGR
    cream: np.ndarray  # H×W bool: the true visible cream
    limb: np.ndarray  # H×W bool: the true visible limb (cream or skin, not occluded)


# ---------------------------------------------------------------- colour helpers


def _to_linear(srgb) -> np.ndarray:
    c = np.asarray(srgb, np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _to_srgb(lin: np.ndarray) -> np.ndarray:
    c = np.clip(lin, 0.0, 1.0)
    return (np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055) * 255.0).astype(np.float32)


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float, wrap_cols: bool) -> np.ndarray:
    """Gaussian-filtered white noise, zero mean, unit SD; columns wrap if asked."""
    pad = int(math.ceil(3 * sigma_px)) + 1
    noise = rng.standard_normal((shape[0] + 2 * pad, shape[1])).astype(np.float32)
    if wrap_cols:
        noise = np.concatenate([noise[:, -pad:], noise, noise[:, :pad]], axis=1)
    else:
        noise = np.pad(noise, ((0, 0), (pad, pad)), mode="reflect")
    k = 2 * int(math.ceil(3 * sigma_px)) + 1
    out = cv2.GaussianBlur(noise, (k, k), sigma_px, borderType=cv2.BORDER_REFLECT)
    out = out[pad:-pad, pad:-pad]
    return (out - out.mean()) / (out.std() + 1e-9)


def _rank_uniform(field: np.ndarray) -> np.ndarray:
    flat = field.ravel()
    ranks = np.empty(flat.size, np.float32)
    ranks[np.argsort(flat, kind="stable")] = (np.arange(flat.size, dtype=np.float32) + 0.5) / flat.size
    return ranks.reshape(field.shape)


# ---------------------------------------------------------------- the static part of a view

_grids: "OrderedDict[tuple, tuple]" = OrderedDict()


def _skin_grids(scene: Scene):
    """The coverage field (uniform 0..1), a slow mottle and a fine grain on the skin (y × phi)."""
    key = (round(scene.length_m, 9), tuple(round(d, 9) for d in scene.diameters_m), scene.texture_seed)
    got = _grids.get(key)
    if got is None:
        rng = np.random.default_rng(np.random.SeedSequence([int(scene.texture_seed), 11]))
        r_mean = float(np.mean(scene.diameters_m)) / 2
        ny_t = max(8, int(round(scene.length_m * 1000 / TEXTURE_MM)))
        nphi_t = max(16, int(round(2 * math.pi * r_mean * 1000 / TEXTURE_MM)))
        sigma = TEXTURE_CORR_MM / TEXTURE_MM / 2.0
        cover = _rank_uniform(_smooth_field(rng, (ny_t, nphi_t), sigma, wrap_cols=True))
        mottle = _smooth_field(rng, (ny_t, nphi_t), 4.0 * sigma, wrap_cols=True)
        fine = _smooth_field(rng, (ny_t, nphi_t), 1.0, wrap_cols=True)
        got = _grids[key] = (cover, mottle, fine)
        while len(_grids) > _CACHE_SIZE:
            _grids.popitem(last=False)
    else:
        _grids.move_to_end(key)
    return got


@dataclass
class _ViewModel:
    limb: np.ndarray  # visible limb (bool)
    map_y: np.ndarray  # fractional row into the cream grid, per pixel (float32), set per grid size
    phi_frac: np.ndarray  # phi / 2π per pixel (float32)
    yy: np.ndarray  # y on the limb per pixel (m)
    n: np.ndarray  # coverage field per pixel (float32, uniform 0..1; 2 off the limb)
    skin: np.ndarray  # H×W×3 sRGB float: the image with no cream
    cream: np.ndarray  # H×W×3 sRGB float: the shaded cream wherever it could be


_models: "OrderedDict[tuple, _ViewModel]" = OrderedDict()


def _model(scene: Scene, view: str) -> _ViewModel:
    key = (round(scene.length_m, 9), tuple(round(d, 9) for d in scene.diameters_m), view, scene.tone, scene.texture_seed,
           scene.look)
    m = _models.get(key)
    if m is None:
        m = _build(scene, view)
        _models[key] = m
        while len(_models) > _CACHE_SIZE:
            _models.popitem(last=False)
    else:
        _models.move_to_end(key)
    return m


def _build(scene: Scene, view: str) -> _ViewModel:
    if view not in VIEW_ANGLE:
        raise ValueError(f"unknown view {view!r} (top, side or bottom)")
    a = VIEW_ANGLE[view]
    w, h = IMAGE_SIZE
    L = float(scene.length_m)
    limb_model = Limb(L, np.asarray(scene.diameters_m, float))
    view_rng = np.random.default_rng(np.random.SeedSequence([int(scene.texture_seed), 12, list(VIEW_ANGLE).index(view)]))

    xs = (np.arange(w, dtype=np.float32) + 0.5 - w / 2) / PX_PER_M + L / 2  # y on the limb per column
    us = (np.arange(h, dtype=np.float32) + 0.5 - h / 2) / PX_PER_M  # lateral offset per row (+ = down)
    r_col = limb_model.radius(np.clip(xs, 0, L)).astype(np.float32)
    # the limb's own computations run on the band of rows it can cover
    r_max = float(np.max(scene.diameters_m)) / 2
    band = np.flatnonzero(np.abs(us) < r_max + 2 / PX_PER_M)
    b0, b1 = int(band[0]), int(band[-1]) + 1
    ub = us[b0:b1, None]
    yb = np.broadcast_to(xs[None, :], (b1 - b0, w))
    rb = r_col[None, :]
    on_b = (np.abs(ub) < rb) & (yb >= 0) & (yb <= L)
    phi = np.mod(a + np.arcsin(np.clip(ub / rb, -1.0, 1.0)), 2 * math.pi).astype(np.float32)
    on_limb = np.zeros((h, w), bool)
    on_limb[b0:b1] = on_b

    # the holder: two padded supports near the limb's ends
    in_support = np.zeros((h, w), bool)
    pad_shape = np.zeros((h, w), np.float32)  # 0..1 cushion profile for its shading
    for share in SUPPORT_AT:
        yc = share * L
        rs = float(limb_model.radius(yc))
        half_u = rs + SUPPORT_MARGIN_M
        cols = np.flatnonzero(np.abs(xs - yc) < SUPPORT_HALF_M)
        if cols.size == 0:
            continue
        c0, c1 = int(cols[0]), int(cols[-1]) + 1
        dy = (np.abs(xs[c0:c1] - yc) / SUPPORT_HALF_M)[None, :]
        uu = us[:, None]
        if view == "side":
            edge = SUPPORT_RISE * rs + 0.35 * rs * dy**2  # a cradle, its top edge rounded
            region = (dy < 1) & (uu > edge) & (uu < rs + 0.12)
            prof = np.clip(1 - dy**2, 0, 1) * np.clip((uu - edge) / 0.02, 0, 1)
        else:
            du = np.abs(uu) / half_u
            region = (dy < 1) & (du < 1)
            prof = np.clip(1 - dy**4, 0, 1) * np.clip(1 - du**4, 0, 1)
        in_support[:, c0:c1] |= region
        sub = pad_shape[:, c0:c1]
        pad_shape[:, c0:c1] = np.where(region, np.maximum(sub, prof), sub)
    if view == "top":
        holder = in_support & ~on_limb  # under the limb: seen beside it
    else:
        holder = in_support  # in front of the limb's lower part (side) or of all of it (bottom)
    limb = on_limb & ~holder
    limb_b = limb[b0:b1]

    # lighting: ambient + diffuse from a little off the camera's direction
    diffuse = np.clip(np.cos(phi - (a + 0.35)), 0.0, None)
    shade_limb = (0.28 + 0.72 * diffuse).astype(np.float32)

    # the skin's surface grids (y × phi), 1 mm steps at the limb's mean radius
    cover, mottle, fine = _skin_grids(scene)
    ny_t, nphi_t = cover.shape
    tx = (phi / (2 * math.pi) * nphi_t - 0.5 + 1).astype(np.float32)
    ty = np.ascontiguousarray(yb / L * ny_t - 0.5, dtype=np.float32)

    def sample(grid):  # wrapping in phi: one extra column each side
        g = np.concatenate([grid[:, -1:], grid, grid[:, :1]], axis=1)
        return cv2.remap(g, tx, ty, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    n = np.full((h, w), 2.0, np.float32)
    n[b0:b1] = np.where(limb_b, sample(cover), 2.0)
    mottle_px = sample(mottle)
    fine_px = sample(fine)

    # the sheet: its colour with wrinkles (a few soft folds, drawn at 1/4 scale) and the limb's shadow
    q = 4
    X, Y = np.meshgrid(np.arange(w // q, dtype=np.float32) * q, np.arange(h // q, dtype=np.float32) * q)
    wrinkle = np.zeros(X.shape, np.float32)
    for _ in range(5):
        ang = view_rng.uniform(0, math.pi)
        period = view_rng.uniform(40, 140)
        ph = view_rng.uniform(0, 2 * math.pi)
        wrinkle += np.sin((X * math.cos(ang) + Y * math.sin(ang)) * (2 * math.pi / period) + ph) ** 3
    shadow = np.roll((on_limb | in_support)[::q, ::q].astype(np.float32), int(0.015 * PX_PER_M) // q, axis=0)
    depth = SHADOWS[scene.look.shadow]
    shade_q = (0.86 + 0.12 * cv2.GaussianBlur(wrinkle, (0, 0), 6 / q) / 5.0) * (1 - depth * cv2.GaussianBlur(shadow, (0, 0), 9 / q))
    sheet_shade = cv2.resize(shade_q.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)

    light = np.asarray(LIGHTS[scene.look.light], np.float32)  # the room's light, on everything in view
    skin_lin = _to_linear(SKIN_TONES[scene.tone][1]) * light
    cream_lin = _to_linear(CREAM_RGB) * light
    sheet_lin = _to_linear(SHEETS[scene.look.sheet]) * light
    holder_lin = _to_linear(HOLDERS[scene.look.holder]) * light

    holder_shade = 0.45 + 0.5 * pad_shape
    bg = sheet_lin[None, None, :] * sheet_shade[..., None]
    bg = np.where(holder[..., None], holder_lin[None, None, :] * holder_shade[..., None], bg)
    skin = _to_srgb(bg)[..., ::-1].copy()  # BGR
    cream_img = skin.copy()
    skin_b = skin_lin[None, None, :] * (shade_limb * (1 + 0.05 * mottle_px + 0.015 * fine_px))[..., None]
    cream_b = cream_lin[None, None, :] * (shade_limb * (1 + 0.025 * fine_px))[..., None]
    skin[b0:b1] = np.where(limb_b[..., None], _to_srgb(skin_b)[..., ::-1], skin[b0:b1])
    cream_img[b0:b1] = np.where(limb_b[..., None], _to_srgb(cream_b)[..., ::-1], cream_img[b0:b1])
    phi_full = np.zeros((h, w), np.float32)
    phi_full[b0:b1] = phi / (2 * math.pi)
    yy = np.broadcast_to(xs[None, :], (h, w)).astype(np.float32)

    return _ViewModel(
        limb=limb,
        map_y=np.zeros(0, np.float32),
        phi_frac=phi_full,
        yy=yy,
        n=n,
        skin=skin,
        cream=cream_img,
    )


def cream_coverage(scene: Scene, view: str) -> np.ndarray:
    """The cream amount at every pixel (c interpolated bilinearly over the grid, wrapping in phi),
    0 off the visible limb."""
    m = _model(scene, view)
    grid = np.asarray(scene.cream, np.float32)
    ny, n_phi = grid.shape
    g = np.concatenate([grid[:, -1:], grid, grid[:, :1]], axis=1)
    mx = m.phi_frac * n_phi - 0.5 + 1
    my = m.yy / scene.length_m * ny - 0.5
    c = cv2.remap(g, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.where(m.limb, c, 0.0).astype(np.float32)


_bases: "OrderedDict[tuple, tuple]" = OrderedDict()
_CACHE_LOCK = threading.RLock()
_NOISE_SLACK = 1 << 16
_noise_bank: dict[int, np.ndarray] = {}


def _noise(shape: tuple[int, ...], offset: int) -> np.ndarray:
    """Sensor noise (Gaussian, NOISE_SD) for one frame: a window, starting at ``offset``, into a
    bank drawn once from a fixed seed. Consecutive frames take different windows, so no two
    frames are identical, at a fraction of the cost of drawing ~1M normals per frame."""
    n = int(np.prod(shape))
    bank = _noise_bank.get(n)
    if bank is None:
        bank = np.random.default_rng(np.random.SeedSequence([2024, 14])).standard_normal(n + _NOISE_SLACK, dtype=np.float32)
        bank *= NOISE_SD
        _noise_bank.clear()
        _noise_bank[n] = bank
    return bank[offset:offset + n].reshape(shape)


def _base(scene: Scene, view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame before its per-frame light and noise: the blurred image and the true cream and
    limb masks. A Scene is a snapshot, so this is kept per scene object (a camera reading the same
    scene over and over, as the warm-up frames and a stream do, renders it once). The caches are
    shared by the cameras of a capture, read side by side in threads: one lock guards them."""
    with _CACHE_LOCK:
        key = (id(scene), view)
        got = _bases.get(key)
        if got is not None and got[0]() is scene:
            _bases.move_to_end(key)
            return got[1]
        m = _model(scene, view)
        c = cream_coverage(scene, view)
        cream = m.limb & (m.n < c)
        img = np.where(cream[..., None], m.cream, m.skin).astype(np.float32)
        # the blur is linear and the light's gains act per channel, so blurring first is the same image
        value = (cv2.GaussianBlur(img, (0, 0), BLUR_SIGMA), cream, m.limb)
        _bases[key] = (weakref.ref(scene), value)
        while len(_bases) > _CACHE_SIZE:
            _bases.popitem(last=False)
        return value


def render_view(scene: Scene, view: str, frame_seed: int) -> Rendered:
    """One frame of ``view``'s camera: the image and its true visible cream and limb masks."""
    blurred, cream, limb = _base(scene, view)
    rng = np.random.default_rng(np.random.SeedSequence([int(frame_seed), 13]))
    gain = 1.0 + GAIN_SD * rng.standard_normal()
    temp = TEMP_SD * rng.standard_normal()
    # in sRGB a linear gain g is about g ** (1 / 2.2)
    gains = np.array([(1 - temp), 1.0, (1 + temp)], np.float32) * gain  # BGR: warmer = more red, less blue
    img = blurred * np.power(gains, 1 / 2.2).astype(np.float32)[None, None, :]
    img += _noise(img.shape, int(rng.integers(0, _NOISE_SLACK)))
    img += 0.5
    np.clip(img, 0, 255, out=img)
    return Rendered(img.astype(np.uint8), cream.copy(), limb.copy())


class SimCamera:
    """A sim rig camera with the parts of ``cv2.VideoCapture`` the capture code uses.

    Every ``read()`` renders the current scene (``scene_fn()``) with a fresh frame seed, so two
    frames are never identical; ``last_truth`` holds the true masks of the last frame returned."""

    def __init__(self, scene_fn: Callable[[], Scene], view: str, seed: int):
        if view not in VIEW_ANGLE:
            raise ValueError(f"unknown view {view!r} (top, side or bottom)")
        self._scene_fn = scene_fn
        self.view = view
        self._seeds = np.random.SeedSequence([int(seed), 17, list(VIEW_ANGLE).index(view)])
        self._frames = 0
        self._open = True
        self.last_truth: Rendered | None = None

    def isOpened(self) -> bool:  # noqa: N802 - cv2.VideoCapture's name
        return self._open

    def read(self):
        if not self._open:
            return False, None
        self._frames += 1
        frame_seed = int(np.random.default_rng(self._seeds.spawn(1)[0]).integers(0, 2**31 - 1))
        out = render_view(self._scene_fn(), self.view, frame_seed)
        self.last_truth = out
        return True, out.image.copy()

    def release(self) -> None:
        self._open = False

    def set(self, prop, value) -> bool:  # noqa: A003 - cv2.VideoCapture's name
        return False

    def get(self, prop) -> float:
        return 0.0


# ---------------------------------------------------------------- wipe patterns (tests, benchmarks)


def wipe_like(grid, effector: str, rng: np.random.Generator, passes: int = 3) -> None:
    """Wipe a :class:`~skingrip_cli.sim.cleaning.CreamGrid` roughly as a trial would:
    a tool whose record's ``wipe_pattern`` is ``wrap`` (``skingrip``) wraps around the limb (most
    cream gone, some left near the bottom), a ``flat`` one (``baseline``, the rigid tool) wipes the
    top, leaving the sides and bottom mostly covered. For checking the
    cameras and the segmentation over realistic after-trial scenes, not a model of the tools."""
    n_phi = grid.n_phi
    phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    step = 0.01
    wrap = effectors.get(effector).wipe_pattern == "wrap"
    for _ in range(passes):
        grid.new_pass()
        tilt = rng.normal(0.0, 0.15)
        for y in np.arange(step / 2, grid.length, step):
            if rng.random() < 0.06:  # a missed stretch
                continue
            if wrap:
                bottom = np.clip(np.cos(phi - math.pi), 0, None) ** 2
                strength = 0.97 - (0.55 + 0.2 * rng.random()) * bottom + rng.normal(0, 0.04, n_phi)
                grid.wipe(float(y), step / 2 + 0.002, phi, np.clip(strength, 0, 1))
            else:
                half = 0.9 + rng.normal(0, 0.12)
                d = np.angle(np.exp(1j * (phi - tilt)))
                sel = np.abs(d) < half
                strength = np.clip(0.92 - 0.5 * (np.abs(d[sel]) / half) ** 4 + rng.normal(0, 0.05, sel.sum()), 0, 1)
                grid.wipe(float(y), step / 2 + 0.002, phi[sel], strength)
