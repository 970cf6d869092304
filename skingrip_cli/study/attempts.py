"""Trial attempts, their per-tick samples and events. Every write commits as it happens."""

from __future__ import annotations

import os
import socket

from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.study.lock import process_alive
from skingrip_cli.study.store import now
from skingrip_cli.study.study import Study

N_MAX = 8  # electrodes a tool may have: the samples table's raw_* and norm_* columns
RAW_COLUMNS = tuple(f"raw_{i}" for i in range(1, N_MAX + 1))  # electrode 1 first
NORM_COLUMNS = tuple(f"norm_{i}" for i in range(1, N_MAX + 1))
SAMPLE_COLUMNS = (
    ["tick", "t_s", "trajectory", "phase", *RAW_COLUMNS, *NORM_COLUMNS]
    + ["theta_left", "theta_right", "motor_goal_left", "motor_goal_right", "motor_present_left", "motor_present_right",
       "motor_current_left_ma", "motor_current_right_ma", "y_m", "z_m", "x_m", "alpha_rad", "gamma_rad", "beta_rad"]
)
_KNOWN = frozenset(SAMPLE_COLUMNS)
_INSERT = (f"INSERT INTO samples (attempt_id, {', '.join(SAMPLE_COLUMNS)}) "
           f"VALUES ({', '.join('?' * (len(SAMPLE_COLUMNS) + 1))})")  # positional: binds faster than by name


def slot_row(study: Study, pid: str, slot: int) -> dict:
    r = study.conn.execute("SELECT * FROM schedule WHERE participant=? AND slot=?", (pid, slot)).fetchone()
    if r is None:
        n = study.conn.execute("SELECT COUNT(*) FROM schedule WHERE participant=?", (pid,)).fetchone()[0]
        raise StudyError(f"{pid} has no slot {slot} (slots 1..{n})")
    return dict(r)


def resolve_slot(study: Study, pid: str, slot: int | None) -> int:
    """``slot`` if the participant has it (else StudyError), or None: their next slot (UsageError
    once every slot is done)."""
    if slot is not None:
        slot_row(study, pid, slot)
        return slot
    nxt = next_slot(study, pid)
    if nxt is None:
        raise UsageError(f"{pid} has completed every slot")
    return nxt


_NEXT_ATTEMPT = "SELECT COALESCE(MAX(attempt), 0) + 1 FROM attempts WHERE participant=? AND slot=?"


def next_attempt_number(study: Study, pid: str, slot: int) -> int:
    """The number the slot's next attempt will get."""
    return study.conn.execute(_NEXT_ATTEMPT, (pid, slot)).fetchone()[0]


def start_attempt(study: Study, pid: str, slot: int, calibration_id: int | None,
                  registration_id: int | None = None, on_start=None, devices=None) -> tuple[int, int]:
    """A new attempt of the slot, status running. Returns (attempt id, attempt number).
    ``on_start(conn, number)``, if given, writes what belongs with it in the same transaction.
    ``devices``: the study's devices the rig was just opened with (hardware), from which the
    attempt records whether they were emulated (attempts.emulated: the bench is a rehearsal)."""
    from skingrip_cli.bench_marker import emulated_rig

    emulated = emulated_rig(devices)
    conn = study.conn
    with conn:
        conn.execute("BEGIN IMMEDIATE")
        number = conn.execute(_NEXT_ATTEMPT, (pid, slot)).fetchone()[0]
        cur = conn.execute(
            "INSERT INTO attempts (participant, slot, attempt, rig, status, started_at, calibration_id, registration_id,"
            " pid, hostname, operator, emulated) VALUES (?,?,?,?, 'running', ?,?,?,?,?,?,?)",
            (pid, slot, number, study.rig, now(), calibration_id, registration_id, os.getpid(), socket.gethostname(),
             study.operator, emulated),
        )
        attempt_id = cur.lastrowid
        assert attempt_id is not None  # an INSERT always gives its row id
        if on_start is not None:
            on_start(conn, number)
    return attempt_id, number


def record_sample(study: Study, attempt_id: int, row: dict) -> None:
    """One tick, committed at once (autocommit; in a scratch study batched, see
    :meth:`Study.record_tick`). ``row`` maps column names (SAMPLE_COLUMNS) to values; a column it
    leaves out is stored NULL (the electrodes a tool does not have)."""
    if not row.keys() <= _KNOWN:  # the common case builds no set
        unknown = row.keys() - _KNOWN
        raise ValueError(f"samples have no column {', '.join(sorted(unknown))}")
    get = row.get
    study.record_tick(_INSERT, (attempt_id, *[get(c) for c in SAMPLE_COLUMNS]))


def record_event(study: Study, attempt_id: int | None, pid: str | None, kind: str, detail: str | None = None,
                 t_s: float | None = None) -> None:
    study.conn.execute(
        "INSERT INTO events (attempt_id, participant, at, t_s, kind, detail) VALUES (?,?,?,?,?,?)",
        (attempt_id, pid, now(), t_s, kind, detail),
    )


