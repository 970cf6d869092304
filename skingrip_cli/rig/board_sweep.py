"""The board's firmware swept in the simulator: the readings it prints at each capacitance, read
with the tool's own parser (``skingrip firmware sweep``; the table in firmware/README.md)."""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.firmware import simulate
from skingrip_cli.rig.capboard import CapLine, parse_line

SWEEP_PF = (5, 10, 15, 22, 30, 50, 75, 105, 150, 200, 250, 275, 300)  # pF: below open air to past the timeout


@dataclass(frozen=True)
class SweepRow:
    pf: float
    counts: float  # the median reading over the run (NaN if every reading timed out)
    timeouts: int  # readings that reported -2
    readings: int
    busy_ms: float  # the longest time from a line's millis() (its readings begin) to its last byte sent
    line_ms: float  # the longest time from one line's end to the next (simulated), ms
    rate_hz: float


def sweep(simulator: Path, elf: Path, pfs: list[float], *, r_ohm: float = 5e6, seconds: float = 2.05) -> list[SweepRow]:
    """Each capacitance on all eight electrodes at once (the slowest line: eight long readings),
    ``seconds`` of simulated time: the reading, the timeouts and whether the lines keep 10 Hz."""
    rows = []
    for pf in pfs:
        run = simulate(simulator, elf, seconds=seconds, pf=pf, r_ohm=r_ohm)
        lines = [p for p in (parse_line(r, n_electrodes=8) for r in run.output.splitlines(keepends=True)[1:])
                 if isinstance(p, CapLine)]
        values = [v for p in lines[1:] for v in p.values if not math.isnan(v)]  # the first line starts from reset
        times = run.line_times_s[1:]
        gaps = [b - a for a, b in zip(times, times[1:])]
        busy = [1000 * t - p.board_ms for p, t in zip(lines[1:], times[1:]) if p.board_ms is not None]
        rows.append(SweepRow(pf, statistics.median(values) if values else math.nan,
                             sum(len(p.codes) for p in lines[1:]), 8 * len(lines[1:]), max(busy) if busy else math.nan,
                             1000 * max(gaps) if gaps else math.nan,
                             (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else math.nan))
    return rows
