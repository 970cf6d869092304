"""Geometry of the two end effectors against the limb, in the tool's cross-section frame.

The tool frame is the limb's cross-section rotated by β: h points along the approach axis (away
from the limb), x is lateral; the nominal limb axis is at (0, 0). ``z`` is the height of the
tool's contact face above the nominal axis. Both tools report, per electrode, the gap to the skin
and how far they press into it (m), and, for cleaning, which surface angles they wipe.

The foam and washcloth conform to the skin: a point within ``FOAM_M`` of the skin still wipes.
"""

from __future__ import annotations

import math

import numpy as np

FOAM_M = 0.010  # conforming foam + washcloth


def _limb_frame(limb, y: float, t: float, beta: float) -> tuple[float, float, float]:
    """Limb centre (cx, ch) in the tool frame and its radius at y."""
    dx, dz = limb.axis_offset(t)
    c, s = math.cos(beta), math.sin(beta)
    return dx * c - dz * s, dx * s + dz * c, float(limb.radius(y))


def _angles(px, ph, cx, ch, beta):
    """World surface angle of the points nearest (px, ph): 0 on top (β = 0), + toward +x."""
    return np.arctan2(px - cx, ph - ch) + beta


class SkinGripGeometry:
    """Two tendon-driven soft fingers hanging from a palm, bent into circular arcs.

    Tendon displacement θ × spool radius bends a finger by Φ = Δl / tendon offset, a circular
    arc of curvature κ = Φ / L. Against a limb of radius ρ the finger behaves as a belt: with
    wrap ratio w = κρ < 1 it curls toward the skin, the point at arc length s standing off by
    (1 − w) s² / 2ρ beyond the gap at its base; at w = 1 it lies on the skin (full contact);
    beyond, extra tendon pull presses the whole wrapped finger evenly into the skin (tight
    contact). The palm carries the inner electrodes 7 and 8; roll γ turns the palm about its centre.
    The fingers hinge at the palm's edges: pressing the palm into the skin does not press them.
    """

    n = 8
    finger_length = 0.11  # m, each finger
    finger_width = 0.030  # m along the limb
    palm_half = 0.015  # m: fingers start at x = ∓palm_half
    inner_x = 0.008  # electrodes 7, 8 at x = ∓inner_x on the palm
    tendon_offset = 0.012  # m: tendon to neutral axis
    press_per_wrap = 0.02  # m of skin compression per unit of wrap ratio beyond 1
    electrode_s = (0.3, 0.6, 0.9)  # along each finger, fraction of its length (top, middle, bottom)

    def __init__(self, spool_radius_m: float):
        self.spool = spool_radius_m
        self._s_el = np.array(self.electrode_s) * self.finger_length
        self._s_el2 = (self._s_el ** 2).tolist()
        self._s_wipe = np.linspace(0.0, self.finger_length, 40)
        self._s_wipe2 = self._s_wipe ** 2
        self._palm_x = np.linspace(-self.palm_half, self.palm_half, 7)
        self._palm_pts = np.array([-self.inner_x, self.inner_x, -self.palm_half, self.palm_half])
        self._palm_pts_list = self._palm_pts.tolist()
        # the wipe's palm points: the four above (electrodes 7, 8 and the finger bases), then the palm's face
        self._palm_wipe = np.concatenate((self._palm_pts, self._palm_x))

    def _fingers(self, theta, d, r):
        """Per finger (left, right) from θ and the signed distances ``d`` of the palm points (the
        finger bases are d[2:4]): (b, ρ, f, p) with the signed gap (m, < 0 pressing) at arc
        length s = (b + f s² / 2ρ) − p; b the gap at the base, ρ the radius it wraps, f = max(1 − w, 0)
        the free curl and p = max(w − 1, 0) × press_per_wrap the press (w = κρ, κ = θ × spool /
        tendon offset / L). Plain floats: two fingers are too few for arrays to pay off."""
        out = []
        for th, base in zip(theta, d[2:4].tolist()):
            kappa = max(float(th), 0.0) * self.spool / self.tendon_offset / self.finger_length
            b = max(base, 0.0)
            rho = r + b
            w = kappa * rho
            out.append((b, rho, max(1.0 - w, 0.0), max(w - 1.0, 0.0) * self.press_per_wrap))
        return out

    def sense(self, pose, theta, limb, t):
        cx, ch, r = _limb_frame(limb, pose.y, t, pose.beta)
        c, s, z = math.cos(pose.gamma), math.sin(pose.gamma), pose.z
        # the palm's points (electrodes 7, 8, the finger bases) at lateral positions xs, rolled by γ
        # about the palm centre (0, z), in plain floats
        xs = self._palm_pts_list
        d = np.hypot([x * c - cx for x in xs], [z + x * s - ch for x in xs]) - r
        fingers = [(b + f * s2 / (2.0 * rho)) - p for b, rho, f, p in self._fingers(theta, d, r) for s2 in self._s_el2]
        g = fingers + d[0:2].tolist()
        neg = [-v for v in g]
        # plain floats, as numpy's maximum(v, 0.0) gives them (NaN and -0.0 kept)
        return np.array([v if not v < 0.0 else 0.0 for v in g]), np.array([v if not v < 0.0 else 0.0 for v in neg])

    def wipe(self, pose, theta, limb, t):
        return _kept(self.wipe_many([pose], [theta], limb, [t]))

    def wipe_many(self, poses, thetas, limb, ts):
        """:meth:`wipe` of many ticks at once, a row each: the same values (numpy's operations act
        element by element), with every point kept: strength 0 where it does not wipe."""
        cx, ch, r = _frames(limb, poses, ts)
        gamma = [p.gamma for p in poses]
        z = _column([p.z for p in poses])
        xs = self._palm_wipe  # the four points sense uses, then the palm's face
        # palm points at lateral positions xs, rolled by γ about the palm centre (0, z)
        px, ph = xs * _column([math.cos(g) for g in gamma]), z + xs * _column([math.sin(g) for g in gamma])
        dx, dh = px - cx, ph - ch
        d = np.hypot(dx, dh) - r  # the signed distance to the skin, and _angles at β = 0 (+ 0.0 as it adds)
        palm_angle = np.arctan2(dx, dh) + 0.0
        # per finger (left, right) and tick: b, ρ, f, p as _fingers gives them
        fingers = [self._fingers(th, row, ri) for th, row, ri in zip(thetas, d, r[:, 0].tolist())]
        (b0, rho0, f0, p0), (b1, rho1, f1, p1) = (tuple(_column(v) for v in zip(*side)) for side in zip(*fingers))
        s, s2 = self._s_wipe, self._s_wipe2
        gaps = np.concatenate(((b0 + f0 * s2 / (2.0 * rho0)) - p0, (b1 + f1 * s2 / (2.0 * rho1)) - p1, d[:, 4:]), axis=1)
        # finger points lie around the limb from their base: left goes to −angle, right to +angle
        angles = np.concatenate((palm_angle[:, 2:3] - s / rho0, palm_angle[:, 3:4] + s / rho1, palm_angle[:, 4:]), axis=1)
        angles += _column([p.beta for p in poses])
        strength = np.minimum(np.maximum(1.0 - gaps / FOAM_M, 0.0), 1.0)  # clip to 0..1
        return self.finger_width / 2, angles, strength


