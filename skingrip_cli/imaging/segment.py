"""The automatic cream mask: the limb first, then the cream on it (OpenCV operations only).

1. **The limb** against the bed sheet and the limb holder. Both are blue (a pale blue sheet,
   blue foam pads); skin of every tone is warm and the cream is neutral, so in CIELAB the limb is
   where b* is clearly above the sheet's (the image's median b*: the sheet fills most of the
   view). The mask is opened and closed, small components are dropped and holes are filled.
2. **The cream** on the limb: shaving cream is neutral, skin is warm at every tone, from very
   light (nearly as bright as the cream, so brightness alone fails) to very dark (nearly neutral
   in CIELAB, but clearly warm in chromaticity). The feature is the chromaticity warmth
   ``(R - B) / (R + G + B)``, which the shading across the limb does not change, plus the
   lightness for the darker tones. An Otsu threshold over the limb's pixels splits skin and
   cream; it is kept only if the two classes are really apart (else the limb is one class:
   all skin unless it is neutral and bright), so a clean limb gets no invented cream.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from skingrip_cli.errors import UsageError
from skingrip_cli.quality import REVIEW_BELOW

LIMB_B_ABOVE_SHEET = 4.5  # b* above the image's median (the sheet) that is limb
MIN_LIMB_AREA = 800  # px: smaller warm blobs are not the limb
WHITE_B, WHITE_R = 11.0, 10.0  # whiteness = 11 B - 10 R: cream ~ +200 (lit), skin <= ~+50 at every tone
MIN_SEPARATION = 0.012  # warmth between the skin and cream classes' medians for two classes
SEPARATION_SHARE = 0.3  # ... and at least this share of the skin's warmth
CREAM_NOT_DARKER = 0.75  # the cream class's brightness at least this share of the skin's
NEUTRAL_WARMTH = 0.012  # a one-class limb below this warmth is all cream
TAIL_GAP = 0.010  # a one-class limb: pixels this much less warm than its median may be cream
TAIL_SDS = 5.0  # ... and at least this many of the skin's own SDs less warm
TAIL_MIN_BLOB = 40  # px: ... in patches at least this large (cream left behind, not the skin's noise)
LOCAL_SIGMA = 6.0  # px: the neighbourhood of the local class means
MIN_CREAM_BLOB = 6  # px: smaller cream specks are noise


@dataclass(frozen=True)
class Segmentation:
    limb: np.ndarray  # H×W bool
    cream: np.ndarray  # H×W bool (inside limb)
    white: tuple[float, float, float, float] | None = None
    """Against a reference: the cream as this camera and light show it, relative to the bare skin
    (its warmth, how many times brighter than the skin it is, and how much the warmth lost and the
    brightness gained vary over the cream), for the after image of the same view
    (:func:`segment_against`); None without a reference."""

    @property
    def cream_px(self) -> int:
        return int(np.count_nonzero(self.cream))

    @property
    def limb_px(self) -> int:
        return int(np.count_nonzero(self.limb))


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(mask)
    cv2.drawContours(out, contours, -1, 255, thickness=cv2.FILLED)
    return out


def _drop_small(mask: np.ndarray, min_area: int) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = np.zeros(n, np.uint8)
    keep[1:] = (stats[1:, cv2.CC_STAT_AREA] >= min_area).astype(np.uint8) * 255
    return keep[labels]


def _two_class_threshold(vals: np.ndarray) -> tuple[float, float, float]:
    """Otsu over the values (scaled to 8 bits over their range), then refined to the midpoint of
    the two classes' medians (Otsu leans towards a small class); returns (t, low, high medians)."""
    lo, hi = float(np.percentile(vals, 0.2)), float(np.percentile(vals, 99.8))
    span = max(hi - lo, 1e-6)
    v8 = np.clip((vals - lo) / span * 255.0, 0, 255).astype(np.uint8).reshape(-1, 1)
    t8, _ = cv2.threshold(v8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t = lo + (t8 + 0.5) / 255.0 * span
    low_m = high_m = float(np.median(vals))
    for _ in range(4):
        low, high = vals[vals <= t], vals[vals > t]
        if low.size == 0 or high.size == 0:
            break
        low_m, high_m = float(np.median(low)), float(np.median(high))
        t = 0.5 * (low_m + high_m)
    return t, low_m, high_m


def find_limb(lab: np.ndarray) -> np.ndarray:
    """The limb (uint8 0/255) from a float CIELAB image."""
    b = lab[..., 2]
    sheet_b = float(np.median(b[::4, ::4]))
    mask: np.ndarray = cv2.threshold(b, sheet_b + LIMB_B_ABOVE_SHEET, 255, cv2.THRESH_BINARY)[1].astype(np.uint8)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k3)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k3)
    mask = _drop_small(mask, MIN_LIMB_AREA)
    return _fill_holes(mask)


