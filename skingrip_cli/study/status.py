"""Where a study stands: each participant's slots, their state, and what comes next."""

from __future__ import annotations

import json

from skingrip_cli.study.study import Study

SLOT_STATES = ("planned", "running", "completed", "aborted", "interrupted", "cancelled")


def schedule_rows(study: Study, pid: str | None = None) -> list[dict]:
    sql = "SELECT * FROM schedule" + (" WHERE participant=?" if pid else "") + " ORDER BY participant, slot"
    rows = study.conn.execute(sql, (pid,) if pid else ()).fetchall()
    return [dict(r) | {"trajectories": json.loads(r["trajectories"])} for r in rows]


def slot_state(attempt_statuses: list[str], cancelled: bool = False) -> str:
    """A slot is completed once any attempt completed; else cancelled if its participant withdrew;
    else the state of its latest attempt."""
    if "completed" in attempt_statuses:
        return "completed"
    if cancelled:
        return "cancelled"
    if not attempt_statuses:
        return "planned"
    return attempt_statuses[-1]


def study_status(study: Study) -> dict:
    """The stable document behind ``study status --json`` (see docs/data.md, "JSON output")."""
    from skingrip_cli.study.attempts import mark_interrupted
    from skingrip_cli.study.completeness import open_items
    from skingrip_cli.study.devices import devices_document
    from skingrip_cli.study.incidents import incident_counts, list_incidents
    from skingrip_cli.study.participants import withdrawal

    mark_interrupted(study)  # a trial cut short (killed process) shows as interrupted from now on
    conn = study.conn
    enrolled = {r["id"]: dict(r) for r in conn.execute("SELECT * FROM participants ORDER BY id")}
    limbs: dict[str, list[str]] = {}
    for r in conn.execute("SELECT participant, limb FROM limb_measurements ORDER BY participant, limb"):
        limbs.setdefault(r["participant"], []).append(r["limb"])
    attempts: dict[tuple[str, int], list[dict]] = {}
    for r in conn.execute("SELECT participant, slot, attempt, status, abort_reason FROM attempts ORDER BY participant, slot, attempt"):
        attempts.setdefault((r["participant"], r["slot"]), []).append(dict(r))
    from skingrip_cli.analysis.statistics import counted_attempts
    from skingrip_cli.study.records import attempt_facts

    counted = {(p, s): (a, why) for (p, s, a), why in counted_attempts(attempt_facts(conn), study.rig).items()}
    calibrations: dict[str, dict[str, int]] = {}
    for r in conn.execute("SELECT participant, effector, MAX(version) AS v FROM calibrations GROUP BY participant, effector"):
        calibrations.setdefault(r["participant"], {})[r["effector"]] = r["v"]

    participants = []
    counts = {s: 0 for s in SLOT_STATES}
    for pid in study.protocol.participants.ids():
        slots = []
        next_slot = None
        for row in schedule_rows(study, pid):
            tries = attempts.get((pid, row["slot"]), [])
            state = slot_state([a["status"] for a in tries], row["cancelled_at"] is not None)
            counts[state] += 1
            if next_slot is None and state not in ("completed", "cancelled"):
                next_slot = row["slot"]
            slots.append(
                {
                    "slot": row["slot"],
                    "effector": row["effector"],
                    "limb": row["limb"],
                    "repetition": row["repetition"],
                    "trajectories": row["trajectories"],
                    "state": state,
                    "attempts": len(tries),
                    "counted_attempt": counted.get((pid, row["slot"]), (None, None))[0],
                    "counted_why": counted.get((pid, row["slot"]), (None, None))[1],
                    "last_abort_reason": next((a["abort_reason"] for a in reversed(tries) if a["abort_reason"]), None),
                }
            )
        gone = withdrawal(study, pid)
        participants.append(
            {
                "id": pid,
                "enrolled": pid in enrolled,
                "withdrawn": None if gone is None else {"at": gone.withdrawn_at, "reason": gone.reason, "operator": gone.operator,
                                                        "data_deleted": gone.data_deleted, "slots_completed": gone.slots_completed},
                "outstanding": [o.as_dict() for o in open_items(study, pid)],
                "consent_date": enrolled.get(pid, {}).get("consent_date"),
                "measured_limbs": limbs.get(pid, []),
                "calibrations": calibrations.get(pid, {}),
                "next_slot": next_slot,
                "slots": slots,
            }
        )
    return {
        "study": str(study.root),
        "protocol": study.protocol.name,
        "protocol_sha256": study.protocol_sha256,
        "seed": study.seed,
        "rig": study.rig,
        "tool_version": study.tool_version,
        "enrolled": len(enrolled),
        "withdrawn": sum(1 for p in participants if p["withdrawn"]),
        "incidents": incident_counts([i.as_dict() for i in list_incidents(study)]),
        "planned_participants": study.protocol.participants.count,
        "slot_counts": counts,
        "participants": participants,
        "devices": devices_document(study)["effectors"],
        "images": _images_document(study),
    }


def _images_document(study: Study) -> dict:
    """How many images and reviewed masks the study holds, and what is still outstanding
    (completed attempts missing an image or a score of a view)."""
    from skingrip_cli.study.scoring import outstanding

    conn = study.conn
    return {
        "images": conn.execute("SELECT COUNT(*) FROM images").fetchone()[0],
        "reviewed": conn.execute("SELECT COUNT(DISTINCT image_id) FROM masks WHERE source='reviewed'").fetchone()[0],
        "outstanding": [{"participant": o.participant, "slot": o.slot, "attempt": o.attempt, "view": o.view, "missing": o.what}
                        for o in outstanding(study)],
    }
