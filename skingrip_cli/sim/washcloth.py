"""The washcloth on the tool: how it cleans beyond the tool's rigid geometry (issue 16).

Three physically motivated mechanisms, each with its parameters in the profile's ``washcloth``
section (:class:`skingrip_cli.profiles.Washcloth`); a profile without that section wipes exactly
as the bare geometry says.

* **Drape** (``drape_m``, ``drape_strength``): the washcloth is wrapped around the foam and is
  wider than the tool's face (or longer than the fingers). Past the last point where the foam
  touches the skin, the loose cloth is dragged along on the skin over ``drape_m`` of arc,
  pressed only by its own weight and the tension the tool's contact puts on it: it wipes with
  ``drape_strength`` × the tool's strongest contact strength, falling linearly to 0 at its end. The arc it covers is ``drape_m / r``
  radians, so it reaches less far around a thicker limb.
* **Foam compliance** (``foam_press_m``): the shape-memory foam under the cloth conforms to the
  skin: a point of the tool within the foam's thickness (:data:`skingrip_cli.effectors.geometry.FOAM_M`)
  of the skin still touches it, compressing the foam by ``c = FOAM_M - gap``. The cloth's grip
  on the cream grows with the foam's pressure and saturates: it wipes
  ``(1 - exp(-c / foam_press_m)) / (1 - exp(-FOAM_M / foam_press_m))`` of what full contact
  does (full contact: the face on the skin, ``c = FOAM_M``). The geometry reports ``c / FOAM_M``
  as its contact strength.
* **Loading** (``capacity_cm2``): the cloth takes up the cream it wipes off. Loaded with
  ``load`` (cm² of cream at full cover), it picks up a share ``1 / (1 + load / capacity_cm2)``
  of what a clean cloth would; the rest is pushed over and left where it was. More cream under
  the cloth (a longer limb, a wider band) loads it sooner. The cloth is fresh for every trial.
"""

from __future__ import annotations

import math

import numpy as np

from skingrip_cli.effectors.geometry import FOAM_M


def foam_strength(compression: np.ndarray, cloth) -> np.ndarray:
    """Wiping strength 0..1 from the geometry's contact strength (the foam's compression as a share
    of its thickness, 0..1)."""
    if cloth.foam_press_m is None:
        return compression
    k = FOAM_M / cloth.foam_press_m
    return (1.0 - np.exp(-k * compression)) / (1.0 - math.exp(-k))


DRAPE_SAMPLES = np.arange(1, 13) / 12  # points along the dragged cloth, as shares of its length
_DRAPE_FALL = 1.0 - DRAPE_SAMPLES  # the dragged cloth's strength falls linearly along it


def drape(angles: np.ndarray, strength: np.ndarray, radii, cloth) -> tuple[np.ndarray, np.ndarray]:
    """Extend wipes by the cloth dragged past their two edges: a row per tick, ``angles`` the
    surface angles (world frame, unwrapped around the tool's direction), ``strength`` 0..1 (0
    where a point does not wipe), on a limb of ``radii[i]`` (m) at row ``i``. A row that wipes
    nowhere gains points of strength 0."""
    if cloth is None or cloth.drape_m <= 0.0 or cloth.drape_strength <= 0.0:
        return angles, strength
    keep = strength > 0
    arc = DRAPE_SAMPLES * (cloth.drape_m / np.asarray(radii, float))[:, None]
    fall = (cloth.drape_strength * strength.max(axis=1, initial=0.0))[:, None] * _DRAPE_FALL
    low = np.where(keep, angles, np.inf).min(axis=1, initial=np.inf)[:, None] - arc
    high = np.where(keep, angles, -np.inf).max(axis=1, initial=-np.inf)[:, None] + arc
    w = np.any(keep, axis=1, keepdims=True)
    angles = np.concatenate((angles, np.where(w, low, 0.0), np.where(w, high, 0.0)), axis=1)
    return angles, np.concatenate((strength, fall, fall), axis=1)


def pickup_share(load_cm2: float, cloth) -> float:
    """Share of the cream under it that a cloth already holding ``load_cm2`` still takes up."""
    if cloth.capacity_cm2 is None:
        return 1.0
    return 1.0 / (1.0 + load_cm2 / cloth.capacity_cm2)


def wipe(cream, cloth, pose, wiped, radius: float, load_cm2: float) -> float:
    """Wipe ``cream`` (a :class:`~skingrip_cli.sim.cleaning.CreamGrid`) with the tool's ``wiped``
    (half length along the limb, surface angles, contact strength, from the geometry) at ``pose``
    through ``cloth`` (a profile's washcloth, or None: the bare geometry), the cloth already
    holding ``load_cm2``. Returns the cream it took up (cm² at full cover). One tick of
    :func:`wipe_many`, which the simulator runs."""
    half, angles, strength = wiped
    rows = (half, np.asarray(angles, float)[None, :], np.asarray(strength, float)[None, :])
    return wipe_many(cream, cloth, [pose.y], rows, [radius], load_cm2) - load_cm2


def wipe_many(cream, cloth, ys, wiped, radii, load_cm2: float) -> float:
    """Wipe ``cream`` at many ticks in their order (``ys`` and ``radii`` per tick, ``wiped`` from a
    geometry's ``wipe_many``: a row per tick, strength 0 where a point does not wipe): each tick's
    contact strength through the foam (:func:`foam_strength`), extended by the cloth dragged past
    its edges (:func:`drape`), then wiped with the share the cloth still takes up
    (:func:`pickup_share`). Returns the cloth's load after them, added up in the ticks' order: only
    the work that does not depend on the cream is done for all at once."""
    half, angles, strength = wiped
    keep = strength > 0
    wiping = keep.any(axis=1)
    if cloth is not None:
        strength = foam_strength(strength, cloth)
    strength = np.where(keep, strength, 0.0)
    angles, strength = drape(np.where(keep, angles, 0.0), strength, radii, cloth)
    columns = cream.columns(angles, strength)
    for i in np.flatnonzero(wiping).tolist():
        if cloth is None:
            cream.wipe_columns(ys[i], half, columns[i])
        else:
            cells = cream.wipe_columns(ys[i], half, columns[i], pickup_share(load_cm2, cloth))
            load_cm2 += cells * cream.cell_area_cm2(radii[i])
    return load_cm2
