"""The tidy tables of an export: what each column means and how its rows come from the study.

Each ``*_table`` function takes a plain read-only sqlite3 connection (tuples, no row factory) and
an ``ExportContext`` and returns ``(description, columns, rows)`` with rows as dicts. These tables
are small (hundreds of rows); the per-tick samples are streamed separately (``samples.py``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from skingrip_cli.analysis.statistics import COUNTED_RULE, counted_attempts, is_rehearsal
from skingrip_cli.effectors import all_effectors
from skingrip_cli.effectors import find as find_effector
from skingrip_cli.export.writers import Column
from skingrip_cli.protocol import VIEWS
from skingrip_cli.rigs import RIGS
from skingrip_cli.study.attempts import ABORT_KINDS, abort_kind_of
from skingrip_cli.study.incidents import CATEGORIES, SEVERITIES
from skingrip_cli.study.incidents import SOURCES as INCIDENT_SOURCES
from skingrip_cli.study.incidents import STATUSES as INCIDENT_STATUSES
from skingrip_cli.study.records import DEVIATION_KINDS, NOTE_TARGETS, attempt_facts
from skingrip_cli.study.scores import PREFERRED_SOURCE_ORDER, PRIMARY_REVIEWER_SQL, SOURCE_LEVELS, all_scores_by_attempt, choose_by_view

MAX_ELECTRODES = 8
ATTEMPT_STATUSES = {
    "running": "the trial was in progress when the export was made",
    "completed": "the trial ran to its end",
    "aborted": "stopped by the safety supervisor or the operator (see abort_reason)",
    "interrupted": "the process died mid-trial (found by a later command)",
}
REHEARSAL_DESC = ("true for attempts run on the sim or emulated rig, or on the hardware rig with emulated devices (the "
                  "emulated bench, see emulated): rehearsal data, never study data")
EMULATED_DESC = ("hardware rig: what showed, when its rig was opened, that its devices were emulated (the emulated bench's "
                 "fleet directory, a pseudo-terminal port): a rehearsal; empty: real devices (or a sim/emulated rig)")


@dataclass
class EffectorInfo:
    key: str
    label: str
    profile: str
    n_electrodes: int
    rate_hz: float
    source: str  # where n_electrodes and rate_hz came from


@dataclass
class ExportContext:
    study_rig: str
    protocol_name: str
    protocol_sha256: str
    seed: int
    limbs: list[str]
    sections: int
    views: tuple[str, ...]
    items: list[tuple[str, str, str]]  # key, label, text
    scale_labels: list[str]
    reasons: list[tuple[str, str]]
    effectors: dict[str, EffectorInfo]
    participant_order: list[str]
    keys: set = field(default_factory=set)  # attempts counted in the analysis, filled by trials_table

    @property
    def likert_levels(self) -> dict:
        return {i + 1: label for i, label in enumerate(self.scale_labels)}

    def pid_rank(self, pid: str) -> int:
        try:
            return self.participant_order.index(pid)
        except ValueError:
            return len(self.participant_order)


def _default_electrodes(effector: str) -> int:
    """The registered tool's electrode count, else the most any tool has."""
    tool = find_effector(effector)
    return tool.n_electrodes if tool else MAX_ELECTRODES


def context_for(study) -> ExportContext:
    from skingrip_cli.profiles import load_profile

    p = study.protocol
    effectors = {}
    for key, eff in p.effectors.items():
        try:
            prof = load_profile(eff.profile)
            info = EffectorInfo(key, eff.label, eff.profile, prof.n_electrodes, float(prof.control.rate_hz),
                                f"profile {eff.profile!r}: electrodes, control.rate_hz")
        except Exception:  # a profile that cannot be loaded must not block an export of recorded data
            info = EffectorInfo(key, eff.label, eff.profile, _default_electrodes(key), 10.0,
                                f"profile {eff.profile!r} could not be loaded; defaults used")
        effectors[key] = info
    return ExportContext(
        study_rig=study.rig,
        protocol_name=p.name,
        protocol_sha256=study.protocol_sha256,
        seed=study.seed,
        limbs=list(p.limbs),
        sections=p.measurements.sections,
        views=VIEWS,
        items=[(i.key, i.label, i.text) for i in p.likert.items],
        scale_labels=list(p.likert.scale.labels),
        reasons=[(r.key, r.text) for r in p.preference.reasons],
        effectors=effectors,
        participant_order=p.participants.ids(),
    )


def _bool(v) -> bool:
    return bool(v)


# ---------------------------------------------------------------- participants