ABORT_KINDS = {
    "operator": "the operator stopped it (q, Esc, Ctrl-C, Ctrl-Z)",
    "safety": "a safety rule of the supervisor stopped it (contact, limits, stale sensor data, runstop)",
    "equipment": "a device failed (capacitance board, tendon motors, robot, port)",
    "process": "the process was told to stop (SIGTERM, SIGHUP, exit)",
    "internal": "an unexpected error in the tool (a safe stop ran)",
    "interrupted": "the process died mid-trial (found by a later command)",
}
"""Why an attempt ended early, as a kind (attempts.abort_kind); the reason's text gives the detail."""


def abort_kind(failure: BaseException | None, by_operator: bool) -> str:
    """The kind of an abort from what ended the trial (see ABORT_KINDS)."""
    from skingrip_cli.errors import FaultError, ProcessStopped, SafetyStop

    if by_operator:
        return "operator"
    if isinstance(failure, SafetyStop):
        return "safety"
    if isinstance(failure, ProcessStopped) or (failure is not None and not isinstance(failure, Exception)):
        return "process"
    if isinstance(failure, (FaultError, OSError)):
        return "equipment"
    return "internal"


def abort_kind_of(status: str, kind: str | None, reason: str | None) -> str | None:
    """An attempt's abort kind as stored, or for attempts recorded before kinds were (schema 7),
    what its reason says; None for attempts that did not end early."""
    if status in ("completed", "running"):
        return None
    if kind:
        return kind
    if status == "interrupted":
        return "interrupted"
    text = (reason or "").lower()
    if text.startswith("operator abort"):
        return "operator"
    if text.startswith("communication failure"):
        return "equipment"
    if text.startswith(("internal error", "process exiting", "the process received")):
        return "internal" if text.startswith("internal") else "process"
    return "safety" if text else "internal"


def finish_attempt(study: Study, attempt_id: int, status: str, duration_s: float, reason: str | None = None,
                   kind: str | None = None) -> None:
    study.flush()  # a scratch study's samples, before the attempt they belong to ends
    study.conn.execute(
        "UPDATE attempts SET status=?, abort_reason=?, abort_kind=?, ended_at=?, duration_s=? WHERE id=?",
        (status, reason, kind, now(), duration_s, attempt_id),
    )


def read_samples(study: Study, attempt_id: int) -> list[dict]:
    """The stored per-tick records of an attempt, in tick order."""
    study.flush()
    rows = study.conn.execute(f"SELECT {', '.join(SAMPLE_COLUMNS)} FROM samples WHERE attempt_id=? ORDER BY tick", (attempt_id,))
    return [dict(r) for r in rows]


def attempt(study: Study, attempt_id: int) -> dict:
    return dict(study.conn.execute("SELECT * FROM attempts WHERE id=?", (attempt_id,)).fetchone())


def latest_attempt(study: Study, pid: str, slot: int) -> dict | None:
    """The slot's newest attempt, or None before its first."""
    r = study.conn.execute("SELECT * FROM attempts WHERE participant=? AND slot=? ORDER BY attempt DESC LIMIT 1",
                           (pid, slot)).fetchone()
    return dict(r) if r else None


_OPEN_SLOTS = ("FROM schedule s WHERE s.participant=? AND s.cancelled_at IS NULL AND NOT EXISTS ("
               " SELECT 1 FROM attempts a WHERE a.participant=s.participant AND a.slot=s.slot AND a.status='completed')")
"""The participant's slots still to complete: planned, not cancelled, no completed attempt."""


def next_slot(study: Study, pid: str) -> int | None:
    """The first slot in the planned order not yet completed (none once the participant withdrew)."""
    r = study.conn.execute(f"SELECT s.slot {_OPEN_SLOTS} ORDER BY s.slot LIMIT 1", (pid,)).fetchone()
    return r[0] if r else None


def open_slots(study: Study, pid: str) -> int:
    """How many of the participant's slots are still to complete (the ones :func:`next_slot` walks)."""
    return study.conn.execute(f"SELECT COUNT(*) {_OPEN_SLOTS}", (pid,)).fetchone()[0]


def mark_interrupted(study: Study, *, lock_held: bool = False) -> list[dict]:
    """Attempts left 'running' by a process that no longer runs them become 'interrupted'.

    Nobody can be running a trial while the study's trial lock is free (or held by the caller,
    ``lock_held``): then every 'running' attempt was cut short (a killed process, a power cut),
    whatever its pid, which may have been reused since. Only while another process holds the
    lock is an attempt of a live pid on this host left alone. Called by ``run-trial`` and by
    ``study status`` (so the next command after a crash shows the slot as interrupted)."""
    import sqlite3

    from skingrip_cli.study import lock

    rows = study.conn.execute("SELECT id, participant, slot, attempt, pid, hostname FROM attempts WHERE status='running'").fetchall()
    if not rows:
        return []
    free = lock_held or lock.is_free(study.root) is True
    found: list[dict] = []
    for r in rows:
        if not free and r["hostname"] == socket.gethostname() and r["pid"] and (r["pid"] == os.getpid() or process_alive(r["pid"])):
            continue
        try:
            study.conn.execute(
                "UPDATE attempts SET status='interrupted', abort_reason=COALESCE(abort_reason, 'process ended during the trial'),"
                " abort_kind='interrupted', ended_at=? "
                "WHERE id=? AND status='running'",
                (now(), r["id"]),
            )
        except sqlite3.OperationalError:  # a read-only copy of a study: report it as it stands
            return found
        found.append(dict(r))
    return found