def _crop(roi, shape) -> tuple[slice, slice] | None:
    """The slices of a region of interest ``(x, y, w, h)``, clipped to the image; None: all of it."""
    if roi is None:
        return None
    x, y, w, h = (int(v) for v in roi)
    return slice(max(0, y), min(shape[0], y + h)), slice(max(0, x), min(shape[1], x + w))


def segment(image_bgr: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> Segmentation:
    """The limb and the cream on it in one BGR image; with ``roi`` (x, y, w, h), inside that
    region only: nothing outside it is ever limb or cream."""
    img = np.asarray(image_bgr)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError("segment() needs an H×W×3 uint8 BGR image")
    crop = _crop(roi, img.shape)
    if crop is not None:
        inner = segment(np.ascontiguousarray(img[crop]))
        limb, cream = np.zeros(img.shape[:2], bool), np.zeros(img.shape[:2], bool)
        limb[crop], cream[crop] = inner.limb, inner.cream
        return Segmentation(limb, cream)
    f = cv2.GaussianBlur(img, (3, 3), 0).astype(np.float32)
    lab = cv2.cvtColor(f / 255.0, cv2.COLOR_BGR2Lab)
    limb = find_limb(lab)
    limb_b = limb > 0
    cream = np.zeros(limb.shape, bool)
    if np.count_nonzero(limb_b) < MIN_LIMB_AREA:
        return Segmentation(limb_b, cream)
    x, y, w, h = cv2.boundingRect(limb)
    m = 8  # px around the limb's box: the smoothing's reach
    x0, y0 = max(0, x - m), max(0, y - m)
    x1, y1 = min(img.shape[1], x + w + m), min(img.shape[0], y + h + m)
    cream[y0:y1, x0:x1] = _cream_on(np.ascontiguousarray(img[y0:y1, x0:x1]), np.ascontiguousarray(limb[y0:y1, x0:x1]))
    return Segmentation(limb_b, cream)


def _cream_on(img: np.ndarray, limb: np.ndarray) -> np.ndarray:
    """The cream (bool) on the limb (uint8 0/255) of a BGR image (cropped to the limb)."""
    cream = np.zeros(limb.shape, bool)

    # 1) which pixels are cream, from the warmth (R - B) / (R + G + B): shading does not change
    # it. Channels are smoothed inside the limb only (normalised convolution: the blue sheet and
    # holder do not bleed in), and the limb's outer ring (mixed with them) is left out.
    f = img.astype(np.float32)
    inner = cv2.erode(limb, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    inner_b = inner > 0
    if np.count_nonzero(inner_b) < MIN_LIMB_AREA // 2:
        return cream
    w_in = inner_b.astype(np.float32)
    den = np.maximum(cv2.GaussianBlur(w_in, (5, 5), 1.0), 1e-3)
    sm = cv2.GaussianBlur(f * w_in[..., None], (5, 5), 1.0) / den[..., None]
    total = sm[..., 0] + sm[..., 1] + sm[..., 2] + 3.0
    warmth = (sm[..., 2] - sm[..., 0]) / total
    vals = warmth[inner_b]
    t, cream_w, skin_w = _two_class_threshold(vals)
    bright = total
    cand = (warmth <= t) & inner_b
    two = False
    if skin_w - cream_w > max(MIN_SEPARATION, SEPARATION_SHARE * skin_w) and np.any(cand) and np.any(inner_b & ~cand):
        # cream is the brightest thing on a limb: a 'cream' class darker than the skin is shading
        two = float(np.median(bright[cand])) >= CREAM_NOT_DARKER * float(np.median(bright[inner_b & ~cand]))
    if not two:
        skin_med = float(np.median(vals))
        if skin_med < NEUTRAL_WARMTH:
            cand = inner_b
        else:
            # a little cream on a mostly clean limb: too few pixels for two classes, but cream is
            # still neutral, at least TAIL_GAP less warm than the skin (the lightest tone's gap
            # is ~0.02) and not darker than the skin
            spread = 1.4826 * float(np.median(np.abs(vals - skin_med)))  # the skin's own noise (robust SD)
            gap = max(TAIL_GAP, TAIL_SDS * spread)
            cand = inner_b & (warmth < skin_med - gap) & (bright >= CREAM_NOT_DARKER * float(np.median(bright[inner_b])))
            cand = _drop_small(cand.astype(np.uint8) * 255, TAIL_MIN_BLOB) > 0
            two = bool(np.any(cand))
    if two:
        # 2) where the edges are, from a linear feature (a pixel half cream, half skin lands half
        # way, unlike a ratio, which the brighter half dominates): whiteness 11 B - 10 R, over the
        # local shading (the brightness of the skin around the pixel), against the levels of the
        # cream's and the skin's cores over the whole image
        white = cv2.addWeighted(sm[..., 0], WHITE_B, sm[..., 2], -WHITE_R, 0.0)
        k5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        cand8 = cand.astype(np.uint8)
        skin_core = (inner_b & (cv2.dilate(cand8, k5) == 0)).astype(np.float32)
        ds = cv2.GaussianBlur(skin_core, (0, 0), LOCAL_SIGMA)
        shade = cv2.GaussianBlur(bright * skin_core, (0, 0), LOCAL_SIGMA) / np.maximum(ds, 1e-6)
        near = ds > 0.02
        rel = white / np.maximum(shade, 1.0)
        cream_core = cv2.erode(cand8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))) > 0
        if not np.any(cream_core & near):
            cream_core = cand
        sel_c, sel_s = cream_core & near, (skin_core > 0) & near
        if np.any(sel_c) and np.any(sel_s):
            level_c, level_s = float(np.median(rel[sel_c])), float(np.median(rel[sel_s]))
            if level_c > level_s:
                cand = np.where(near, rel > 0.5 * (level_c + level_s), cand) & inner_b
    cream = cand.astype(np.uint8) * 255
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    cream = cv2.morphologyEx(cream, cv2.MORPH_OPEN, k3)
    cream = _drop_small(cream, MIN_CREAM_BLOB)
    # the limb's outer ring (mixed with the sheet or the holder) takes its neighbours' class
    ring = cv2.subtract(limb, inner)
    grown = cv2.dilate(cream, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)))
    cream = cv2.bitwise_or(cream, cv2.bitwise_and(grown, ring))
    cream = cv2.bitwise_and(cream, limb)
    return cream > 0