def participants_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("age_years", "number", "age", "years"),
        Column("sex", "string", "sex", levels={"female": "female", "male": "male", "other": "other", "undisclosed": "undisclosed"}),
        Column("weight_kg", "number", "body weight", "kg"),
        Column("height_cm", "number", "body height", "cm"),
        Column("enrolled_at", "string", "when the participant was enrolled (UTC, ISO 8601)"),
        Column("consent_date", "string", "date the participant gave informed consent (YYYY-MM-DD); empty if not recorded"),
        Column("consent_form", "string", "version of the consent form signed (the protocol's consent.form_version)"),
        Column("consent_recorded_by", "string", "the operator who recorded the consent"),
    ]
    cols += [
        Column("withdrawn", "boolean", "true if the participant withdrew (see withdrawals); their trials are not counted"),
        Column("withdrawn_at", "string", "when they withdrew (UTC, ISO 8601), else empty"),
        Column("withdrawal_reason", "string", "why they withdrew, else empty"),
    ]
    limb_start_end = {"arm": ("wrist", "shoulder"), "leg": ("ankle", "knee")}
    for limb in ctx.limbs:
        a, b = limb_start_end.get(limb, ("start", "end"))
        cols.append(Column(f"{limb}_length_cm", "number", f"{limb} length, {a} to {b}", "cm"))
        cols.append(Column(f"{limb}_diameter_mean_cm", "number", f"mean of the {ctx.sections} section diameters of the {limb}", "cm"))
        for i in range(1, ctx.sections + 1):
            cols.append(Column(f"{limb}_diameter_{i}_cm", "number", f"{limb} diameter of section {i} of {ctx.sections} (1 = {a})", "cm"))
    limbs: dict[str, dict] = {}
    for pid, limb, length, diam in conn.execute("SELECT participant, limb, length_cm, diameters_cm FROM limb_measurements"):
        d = json.loads(diam)
        e = limbs.setdefault(pid, {})
        e[f"{limb}_length_cm"] = length
        e[f"{limb}_diameter_mean_cm"] = sum(d) / len(d) if d else None
        for i, v in enumerate(d, 1):
            e[f"{limb}_diameter_{i}_cm"] = v
    gone = {pid: (at, reason) for pid, at, reason in conn.execute("SELECT participant, withdrawn_at, reason FROM withdrawals")}
    rows = []
    for pid, age, sex, w, h, at, c_date, c_form, c_op in conn.execute(
            "SELECT id, age_years, sex, weight_kg, height_cm, enrolled_at, consent_date, consent_form, consent_operator FROM participants"):
        w_at, w_reason = gone.get(pid, (None, None))
        rows.append({"participant": pid, "age_years": age, "sex": sex, "weight_kg": w, "height_cm": h, "enrolled_at": at,
                     "consent_date": c_date, "consent_form": c_form, "consent_recorded_by": c_op,
                     "withdrawn": pid in gone, "withdrawn_at": w_at, "withdrawal_reason": w_reason} | limbs.get(pid, {}))
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"]))
    return "Enrolled participants (pseudonyms only) with demographics and limb measurements.", cols, rows


# ---------------------------------------------------------------- trials


