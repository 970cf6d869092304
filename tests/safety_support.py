"""Shared set-up for the safety tests: small pilot studies with simulated participants, the real
CLI in process and as a subprocess, and a read-only view of a study's database."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study
from skingrip_cli.usecases.calibration import calibrate_auto

SEED = 7


#: In the pilot study with seed 7, P01 starts with the SkinGrip (slot 1), P02 with the baseline.
FIRST = {"skingrip": "P01", "baseline": "P02"}


def make_study(root: Path, rig: str = "sim", protocol: str = "pilot", seed: int = SEED, calibrate: bool = True,
               pids: tuple[str, ...] = ("P01",)) -> Path:
    """A study with ``pids`` enrolled (arm and leg measured) and, unless told otherwise, calibrated
    for both effectors. Returns its directory (the connection is closed)."""
    study = init_study(root, load_protocol(protocol_path(protocol)), rig=rig, seed=seed)
    try:
        for pid in pids:
            sp = simulated_participant(pid, study.protocol.participants.ids().index(pid) + 1, seed)
            P.enroll(study, pid, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
                     [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
            if calibrate:
                for effector in ("skingrip", "baseline"):
                    calibrate_auto(study, pid, effector)
    finally:
        study.close()
    return Path(root)


def slot_of(root: Path, effector: str, limb: str = "arm", pid: str = "P01") -> int:
    with ro(root) as c:
        return c.execute("SELECT slot FROM schedule WHERE participant=? AND effector=? AND limb=? ORDER BY slot LIMIT 1",
                         (pid, effector, limb)).fetchone()[0]


class ro:
    """A read-only connection to a study's database (never takes a write lock)."""

    def __init__(self, root: Path):
        self.conn = sqlite3.connect(f"file:{Path(root) / 'study.sqlite'}?mode=ro", uri=True, timeout=10)
        self.conn.row_factory = sqlite3.Row

    def __enter__(self):
        return self.conn

    def __exit__(self, *exc):
        self.conn.close()


def attempts(root: Path, slot: int | None = None, pid: str = "P01") -> list[dict]:
    with ro(root) as c:
        sql = "SELECT * FROM attempts WHERE participant=?" + (" AND slot=?" if slot is not None else "") + " ORDER BY id"
        return [dict(r) for r in c.execute(sql, (pid, slot) if slot is not None else (pid,))]


def samples(root: Path, attempt_id: int) -> list[dict]:
    with ro(root) as c:
        return [dict(r) for r in c.execute("SELECT * FROM samples WHERE attempt_id=? ORDER BY tick", (attempt_id,))]


def events(root: Path, attempt_id: int, kind: str | None = None) -> list[dict]:
    with ro(root) as c:
        sql = "SELECT * FROM events WHERE attempt_id=?" + (" AND kind=?" if kind else "") + " ORDER BY id"
        return [dict(r) for r in c.execute(sql, (attempt_id, kind) if kind else (attempt_id,))]


def cli(capsys, *args) -> tuple[int, str, str]:
    """The real command line in this process: (exit code, stdout, stderr)."""
    from skingrip_cli.cli.app import main

    capsys.readouterr()
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    else:  # main always exits
        raise AssertionError("main() returned without exiting")
    out = capsys.readouterr()
    return code, out.out, out.err


def skingrip_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "skingrip_cli", *map(str, args)]


def spawn(*args, **kw) -> subprocess.Popen:
    """The real command line as a subprocess (its own process group, so a test can signal it)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("SKINGRIP_STUDY", None)
    return subprocess.Popen(skingrip_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True, **kw)


def status_json(root: Path) -> dict:
    r = subprocess.run(skingrip_cmd("--study", root, "study", "status", "--json"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def real_time_permitted() -> bool:
    """Whether this system lets a thread of this user take real-time priority (root, CAP_SYS_NICE)."""
    import threading

    from skingrip_cli import realtime

    got: list[bool] = []

    def ask() -> None:
        with realtime.priority() as raised:
            got.append(raised)

    t = threading.Thread(target=ask)  # a throw-away thread
    t.start()
    t.join()
    return got[0]
