"""The simulated protocol, participant by participant, in parallel processes (issue 16).

Each participant runs in a scratch study of its own (``Study.scratch``: no audit log, samples
written in batches; the same protocol and seed, so the same
schedule, sensors and limbs as in a study of all of them: every random draw is keyed by the study
seed and the participant's number), enrolled, calibrated and through all of its slots on the sim
rig. A worker returns plain records; :func:`simulate_protocol` gives them in participant order,
the same whether one process ran them or several (``spawn``-safe: workers import what they need).
"""

from __future__ import annotations

import importlib
import os
import tempfile
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path


@dataclass(frozen=True)
class TrialRun:
    slot: int
    effector: str
    limb: str
    status: str
    duration_s: float  # simulated trial time
    wall_s: float
    cpu_s: float
    cleaning: dict  # view -> %, the simulator's own grid


@dataclass(frozen=True)
class ParticipantRun:
    pid: str
    limbs: dict  # limb -> (length_cm, diameters_cm)
    trials: tuple[TrialRun, ...]


def simulate_participant(protocol: str, seed: int, pid: str) -> ParticipantRun:
    """``pid``'s whole block on the sim rig in a throw-away study (calibrations, then every slot)."""
    from skingrip_cli import resources
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.study.study import init_study
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.simulated_participant import enroll_simulated
    from skingrip_cli.usecases.trial import run_trial

    loaded = load_protocol(resources.protocol_path(protocol))
    p = loaded.protocol
    trials = []
    with tempfile.TemporaryDirectory(prefix="skingrip-sim-") as tmp:
        study = init_study(Path(tmp) / "study", loaded, rig="sim", seed=seed, scratch=True)
        with study:
            limbs = {m.limb: (m.length_cm, tuple(m.diameters_cm)) for m in enroll_simulated(study, pid)}
            for effector in p.effectors:
                calibrate_auto(study, pid, effector)
            for _ in range(len(p.effectors) * len(p.limbs) * p.repetitions):
                c0, t0 = time.process_time(), time.perf_counter()
                r = run_trial(study, pid, realtime=False)
                trials.append(TrialRun(r.slot, r.effector, r.limb, r.status, r.duration_s, time.perf_counter() - t0,
                                       time.process_time() - c0, dict(r.cleaning)))
    return ParticipantRun(pid, limbs, tuple(trials))


def default_workers() -> int:
    """One worker per core this process may use."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``spawn``ed workers with the simulator imported."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_import_sim)


SIM_MODULES = ("numpy.random", "skingrip_cli.usecases.calibration", "skingrip_cli.usecases.trial",
               "skingrip_cli.usecases.study_rig", "skingrip_cli.rig.stretch", "skingrip_cli.sim.setup",
               "skingrip_cli.usecases.simulated_participant", "skingrip_cli.sim.population",
               "skingrip_cli.effectors.skingrip", "skingrip_cli.effectors.baseline", "skingrip_cli.usecases.capture",
               "skingrip_cli.study.devices", "skingrip_cli.study.records", "skingrip_cli.study.registrations")
"""What a simulated participant's run imports (most of it inside the functions that use it)."""


def _import_sim() -> None:
    for name in SIM_MODULES:
        importlib.import_module(name)


def simulate_protocol(protocol: str, seed: int, pids: list[str], executor: Executor | None = None) -> list[ParticipantRun]:
    """Every participant of ``pids`` through the protocol, in ``pids``' order; in ``executor``'s
    processes if given, else one after the other in this one."""
    if executor is None:
        return [simulate_participant(protocol, seed, pid) for pid in pids]
    return list(executor.map(simulate_participant, [protocol] * len(pids), [seed] * len(pids), pids))