def trials_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "position of the trial in the participant's planned order (1-based)"),
        Column("attempt", "integer", "attempt number of this slot (an aborted or repeated trial is a new attempt)"),
        Column("effector", "string", "end effector", levels={k: e.label for k, e in ctx.effectors.items()}),
        Column("limb", "string", "limb bathed", levels={k: k for k in ctx.limbs}),
        Column("repetition", "integer", "repetition of this effector and limb (1-based); pairs the effectors in the paired tests"),
        Column("block", "integer", "effector block of the participant's order (1-based)"),
        Column("trajectories", "string",
               "planned trajectories, space separated (#1 start to end, #2 back at beta +60 deg, #3 at beta -60 deg)"),
        Column("rig", "string", "rig the attempt ran on", levels={n: b.description for n, b in RIGS.items()}),
        Column("rehearsal", "boolean", REHEARSAL_DESC),
        Column("emulated", "string", EMULATED_DESC),
        Column("status", "string", "attempt outcome", levels=ATTEMPT_STATUSES),
        Column("abort_reason", "string", "why the attempt was stopped (aborted/interrupted), else empty"),
        Column("abort_kind", "string", "what kind of stop it was (aborted/interrupted), else empty", levels=ABORT_KINDS),
        Column("participant_withdrawn", "boolean", "true if the participant later withdrew: the attempt is kept but not counted"),
        Column("started_at", "string", "start of the attempt (UTC, ISO 8601)"),
        Column("operator", "string", "who ran the trial (the study's operator: --operator, $SKINGRIP_OPERATOR or asked)"),
        Column("ended_at", "string", "end of the attempt (UTC, ISO 8601); empty while running"),
        Column("duration_s", "number", "duration of the attempt", "s"),
        Column("n_samples", "integer", "number of recorded control ticks (rows of the samples file)"),
        Column("calibration_version", "integer", "version of the participant's calibration for this effector used by the attempt"),
        Column("registration_version", "integer",
               "version of the limb's registration (where the limb lay for the robot) the attempt used; empty if none"),
        Column("thresholds", "string",
               "capacitance thresholds used (JSON: s1 = C_th^{s1} of electrodes 1-6, s2 = C_th^{s2}, s3 = C_th^{s3}; r = C_th^r of "
               "electrodes 1-6)", "1 (normalized capacitance)"),
    ]
    rule = ("per view, the first source that scored it of " + ", ".join(PREFERRED_SOURCE_ORDER)
            + " (reviewed and imported: the primary reviewer's, the first who reviewed in this study)")
    for v in ctx.views:
        cols.append(Column(f"cleaning_{v}", "number",
                           f"share of shaving cream removed in the {v} camera view, (A_b - A_a) / A_b * 100, "
                           f"from cleaning_{v}_source", "%"))
        cols.append(Column(f"cleaning_{v}_source", "string", f"source of cleaning_{v}: {rule}", levels=SOURCE_LEVELS))
    cols += [
        Column("cleaning_mean", "number",
               "mean of the three views' cleaning %; empty unless every view was scored (see cleaning_complete)", "%"),
        Column("cleaning_complete", "boolean",
               "true if every camera view has a cleaning % (an incomplete trial is left out of the all-views figures and listed "
               "as outstanding)"),
        Column("cleaning_source", "string",
               "the sources of the cleaning_* values, space separated, in order of preference (one word when every view came from "
               "the same source)"),
        Column("cleaning_sources_available", "string", "every source that scored this attempt, space separated (see cleaning_scores)"),
        Column("counted", "boolean",
               "true if the attempt enters the summary statistics: " + COUNTED_RULE
               + " (in a hardware study only hardware attempts; never a withdrawn participant's)"),
        Column("counted_why", "string", "why this attempt counts (empty if it does not)",
               levels={"operator's choice": "the operator chose it (see deviations, kind counted_attempt)",
                       "first completed with answers": "the slot's first completed attempt with Likert answers",
                       "first completed": "the slot's first completed attempt (none has answers)"}),
        Column("answered", "boolean", "true if the attempt has at least one Likert answer (not a skip)"),
    ]
    nsamples = dict(conn.execute("SELECT attempt_id, COUNT(*) FROM samples GROUP BY attempt_id").fetchall())
    scores = all_scores_by_attempt(conn)
    facts = {(f["participant"], f["slot"], f["attempt"]): f for f in attempt_facts(conn)}
    rows = []
    withdrawn = {r[0] for r in conn.execute("SELECT participant FROM withdrawals")}
    for (aid, pid, slot, att, eff, limb, rep, block, traj, rig, status, reason, kind, start, end, dur, cal_v, thr, reg_v,
         ran_by, emulated) in conn.execute(
        """SELECT a.id, a.participant, a.slot, a.attempt, s.effector, s.limb, s.repetition, s.block, s.trajectories,
                  a.rig, a.status, a.abort_reason, a.abort_kind, a.started_at, a.ended_at, a.duration_s, c.version, c.thresholds, r.version,
                  a.operator, a.emulated
           FROM attempts a JOIN schedule s ON s.participant = a.participant AND s.slot = a.slot
           LEFT JOIN calibrations c ON c.id = a.calibration_id
           LEFT JOIN registrations r ON r.id = a.registration_id"""
    ):
        by_source = scores.get((pid, slot, att), {})
        chosen = choose_by_view(by_source, ctx.views)
        used = {src for src, _ in chosen.values()}
        row = {
            "attempt_id": aid, "participant": pid, "slot": slot, "attempt": att, "effector": eff, "limb": limb,
            "repetition": rep, "block": block, "trajectories": " ".join(str(t) for t in json.loads(traj)),
            "rig": rig, "rehearsal": is_rehearsal(rig, emulated), "emulated": emulated, "status": status, "abort_reason": reason,
            "abort_kind": abort_kind_of(status, kind, reason), "participant_withdrawn": pid in withdrawn, "started_at": start,
            "ended_at": end, "duration_s": dur, "n_samples": nsamples.get(aid, 0), "calibration_version": cal_v,
            "registration_version": reg_v, "thresholds": thr,
            "cleaning_source": " ".join(x for x in PREFERRED_SOURCE_ORDER if x in used) or None,
            "cleaning_sources_available": " ".join(x for x in PREFERRED_SOURCE_ORDER if by_source.get(x)) or None,
            "answered": facts[(pid, slot, att)]["answered"], "chosen": facts[(pid, slot, att)]["chosen"],
            "operator": ran_by,
        }
        vals = []
        for v in ctx.views:
            src, pct = chosen.get(v, (None, None))
            row[f"cleaning_{v}"], row[f"cleaning_{v}_source"] = pct, src
            if pct is not None:
                vals.append(pct)
        complete = len(vals) == len(ctx.views)
        row["cleaning_mean"] = sum(vals) / len(vals) if complete else None
        row["cleaning_complete"] = complete
        rows.append(row)
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r["slot"], r["attempt"]))
    why = counted_attempts(rows, ctx.study_rig)
    ctx.keys = set(why)
    for r in rows:
        r["counted_why"] = why.get((r["participant"], r["slot"], r["attempt"]))
        r["counted"] = r["counted_why"] is not None
    return "One row per trial attempt, with its outcome, thresholds and cleaning % per camera view.", cols, rows


# ---------------------------------------------------------------- likert


def likert_table(conn, ctx: ExportContext):
    item_levels = {k: f"{label}: {text!r}" for k, label, text in ctx.items}
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "slot of the trial answered about"),
        Column("attempt", "integer", "attempt of the slot answered about"),
        Column("effector", "string", "end effector of that trial", levels={k: e.label for k, e in ctx.effectors.items()}),
        Column("limb", "string", "limb of that trial"),
        Column("repetition", "integer", "repetition of that effector and limb (pairs the effectors)"),
        Column("item", "string", "Likert item", levels=item_levels),
        Column("response", "integer", f"answer on the {len(ctx.scale_labels)}-point scale; empty when skipped", levels=ctx.likert_levels),
        Column("skipped", "boolean", "true when the participant skipped the item (response is then empty)"),
        Column("answered_at", "string", "when the answer was given (UTC, ISO 8601)"),
        Column("operator", "string", "who recorded the answer (the study's operator: --operator, $SKINGRIP_OPERATOR or asked)"),
        Column("attempt_status", "string", "outcome of the attempt answered about", levels=ATTEMPT_STATUSES),
        Column("rig", "string", "rig of the attempt answered about"),
        Column("rehearsal", "boolean", REHEARSAL_DESC),
        Column("counted", "boolean", "true if the answer's attempt enters the summary statistics (see trials.counted)"),
    ]
    order = {k: i for i, (k, _, _) in enumerate(ctx.items)}
    rows = []
    for pid, slot, att, item, resp, skipped, at, who, eff, limb, rep, status, rig, emulated in conn.execute(
        """SELECT l.participant, l.slot, l.attempt, l.item, l.response, l.skipped, l.answered_at, l.operator,
                  s.effector, s.limb, s.repetition, a.status, a.rig, a.emulated
           FROM likert l JOIN schedule s ON s.participant = l.participant AND s.slot = l.slot
           LEFT JOIN attempts a ON a.participant = l.participant AND a.slot = l.slot AND a.attempt = l.attempt"""
    ):
        rows.append({
            "participant": pid, "slot": slot, "attempt": att, "effector": eff, "limb": limb, "repetition": rep,
            "item": item, "response": None if skipped else resp, "skipped": bool(skipped), "answered_at": at, "operator": who,
            "attempt_status": status, "rig": rig, "rehearsal": is_rehearsal(rig, emulated),
            "counted": (pid, slot, att) in ctx.keys,
        })
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r["slot"], r["attempt"],
                             order.get(r["item"], 99), r["item"]))
    return "Likert answers after each trial, long format: one row per (attempt, item).", cols, rows


