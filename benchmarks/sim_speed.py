"""How many times faster than real time whole simulated trials run in --fast mode.

Runs every slot of a number of simulated participants on the sim rig (calibration excluded) and
prints simulated trial seconds per wall second, overall and per effector (and per CPU second of
this process, which other work on a shared machine disturbs less). ``--json`` prints one object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from skingrip_cli.calibration.service import calibrate_auto
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.sim.participant import enroll_simulated
from skingrip_cli.study.study import init_study
from skingrip_cli.trial.runner import run_trial


def measure(participants: int, seed: int = 20250) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        loaded = load_protocol(protocol_path("skingrip-study"))
        study = init_study(Path(tmp) / "s", loaded, seed=seed)
        sim = {"skingrip": 0.0, "baseline": 0.0}
        wall = {"skingrip": 0.0, "baseline": 0.0}
        cpu = 0.0
        with study:
            for k in range(1, participants + 1):
                pid = f"P{k:02d}"
                enroll_simulated(study, pid)
                for e in ("skingrip", "baseline"):
                    calibrate_auto(study, pid, e)
                for _ in range(8):
                    c0, t0 = time.process_time(), time.perf_counter()
                    r = run_trial(study, pid, realtime=False)
                    wall[r.effector] += time.perf_counter() - t0
                    cpu += time.process_time() - c0
                    sim[r.effector] += r.duration_s
    total_sim, total_wall = sum(sim.values()), sum(wall.values())
    return {
        "participants": participants,
        "trials": participants * 8,
        "simulated_s": round(total_sim, 1),
        "wall_s": round(total_wall, 3),
        "sim_realtime_factor": round(total_sim / total_wall, 1),
        "cpu_s": round(cpu, 3),
        "sim_cpu_factor": round(total_sim / cpu, 1),  # per CPU second: what a busy machine takes away less
        "skingrip_realtime_factor": round(sim["skingrip"] / wall["skingrip"], 1),
        "baseline_realtime_factor": round(sim["baseline"] / wall["baseline"], 1),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = measure(args.participants)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>26}: {v}")