# ---------------------------------------------------------------- against a reference

CHANGE_SDS = 4.0  # a pixel changed from the reference: this many noise SDs (the frame's own, scaled by its light)
STRONG_SDS = 12.0  # ... and surely cream: this many (the cream's colour is read from these)
MIN_STRONG = 30  # px of sure cream needed to read the cream's colour from the image itself
HALF_CREAM = 0.5  # a pixel at least half covered by cream is cream (the blur mixes cream and skin at its edge)
MIN_REF_BLOB = 3  # px: smaller changes are noise
MAX_OTHER_CHANGE = 0.02  # of the view: changed, but not towards cream (the limb or something else moved)


def _warmth_and_sum(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = cv2.GaussianBlur(img, (3, 3), 0).astype(np.float32) + 1.0
    s = f.sum(axis=2)
    return f, s, (f[..., 2] - f[..., 0]) / s


def _spread(x: np.ndarray) -> float:
    """A robust SD (the median absolute deviation, scaled)."""
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def _robust_sd(x: np.ndarray) -> float:
    return _spread(x[::5, ::5]) + 1e-6


def _differences(image: np.ndarray, reference: np.ndarray):
    """Per pixel: the warmth the image lost (dw) and the brightness it gained as a share (dl)
    against the reference, after the frame's own light gain (per channel, the median ratio: most
    of the view is unchanged), and the noise SD of each (the frame's, growing as the light falls).
    A channel the brighter of the two frames clipped is clipped in both at the same level (what
    the sensor saturated says nothing of the light, and would read as a change of colour)."""
    f, _, _ = _warmth_and_sum(image)
    f0, _, _ = _warmth_and_sum(reference)
    gain = np.median((f / f0).reshape(-1, 3)[::7], axis=0)
    clip = np.minimum(256.0, 256.0 * gain)  # 255 + the offset of 1, in this frame's scale
    f, f0 = np.minimum(f, clip), np.minimum(f0 * gain, clip)
    s, s0 = f.sum(axis=2), f0.sum(axis=2)
    w, w0 = (f[..., 2] - f[..., 0]) / s, (f0[..., 2] - f0[..., 0]) / s0
    dw, dl = w0 - w, (s - s0) / s0
    typical = float(np.median(s0))
    scale = typical / s0
    # the frames are 8-bit: where most of the view holds still, the differences take a few
    # values and their MAD can fall below one level (then the sensor's own noise reads as a
    # change); one level of one channel, as a share of a typical pixel's sum, is the least noise
    level = 1.0 / typical
    return w, w0, s / s0, dw, dl, max(_robust_sd(dw), level) * scale, max(_robust_sd(dl), level) * scale


def segment_against(image_bgr: np.ndarray, reference_bgr: np.ndarray, roi: tuple[int, int, int, int] | None = None,
                    white: tuple[float, float, float, float] | None = None) -> Segmentation:
    """The cream in one image against a ``reference`` of the same view without cream (the bare
    limb on its holder, same camera and light): cream is what changed towards neutral and bright.
    The sheet, the holder and the room are in both, so their colours do not matter; the skin's own
    colour, pixel by pixel, is the reference's. The cream's colour (``white``) is read from the
    pixels that changed, once enough of them surely changed to cream; an after image, with little
    cream left, takes its before image's (``Segmentation.white``). Each pixel's share of cream is
    the warmth it lost over the warmth the cream takes away, and the brightness it gained over
    what the cream adds, weighted by how well each is measured and how steady it is over the
    cream (warmth for the lighter tones, brightness for the darker; the cream hides the skin's
    mottle, so the brightness it adds varies where the warmth it takes does not); at least half
    is cream. The camera is fixed, so the images are not aligned: a limb that moved since the
    reference is a doubt (:func:`confidence_against`), not a shift to undo. The limb is the
    reference's (found against the sheet) and the cream."""
    img, ref = np.asarray(image_bgr), np.asarray(reference_bgr)
    if img.shape != ref.shape or img.ndim != 3 or img.dtype != np.uint8 or ref.dtype != np.uint8:
        raise ValueError("segment_against() needs two H×W×3 uint8 BGR images of one size")
    crop = _crop(roi, img.shape)
    if crop is not None:
        inner = segment_against(np.ascontiguousarray(img[crop]), np.ascontiguousarray(ref[crop]), white=white)
        limb, cream = np.zeros(img.shape[:2], bool), np.zeros(img.shape[:2], bool)
        limb[crop], cream[crop] = inner.limb, inner.cream
        return Segmentation(limb, cream, inner.white)
    w, w0, ratio, dw, dl, sw, sl = _differences(img, ref)
    zw, zl = dw / sw, dl / sl
    changed = ((zw > CHANGE_SDS) & (dl > -0.15)) | ((zl > CHANGE_SDS) & (dw > -0.01))
    strong = changed & ((zw > STRONG_SDS) | (zl > STRONG_SDS))
    if white is None and np.count_nonzero(strong) >= MIN_STRONG:
        # read over every changed pixel (the sure ones alone are the brightest cream), with how
        # much each cue varies over the cream itself
        white = (float(np.median(w[changed])), float(np.median(ratio[changed])), _spread(dw[changed]), _spread(dl[changed]))
    cream = changed
    if white is not None:
        cw = np.maximum(w0 - white[0], 1e-6)  # the warmth the cream takes away from this pixel's skin
        cl = max(white[1] - 1.0, 1e-6)  # the brightness it adds, as a share
        ww, wl = cw**2 / (sw**2 + white[2] ** 2), cl**2 / (sl**2 + white[3] ** 2)
        share = (ww * (dw / cw) + wl * (dl / cl)) / (ww + wl)
        cream = changed & (share >= HALF_CREAM)
    cream = _drop_small(cream.astype(np.uint8) * 255, MIN_REF_BLOB) > 0
    lab = cv2.cvtColor(cv2.GaussianBlur(ref, (3, 3), 0).astype(np.float32) / 255.0, cv2.COLOR_BGR2Lab)
    return Segmentation((find_limb(lab) > 0) | cream, cream, white)


def confidence_against(image_bgr: np.ndarray, reference_bgr: np.ndarray, seg: Segmentation,
                       roi: tuple[int, int, int, int] | None = None) -> Confidence:
    """How far a mask found against a reference can be trusted: the view must be the reference's
    but for the cream. What changed without turning neutral and bright (a limb that moved, a hand,
    a towel, another light) beyond a small share of the view is a doubt."""
    img, ref = np.asarray(image_bgr), np.asarray(reference_bgr)
    crop = _crop(roi, img.shape)
    if crop is not None:
        img, ref = np.ascontiguousarray(img[crop]), np.ascontiguousarray(ref[crop])
        seg = Segmentation(seg.limb[crop], seg.cream[crop], seg.white)
    _, _, _, dw, dl, sw, sl = _differences(img, ref)
    other = ((np.abs(dw) > CHANGE_SDS * sw) | (np.abs(dl) > CHANGE_SDS * sl)) & ~seg.cream
    k5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    other = cv2.morphologyEx(other.astype(np.uint8) * 255, cv2.MORPH_OPEN, k5)  # noise is specks; a move is a band
    other = cv2.bitwise_and(other, cv2.bitwise_not(cv2.dilate(seg.cream.astype(np.uint8) * 255, k5)))  # the cream's own rim
    share = np.count_nonzero(other) / float(other.size)
    if share > MAX_OTHER_CHANGE:
        return Confidence(0.3, (f"{100 * share:.1f} % of the view changed since the reference without turning to cream "
                                "(the limb or something else moved?)",))
    return Confidence(1.0, ())


# ---------------------------------------------------------------- doubt

MAX_LIMB_SHARE = 0.6  # of the view: more is the sheet (or the holder) taken for the limb
MIN_SOLIDITY = 0.85  # the limb's area over its convex hull's: a limb (or a part of one) is convex
MIN_EDGE_SUPPORT = 0.6  # the share of the limb's outline on an edge of the image
EDGE_OVER_NOISE = 4.0  # an edge: a gradient this many times the image's median gradient
MISSED_CREAM_SHARE = 0.01  # of the limb: bright, neutral patches the cream mask missed ...
MISSED_CREAM_OF_FOUND = 0.2  # ... and this share of all the cream (found and missed)
CREAM_OF_BRIGHTEST = 0.8  # cream is among the brightest things in view: at least this share of the 99.5th percentile


@dataclass(frozen=True)
class Confidence:
    """How far a mask can be trusted, from what the image itself can check (0-1), and why not."""

    value: float
    reasons: tuple[str, ...]

    @property
    def needs_review(self) -> bool:
        return self.value < REVIEW_BELOW


def _solidity(contour) -> float:
    hull = float(cv2.contourArea(cv2.convexHull(contour)))
    return float(cv2.contourArea(contour)) / hull if hull > 0 else 0.0


def _outline(mask8: np.ndarray) -> np.ndarray:
    return (mask8 > 0) & (cv2.erode(mask8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))) == 0)