# ---------------------------------------------------------------- preferences


def preferences_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("preferred", "string", "the end effector the participant preferred; empty if they named none",
               levels={k: e.label for k, e in ctx.effectors.items()}),
    ]
    for key, text in ctx.reasons:
        cols.append(Column(f"reason_{key}", "integer", f"1 if the participant chose the reason {text!r}, else 0",
                           levels={0: "not chosen", 1: "chosen"}))
    cols += [
        Column("free_text", "string", "the participant's own reason, if any"),
        Column("answered_at", "string", "when the questionnaire was answered (UTC, ISO 8601)"),
        Column("operator", "string", "who recorded the answers (the study's operator: --operator, $SKINGRIP_OPERATOR or asked)"),
    ]
    rows = []
    for pid, pref, reasons, text, at, who in conn.execute("SELECT participant, preferred, reasons, free_text, answered_at, operator "
                                                          "FROM preferences"):
        chosen = set(json.loads(reasons))
        row = {"participant": pid, "preferred": pref, "free_text": text, "answered_at": at, "operator": who}
        for key, _ in ctx.reasons:
            row[f"reason_{key}"] = 1 if key in chosen else 0
        rows.append(row)
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"]))
    return "The final preference questionnaire: preferred effector, one 0/1 column per listed reason, free text.", cols, rows


# ---------------------------------------------------------------- calibrations


def threshold_keys() -> list[tuple[str, int | None, str]]:
    """(key, electrodes or None for a single number, label) of every registered tool's
    calibration thresholds, each key once, the shipped tools' first."""
    out: dict[str, tuple[str, int | None, str]] = {}
    for tool in all_effectors():
        for t in tool.threshold_keys:
            out.setdefault(t.key, (t.key, len(t.electrodes) if len(t.electrodes) > 1 else None, t.label))
    return list(out.values())


def calibrations_table(conn, ctx: ExportContext):
    cols = [
        Column("calibration_id", "integer", "calibration ID (trials refer to it through calibration_version)"),
        Column("participant", "string", "pseudonymous participant ID"),
        Column("effector", "string", "end effector calibrated"),
        Column("version", "integer", "version of this participant's calibration for the effector (1-based)"),
        Column("created_at", "string", "when it was made (UTC, ISO 8601)"),
        Column("rig", "string", "rig it was made on"),
        Column("rehearsal", "boolean", REHEARSAL_DESC),
        Column("emulated", "string", EMULATED_DESC + "; from the registration its rig used"),
        Column("method", "string", "who reported comfortable full contact",
               levels={"auto": "the simulated participant", "operator": "the participant, through the operator"}),
        Column("limb", "string",
               "the limb it was taken on (empty: a study from before limbs were recorded, the protocol's first measured limb)"),
        Column("operator", "string", "who calibrated (the study's operator: --operator, $SKINGRIP_OPERATOR or asked)"),
    ]
    for what, desc in (("c_min", "C_min, raw reading without contact"), ("c_max", "C_max, raw reading at comfortable full contact"),
                       ("noise", "noise (SD) of the raw reading")):
        for i in range(1, MAX_ELECTRODES + 1):
            cols.append(Column(f"{what}_{i}", "number", f"{desc}, electrode {i} (empty beyond the effector's electrodes)", "counts"))
    keys = threshold_keys()
    for key, n, desc in keys:
        if n:
            for i in range(1, n + 1):
                cols.append(Column(f"threshold_{key}_{i}", "number", f"{desc} {i}", "1 (normalized capacitance)"))
        else:
            cols.append(Column(f"threshold_{key}", "number", desc, "1 (normalized capacitance)"))
    cols += [Column("thresholds_json", "string", "the thresholds exactly as stored (JSON)"), Column("note", "string", "operator note")]
    rows = []
    for cid, pid, eff, ver, at, rig, method, cmin, cmax, noise, thr, note, limb, who, emulated in conn.execute(
        "SELECT id, participant, effector, version, created_at, rig, method, c_min, c_max, noise, thresholds, note, limb, operator,"
        " emulated FROM calibrations"
    ):
        row = {"calibration_id": cid, "participant": pid, "effector": eff, "version": ver, "created_at": at, "rig": rig,
               "rehearsal": is_rehearsal(rig, emulated), "emulated": emulated, "method": method, "limb": limb, "operator": who,
               "thresholds_json": thr, "note": note}
        for what, text in (("c_min", cmin), ("c_max", cmax), ("noise", noise)):
            for i, v in enumerate(json.loads(text)[:MAX_ELECTRODES], 1):
                row[f"{what}_{i}"] = v
        t = json.loads(thr) if thr else {}
        for key, n, _ in keys:
            v = t.get(key)
            if n and isinstance(v, list):
                for i, x in enumerate(v[:n], 1):
                    row[f"threshold_{key}_{i}"] = x
            elif not n and isinstance(v, (int, float)):
                row[f"threshold_{key}"] = v
        rows.append(row)
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r["effector"], r["version"]))
    return "Capacitance calibrations per participant and effector: C_min, C_max, noise per electrode and thresholds.", cols, rows


