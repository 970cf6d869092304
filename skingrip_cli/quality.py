"""Dice and the cleaning error of one mask against another (e.g. automatic vs the sim's truth)."""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Iterable

import numpy as np

REVIEW_BELOW = 0.5
"""An automatic mask whose confidence is below this needs a person to review it (``needs_review``);
its score does not count until a reviewer saves a mask."""


def dice(a: np.ndarray, b: np.ndarray) -> float:
    """Dice overlap 2|A∩B| / (|A| + |B|) of two boolean masks; 1.0 when both are empty."""
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"masks differ in size: {a.shape} vs {b.shape}")
    total = int(np.count_nonzero(a)) + int(np.count_nonzero(b))
    if total == 0:
        return 1.0
    return 2.0 * int(np.count_nonzero(a & b)) / total


def cleaning_percent(before_px: float, after_px: float) -> float:
    """The cleaning % (A_b - A_a) / A_b; NaN when there was no cream before."""
    before_px = float(before_px)
    if before_px <= 0:
        return float("nan")
    return 100.0 * (before_px - float(after_px)) / before_px


@dataclass(frozen=True)
class PairResult:
    """One before/after pair of a view, each with a test mask and a reference mask."""

    dice_before: float
    dice_after: float
    percent_test: float
    percent_ref: float

    @property
    def percent_error(self) -> float:
        """|cleaning % from the test masks - from the reference masks| (points)."""
        return abs(self.percent_test - self.percent_ref)


def compare_pair(before_test, before_ref, after_test, after_ref) -> PairResult:
    """Dice of each image's masks and the cleaning % from each source's masks."""
    return PairResult(
        dice(before_test, before_ref),
        dice(after_test, after_ref),
        cleaning_percent(int(np.count_nonzero(before_test)), int(np.count_nonzero(after_test))),
        cleaning_percent(int(np.count_nonzero(before_ref)), int(np.count_nonzero(after_ref))),
    )


@dataclass(frozen=True)
class Summary:
    n_pairs: int
    dice_median: float
    dice_min: float
    error_median: float
    error_worst: float
    within_3: float = float("nan")
    """The share of pairs whose cleaning % error is at most 3 points."""

    def as_dict(self) -> dict:
        return {
            "pairs": self.n_pairs,
            "dice_median": self.dice_median,
            "dice_min": self.dice_min,
            "cleaning_error_median": self.error_median,
            "cleaning_error_worst": self.error_worst,
            "within_3_points": self.within_3,
        }


def evaluate(pairs: Iterable[PairResult]) -> Summary:
    """Median and worst Dice (over every image) and cleaning % error (over every pair)."""
    pairs = list(pairs)
    if not pairs:
        nan = float("nan")
        return Summary(0, nan, nan, nan, nan)
    dices = [d for p in pairs for d in (p.dice_before, p.dice_after)]
    errors = [p.percent_error for p in pairs if not math.isnan(p.percent_error)]
    return Summary(
        len(pairs),
        float(statistics.median(dices)),
        float(min(dices)),
        float(statistics.median(errors)) if errors else float("nan"),
        float(max(errors)) if errors else float("nan"),
        float(np.mean([e <= 3.0 for e in errors])) if errors else float("nan"),
    )