def confidence(image_bgr: np.ndarray, seg: Segmentation, roi: tuple[int, int, int, int] | None = None) -> Confidence:
    """The checks a mask must pass to be scored without a reviewer:

    * a limb was found, and it is not most of the view (the sheet or the holder taken for it);
    * it is one piece, and convex (solidity): a limb with a holder bar or a bed rail taken with
      it is neither;
    * its outline lies on edges of the image (a mask cut through the skin or the sheet is not);
    * no bright, neutral patch on it was left as skin (cream the method missed).

    Each failed check says why; the confidence is the lowest of the checks' (1 when all pass).
    With ``roi``, what is checked is that region (its edge, like the frame's, is no limb's edge)."""
    img = np.asarray(image_bgr)
    crop = _crop(roi, img.shape)
    if crop is not None:
        return confidence(np.ascontiguousarray(img[crop]), Segmentation(seg.limb[crop], seg.cream[crop]))
    h, w = img.shape[:2]
    limb8 = seg.limb.astype(np.uint8) * 255
    if seg.limb_px < MIN_LIMB_AREA:
        return Confidence(0.0, ("no limb found",))
    scores, reasons = [1.0], []
    share = seg.limb_px / float(h * w)
    if share > MAX_LIMB_SHARE:
        scores.append(0.2)
        reasons.append(f"the limb covers {100 * share:.0f} % of the view (the sheet taken for the limb?)")
    contours, _ = cv2.findContours(limb8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pieces = sorted((c for c in contours if cv2.contourArea(c) >= 0.05 * seg.limb_px), key=cv2.contourArea, reverse=True)
    main = pieces[0] if pieces else max(contours, key=cv2.contourArea)
    (_, (rw, rh), _) = cv2.minAreaRect(main)
    vx, vy, x0, y0 = (float(v) for v in cv2.fitLine(main, cv2.DIST_L2, 0, 0.01, 0.01).ravel())
    off_axis = 0
    for piece in pieces[1:]:  # pieces of one limb (the holder's pads hide parts of it) lie on its axis
        m = cv2.moments(piece)
        cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
        if abs((cx - x0) * vy - (cy - y0) * vx) > 0.5 * min(rw, rh):
            off_axis += 1
    if off_axis:
        scores.append(0.3)
        reasons.append(f"the limb is in pieces, {off_axis} of them off its axis")
    worst = min(_solidity(c) for c in pieces) if pieces else _solidity(main)
    if worst < MIN_SOLIDITY:
        scores.append(0.3)
        reasons.append(f"the limb's outline is not a limb's (solidity {worst:.2f}): something beside it taken for it?")
    grey = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32), (3, 3), 0)
    grad = cv2.magnitude(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    grad = cv2.dilate(grad, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))  # an edge within 2 px
    outline = _outline(limb8)
    border = np.zeros_like(outline)
    border[2:-2, 2:-2] = True  # the frame's edge is no edge of the limb (a limb partly out of view)
    outline &= border
    if np.count_nonzero(outline):
        noise = max(float(np.median(grad)), 1.0)
        support = float(np.mean(grad[outline] > EDGE_OVER_NOISE * noise))
        if support < MIN_EDGE_SUPPORT:
            scores.append(0.3)
            reasons.append(f"only {100 * support:.0f} % of the limb's outline lies on an edge of the image")
    skin = seg.limb & ~seg.cream
    if np.count_nonzero(skin) > MIN_LIMB_AREA // 2:
        # cream is bright and neutral next to the skin: such patches left as skin are cream the
        # mask missed
        f = img.astype(np.float32)
        total = f.sum(axis=2) + 3.0
        warmth = (f[..., 2] - f[..., 0]) / total
        creamlike = ((total > 1.15 * float(np.percentile(total[skin], 90))) & (warmth < float(np.median(warmth[skin])) - 0.03)
                     & (total > CREAM_OF_BRIGHTEST * float(np.percentile(total, 99.5))))  # not a highlight on dark skin
        for where, what in ((skin, "on the limb were left as skin"),):
            missed = _drop_small((creamlike & where).astype(np.uint8) * 255, TAIL_MIN_BLOB) > 0
            n_missed = int(np.count_nonzero(missed))
            if n_missed > MISSED_CREAM_SHARE * seg.limb_px and n_missed > MISSED_CREAM_OF_FOUND * (seg.cream_px + n_missed):
                scores.append(0.3)
                reasons.append(f"{n_missed} px of bright, neutral patches {what}")
    return Confidence(min(scores), tuple(reasons))