class BaselineGeometry:
    """A flat rigid tool with a 2×3 electrode grid on its face."""

    n = 6
    half_width = 0.045  # m across the limb
    half_length = 0.030  # m along the limb
    grid_u = (0.018, 0.0, -0.018, 0.018, 0.0, -0.018)  # lateral position of electrodes 1-6
    grid_v = (0.015, 0.015, 0.015, -0.015, -0.015, -0.015)  # along the limb

    def __init__(self):
        self._u = np.array(self.grid_u)
        self._v = np.array(self.grid_v)
        self._wipe_u = np.linspace(-self.half_width, self.half_width, 37)

    @staticmethod
    def _gap(xs, hs, cx, ch, r):
        """Gap along the approach axis from the face to the skin below each point."""
        dx = xs - cx
        inside = np.abs(dx) < r
        top = ch + np.sqrt(np.where(inside, r * r - dx * dx, 0.0))
        return np.where(inside, hs - top, 1.0), top

    def sense(self, pose, theta, limb, t):
        """:meth:`_gap` of the six electrodes in plain floats (six are too few for arrays to pay
        off): the same operations on each, so the same values."""
        ca, sa = math.cos(pose.alpha), math.sin(pose.alpha)
        tg = math.tan(pose.gamma)
        x, y, z = pose.x, pose.y, pose.z
        uv = tuple(zip(self.grid_u, self.grid_v))
        xs = [x + u * ca - v * sa for u, v in uv]
        hs = [z + v * tg for v in self.grid_v]
        dx, dz = limb.axis_offset(t)
        c, s = math.cos(pose.beta), math.sin(pose.beta)
        cx, ch = dx * c - dz * s, dx * s + dz * c
        rs = limb.radius(np.array([y + u * sa + v * ca for u, v in uv])).tolist()
        g = []
        for xi, hi, r in zip(xs, hs, rs):
            d = xi - cx
            g.append(hi - (ch + math.sqrt(r * r - d * d)) if abs(d) < r else 1.0)
        neg = [-v for v in g]
        # as numpy's maximum(v, 0.0) gives them (NaN and -0.0 kept)
        return np.array([v if not v < 0.0 else 0.0 for v in g]), np.array([v if not v < 0.0 else 0.0 for v in neg])

    def wipe(self, pose, theta, limb, t):
        return _kept(self.wipe_many([pose], [theta], limb, [t]))

    def wipe_many(self, poses, thetas, limb, ts):
        """:meth:`wipe` of many ticks at once, a row each, every point kept (strength 0 where it
        does not wipe); the same values, numpy's operations acting element by element."""
        cx, ch, r = _frames(limb, poses, ts)
        xs = _column([p.x for p in poses]) + self._wipe_u * _column([math.cos(p.alpha) for p in poses])
        g, top = self._gap(xs, _column([p.z for p in poses]), cx, ch, r)
        strength = np.minimum(np.maximum(1.0 - g / FOAM_M, 0.0), 1.0)  # clip to 0..1
        return self.half_length, _angles(xs, top, cx, ch, _column([p.beta for p in poses])), strength


def _column(values) -> np.ndarray:
    return np.array(values, dtype=float)[:, None]


def _frames(limb, poses, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_limb_frame` of each tick, as columns (cx, ch, r)."""
    cx, ch = [], []
    for p, t in zip(poses, ts):  # as _limb_frame turns the axis offset into the tool frame
        dx, dz = limb.axis_offset(t)
        c, s = math.cos(p.beta), math.sin(p.beta)
        cx.append(dx * c - dz * s)
        ch.append(dx * s + dz * c)
    r = limb.radius(np.array([p.y for p in poses], dtype=float))  # one interpolation for all: the same values
    return _column(cx), _column(ch), r[:, None]


def _kept(wiped):
    """One tick's wipe as :meth:`wipe` gives it: only the points that wipe (strength > 0)."""
    half, angles, strength = wiped
    keep = strength[0] > 0
    return half, angles[0][keep], strength[0][keep]
