"""Every command that moves the robot takes the study's trial lock; export sees interrupted attempts."""

from __future__ import annotations

import csv

from skingrip_cli.cli.app import main
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.study import attempts as A
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study, open_study


def _run(capsys, *args):
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr()


def _study(tmp_path):
    root = tmp_path / "s"
    with init_study(root, load_protocol(protocol_path("pilot")), seed=2) as s:
        P.enroll(s, "P01", P.validate_demographics(30, "m", 80, 180),
                 [P.validate_limb(s, "arm", 50, "6,7,8,9,10"), P.validate_limb(s, "leg", 40, "8,9,10,11,11")])
    return root


def test_calibrate_and_session_refuse_while_a_trial_holds_the_lock(tmp_path, capsys):
    import subprocess
    import sys
    import time

    root = _study(tmp_path)
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time; from skingrip_cli.study.lock import trial_lock\n"
                               "with trial_lock(sys.argv[1], 'run-trial --participant P02'):\n"
                               "    print('held', flush=True); time.sleep(30)", str(root)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        for args in (("calibrate", "--participant", "P01", "--effector", "skingrip", "--auto"),
                     ("session", "--participant", "P01", "--auto")):
            code, out = _run(capsys, "--study", root, *args)
            assert code == 2, out
            assert "another trial is running" in out.err and f"pid {holder.pid}" in out.err
        with open_study(root) as s:
            assert s.conn.execute("SELECT COUNT(*) FROM calibrations").fetchone()[0] == 0
    finally:
        holder.kill()
        holder.wait()
    time.sleep(0.1)
    code, out = _run(capsys, "--study", root, "calibrate", "--participant", "P01", "--effector", "skingrip", "--auto")
    assert code == 0, out.err


def test_export_marks_a_cut_short_attempt_interrupted(tmp_path, capsys):
    root = _study(tmp_path)
    with open_study(root) as s:
        aid, _ = A.start_attempt(s, "P01", 1, None)  # 'running', and no process holds the lock
    code, out = _run(capsys, "--study", root, "export", "--out", tmp_path / "x", "--no-plots")
    assert code == 0, out.err
    with open(tmp_path / "x" / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["participant"], r["slot"], r["status"]) for r in rows] == [("P01", "1", "interrupted")]
