"""How many times faster than real time the whole simulated protocol runs in --fast mode.

Runs every slot of a number of simulated participants on the sim rig, participants in parallel
processes (:mod:`skingrip_cli.usecases.parallel_sim`, one per core unless ``--workers``), and prints
simulated trial seconds per wall second: ``sim_realtime_factor`` over the wall time from handing
the participants to a warm pool until the last one is back (their calibrations included),
``trials_realtime_factor`` over the longest worker's time in trials alone. Also per CPU second
of trials (what other work on a shared machine disturbs less) and per effector. ``--json``
prints one object.
"""

from __future__ import annotations

import argparse
import json
import time

from unattended import name_the_operator

from skingrip_cli.usecases.parallel_sim import default_workers, process_pool, simulate_protocol


def _started(_: int) -> None:
    time.sleep(0.2)  # long enough that every worker of the pool takes one


def measure(participants: int, seed: int = 20250, workers: int | None = None) -> dict:
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.resources import protocol_path

    workers = workers or default_workers()
    pids = load_protocol(protocol_path("skingrip-study")).protocol.participants.ids()[:participants]
    with process_pool(workers) as pool:
        list(pool.map(_started, range(workers)))  # every worker spawned and the simulator imported
        t0 = time.perf_counter()
        runs = simulate_protocol("skingrip-study", seed, pids, pool)
        wall = time.perf_counter() - t0
    trials = [t for r in runs for t in r.trials]
    sim = {e: sum(t.duration_s for t in trials if t.effector == e) for e in ("skingrip", "baseline")}
    twall = {e: sum(t.wall_s for t in trials if t.effector == e) for e in ("skingrip", "baseline")}
    per_worker = sum(t.wall_s for t in trials) / workers  # trials' wall time each worker carried, on average
    total_sim, cpu = sum(sim.values()), sum(t.cpu_s for t in trials)
    return {
        "participants": participants,
        "workers": workers,
        "trials": len(trials),
        "simulated_s": round(total_sim, 1),
        "wall_s": round(wall, 3),
        "sim_realtime_factor": round(total_sim / wall, 1),
        "trials_realtime_factor": round(total_sim / per_worker, 1),
        "cpu_s": round(cpu, 3),
        "sim_cpu_factor": round(total_sim / cpu, 1),  # per CPU second of one process
        "skingrip_realtime_factor": round(sim["skingrip"] / twall["skingrip"], 1),  # one process's view
        "baseline_realtime_factor": round(sim["baseline"] / twall["baseline"], 1),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--participants", type=int, default=12)
    ap.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    name_the_operator()
    res = measure(args.participants, workers=args.workers)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>26}: {v}")
