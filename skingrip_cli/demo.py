"""``skingrip demo``: a whole simulated study, unattended, on the sim rig.

A generator of progress messages, so the library never prints; the CLI renders them.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from skingrip_cli import resources
from skingrip_cli.errors import UsageError
from skingrip_cli.protocol import load_protocol
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import participants as P
from skingrip_cli.study.status import study_status
from skingrip_cli.study.study import init_study


def run_demo(out: Path | None = None, participants: int | None = None, protocol: str = "skingrip-study", seed: int | None = None):
    loaded = load_protocol(resources.protocol_path(protocol))
    ids = loaded.protocol.participants.ids()
    n = len(ids) if participants is None else participants
    if not 1 <= n <= len(ids):
        raise UsageError(f"--participants must be between 1 and {len(ids)} for this protocol")
    if out is None:
        out = Path.cwd() / f"skingrip-demo-{datetime.now():%Y%m%d-%H%M%S}"
    if seed is None:
        seed = loaded.protocol.randomization.seed or 0
    study = init_study(out, loaded, rig="sim", seed=seed)
    yield f"Created study [bold]{out}[/] on the sim rig (protocol {loaded.protocol.name!r}, seed {seed})."
    with study:
        for index, pid in enumerate(ids[:n], start=1):
            sp = simulated_participant(pid, index, seed, loaded.protocol.measurements.sections)
            demographics = P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm)
            limbs = [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in loaded.protocol.limbs]
            P.enroll(study, pid, demographics, limbs)
        yield f"Enrolled {n} simulated participants with measured arms and legs."
        yield study_status(study)
