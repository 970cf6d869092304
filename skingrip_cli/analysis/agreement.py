"""Agreement between the people (and the automatic segmentation) who produced cream masks.

Two figures per pair of raters:

* **Dice** per image between the two raters' newest masks of that image (the newest take of
  every view and phase): its median and minimum over the images both masked;
* **ICC(2,1)** on the cleaning % per (attempt, view) both raters scored: two-way random effects,
  absolute agreement, single rater (:func:`icc`).

A reviewer's masks are their ``reviewed`` and ``imported`` masks (the newest version of either);
the automatic segmentation is the rater ``automatic``. Pairs are every two reviewers, and the
automatic segmentation with each reviewer. Nothing here prints; :func:`agreement_summary`
returns a JSON-able dict.
"""

from __future__ import annotations

import statistics
from itertools import combinations
from typing import Any

import numpy as np

from skingrip_cli.study import images as IS
from skingrip_cli.study.study import Study

AUTOMATIC = "automatic"


def icc(ratings, kind: str = "2,1") -> float:
    """Intraclass correlation of an n x k table (n targets in rows, k raters in columns).

    From the two-way ANOVA of the table (Shrout & Fleiss 1979, Table 2; McGraw & Wong 1996,
    Table 4), with the grand mean m, row means r_i, column means c_j::

        BMS = k * sum_i (r_i - m)^2 / (n - 1)                  targets (rows)
        JMS = n * sum_j (c_j - m)^2 / (k - 1)                  raters (columns)
        EMS = (sum_ij (x_ij - m)^2 - (n-1) BMS - (k-1) JMS) / ((n - 1)(k - 1))   residual

        ICC(2,1) = (BMS - EMS) / (BMS + (k - 1) EMS + k (JMS - EMS) / n)
        ICC(3,1) = (BMS - EMS) / (BMS + (k - 1) EMS)

    ICC(2,1) ("two-way random, absolute agreement, single rater"; McGraw & Wong's ICC(A,1)) is
    the one reported between reviewers: a reviewer who scores everything 5 points higher lowers
    it. ICC(3,1) (consistency, McGraw & Wong's ICC(C,1)) ignores such a constant offset.

    Shrout, P. E. & Fleiss, J. L. (1979). Intraclass correlations: uses in assessing rater
    reliability. Psychological Bulletin 86(2), 420-428. McGraw, K. O. & Wong, S. P. (1996).
    Forming inferences about some intraclass correlation coefficients. Psychological Methods
    1(1), 30-46. Their 6 x 4 example gives ICC(2,1) = 0.29 and ICC(3,1) = 0.71.

    Needs n >= 2 targets and k >= 2 raters; returns NaN when the table has no variance at all.
    """
    x = np.asarray(ratings, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 2:
        raise ValueError(f"ICC needs at least 2 targets x 2 raters (got shape {x.shape})")
    if not np.isfinite(x).all():
        raise ValueError("ICC needs finite ratings (no missing values)")
    n, k = x.shape
    m = x.mean()
    bms = k * ((x.mean(axis=1) - m) ** 2).sum() / (n - 1)
    jms = n * ((x.mean(axis=0) - m) ** 2).sum() / (k - 1)
    sst = ((x - m) ** 2).sum()
    ems = (sst - (n - 1) * bms - (k - 1) * jms) / ((n - 1) * (k - 1))
    if kind == "2,1":
        den = bms + (k - 1) * ems + k * (jms - ems) / n
    elif kind == "3,1":
        den = bms + (k - 1) * ems
    else:
        raise ValueError(f"unknown ICC kind {kind!r}: '2,1' or '3,1'")
    if den == 0:
        return float("nan")
    return float((bms - ems) / den)


def _newest_mask(study: Study, image_id: int, rater: str) -> IS.MaskRow | None:
    if rater == AUTOMATIC:
        return IS.latest_mask(study, image_id, AUTOMATIC)
    r = study.conn.execute(
        "SELECT * FROM masks WHERE image_id=? AND reviewer=? AND source IN ('reviewed', 'imported') ORDER BY version DESC LIMIT 1",
        (image_id, rater)).fetchone()
    return IS._mask(r) if r else None


def _scores(study: Study, rater: str) -> dict[tuple, float]:
    """{(participant, slot, attempt, view): cleaning %} from the rater's masks (a reviewer's
    reviewed score wins over their imported one)."""
    if rater == AUTOMATIC:
        rows = study.conn.execute("SELECT * FROM cleaning_scores WHERE source='automatic'")
        return {(r["participant"], r["slot"], r["attempt"], r["view"]): float(r["percent"]) for r in rows}
    out: dict[tuple, float] = {}
    for source in ("imported", "reviewed"):  # reviewed last: it wins
        for r in study.conn.execute("SELECT * FROM cleaning_scores WHERE source=? AND reviewer=?", (source, rater)):
            out[(r["participant"], r["slot"], r["attempt"], r["view"])] = float(r["percent"])
    return out


def pair_agreement(study: Study, a: str, b: str, images: list[IS.ImageRow] | None = None) -> dict:
    """Dice per image and ICC(2,1) on cleaning % between raters ``a`` and ``b`` (reviewer names
    or ``automatic``)."""
    from skingrip_cli.quality import dice

    images = IS.current_images(study) if images is None else images
    per_image: list[dict[str, Any]] = []
    for img in images:
        ma, mb = _newest_mask(study, img.id, a), _newest_mask(study, img.id, b)
        if ma is None or mb is None:
            continue
        d = float(dice(IS.load_mask(study, ma), IS.load_mask(study, mb)))
        per_image.append({"image_id": img.id, "image": img.path.rsplit("/", 1)[-1], "mask_a": ma.id, "mask_b": mb.id,
                          "dice": round(d, 6)})
    values = [p["dice"] for p in per_image]
    sa, sb = _scores(study, a), _scores(study, b)
    both = sorted(set(sa) & set(sb))
    table = [[sa[key], sb[key]] for key in both]
    icc_value = None
    icc_note = None
    if len(table) < 2:
        icc_note = f"needs at least 2 (attempt, view) pairs scored by both (got {len(table)})"
    else:
        v = icc(table, "2,1")
        if np.isnan(v):
            icc_note = "every score is the same: ICC undefined"
        else:
            icc_value = round(v, 6)
    return {
        "a": a, "b": b,
        "dice": {"n": len(values), "median": round(statistics.median(values), 6) if values else None,
                 "min": round(min(values), 6) if values else None, "per_image": per_image},
        "icc": {"kind": "ICC(2,1)", "n": len(table), "value": icc_value, "note": icc_note,
                "scores": [{"participant": k[0], "slot": k[1], "attempt": k[2], "view": k[3], "a": round(x, 4), "b": round(y, 4)}
                           for k, (x, y) in zip(both, table)]},
    }


def agreement_summary(study: Study) -> dict:
    """Agreement between every two reviewers and between the automatic masks and each reviewer
    (JSON-able): ``{"reviewers", "images", "pairs": [pair_agreement(...), ...]}``."""
    who = IS.reviewers(study)
    images = IS.current_images(study)
    pairs = [(a, b) for a, b in combinations(who, 2)] + [(AUTOMATIC, r) for r in who]
    return {"reviewers": who, "images": len(images), "pairs": [pair_agreement(study, a, b, images) for a, b in pairs]}