# ---------------------------------------------------------------- events


def events_table(conn, ctx: ExportContext):
    cols = [
        Column("event_id", "integer", "event ID, in the order recorded"),
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "slot of the attempt the event belongs to (empty for events outside a trial)"),
        Column("attempt", "integer", "attempt the event belongs to (empty outside a trial)"),
        Column("at", "string", "when (UTC, ISO 8601)"),
        Column("t_s", "number", "trial time of the event", "s"),
        Column("kind", "string", "event kind (phase change, safety stop, operator abort, ...)"),
        Column("detail", "string", "details (often JSON)"),
        Column("rig", "string", "rig of the attempt (empty outside a trial)"),
        Column("rehearsal", "boolean", REHEARSAL_DESC + " (false outside a trial)"),
    ]
    rows = []
    for eid, pid, slot, att, at, t_s, kind, detail, rig, emulated in conn.execute(
        """SELECT e.id, COALESCE(e.participant, a.participant), a.slot, a.attempt, e.at, e.t_s, e.kind, e.detail, a.rig, a.emulated
           FROM events e LEFT JOIN attempts a ON a.id = e.attempt_id ORDER BY e.id"""
    ):
        rows.append({"event_id": eid, "participant": pid, "slot": slot, "attempt": att, "at": at, "t_s": t_s, "kind": kind,
                     "detail": detail, "rig": rig, "rehearsal": is_rehearsal(rig, emulated)})
    return "Everything that happened during the study, in order (phase changes, safety stops, aborts).", cols, rows


# ---------------------------------------------------------------- cleaning scores


def cleaning_scores_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "slot"),
        Column("attempt", "integer", "attempt"),
        Column("effector", "string", "end effector"),
        Column("limb", "string", "limb"),
        Column("repetition", "integer", "repetition"),
        Column("view", "string", "camera view", levels={v: f"{v} camera" for v in ctx.views}),
        Column("source", "string", "where the areas came from", levels=SOURCE_LEVELS),
        Column("reviewer", "string", "who reviewed or imported the masks (reviewed and imported scores), else empty"),
        Column("area_before", "number", "A_b: area of shaving cream before the trial",
               "pixels of the mask for mask-based sources; typed: the operator's labelling units (the same for before and after)"),
        Column("area_after", "number", "A_a: area of shaving cream after the trial", "as area_before"),
        Column("mask_before", "string",
               "the before mask the score came from, relative to the export (masks/...); empty for typed and simulator scores"),
        Column("mask_after", "string", "the after mask the score came from (masks/...)"),
        Column("percent", "number", "(A_b - A_a) / A_b * 100", "%"),
        Column("scored_at", "string", "when it was scored (UTC, ISO 8601)"),
        Column("operator", "string", "who recorded the score (the study's operator: --operator, $SKINGRIP_OPERATOR or asked)"),
        Column("rig", "string", "rig of the attempt scored"),
        Column("rehearsal", "boolean", REHEARSAL_DESC),
        Column("counted", "boolean", "true if the attempt enters the summary statistics (see trials.counted)"),
    ]
    order = {v: i for i, v in enumerate(ctx.views)}
    rows = []
    for pid, slot, att, view, src, who, ab, aa, pct, at, op, eff, limb, rep, rig, mb, ma, emulated in conn.execute(
        """SELECT c.participant, c.slot, c.attempt, c.view, c.source, c.reviewer, c.area_before, c.area_after, c.percent,
                  c.scored_at, c.operator,
                  s.effector, s.limb, s.repetition, a.rig, mb.path, ma.path, a.emulated
           FROM cleaning_scores c JOIN schedule s ON s.participant = c.participant AND s.slot = c.slot
           LEFT JOIN attempts a ON a.participant = c.participant AND a.slot = c.slot AND a.attempt = c.attempt
           LEFT JOIN masks mb ON mb.id = c.mask_before LEFT JOIN masks ma ON ma.id = c.mask_after"""
    ):
        rows.append({"participant": pid, "slot": slot, "attempt": att, "effector": eff, "limb": limb, "repetition": rep, "view": view,
                     "source": src, "reviewer": who or None, "area_before": ab, "area_after": aa, "mask_before": mb, "mask_after": ma,
                     "percent": pct, "scored_at": at, "operator": op, "rig": rig, "rehearsal": is_rehearsal(rig, emulated),
                     "counted": (pid, slot, att) in ctx.keys})
    rank = {x: i for i, x in enumerate(PREFERRED_SOURCE_ORDER)}
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r["slot"], r["attempt"], rank.get(r["source"], 9),
                             r["reviewer"] or "", order.get(r["view"], 9)))
    return "Every cleaning score, long format, labelled by source and reviewer (sources kept apart).", cols, rows


