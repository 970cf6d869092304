"""The figures: every PNG is written, is a real image of a sensible size, is listed in the
summary with the paper figure it corresponds to; empty data draws too; matplotlib stays out of
``skingrip --help``."""

from __future__ import annotations

import json
import struct
import subprocess
import sys

import pytest

from helpers_fakestudy import make_fake_study, shared_export
from skingrip_cli.analysis.figures import FIGURE_FILES
from skingrip_cli.export import export_study
from skingrip_cli.study.study import open_study

PAPER = {
    "cleaning_by_view.png": "Fig. 5a",
    "cleaning_vs_diameter.png": "Fig. 5b-c",
    "cleaning_vs_length.png": "Fig. 5d-e",
    "likert_radar.png": "Fig. 6",
    "likert_boxplot.png": "Fig. 7",
    "capacitance_traces.png": "Fig. 3c-d",
}


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    w, h = struct.unpack(">II", data[16:24])
    return w, h, len(data)


def test_every_figure_is_written_and_listed(tmp_path):
    fake, out = shared_export(plots=True)
    figs = out / "summary" / "figures"
    assert sorted(p.name for p in figs.iterdir()) == sorted(FIGURE_FILES)
    for name in FIGURE_FILES:
        w, h, n = png_size(figs / name)
        assert 600 <= w <= 2000 and 300 <= h <= 1200 and n > 20_000, (name, w, h, n)
    summary = json.loads((out / "summary" / "summary.json").read_text())
    listed = {f["file"]: f["title"] for f in summary["figures"]}
    assert set(listed) == {f"figures/{n}" for n in FIGURE_FILES}
    for name, ref in PAPER.items():
        assert ref in listed[f"figures/{name}"]
    md = (out / "summary" / "summary.md").read_text()
    assert all(f"figures/{n}" in md for n in FIGURE_FILES)


def test_figures_draw_without_data(tmp_path):
    fake = make_fake_study(tmp_path / "e", n_participants=1, ticks=5, slots_run=0, preferences=False)
    with open_study(fake.root) as s:
        r = export_study(s, tmp_path / "exp", "csv", True)
    assert sorted(r.figures) == sorted(f"figures/{n}" for n in FIGURE_FILES)
    for name in FIGURE_FILES:
        png_size(tmp_path / "exp" / "summary" / "figures" / name)


@pytest.mark.parametrize("argv", [["--help"], ["export", "--help"], ["questionnaire", "--help"]])
def test_help_imports_nothing_heavy(argv):
    code = (
        "import sys\n"
        "from skingrip_cli.cli.app import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = [m for m in ('matplotlib', 'scipy', 'numpy', 'pyarrow') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "HEAVY []" in p.stdout, p.stdout + p.stderr


def test_agg_backend_is_used():
    code = (
        "import sys\n"
        "from skingrip_cli.analysis import figures\n"
        "plt = figures._plt()\n"
        "import matplotlib\n"
        "print('BACKEND', matplotlib.get_backend())\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env={"MPLBACKEND": "TkAgg", "PATH": ""})
    assert "backend agg" in p.stdout.lower(), p.stdout + p.stderr


def test_every_phase_of_the_trial_loop_has_its_own_colour():
    from skingrip_cli.analysis.figures import PHASE_COLORS
    from skingrip_cli.trial.loop import RETRACT, ROTATE

    phases = ("approach", "closure", "cleaning", ROTATE, RETRACT)
    assert set(phases) <= set(PHASE_COLORS) and len({PHASE_COLORS[p] for p in phases}) == len(phases)
