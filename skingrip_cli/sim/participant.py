"""The simulated participant answering the study's questionnaires (``--auto``, the demo)."""

from __future__ import annotations

from skingrip_cli.sim import answers
from skingrip_cli.sim.setup import participant_index, sim_seed
from skingrip_cli.study import questionnaire as Q


def answer_likert(study, pid: str, slot: int, attempt: int, effector: str, cleaning: dict | None) -> dict:
    """Record the simulated participant's answers to the post-trial Likert items."""
    spec = Q.likert_spec(study)
    mean_clean = sum(cleaning.values()) / len(cleaning) if cleaning else None
    values = answers.likert_answers([i.key for i in spec.items], effector, mean_clean, spec.points,
                                    sim_seed(study.seed, participant_index(study, pid), 2, slot, attempt))
    return Q.record_answers(study, pid, slot, [values[i.key] for i in spec.items], attempt=attempt)


def answer_preference(study, pid: str):
    """Record the simulated participant's final preference from their own Likert answers."""
    rows = study.conn.execute(
        "SELECT s.effector, AVG(l.response) AS m FROM likert l JOIN schedule s ON s.participant=l.participant AND s.slot=l.slot"
        " WHERE l.participant=? AND l.skipped=0 GROUP BY s.effector", (pid,)
    ).fetchall()
    means = {r["effector"]: r["m"] for r in rows} or {next(iter(study.protocol.effectors)): 0.0}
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