def registrations_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonym"),
        Column("limb", "string", "limb registered", levels={k: k for k in ctx.limbs}),
        Column("version", "integer", "version of this participant's registration of the limb (1-based); trials name the one they used"),
        Column("created_at", "string", "when it was registered (UTC, ISO 8601)"),
        Column("rig", "string", "rig it was registered on", levels={n: b.description for n, b in RIGS.items()}),
        Column("rehearsal", "boolean", REHEARSAL_DESC.replace("attempts", "registrations")),
        Column("emulated", "string", EMULATED_DESC),
        Column("base_x_m", "number", "base position (from the wheels) with the tool over the limb's start", "m"),
        Column("lift_m", "number", "lift height with the tool's face on the limb's top line at its start", "m"),
        Column("arm_m", "number", "arm extension there", "m"),
        Column("radius_m", "number", "measured radius at the limb's start (first section's diameter / 2)", "m"),
        Column("direction_rad", "number", "the limb's angle from the base's direction of travel (one-point registration: 0)", "rad"),
        Column("error_mm", "number",
               "sim and emulated rigs: distance of the registration from the simulated limb's true start; empty on hardware", "mm"),
        Column("error_deg", "number", "sim and emulated rigs: direction error against the simulated limb", "deg"),
        Column("note", "string", "operator's note"),
    ]
    rows = [dict(zip(("participant", "limb", "version", "created_at", "rig", "base_x_m", "lift_m", "arm_m", "radius_m",
                      "direction_rad", "error_mm", "error_deg", "note", "emulated"), r))
            for r in conn.execute("SELECT participant, limb, version, created_at, rig, base_x_m, lift_m, arm_m, radius_m,"
                                  " direction_rad, error_mm, error_deg, note, emulated FROM registrations")]
    for r in rows:
        r["rehearsal"] = is_rehearsal(r["rig"], r["emulated"])
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r["limb"], r["version"]))
    return "Limb registrations: where each limb lay for the robot, per version.", cols, rows


# ---------------------------------------------------------------- images and masks


MASK_LEVELS = {
    "automatic": "the automatic cream mask computed at capture",
    "reviewed": "corrected and saved on the review page (skingrip label)",
    "imported": "labelled elsewhere (labelme, COCO) and imported",
    "truth": "the simulator's own true cream mask (rehearsal; checks the automatic one)",
}


def images_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "slot of the trial"),
        Column("attempt", "integer", "attempt of the slot"),
        Column("limb", "string", "the limb of the slot (a reference is of that limb, for every slot on it)",
               levels={k: k for k in ctx.limbs}),
        Column("view", "string", "camera view", levels={v: f"{v} camera" for v in ctx.views}),
        Column("when", "string", "taken before the trial (cream on), after it (tool backed away), or the reference "
               "(the bare limb before its first cream; attempt 0 of the slot it was taken for, no mask)",
               levels={"before": "before", "after": "after", "reference": "reference (bare limb)"}),
        Column("take", "integer", "1, then 2... for each retake of the same view"),
        Column("current", "boolean", "true for the newest take of its view and phase: the one scored"),
        Column("image", "string", "the image file, relative to the export (images/...), lossless PNG"),
        Column("sha256", "string", "sha256 of the image file"),
        Column("width", "integer", "image width", "px"),
        Column("height", "integer", "image height", "px"),
        Column("captured_at", "string", "when it was taken (UTC, ISO 8601)"),
        Column("rig", "string", "rig it was taken on", levels={n: b.description for n, b in RIGS.items()}),
        Column("camera_source", "string", "the camera it came from (what OpenCV opened; sim:VIEW on the sim rig)"),
        Column("camera_settings", "string",
               "JSON: the settings asked for (automatic exposure, white balance and focus off) and what the camera reported"),
        Column("mask", "string",
               "the cream mask used for this image (masks/..., PNG 0/255): the primary reviewer's reviewed, else imported, else automatic"),
        Column("mask_source", "string", "where that mask came from", levels={k: v for k, v in MASK_LEVELS.items() if k != "truth"}),
        Column("mask_version", "integer", "version of that mask among the image's masks (see masks)"),
        Column("mask_reviewer", "string", "who reviewed or imported it; empty for automatic"),
        Column("cream_px", "integer", "area of cream in that mask", "px"),
        Column("rehearsal", "boolean", REHEARSAL_DESC),
    ]
    primary = conn.execute(f"SELECT {PRIMARY_REVIEWER_SQL}").fetchone()[0]
    masks: dict[int, list] = {}
    for r in conn.execute("SELECT image_id, source, reviewer, version, path, cream_px FROM masks ORDER BY version"):
        masks.setdefault(r[0], []).append(r)
    rank = {"reviewed": 0, "imported": 1, "automatic": 2}
    rows = []
    for (iid, pid, slot, limb, att, view, phase, take, path, sha, w, h, at, rig, src, settings, newest, emulated) in conn.execute(
        """SELECT i.id, i.participant, i.slot, s.limb, i.attempt, i.view, i.phase, i.take, i.path, i.sha256, i.width, i.height,
                  i.captured_at, i.rig, i.camera_source, i.camera_settings,
                  i.take = (SELECT MAX(take) FROM images j WHERE j.participant=i.participant AND j.slot=i.slot
                            AND j.attempt=i.attempt AND j.view=i.view AND j.phase=i.phase), a.emulated
           FROM images i LEFT JOIN attempts a ON a.participant = i.participant AND a.slot = i.slot AND a.attempt = i.attempt
           LEFT JOIN schedule s ON s.participant = i.participant AND s.slot = i.slot"""
    ):
        usable = [m for m in masks.get(iid, []) if m[1] == "automatic" or (m[1] in ("reviewed", "imported") and m[2] == primary)]
        best = min(usable, key=lambda m: (rank[m[1]], -m[3])) if usable else None
        rows.append({"participant": pid, "slot": slot, "limb": limb, "attempt": att, "view": view, "when": phase, "take": take,
                     "current": bool(newest), "image": path, "sha256": sha, "width": w, "height": h, "captured_at": at,
                     "rig": rig, "camera_source": src, "camera_settings": settings,
                     "mask": best[4] if best else None, "mask_source": best[1] if best else None,
                     "mask_version": best[3] if best else None, "mask_reviewer": best[2] if best else None,
                     "cream_px": best[5] if best else None, "rehearsal": is_rehearsal(rig, emulated)})
    order = {v: i for i, v in enumerate(ctx.views)}
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r["slot"], r["attempt"], order.get(r["view"], 9),
                             ("reference", "before", "after").index(r["when"]), r["take"]))
    return "Every camera image with the cream mask its scores use; files under images/ and masks/.", cols, rows


