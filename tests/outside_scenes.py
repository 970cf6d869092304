"""Photos of a limb on a bed that the project's renderer (skingrip_cli/imaging/scene.py) does not
make: drawn here with OpenCV primitives, for the tests of the automatic mask's doubt.

A tapered limb (a polygon, shaded across its width) lies over a sheet of one colour with a weave
noise, optionally across a limb-holder bar of another colour, under a white-balance cast; cream
is bright, neutral rings partly wiped off the limb; the image gets sensor noise and a slight
blur. Each scene returns the image and its true limb and cream masks."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

SHEETS = {"pale blue": (205, 190, 170), "white": (232, 232, 228), "green": (150, 185, 140), "beige": (170, 200, 222)}
"""Sheet colours, BGR."""
HOLDERS = {"none": None, "dark grey": (70, 70, 72), "black": (30, 30, 32), "white": (225, 225, 225),
           "blue": (160, 90, 40)}
SKINS = {"very light": (190, 205, 240), "light": (150, 175, 225), "medium": (105, 140, 195), "tan": (80, 110, 160),
         "dark": (45, 65, 105)}
"""Skin tones, BGR (lit)."""
CASTS = {"neutral": (1.0, 1.0, 1.0), "warm": (0.85, 0.97, 1.1), "cool": (1.12, 1.0, 0.88)}
"""White-balance casts, per BGR channel."""


@dataclass(frozen=True)
class Photo:
    image: np.ndarray  # H×W×3 uint8 BGR
    limb: np.ndarray  # H×W bool
    cream: np.ndarray  # H×W bool


def photo(sheet: str = "pale blue", holder: str = "none", skin: str = "medium", cast: str = "neutral", *,
          cream_left: float = 0.6, seed: int = 0, size: tuple[int, int] = (480, 640)) -> Photo:
    """One photo (see the module); ``cream_left``: the share of each cream ring not wiped off."""
    rng = np.random.default_rng(seed)
    h, w = size
    img = np.empty((h, w, 3), np.float32)
    img[:] = SHEETS[sheet]
    img += rng.normal(0, 4.0, (h, w, 1)).astype(np.float32)  # the weave, grey
    if HOLDERS[holder] is not None:  # a bar across, under the limb
        x0 = int(w * 0.55)
        img[:, x0:x0 + int(w * 0.12)] = HOLDERS[holder]
    # the limb: from the wrist (left, narrow) to the elbow (right, wide), a little tilted
    ys = np.array([h * 0.50 - 45, h * 0.48 - 75, h * 0.48 + 75, h * 0.50 + 45])
    xs = np.array([w * 0.08, w * 0.95, w * 0.95, w * 0.08])
    poly = np.stack([xs, ys], 1).astype(np.int32)
    limb8 = np.zeros((h, w), np.uint8)
    cv2.fillPoly(limb8, [poly], 255)
    limb = limb8 > 0
    # shading across the limb: brightest on its top line
    dist = cv2.distanceTransform(limb8, cv2.DIST_L2, 5)
    shade = 0.72 + 0.28 * np.clip(dist / max(float(dist.max()), 1.0), 0, 1) ** 0.5
    skin = np.array(SKINS[skin], np.float32) * shade[..., None]
    img[limb] = skin[limb] + rng.normal(0, 2.5, (int(limb.sum()), 3)).astype(np.float32)
    # cream: three rings along the limb, each partly wiped (a wedge left)
    cream8 = np.zeros((h, w), np.uint8)
    for cx in (0.3, 0.5, 0.7):
        c = (int(w * cx), int(h * 0.49))
        cv2.ellipse(cream8, c, (int(w * 0.07), 60), 0, 0, 360 * cream_left, 255, -1)
    cream = (cream8 > 0) & limb
    lum = 225.0 * shade
    img[cream] = np.stack([lum, lum, lum * 0.99], -1)[cream] + rng.normal(0, 2.0, (int(cream.sum()), 3)).astype(np.float32)
    img *= np.array(CASTS[cast], np.float32)
    img += rng.normal(0, 3.0, img.shape).astype(np.float32)  # the sensor
    img = cv2.GaussianBlur(img, (3, 3), 0.8)
    return Photo(np.clip(img, 0, 255).astype(np.uint8), limb, cream)