# ---------------------------------------------------------------- files


def read_image(path) -> np.ndarray:
    """A BGR uint8 image from ``path``; UsageError if it is missing or not an image."""
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{p}: no such image file")
    data = np.fromfile(str(p), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise UsageError(f"{p}: not an image OpenCV can read (PNG, JPEG, ...)")
    return img


def write_mask(path, mask: np.ndarray) -> None:
    """Write a boolean mask as a PNG (0/255, one channel)."""
    p = Path(path)
    ok, buf = cv2.imencode(".png", np.where(np.asarray(mask, bool), 255, 0).astype(np.uint8))
    if not ok:  # pragma: no cover - PNG encoding of a uint8 array does not fail
        raise UsageError(f"{p}: could not encode the mask")
    try:
        p.write_bytes(buf.tobytes())
    except OSError as exc:
        raise UsageError(f"{p}: cannot write the mask ({exc.strerror or exc})") from None


def read_mask(path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A boolean mask from a PNG (non-zero = set); UsageError if it is not an image or, with
    ``shape`` (height, width), not that size."""
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{p}: no such mask file")
    data = np.fromfile(str(p), dtype=np.uint8)
    m = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if m is None:
        raise UsageError(f"{p}: not an image OpenCV can read")
    if shape is not None and tuple(m.shape[:2]) != tuple(shape[:2]):
        raise UsageError(f"{p}: mask is {m.shape[1]}×{m.shape[0]} px, the image is {shape[1]}×{shape[0]}")
    return m > 0