def masks_table(conn, ctx: ExportContext):
    cols = [
        Column("image", "string", "the image the mask belongs to (images/...)"),
        Column("version", "integer", "version among the image's masks (1, 2...; a correction is a new version, never an overwrite)"),
        Column("source", "string", "where the mask came from", levels=MASK_LEVELS),
        Column("reviewer", "string", "who reviewed or imported it; empty for automatic and truth"),
        Column("mask", "string", "the mask file, relative to the export (masks/..., PNG 0/255)"),
        Column("sha256", "string", "sha256 of the mask file"),
        Column("cream_px", "integer", "area of cream in the mask", "px"),
        Column("limb_px", "integer", "area of the limb found (automatic and truth masks)", "px"),
        Column("based_on", "string", "the mask a review corrected (masks/...), else empty"),
        Column("created_at", "string", "when it was made (UTC, ISO 8601)"),
        Column("confidence", "number", "automatic masks: how far the segmentation trusts it (0-1; below 0.5 its view waits "
                                       "for a reviewed mask); empty for other sources and masks made before it was kept"),
        Column("doubts", "string", "automatic masks: why not trusted, JSON list (empty list: none)"),
    ]
    names = ("image", "version", "source", "reviewer", "mask", "sha256", "cream_px", "limb_px", "based_on", "created_at",
             "confidence", "doubts")
    rows = [dict(zip(names, r))
            for r in conn.execute("SELECT i.path, m.version, m.source, m.reviewer, m.path, m.sha256, m.cream_px, m.limb_px, b.path,"
                                  " m.created_at, m.confidence, m.doubts FROM masks m JOIN images i ON i.id = m.image_id"
                                  " LEFT JOIN masks b ON b.id = m.based_on ORDER BY i.path, m.version")]
    return "Every cream mask of every image, all versions and sources.", cols, rows


# ---------------------------------------------------------------- withdrawals, incidents


def withdrawals_table(conn, ctx: ExportContext):
    cols = [
        Column("participant", "string", "pseudonymous participant ID"),
        Column("withdrawn_at", "string", "when they withdrew (UTC, ISO 8601)"),
        Column("reason", "string", "why"),
        Column("operator", "string", "who recorded the withdrawal"),
        Column("slots_completed", "integer", "slots completed before the withdrawal"),
        Column("slots_cancelled", "integer", "slots of the schedule cancelled by the withdrawal (the allocation is kept)"),
        Column("data_deleted", "boolean", "true if every record and file of the participant was deleted (this row is the tombstone)"),
        Column("rows_deleted", "string", "JSON: rows deleted per table and files deleted; empty when the data was kept"),
        Column("data_deleted_at", "string", "when the data was deleted (at the withdrawal or later; UTC, ISO 8601)"),
        Column("data_deleted_by", "string", "operator who deleted it"),
        Column("deletion_reason", "string", "why it was deleted"),
    ]
    names = ("participant", "withdrawn_at", "reason", "operator", "slots_completed", "slots_cancelled", "data_deleted", "rows_deleted",
             "data_deleted_at", "data_deleted_by", "deletion_reason")
    rows = [dict(zip(names, r)) | {"data_deleted": bool(r[6])} for r in conn.execute(
        "SELECT participant, withdrawn_at, reason, operator, slots_completed, slots_cancelled, data_deleted, deleted,"
        " data_deleted_at, data_deleted_by, deletion_reason FROM withdrawals")]
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"]))
    return "Participants who withdrew: when, why, by whom, and whether their data was deleted.", cols, rows


def incidents_table(conn, ctx: ExportContext):
    cols = [
        Column("incident_id", "integer", "incident number (skingrip incident list)"),
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "slot it happened in, else empty"),
        Column("attempt", "integer", "attempt of that slot, else empty"),
        Column("status", "string", "draft, recorded or dismissed", levels=INCIDENT_STATUSES),
        Column("severity", "string", "how serious (recorded incidents)", levels={s: s for s in SEVERITIES}),
        Column("category", "string", "what kind (recorded incidents)", levels=CATEGORIES),
        Column("description", "string", "what happened (a safety stop's draft starts with the stop's reason)"),
        Column("source", "string", "how it was opened", levels=INCIDENT_SOURCES),
        Column("opened_at", "string", "when it was opened (UTC, ISO 8601)"),
        Column("opened_by", "string", "operator who opened it (the trial's operator for a safety stop)"),
        Column("closed_at", "string", "when the draft was completed or dismissed (UTC, ISO 8601)"),
        Column("closed_by", "string", "operator who completed or dismissed it"),
        Column("dismiss_reason", "string", "why a draft was dismissed"),
    ]
    names = ("incident_id", "participant", "slot", "attempt", "status", "severity", "category", "description", "source",
             "opened_at", "opened_by", "closed_at", "closed_by", "dismiss_reason")
    rows = [dict(zip(names, r)) for r in conn.execute(
        "SELECT id, participant, slot, attempt, status, severity, category, description, source, opened_at, opened_by,"
        " closed_at, closed_by, dismiss_reason FROM incidents ORDER BY id")]
    return "Incidents and adverse events, with the drafts opened by safety stops.", cols, rows


