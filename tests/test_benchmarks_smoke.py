"""CI's smoke check of the benchmarks: ``benchmarks/run.py --quick --json`` runs and prints every
figure of the Benchmarks issue as a number. It asserts no timing (shared CI machines are noisy)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
UNNAMED = {k: v for k, v in os.environ.items() if k != "SKINGRIP_OPERATOR"}
"""The environment of someone following docs/performance.md: no operator named (the tests name one)."""
KEYS = (
    "loop_jitter_p99_ms_10hz",
    "loop_jitter_p99_ms_100hz",
    "loop_drift_ms_10hz",
    "loop_lateness_p99_ms_10hz",
    "loop_lateness_p99_ms_100hz",
    "sleep_floor_lateness_p99_ms_10hz",
    "sleep_floor_lateness_p99_ms_100hz",
    "sense_to_command_p99_ms",
    "hardware_loop_lateness_p99_ms_10hz",
    "hardware_sleep_floor_lateness_p99_ms_10hz",
    "hardware_sense_to_command_p99_ms",
    "sim_realtime_factor",
    "cli_help_ratio",
    "export_ratio",
)


@pytest.mark.slow  # real-time trials on the emulated bench, a quick demo study and fresh CLI processes: about a minute
def test_quick_benchmark_prints_every_figure():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "run.py"), "--quick", "--json"],
                          capture_output=True, text=True, timeout=600, cwd=REPO, env=UNNAMED, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(proc.stdout)  # one JSON object, nothing else on stdout
    for key in KEYS:
        assert key in doc, key
        value = doc[key]
        assert isinstance(value, (int, float)) and not isinstance(value, bool), (key, value)
        assert math.isfinite(value), (key, value)
    assert doc["mode"] == "quick"
    assert doc["loop"]["10hz"][0]["ticks"] >= 100 and doc["loop"]["100hz"][0]["ticks"] >= 300
    assert doc["ticks_10hz"] >= 100 and "indicative" in doc["note"]
    from skingrip_cli.usecases.trial import TICK_STAGES

    for rate in ("10hz", "100hz"):  # the per-stage profile: every stage a SkinGrip tick goes through
        assert list(doc["stages"][rate]) == list(TICK_STAGES), doc["stages"][rate]
        assert all(v["ticks"] > 0 and v["p99_ms"] >= v["p50_ms"] >= 0 for v in doc["stages"][rate].values())
    # the hardware rig (stretch_body against the emulated bench) at 10 Hz: the same stages
    assert doc["hardware_ticks_10hz"] >= 100
    assert list(doc["hardware_stages"]["10hz"]) == list(TICK_STAGES), doc["hardware_stages"]["10hz"]


@pytest.mark.parametrize("script", [["sim_speed.py", "--participants", "1", "--json"],
                                    ["bench_export.py", "--runs", "1", "--ticks", "20"]])
def test_a_benchmark_that_writes_a_study_names_its_own_operator(script, tmp_path):
    """As docs/performance.md runs them: no $SKINGRIP_OPERATOR and no terminal to ask at, so the script
    names itself (benchmarks/unattended.py), its workers and the CLI it times included."""
    env = {**UNNAMED, "TMPDIR": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / script[0]), *script[1:]], capture_output=True,
                          text=True, timeout=300, cwd=REPO, env=env, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    if script[0] == "sim_speed.py":
        assert json.loads(proc.stdout)["trials"] == 8  # one participant's eight trials, simulated
    else:
        assert "ratio export / plain dump" in proc.stdout


def test_one_part_alone_prints_its_own_figures():
    """``--only`` with the table (no --json): a part without ticks has no per-stage table."""
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "run.py"), "--quick", "--only", "sim", "--only", "cli"],
                          capture_output=True, text=True, timeout=600, cwd=REPO, env=UNNAMED, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| `")]
    assert [row.split("`")[1] for row in rows] == ["sim_realtime_factor", "cli_help_ratio"], proc.stdout
    assert "| stage |" not in proc.stdout


def test_the_segmentation_benchmark_reports_each_room_factor():
    """``benchmarks/segmentation.py --rooms``: a table per scene factor (sheet, holder, light,
    shadow) besides the tones, each level with its pairs, from the participants' own rooms."""
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "segmentation.py"), "--rooms", "--participants", "2",
                        "--json"], capture_output=True, text=True, env=UNNAMED, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    sys.path.insert(0, str(REPO))
    from skingrip_cli.imaging.scene import look_for

    seed = 20250  # the benchmark's demo seed
    rooms = [look_for(seed, i).as_dict() for i in (1, 2)]
    assert set(doc["factors"]) == {"sheet", "holder", "light", "shadow"}
    for factor, table in doc["factors"].items():
        levels = {room[factor] for room in rooms}
        assert set(table) == levels | {"overall"}, (factor, table.keys())
        assert table["overall"]["pairs"] == 2 * 2 * 2 * 3  # participants, limbs, tools, views
        assert sum(table[lv]["pairs"] for lv in levels) == table["overall"]["pairs"]
    assert doc["groups"]["overall"]["pairs"] == 24
    within = doc["groups"]["overall"]["within_3_points"]  # NaN when no pair has a cleaning % (no cream found before)
    assert doc["reference"] is False and (within != within or 0.0 <= within <= 1.0)

    # --reference: the same rooms, each view also rendered without cream and segmented against it
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "segmentation.py"), "--rooms", "--reference",
                        "--participants", "2", "--json"], capture_output=True, text=True, env=UNNAMED, timeout=600)
    assert r.returncode == 0, r.stderr
    ref = json.loads(r.stdout)
    assert ref["reference"] is True and ref["groups"]["overall"]["pairs"] == 24
    assert ref["factors"]["sheet"].keys() == doc["factors"]["sheet"].keys()
    assert ref["groups"]["overall"]["dice_median"] > max(0.9, doc["groups"]["overall"]["dice_median"])
    assert ref["groups"]["overall"]["within_3_points"] >= 0.8
