"""What a calibration must meet before it may be saved: plain functions over the readings.

Open air (C_min, noise, drift; dead, noisy and drifting electrodes), C_max above C_min by a
margin over the noise, thresholds inside (0, 1). The limits come from the profile's
``calibration:`` section. Used by the operator's calibration and by ``--auto``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skingrip_cli import effectors
from skingrip_cli.control.normalize import normalize
from skingrip_cli.errors import OperatorAbort, UsageError


class CalibrationRefused(UsageError):
    """The readings cannot make a valid calibration; nothing was saved (exit 2)."""


class CalibrationDiscarded(OperatorAbort):
    """The operator quit the calibration and discarded it; nothing was saved (exit 130)."""


@dataclass(frozen=True)
class OpenAir:
    """Open-air statistics per electrode; ``problems`` name every electrode that is unusable."""

    c_min: np.ndarray
    noise: np.ndarray
    drift: np.ndarray  # counts over the window (slope × duration)
    spikes: np.ndarray  # samples left out as spikes
    problems: tuple[str, ...]


COUNT_RESOLUTION = 1.0  # counts: every board prints whole counts


def open_air_stats(samples, limits, dt: float) -> OpenAir:
    """C_min, noise and drift from open-air samples (rows: samples, columns: electrodes, NaN =
    invalid reading), with the reasons an electrode cannot be calibrated."""
    x = np.asarray(samples, float)
    n_samples, n = x.shape
    t = np.arange(n_samples) * dt
    c_min, noise, drift, spikes = (np.full(n, np.nan) for _ in range(4))
    problems = []
    for i in range(n):
        col = x[:, i]
        ok = np.isfinite(col)
        e = i + 1
        if ok.sum() < n_samples / 2:
            problems.append(f"electrode {e} is dead: {n_samples - ok.sum()} of {n_samples} readings invalid")
            continue
        v, tv = col[ok], t[ok]
        med = np.median(v)
        robust = 1.4826 * np.median(np.abs(v - med))
        # the readings are whole counts: a robust SD below one count is the board's resolution,
        # not its noise (a quiet electrode read by the firmware in few samples holds one value
        # most of the time, its MAD 0), so spikes are judged against one count at least
        keep = np.abs(v - med) <= limits.spike_sigma * max(robust, COUNT_RESOLUTION)
        spikes[i] = float((~keep).sum())
        v, tv = v[keep], tv[keep]
        c_min[i] = float(v.mean())
        noise[i] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
        drift[i] = float(np.polyfit(tv, v, 1)[0] * (t[-1] - t[0])) if len(v) > 2 and np.ptp(tv) > 0 else 0.0
        if noise[i] <= limits.dead_sd_counts:
            problems.append(f"electrode {e} is dead: a flat line at {c_min[i]:.0f} counts (no signal)")
        elif c_min[i] <= limits.floor_counts:
            problems.append(f"electrode {e} is dead: reads {c_min[i]:.1f} counts, at the floor (no signal)")
        elif noise[i] > limits.noise_max_counts:
            problems.append(f"electrode {e} is noisy: SD {noise[i]:.1f} counts in open air (limit {limits.noise_max_counts:g})")
        elif spikes[i] > limits.spikes_max_fraction * n_samples:
            problems.append(f"electrode {e} is noisy: {spikes[i]:.0f} spikes in {n_samples} samples")
        elif abs(drift[i]) > limits.drift_max_counts:
            problems.append(f"electrode {e} is drifting: {drift[i]:+.1f} counts over {t[-1] - t[0]:.1f} s in open air (limit "
                            f"{limits.drift_max_counts:g})")
    return OpenAir(c_min, noise, drift, spikes, tuple(problems))


def c_max_problems(c_min, c_max, noise, limits) -> list[str]:
    """C_max must lie above C_min by ``margin_sigma`` noise SDs on every electrode."""
    out = []
    for i, (lo, hi, sd) in enumerate(zip(c_min, c_max, noise), start=1):
        need = limits.margin_sigma * max(sd, limits.dead_sd_counts)
        if not (math.isfinite(hi) and hi - lo > need):
            out.append(f"electrode {i}: C_max {hi:.0f} is not above C_min {lo:.0f} by {limits.margin_sigma:g} noise SDs "
                       f"({need:.0f} counts)")
    return out


def threshold_problems(thresholds: dict, c_min, c_max, noise, limits, effector: str) -> list[str]:
    """Every threshold of ``effector``'s calibration in (0, 1), ``threshold_sigma`` noise SDs clear of both ends."""
    out = []
    tool = effectors.get(effector)
    for key, values in thresholds.items():
        idx = tool.threshold_of(key).electrodes
        vals = values if isinstance(values, list) else [values]
        for i, v in zip(idx, vals):
            span = c_max[i] - c_min[i]
            pad = limits.threshold_sigma * max(noise[i], limits.dead_sd_counts) / span if span > 0 else math.inf
            if not (math.isfinite(v) and pad < v < 1 - pad):
                out.append(f"C_th^{key} of electrode {i + 1} is {v:.3f}: outside (0, 1) (at least {pad:.3f} clear of either end)")
    return out


def thresholds_from(raw_mean, c_min, c_max, effector: str) -> dict:
    """Normalized thresholds from the raw window mean at comfortable full contact."""
    norm = normalize(np.asarray(raw_mean, float), np.asarray(c_min, float), np.asarray(c_max, float))
    return effectors.get(effector).thresholds_from_norm(norm)


def calibration_problems(result, limits, dead: tuple[str, ...] = ()) -> list[str]:
    """Everything that stops a calibration from being saved."""
    return list(dead) + c_max_problems(result.c_min, result.c_max, result.noise, limits) + threshold_problems(
        result.thresholds, result.c_min, result.c_max, result.noise, limits, result.effector)
