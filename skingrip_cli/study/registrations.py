"""Limb registrations: where a participant's limb is, in the robot's joint coordinates, stored in
versions like calibrations (the newest is used; each attempt records the one it used)."""

from __future__ import annotations

from dataclasses import dataclass

from skingrip_cli.study.store import inserted_id, now
from skingrip_cli.study.study import Study


@dataclass(frozen=True)
class Registration:
    id: int
    participant: str
    limb: str
    version: int
    created_at: str
    rig: str
    base_x_m: float
    lift_m: float
    arm_m: float
    radius_m: float
    y_sign: int
    direction_rad: float
    error_mm: float | None
    error_deg: float | None
    note: str | None
    emulated: str | None = None  # what showed its hardware rig's devices were emulated (a rehearsal); None: real


def _row(r) -> Registration:
    return Registration(r["id"], r["participant"], r["limb"], r["version"], r["created_at"], r["rig"], r["base_x_m"],
                        r["lift_m"], r["arm_m"], r["radius_m"], r["y_sign"], r["direction_rad"], r["error_mm"],
                        r["error_deg"], r["note"], r["emulated"])


def save_registration(study: Study, pid: str, limb: str, *, base_x_m: float, lift_m: float, arm_m: float,
                      radius_m: float, y_sign: int = 1, direction_rad: float = 0.0, error_mm: float | None = None,
                      error_deg: float | None = None, note: str | None = None, emulated: str | None = None) -> Registration:
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        version = conn.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM registrations WHERE participant=? AND limb=?",
                               (pid, limb)).fetchone()[0]
        cur = conn.execute(
            "INSERT INTO registrations (participant, limb, version, created_at, rig, base_x_m, lift_m, arm_m, radius_m,"
            " y_sign, direction_rad, error_mm, error_deg, note, operator, emulated) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (pid, limb, version, now(), study.rig, float(base_x_m), float(lift_m), float(arm_m), float(radius_m),
             int(y_sign), float(direction_rad), error_mm, error_deg, note, study.operator, emulated),
        )
    return get_registration(study, inserted_id(cur))


def get_registration(study: Study, reg_id: int) -> Registration:
    return _row(study.conn.execute("SELECT * FROM registrations WHERE id=?", (reg_id,)).fetchone())


def latest_registration(study: Study, pid: str, limb: str) -> Registration | None:
    r = study.conn.execute("SELECT * FROM registrations WHERE participant=? AND limb=? ORDER BY version DESC LIMIT 1",
                           (pid, limb)).fetchone()
    return _row(r) if r else None
