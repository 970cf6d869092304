"""Benchmark: ``skingrip export --no-plots`` against a plain sqlite3 -> CSV dump of the same rows.

A fake 12-participant study (the paper's 8 slots each, a few aborted/repeated attempts: about
100 attempts, 600 ticks per completed attempt) is built once; then the two commands run as
fresh processes, interleaved, ``--runs`` times each, and the medians are compared.

    .venv/bin/python benchmarks/bench_export.py [--runs 5] [--ticks 600]

The plain dump writes every table (``SELECT *``) and all samples (one file, ``SELECT * FROM
samples``) with the csv module: the floor for getting the same rows out as CSV. The export does
more (joins, per-attempt files with only the effector's columns, JSON sidecars, and the summary
statistics with scipy), so the goal is a ratio of at most 5.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from unattended import name_the_operator  # noqa: E402

PLAIN_DUMP = r"""
import csv, sqlite3, sys
db, out = sys.argv[1], sys.argv[2]
conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")]
for t in tables:
    cur = conn.execute(f"SELECT * FROM {t}")
    with open(f"{out}/{t}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([d[0] for d in cur.description])
        w.writerows(cur)
"""


def timed(cmd) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def compare(study_root: Path, runs: int = 5, work: Path | None = None) -> dict:
    """``skingrip export --no-plots`` of ``study_root`` against the plain dump, as fresh processes,
    interleaved (the order alternates each run); medians in seconds and their ratio."""
    base = Path(tempfile.mkdtemp(prefix="skingrip-bench-out-", dir=work))
    skingrip = [sys.executable, "-m", "skingrip_cli", "--study", str(study_root), "export", "--no-plots", "--out"]
    dump = [sys.executable, "-c", PLAIN_DUMP, str(Path(study_root) / "study.sqlite")]
    ex_times, dump_times = [], []
    try:
        for i in range(runs):
            for which in ((0, 1) if i % 2 == 0 else (1, 0)):  # interleaved, alternating order
                out = base / f"out-{i}-{which}"
                if which == 0:
                    ex_times.append(timed(skingrip + [str(out)]))
                else:
                    out.mkdir()
                    dump_times.append(timed(dump + [str(out)]))
                shutil.rmtree(out, ignore_errors=True)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    me, md = statistics.median(ex_times), statistics.median(dump_times)
    return {"export_s": me, "plain_dump_s": md, "export_ratio": me / md, "export_runs_s": ex_times, "plain_dump_runs_s": dump_times}


def study_rows(study_root: Path) -> tuple[int, int]:
    """(attempts, sample rows) of a study."""
    import sqlite3

    conn = sqlite3.connect(f"file:{Path(study_root) / 'study.sqlite'}?mode=ro", uri=True)
    try:
        return (conn.execute("SELECT COUNT(*) FROM attempts").fetchone()[0], conn.execute("SELECT COUNT(*) FROM samples").fetchone()[0])
    finally:
        conn.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=600)
    args = ap.parse_args()
    name_the_operator()

    from helpers_fakestudy import make_fake_study

    base = Path(tempfile.mkdtemp(prefix="skingrip-bench-"))
    try:
        t = time.perf_counter()
        fake = make_fake_study(base / "study", ticks=args.ticks)
        n_attempts, n_samples = study_rows(fake.root)
        print(f"fake study: {n_attempts} attempts, {n_samples} sample rows (built in {time.perf_counter() - t:.1f} s)")
        res = compare(fake.root, args.runs, base)
        me, md, ratio = res["export_s"], res["plain_dump_s"], res["export_ratio"]
        print(f"skingrip export --no-plots: median {me:.3f} s  (runs: {', '.join(f'{x:.3f}' for x in res['export_runs_s'])})")
        print(f"plain sqlite3 CSV dump:     median {md:.3f} s  (runs: {', '.join(f'{x:.3f}' for x in res['plain_dump_runs_s'])})")
        print(f"ratio export / plain dump: {ratio:.2f} (goal <= 5): {'OK' if ratio <= 5 else 'over the goal'}")
    finally:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