def allocation_rows(conn) -> list[dict]:
    """Each participant's effector order (the schedule's blocks) and how many slots are cancelled:
    the allocation the flow figure counts (every allocated ID, enrolled or not)."""
    blocks: dict[str, dict[int, str]] = {}
    slots: dict[str, int] = {}
    cancelled: dict[str, int] = {}
    for pid, block, eff, gone in conn.execute("SELECT participant, block, effector, cancelled_at FROM schedule ORDER BY participant, slot"):
        blocks.setdefault(pid, {}).setdefault(block, eff)
        slots[pid] = slots.get(pid, 0) + 1
        cancelled[pid] = cancelled.get(pid, 0) + (gone is not None)
    return [{"participant": pid, "effector_order": [b[k] for k in sorted(b)], "slots": slots[pid], "slots_cancelled": cancelled[pid]}
            for pid, b in blocks.items()]


# ---------------------------------------------------------------- records: amendments, deviations, notes


AMENDED_TARGETS = {
    "participants": "demographics (key empty)",
    "limb_measurements": "a limb's length or diameters (key: the limb)",
    "likert": "a Likert answer (key: the item)",
    "preferences": "the final preference (key empty)",
    "cleaning_scores": "a typed cleaning score (key: the view)",
}


def _record_table(conn, ctx: ExportContext, table: str, description: str, cols: list[Column]):
    """A record table exported as stored: the first column is the row's ``id``, the others
    carry their stored names; rows in participant order, then in the order recorded."""
    names = [c.name for c in cols]
    rows = [dict(zip(names, r)) for r in conn.execute(f"SELECT id, {', '.join(names[1:])} FROM {table}")]
    rows.sort(key=lambda r: (ctx.pid_rank(r["participant"]), r["participant"], r[names[0]]))
    return description, cols, rows


def amendments_table(conn, ctx: ExportContext):
    return _record_table(conn, ctx, "amendments",
                         "Every correction of a recorded value: old, new, who, when and why (the tables hold the current values).", [
        Column("amendment_id", "integer", "amendment ID, in the order made"),
        Column("participant", "string", "pseudonymous participant ID"),
        Column("target", "string", "the table whose value was amended (its current value is in that table)", levels=AMENDED_TARGETS),
        Column("slot", "integer", "slot (Likert answers and scores), else empty"),
        Column("attempt", "integer", "attempt (Likert answers and scores), else empty"),
        Column("key", "string",
               "which row of the participant: the limb, the Likert item or the view; empty for demographics and the preference"),
        Column("field", "string", "the column amended"),
        Column("old_value", "string", "the value before the amendment (JSON; null: none)"),
        Column("new_value", "string", "the value after it (JSON)"),
        Column("reason", "string", "why it was amended"),
        Column("operator", "string", "who amended it"),
        Column("amended_at", "string", "when (UTC, ISO 8601)"),
    ])


def deviations_table(conn, ctx: ExportContext):
    return _record_table(conn, ctx, "deviations", "Protocol deviations, each with the operator's reason.", [
        Column("deviation_id", "integer", "deviation ID, in the order recorded"),
        Column("participant", "string", "pseudonymous participant ID"),
        Column("kind", "string", "what deviated from the protocol", levels=DEVIATION_KINDS),
        Column("slot", "integer", "slot concerned, else empty"),
        Column("attempt", "integer", "attempt concerned (the new attempt of a repeat; the attempt chosen to count), else empty"),
        Column("detail", "string", "what happened"),
        Column("reason", "string", "the operator's reason"),
        Column("operator", "string", "who recorded it"),
        Column("recorded_at", "string", "when (UTC, ISO 8601)"),
    ])


def notes_table(conn, ctx: ExportContext):
    return _record_table(conn, ctx, "notes", "The operator's notes about participants, trials, questionnaires and scores.", [
        Column("note_id", "integer", "note ID, in the order written"),
        Column("participant", "string", "pseudonymous participant ID"),
        Column("slot", "integer", "slot the note is about, else empty"),
        Column("attempt", "integer", "attempt the note is about, else empty"),
        Column("attached_to", "string", "what the note was written with", levels={k: k for k in NOTE_TARGETS}),
        Column("text", "string", "the note"),
        Column("operator", "string", "who wrote it"),
        Column("created_at", "string", "when (UTC, ISO 8601)"),
    ])


TABLES = [
    ("participants", participants_table),
    ("trials", trials_table),
    ("likert", likert_table),
    ("preferences", preferences_table),
    ("calibrations", calibrations_table),
    ("registrations", registrations_table),
    ("events", events_table),
    ("cleaning_scores", cleaning_scores_table),
    ("images", images_table),
    ("masks", masks_table),
    ("withdrawals", withdrawals_table),
    ("incidents", incidents_table),
    ("amendments", amendments_table),
    ("deviations", deviations_table),
    ("notes", notes_table),
]
"""In this order: ``trials`` fills ``ctx.keys`` that ``likert`` uses."""
