"""The simulated participant answering the study's questionnaires (``--auto``, the demo)."""

from __future__ import annotations

from skingrip_cli.sim import answers
from skingrip_cli.sim.setup import participant_index, sim_seed
from skingrip_cli.study import questionnaire as Q


def experience(study, pid: str, slot: int, attempt: int, cleaning: dict | None) -> answers.Experience:
    """What the participant lived through in the attempt, from its recorded samples."""
    row = study.conn.execute(
        "SELECT a.duration_s AS d, COUNT(s.tick) AS n, SUM(s.phase != 'cleaning') AS still,"
        " AVG(CASE WHEN s.phase = 'cleaning' THEN max(s.norm_1, s.norm_2, s.norm_3, s.norm_4, s.norm_5, s.norm_6)"
        " - (s.norm_1 + s.norm_2 + s.norm_3 + s.norm_4 + s.norm_5 + s.norm_6) / 6.0 END) AS peak"
        " FROM attempts a LEFT JOIN samples s ON s.attempt_id = a.id WHERE a.participant=? AND a.slot=? AND a.attempt=?",
        (pid, slot, attempt),
    ).fetchone()
    duration = row["d"] or 0.0
    wait = duration * (row["still"] or 0) / row["n"] if row["n"] else 0.0
    worst = min(cleaning.values()) / 100.0 if cleaning else None
    return answers.Experience(duration, wait, row["peak"] or 0.0, worst)


def answer_likert(study, pid: str, slot: int, attempt: int, effector: str, cleaning: dict | None) -> dict:
    """Record the simulated participant's answers to the post-trial Likert items, from what the
    attempt did to them (``effector`` is kept for the callers; the answers do not read it)."""
    spec = Q.likert_spec(study)
    values = answers.likert_answers([i.key for i in spec.items], experience(study, pid, slot, attempt, cleaning), spec.points,
                                    sim_seed(study.seed, participant_index(study, pid), 2, slot, attempt))
    return Q.record_answers(study, pid, slot, [values[i.key] for i in spec.items], attempt=attempt)


def answer_preference(study, pid: str):
    """Record the simulated participant's final preference from their own Likert answers."""
    rows = study.conn.execute(
        "SELECT s.effector, l.item, AVG(l.response) AS m FROM likert l JOIN schedule s ON s.participant=l.participant AND s.slot=l.slot"
        " WHERE l.participant=? AND l.skipped=0 GROUP BY s.effector, l.item ORDER BY s.effector, l.item", (pid,)
    ).fetchall()
    means: dict = {}
    for r in rows:
        means.setdefault(r["effector"], {})[r["item"]] = r["m"]
    means = means or {next(iter(study.protocol.effectors)): {}}
    spec = Q.preference_spec(study)
    preferred, reasons, text = answers.preference([k for k, _ in spec.reasons], means,
                                                  sim_seed(study.seed, participant_index(study, pid), 4))
    return Q.record_preference(study, pid, preferred, reasons, text)


def enroll_simulated(study, pid: str, seed: int | None = None):
    """Enroll ``pid`` as a simulated participant with plausible measurements (the cohort of
    :mod:`skingrip_cli.sim.population`), deterministic for (seed, participant number)."""
    from skingrip_cli.sim.population import simulated_participant
    from skingrip_cli.study import participants as P

    p = study.protocol
    sp = simulated_participant(pid, participant_index(study, pid), study.seed if seed is None else seed, p.measurements.sections)
    import datetime

    from skingrip_cli.study.participants import check_consent

    limbs = [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in p.limbs]
    consent = check_consent(study, datetime.date.today().isoformat())  # the simulated participant consents on the day
    P.enroll(study, pid, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm), limbs, consent)
    return limbs
