"""One record per end effector, registered by name (the two tools of the
paper, SkinGrip and the rigid baseline, and whatever tool comes next).

An :class:`Effector` says everything the rest of the code asks about a tool: its electrodes, its
gains, its controller (start, step, the pose a state commands, how it retracts), its calibration
thresholds and steps, the sample columns it fills, how the simulator models it and how reports
name it. Modules ask the record (``effectors.get(profile.effector)``) instead of comparing names.

The shipped tools are loaded on first use from their own modules (like python-can's interface
table), so this module imports nothing of the project and anything may import it. A new tool is
one module with its record plus its profile: ``register(Effector(...))``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel

BUILTIN = {
    "skingrip": "skingrip_cli.effectors.skingrip:SKINGRIP",
    "baseline": "skingrip_cli.effectors.baseline:BASELINE",
}
"""The shipped tools: name -> ``module:record``, imported when first asked for."""


@dataclass(frozen=True)
class Threshold:
    """One calibration threshold of a tool: ``C_th^{key}`` over some of its electrodes."""

    key: str
    """Its key in the stored thresholds (``s1``)."""
    electrodes: tuple[int, ...]
    """The electrodes it covers (0-based). Over one electrode it is stored as a number, over
    several as a list (``s1``: 6 values, ``s2``: one)."""
    label: str
    """What the export's calibrations table says it is (``C_th^{s1}: SkinGrip finger electrode``)."""


@dataclass(frozen=True)
class Effector:
    name: str
    """The key in protocols, profiles, the store and exports (``skingrip``)."""
    display_name: str
    """How figures name it (``SkinGrip (Ours)``)."""
    short_name: str
    """How the terminal names it (``SkinGrip``)."""
    colour: str
    """Its colour in the figures."""
    roles: tuple[str, ...]
    """The profile's electrode roles, electrode 1 first: their count is the tool's electrode count."""
    roles_message: str
    """What a profile with other electrodes is told (``a baseline profile has 6 grid electrodes``)."""
    motors: bool
    """It has tendon motors (the profile must give them; the others must not)."""
    gains_type: type[BaseModel]
    """The pydantic model of its profile's ``control.gains``."""
    gains_message: str
    """What a profile with another kind of gains is told."""
    gains: Callable[[Any], Any]
    """The controller's gains from a profile."""
    threshold_keys: tuple[Threshold, ...]
    """Its calibration thresholds, in the order they are stored."""
    controller_thresholds: Callable[[dict], Any]
    """The controller's thresholds from a calibration's stored ``thresholds``."""
    start: Callable[[float], Any]
    """The controller's first state, the tool's face at height z0."""
    step: Callable[[Any, Any, Any, Any], Any]
    """One controller tick: (state, C_norm, thresholds, gains) -> state."""
    pose: Callable[[Any, float, float], Any]
    """The rig's Pose a controller state commands at (y, β)."""
    theta: Callable[[Any], Any]
    """The tendon angles θ a state commands (None: no motors)."""
    retract: Callable[[Any, float], Any]
    """The state that ends a trial: fingers open, the tool backed away by the given distance."""
    sample_columns: tuple[str, ...]
    """The optional per-tick sample columns it fills (the tendon motors'), beyond raw/norm/pose."""
    participant_report: Callable[[Any, str], str]
    """What the simulated participant says about the contact (press per electrode, calibration step)."""
    tight_contact: Callable[[Any, float, float], Any]
    """Calibration: C_max from tight contact, the tool already pressed in at (y, surface height)."""
    comfortable_contact: Callable[[Any, Any, float, float], None]
    """Calibration: bring the tool (rig, world, y, surface height) into comfortable full contact."""
    geometry: Callable[[Any], Any]
    """The simulator's model of the tool against the limb, from its profile."""
    small_electrodes: tuple[int, ...]
    """Electrodes (0-based) whose foil is smaller: the simulator gives them less capacitance."""
    sensor_key: int
    """The simulator's seed key of this tool's electrodes (one physical sensor per participant)."""
    margin_m: float
    """Half the tool's length along the limb: how far inside each end of the limb it travels."""
    wipe_pattern: str = "flat"
    """Which cream pattern the imaging tests paint for it: ``wrap`` (around the limb) or ``flat``."""
    profiles_dir: Path | None = None
    """A folder of this tool's profiles, for a tool from outside the package (protocols name
    profiles; the shipped ones are found in the package's ``profiles`` folder)."""

    @property
    def n_electrodes(self) -> int:
        return len(self.roles)

    def per_electrode(self, thresholds: dict) -> list[float]:
        """A calibration's thresholds, one per electrode in electrode order."""
        out = [0.0] * self.n_electrodes
        for t in self.threshold_keys:
            values = thresholds[t.key] if len(t.electrodes) > 1 else [thresholds[t.key]]
            for i, v in zip(t.electrodes, values):
                out[i] = v
        return out

    def threshold_of(self, key: str) -> Threshold:
        for t in self.threshold_keys:
            if t.key == key:
                return t
        raise KeyError(f"{self.name} has no threshold {key!r}")

    def thresholds_from_norm(self, norm) -> dict:
        """The stored thresholds from the normalized readings at comfortable full contact."""
        return {t.key: [float(norm[i]) for i in t.electrodes] if len(t.electrodes) > 1 else float(norm[t.electrodes[0]])
                for t in self.threshold_keys}


_REGISTERED: dict[str, Effector] = {}


def register(effector: Effector) -> Effector:
    """Add (or replace) a tool; returns it, so a module can write ``X = register(Effector(...))``."""
    _REGISTERED[effector.name] = effector
    return effector


def unregister(name: str) -> None:
    """Forget a registered tool (tests that register one of their own)."""
    _REGISTERED.pop(name, None)


def names() -> tuple[str, ...]:
    """Every known tool's name, the shipped ones first."""
    return tuple(BUILTIN) + tuple(n for n in _REGISTERED if n not in BUILTIN)


def get(name: str) -> Effector:
    """The record of tool ``name``; KeyError names the known ones."""
    if name not in _REGISTERED and name in BUILTIN:
        module, attr = BUILTIN[name].split(":")
        register(getattr(importlib.import_module(module), attr))
    try:
        return _REGISTERED[name]
    except KeyError:
        raise KeyError(f"unknown effector {name!r} (known: {', '.join(names())})") from None


def find(name: str) -> Effector | None:
    """The record of tool ``name``, None for a name no tool is registered under (old data)."""
    try:
        return get(name)
    except KeyError:
        return None


def profile_dirs() -> list[Path]:
    """The profile folders registered tools bring (the shipped tools bring none)."""
    return [t.profiles_dir for t in _REGISTERED.values() if t.profiles_dir is not None]


def all_effectors() -> list[Effector]:
    return [get(n) for n in names()]
