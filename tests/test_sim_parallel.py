"""Participants in parallel processes give what one process gives (issue 16)."""

from __future__ import annotations

import re
import shutil
from dataclasses import replace

import pytest

from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.study import audit
from skingrip_cli.study.merge import merge_copy
from skingrip_cli.study.study import init_study, open_study
from skingrip_cli.usecases.calibration import calibrate_auto
from skingrip_cli.usecases.parallel_sim import process_pool, simulate_protocol
from skingrip_cli.usecases.simulated_participant import enroll_simulated

TS = re.compile(r"\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}:\d{2}(?:\.\d+)?(?:Z|[+-]\d{2}:?\d{2})?")


def _dump(study) -> dict:
    """Every data table's rows, timestamps masked."""
    conn = study.conn
    return {t: [tuple(TS.sub("<ts>", v) if isinstance(v, str) else v for v in r)
                for r in conn.execute(f'SELECT * FROM "{t}" ORDER BY 1, 2')]
            for t in audit.data_tables(conn)}


def _enroll_and_calibrate(study, pid):
    enroll_simulated(study, pid)
    for e in ("skingrip", "baseline"):
        calibrate_auto(study, pid, e)


def test_copies_merged_in_participant_order_are_the_serial_study(tmp_path):
    loaded = load_protocol(protocol_path("skingrip-study"))
    serial = init_study(tmp_path / "serial", loaded, seed=7, operator="tester")
    with serial:
        for pid in ("P01", "P02"):
            _enroll_and_calibrate(serial, pid)
        want = _dump(serial)
    merged = init_study(tmp_path / "merged", loaded, seed=7, operator="tester")
    shutil.copytree(merged.root, tmp_path / "template")
    for pid in ("P02", "P01"):  # the copies may finish in any order
        shutil.copytree(tmp_path / "template", tmp_path / pid)
        with open_study(tmp_path / pid) as copy:
            copy.operator = "tester"
            _enroll_and_calibrate(copy, pid)
    with merged:
        for pid in ("P01", "P02"):  # merged in participant order
            merge_copy(merged.conn, merged.root, tmp_path / pid, tmp_path / "template")
        got = _dump(merged)
    assert got["calibrations"] and got == want


@pytest.mark.sim_study
def test_participants_in_processes_run_as_in_one(tmp_path):
    pids = ["P03", "P07"]
    one = simulate_protocol("skingrip-study", 11, pids)
    with process_pool(2) as pool:
        two = simulate_protocol("skingrip-study", 11, pids, pool)

    def plain(runs):
        return [(r.pid, r.limbs, [replace(t, wall_s=0.0, cpu_s=0.0) for t in r.trials]) for r in runs]

    assert [r.pid for r in two] == pids and len(two[0].trials) == 8
    assert plain(one) == plain(two)
