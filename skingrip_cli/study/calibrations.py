"""Calibration versions per participant and effector: C_min, C_max, noise and thresholds.

Every save is a new version, with the limb it was taken on; trials record the version they
used. Which version a trial uses: :func:`calibration_for`."""

from __future__ import annotations

import json
from dataclasses import dataclass

from skingrip_cli.study.store import inserted_id, now
from skingrip_cli.study.study import Study


@dataclass(frozen=True)
class StoredCalibration:
    id: int
    participant: str
    effector: str
    version: int
    created_at: str
    rig: str
    method: str
    c_min: list
    c_max: list
    noise: list
    thresholds: dict
    note: str | None
    limb: str | None = None  # where it was taken (None: a study from before limbs were recorded)


def save_calibration(study: Study, pid: str, effector: str, c_min, c_max, noise, thresholds: dict, *, method: str,
                     note: str | None = None, limb: str | None = None) -> StoredCalibration:
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        version = conn.execute(
            "SELECT COALESCE(MAX(version), 0) + 1 FROM calibrations WHERE participant=? AND effector=?", (pid, effector)
        ).fetchone()[0]
        cur = conn.execute(
            "INSERT INTO calibrations (participant, effector, version, created_at, rig, method, c_min, c_max, noise, thresholds,"
            " note, limb, operator) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (pid, effector, version, now(), study.rig, method, json.dumps(list(c_min)), json.dumps(list(c_max)),
             json.dumps(list(noise)), json.dumps(thresholds), note, limb, study.operator),
        )
        cal_id = inserted_id(cur)
    return get_calibration(study, cal_id)


def _row(r) -> StoredCalibration:
    return StoredCalibration(
        r["id"], r["participant"], r["effector"], r["version"], r["created_at"], r["rig"], r["method"],
        json.loads(r["c_min"]), json.loads(r["c_max"]), json.loads(r["noise"]), json.loads(r["thresholds"]), r["note"], r["limb"],
    )


def get_calibration(study: Study, cal_id: int) -> StoredCalibration:
    return _row(study.conn.execute("SELECT * FROM calibrations WHERE id=?", (cal_id,)).fetchone())


def latest_calibration(study: Study, pid: str, effector: str, limb: str | None = None) -> StoredCalibration | None:
    """The newest calibration of ``effector`` (taken on ``limb``, if given)."""
    r = study.conn.execute(
        "SELECT * FROM calibrations WHERE participant=? AND effector=?" + (" AND limb=?" if limb else "")
        + " ORDER BY version DESC LIMIT 1",
        (pid, effector, limb) if limb else (pid, effector),
    ).fetchone()
    return _row(r) if r else None


def calibration_for(study: Study, pid: str, effector: str, limb: str) -> StoredCalibration | None:
    """The calibration a trial of ``effector`` on ``limb`` uses: the newest taken on that limb;
    failing that, under the protocol's ``calibration: per_effector`` (the paper), the newest of
    the effector on any limb; under ``per_effector_and_limb``, none."""
    on_limb = latest_calibration(study, pid, effector, limb)
    if on_limb is not None or study.protocol.calibrates_per_limb:
        return on_limb
    return latest_calibration(study, pid, effector)


def scope(study: Study, limb: str | None) -> str:
    """Which trials a calibration taken on ``limb`` serves, in words (see :func:`calibration_for`)."""
    if limb is None:
        return "on every limb"
    if study.protocol.calibrates_per_limb:
        return f"on the {limb}"
    return f"on the {limb} (and on any limb without a calibration of its own)"
