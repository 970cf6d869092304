"""A realistic fake study for the results tests: created with ``init_study`` + ``enroll`` and
filled by inserting rows with SQL, as the trial runner would (schema.py).

12 participants x 8 slots of the paper's protocol, with
* calibrations (one per participant and effector; a second SkinGrip version for P04),
* one completed attempt per slot, plus: P02 slot 3 aborted then completed, P05 slot 6
  interrupted then completed, P09 slot 1 aborted then completed, P11 slot 8 completed twice
  (a repeated trial: the first, answered, counts),
* per-tick samples with phases (approach, closure for the SkinGrip, cleaning) and trajectories,
  raw_1..raw_N / norm_1..norm_N for the effector's N electrodes, motor columns for the SkinGrip,
* events (trial start, phase changes, end / safety stop),
* simulator cleaning scores for every attempt and view; operator scores for all of P01's
  attempts and for the top view only of P06 slot 1,
* Likert answers after every attempt (also after the aborted ones, with very different values,
  so that counting them would show), two skipped items among the counted ones,
* the final preferences of all participants.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skingrip_cli import resources
from skingrip_cli.protocol import load_protocol
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import participants as P
from skingrip_cli.study.status import schedule_rows
from skingrip_cli.study.store import now
from skingrip_cli.study.study import init_study, open_study

SAMPLE_COLS = (
    ["attempt_id", "tick", "t_s", "trajectory", "phase"]
    + [f"raw_{i}" for i in range(1, 9)]
    + [f"norm_{i}" for i in range(1, 9)]
    + ["theta_left", "theta_right", "motor_goal_left", "motor_goal_right", "motor_present_left", "motor_present_right",
       "motor_current_left_ma", "motor_current_right_ma", "y_m", "z_m", "x_m", "alpha_rad", "gamma_rad", "beta_rad"]
)
N_EL = {"skingrip": 8, "baseline": 6}
# Mean cleaning % the fake study aims at (like the paper's Fig. 5a).
CLEAN = {
    ("skingrip", "arm"): {"top": 92, "side": 89, "bottom": 85},
    ("skingrip", "leg"): {"top": 86, "side": 81, "bottom": 77},
    ("baseline", "arm"): {"top": 88, "side": 63, "bottom": 39},
    ("baseline", "leg"): {"top": 82, "side": 50, "bottom": 35},
}
LIKERT_MEAN = {"skingrip": {"safety": 6.7, "comfort": 6.6, "cleaning_area": 6.0, "reasonable_time": 5.6},
               "baseline": {"safety": 5.8, "comfort": 5.7, "cleaning_area": 3.2, "reasonable_time": 5.9}}
EXTRA = {("P02", 3): ["aborted", "completed"], ("P05", 6): ["interrupted", "completed"],
         ("P09", 1): ["aborted", "completed"], ("P11", 8): ["completed", "completed"]}
SKIPS = {("P03", 2, "comfort"), ("P07", 5, "reasonable_time")}
OPERATOR_ALL = {"P01"}
OPERATOR_TOP_ONLY = {("P06", 1)}


@dataclass
class FakeStudy:
    root: Path
    rig: str
    ticks: int
    attempts: list[dict] = field(default_factory=list)  # every attempt inserted
    rehearsal_slots: set = field(default_factory=set)


def _norm_curve(rng, n, eff, n_el, phase_idx):
    """Normalized capacitance rising during approach/closure, levelling off at full contact."""
    t = np.arange(n)
    rise_end = max(phase_idx[-1], 2)
    base = 1.0 / (1.0 + np.exp(-(t - rise_end * 0.6) / max(rise_end * 0.12, 1.0)))
    out = np.empty((n, n_el))
    for e in range(n_el):
        level = rng.uniform(0.75, 0.98)
        drift = 0.03 * np.sin(t / 37.0 + e)
        out[:, e] = np.clip(base * level + drift + rng.normal(0, 0.02, n), -0.05, 1.1)
    return out


def _samples(rng, attempt_id, eff, n, trajectories, rate_hz=10.0):
    n_el = N_EL[eff]
    approach = max(n // 10, 2)
    closure = max(n // 10, 2) if eff == "skingrip" else 0
    phases = ["approach"] * approach + ["closure"] * closure + ["cleaning"] * (n - approach - closure)
    phases = phases[:n]
    cleaning_ticks = n - approach - closure
    traj = [trajectories[0]] * (approach + closure) + [
        trajectories[min(int(k * len(trajectories) / max(cleaning_ticks, 1)), len(trajectories) - 1)] for k in range(cleaning_ticks)
    ]
    norm = _norm_curve(rng, n, eff, n_el, [approach + closure])
    cmin = rng.uniform(180, 260, n_el)
    cmax = cmin + rng.uniform(300, 600, n_el)
    raw = cmin + norm * (cmax - cmin) + rng.normal(0, 3, (n, n_el))
    rows = []
    for i in range(n):
        r = [attempt_id, i, round(i / rate_hz, 3), traj[i], phases[i]]
        r += [float(raw[i, e]) if e < n_el else None for e in range(8)]
        r += [float(norm[i, e]) if e < n_el else None for e in range(8)]
        if eff == "skingrip":
            th = min(i / max(approach + closure, 1), 1.0) * 4.0
            r += [th, th, 2048 + int(th * 651.9), 2048 - int(th * 651.9), 2048 + int(th * 640), 2048 - int(th * 640),
                  120.0 + 30 * th, 118.0 + 30 * th]
        else:
            r += [None] * 8
        y = 0.004 * max(i - approach - closure, 0)
        r += [y, max(0.05 - 0.003 * i, 0.0), 0.0, 0.0, 0.01 * np.sin(i / 20), 0.0]
        rows.append(tuple(r))
    return rows, cmin, cmax


def _likert_value(rng, eff, item, limb):
    m = LIKERT_MEAN[eff][item] - (0.3 if limb == "leg" and eff == "baseline" else 0.0)
    return int(np.clip(np.rint(rng.normal(m, 0.8)), 1, 7))


def make_fake_study(root, *, rig: str = "sim", ticks: int = 120, seed: int = 11, n_participants: int = 12,
                    rehearsal_slots: set | None = None, preferences: bool = True, likert: bool = True,
                    scores: bool = True, slots_run: int | None = None) -> FakeStudy:
    """Build the fake study at ``root`` (see module doc). ``rehearsal_slots`` (hardware studies):
    (participant, slot) that get one more, *latest*, completed attempt on the sim rig with very
    different answers and scores — it must be left out of the statistics."""
    loaded = load_protocol(resources.protocol_path("skingrip-study"))
    study = init_study(root, loaded, rig=rig, seed=seed)
    fake = FakeStudy(Path(root), rig, ticks, rehearsal_slots=set(rehearsal_slots or ()))
    rng = np.random.default_rng(seed)
    with study:
        ids = study.protocol.participants.ids()[:n_participants]
        for index, pid in enumerate(ids, 1):
            sp = simulated_participant(pid, index, seed)
            demo = P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm)
            P.enroll(study, pid, demo,
                     [P.validate_limb(study, limb, sp.limbs[limb][0], list(sp.limbs[limb][1])) for limb in ("arm", "leg")])
        conn = study.conn
        with conn:
            conn.execute("BEGIN")
            _fill(conn, study, fake, rng, ids, preferences, likert, scores, slots_run)
    return fake


def _fill(conn, study, fake, rng, ids, preferences, likert=True, scores=True, slots_run=None):
    limbs = {pid: P.limb_measurements(study, pid) for pid in ids}
    cal_ids = {}
    for pid in ids:
        for eff in ("skingrip", "baseline"):
            versions = (1, 2) if (pid == "P04" and eff == "skingrip") else (1,)
            for v in versions:
                n = N_EL[eff]
                th = {"s1": [round(float(x), 3) for x in rng.uniform(0.6, 0.9, 6)], "s2": 0.7, "s3": 0.68} if eff == "skingrip" \
                    else {"r": [round(float(x), 3) for x in rng.uniform(0.5, 0.8, 6)]}
                cur = conn.execute(
                    "INSERT INTO calibrations (participant, effector, version, created_at, rig, method, c_min, c_max, noise, "
                    "thresholds, note) "
                    "VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                    (pid, eff, v, now(), fake.rig if fake.rig != "hardware" else "hardware", "auto" if fake.rig == "sim" else "operator",
                     json.dumps([200.0 + i for i in range(n)]), json.dumps([700.0 + i for i in range(n)]), json.dumps([2.5] * n),
                     json.dumps(th), None),
                )
                cal_ids[(pid, eff)] = cur.lastrowid
    sample_rows = []
    for pid in ids:
        for row in schedule_rows(study, pid):
            slot, eff, limb = row["slot"], row["effector"], row["limb"]
            if slots_run is not None and slot > slots_run:
                continue
            statuses = list(EXTRA.get((pid, slot), ["completed"]))
            rigs = [fake.rig] * len(statuses)
            if (pid, slot) in fake.rehearsal_slots:
                statuses.append("completed")
                rigs.append("sim")
            for k, (status, rig) in enumerate(zip(statuses, rigs), 1):
                n = fake.ticks if status == "completed" else max(fake.ticks * 2 // 5, 5)
                reason = {"aborted": "tight_contact: electrode 3 above 1.05 for 1.6 s",
                          "interrupted": "process died (pid 4242)"}.get(status)
                cur = conn.execute(
                    "INSERT INTO attempts (participant, slot, attempt, rig, status, abort_reason, started_at, ended_at, duration_s, "
                    "calibration_id, pid, hostname) "
                    "VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                    (pid, slot, k, rig, status, reason, now(), now(), n / 10.0, cal_ids[(pid, eff)], 4242, "bench"),
                )
                aid = cur.lastrowid
                rehearsal_extra = rig == "sim" and fake.rig == "hardware"
                fake.attempts.append({"participant": pid, "slot": slot, "attempt": k, "status": status, "rig": rig,
                                      "effector": eff, "limb": limb, "repetition": row["repetition"], "ticks": n, "id": aid})
                rows, _, _ = _samples(rng, aid, eff, n, row["trajectories"])
                sample_rows.extend(rows)
                conn.execute("INSERT INTO events (attempt_id, participant, at, t_s, kind, detail) VALUES (?,?,?,?,?,?)",
                             (aid, pid, now(), 0.0, "trial_start", json.dumps({"rig": rig})))
                conn.execute("INSERT INTO events (attempt_id, participant, at, t_s, kind, detail) VALUES (?,?,?,?,?,?)",
                             (aid, pid, now(), n / 20.0, "phase", json.dumps({"phase": "cleaning"})))
                conn.execute("INSERT INTO events (attempt_id, participant, at, t_s, kind, detail) VALUES (?,?,?,?,?,?)",
                             (aid, pid, now(), n / 10.0, "safety_stop" if status == "aborted" else "trial_end", reason))
                # cleaning scores
                diam = float(np.mean(limbs[pid][limb].diameters_cm))
                for view, mean in (CLEAN[(eff, limb)].items() if scores else ()):
                    pct = mean - (0 if eff == "skingrip" else 6.0 * (diam - (7.8 if limb == "arm" else 10.0)))
                    pct = float(np.clip(pct + rng.normal(0, 4), 0, 100))
                    if status != "completed":
                        pct *= 0.4
                    if rehearsal_extra:
                        pct = 5.0
                    before = float(rng.uniform(900, 1500))
                    after = before * (1 - pct / 100)
                    conn.execute("INSERT INTO cleaning_scores (participant, slot, attempt, view, source, area_before, area_after, percent,"
                                 " scored_at) VALUES (?,?,?,?,?,?,?,?,?)",
                                 (pid, slot, k, view, "simulator", before, after, (before - after) / before * 100, now()))
                    if ((pid in fake_operator_all() or ((pid, slot) in OPERATOR_TOP_ONLY and view == "top"))
                            and status == "completed" and not rehearsal_extra):
                        ob = float(rng.uniform(900, 1500))
                        op = float(np.clip(pct + rng.normal(0, 3), 0, 100))
                        oa = ob * (1 - op / 100)
                        conn.execute("INSERT INTO cleaning_scores (participant, slot, attempt, view, source, area_before, area_after,"
                                     " percent, scored_at) VALUES (?,?,?,?,?,?,?,?,?)",
                                     (pid, slot, k, view, "typed", ob, oa, (ob - oa) / ob * 100, now()))
                # Likert
                for item in (("safety", "comfort", "cleaning_area", "reasonable_time") if likert else ()):
                    if status != "completed" or rehearsal_extra:
                        value = 1 if eff == "skingrip" else 7  # would flip the results if counted
                    else:
                        value = _likert_value(rng, eff, item, limb)
                    skipped = (pid, slot, item) in SKIPS and status == "completed" and k == len(statuses)
                    conn.execute("INSERT INTO likert (participant, slot, attempt, item, response, skipped, answered_at)"
                                 " VALUES (?,?,?,?,?,?,?)",
                                 (pid, slot, k, item, None if skipped else value, 1 if skipped else 0, now()))
    conn.executemany(f"INSERT INTO samples ({', '.join(SAMPLE_COLS)}) VALUES ({', '.join('?' * len(SAMPLE_COLS))})", sample_rows)
    if preferences:
        for i, pid in enumerate(ids):
            reasons = ["larger_area"] + (["more_comfortable"] if i < 7 else []) + (["safer"] if i % 2 == 0 and i < 10 else [])
            conn.execute("INSERT INTO preferences (participant, preferred, reasons, free_text, answered_at) VALUES (?,?,?,?,?)",
                         (pid, "skingrip", json.dumps(reasons), "the fingers hugged my arm" if pid == "P03" else None, now()))


def fake_operator_all():
    return OPERATOR_ALL


def open_fake(fake: FakeStudy):
    return open_study(fake.root)


_SHARED: dict = {}


def shared_export(plots: bool = True):
    """One fake sim study (12 x 8 slots, 120 ticks per completed attempt) and its CSV export,
    built once per test process and shared by the test modules (read only!).
    Returns (fake, export_dir)."""
    import atexit
    import shutil
    import tempfile

    from skingrip_cli.export import export_study

    if plots not in _SHARED:
        base = Path(tempfile.mkdtemp(prefix="skingrip-shared-"))
        atexit.register(shutil.rmtree, base, True)
        fake = make_fake_study(base / "study", ticks=120)
        with open_study(fake.root) as s:
            export_study(s, base / "export", "csv", plots)
        _SHARED[plots] = (fake, base / "export")
    return _SHARED[plots]


def read_csv(path) -> list[dict]:
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))
