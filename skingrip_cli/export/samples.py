"""Per-attempt samples: ``samples/<participant>/<participant>_slot-<N>_attempt-<K>_samples.csv``
(or .parquet) with a JSON sidecar giving ``SamplingFrequency``, units per column and the
protocol hash. Only the columns that apply to the effector are written: raw_1..raw_N and
norm_1..norm_N for its N electrodes, and the tendon-motor columns only for a tool with motors
(its effector record's ``sample_columns``).

CSV rows go straight from the sqlite cursor to the csv writer (no per-cell Python work)."""

from __future__ import annotations

from pathlib import Path

from skingrip_cli.effectors import find as find_effector
from skingrip_cli.export.tables import ExportContext
from skingrip_cli.export.writers import Column, stream_csv, table_sidecar, write_json, write_parquet

MOTOR_UNITS = "motor units (4096 per turn; Dynamixel Present/Goal Position)"


OPTIONAL_COLUMNS = {c.name: c for c in (
    Column("theta_left", "number", "theta of the left tendon motor, controller state of eq. 1", "rad"),
    Column("theta_right", "number", "theta of the right tendon motor, controller state of eq. 1", "rad"),
    Column("motor_goal_left", "integer", "goal position sent to the left motor", MOTOR_UNITS),
    Column("motor_goal_right", "integer", "goal position sent to the right motor", MOTOR_UNITS),
    Column("motor_present_left", "integer", "present position of the left motor", MOTOR_UNITS),
    Column("motor_present_right", "integer", "present position of the right motor", MOTOR_UNITS),
    Column("motor_current_left_ma", "number", "present current of the left motor", "mA"),
    Column("motor_current_right_ma", "number", "present current of the right motor", "mA"),
)}
"""The sample columns only some tools fill (their record's ``sample_columns``)."""


def _filled(effector: str) -> tuple[str, ...]:
    tool = find_effector(effector)
    return tool.sample_columns if tool else ()  # a tool this version does not know: the columns every tool fills


def sample_columns(effector: str, n_electrodes: int) -> list[Column]:
    cols = [
        Column("tick", "integer", "control tick, from 0"),
        Column("t_s", "number", "trial time", "s"),
        Column("trajectory", "integer", "trajectory being run (#1, #2, #3)"),
        Column("phase", "string", "controller phase",
               levels={"approach": "Approach", "closure": "Closure (SkinGrip)", "cleaning": "Cleaning"}),
    ]
    for i in range(1, n_electrodes + 1):
        cols.append(Column(f"raw_{i}", "number", f"raw capacitance of electrode {i}", "counts (CapacitiveSensor / touchRead units)"))
    for i in range(1, n_electrodes + 1):
        cols.append(Column(f"norm_{i}", "number", f"C_norm of electrode {i}: (mean of the last samples - C_min) / (C_max - C_min)",
                           "1 (normalized)"))
    cols += [OPTIONAL_COLUMNS[name] for name in _filled(effector)]
    cols += [
        Column("y_m", "number", "tool position along the limb from its start (wrist/ankle)", "m"),
        Column("z_m", "number", "tool height along the approach axis above the limb surface", "m"),
        Column("x_m", "number", "lateral tool position", "m"),
        Column("alpha_rad", "number", "yaw alpha", "rad"),
        Column("gamma_rad", "number", "roll gamma", "rad"),
        Column("beta_rad", "number", "rotation beta around the limb", "rad"),
    ]
    return cols


def samples_relpath(pid: str, slot: int, attempt: int, ext: str) -> str:
    return f"samples/{pid}/{pid}_slot-{slot}_attempt-{attempt}_samples.{ext}"


def write_attempt_samples(conn, out: Path, ctx: ExportContext, trial: dict, fmt: str) -> str | None:
    """Write one attempt's samples and sidecar; returns the data file's path relative to ``out``,
    or None when the attempt recorded no sample."""
    if not trial.get("n_samples"):
        return None
    eff = ctx.effectors.get(trial["effector"])
    n_el = eff.n_electrodes if eff else 8
    cols = sample_columns(trial["effector"], n_el)
    names = [c.name for c in cols]
    rel = samples_relpath(trial["participant"], trial["slot"], trial["attempt"], fmt)
    path = out / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    cur = conn.execute(f"SELECT {', '.join(names)} FROM samples WHERE attempt_id=? ORDER BY tick", (trial["attempt_id"],))
    if fmt == "csv":
        stream_csv(path, names, cur)
    else:
        write_parquet(path, cols, cur.fetchall())
    sidecar = table_sidecar(
        f"Per-tick samples of {trial['participant']} slot {trial['slot']} attempt {trial['attempt']} "
        f"({trial['effector']}, {trial['limb']}, repetition {trial['repetition']}).",
        cols,
        {
            "SamplingFrequency": eff.rate_hz if eff else 10.0,
            "SamplingFrequencyUnits": "Hz",
            "SamplingFrequencySource": eff.source if eff else "default",
            "StartTime": 0.0,
            "Participant": trial["participant"],
            "Slot": trial["slot"],
            "Attempt": trial["attempt"],
            "Effector": trial["effector"],
            "EffectorProfile": eff.profile if eff else None,
            "ElectrodeCount": n_el,
            "Limb": trial["limb"],
            "Repetition": trial["repetition"],
            "Rig": trial["rig"],
            "Rehearsal": trial["rehearsal"],
            "Emulated": trial["emulated"],
            "Status": trial["status"],
            "AbortReason": trial["abort_reason"],
            "StartedAt": trial["started_at"],
            "RowCount": trial["n_samples"],
            "ProtocolName": ctx.protocol_name,
            "ProtocolSHA256": ctx.protocol_sha256,
        },
    )
    write_json(path.with_name(path.name.rsplit(".", 1)[0] + ".json"), sidecar)
    return rel
