"""One trial at a time per study: the flock on DIR/.trial.lock."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from safety_support import attempts, make_study, samples, skingrip_cmd, spawn
from skingrip_cli.errors import TrialLocked
from skingrip_cli.study import lock

HOLD = """
import sys, time
from skingrip_cli.study.lock import trial_lock
with trial_lock(sys.argv[1], "holder for a test"):
    print("held", flush=True)
    sys.stdin.readline()
"""


def _holder(root):
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(root)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_lock_held_by_another_process_is_refused_with_who_holds_it(tmp_path):
    p = _holder(tmp_path)
    try:
        assert lock.is_free(tmp_path) is False
        with pytest.raises(TrialLocked) as info:
            with lock.trial_lock(tmp_path):
                pass
        msg = str(info.value)
        assert f"pid {p.pid} on {socket.gethostname()}" in msg and "(holder for a test)" in msg and "since 20" in msg
        assert TrialLocked.exit_code == 2
    finally:
        p.communicate("\n", timeout=10)
    assert lock.is_free(tmp_path) is True
    with lock.trial_lock(tmp_path, "mine"):  # free again once the holder is gone
        assert lock.read_holder(tmp_path).pid == os.getpid()
    assert lock_file_text(tmp_path) == ""  # emptied on a clean release


def lock_file_text(root):
    return (root / lock.LOCK_FILE).read_text()


def test_a_killed_holder_leaves_no_lock_and_its_leftover_file_is_overwritten(tmp_path):
    p = _holder(tmp_path)
    p.kill()
    p.wait(timeout=10)
    left = json.loads(lock_file_text(tmp_path))
    assert left["pid"] == p.pid  # the file stays behind with the dead holder's details
    assert lock.is_free(tmp_path) is True  # but the kernel released the flock
    with lock.trial_lock(tmp_path, "after the crash"):
        h = lock.read_holder(tmp_path)
        assert (h.pid, h.command) == (os.getpid(), "after the crash")


@pytest.mark.parametrize("content", ["", "garbage {", "[1, 2]", '{"pid": "x"}', "\x00\xff"])
def test_any_leftover_lock_file_content_is_handled(tmp_path, content):
    (tmp_path / lock.LOCK_FILE).write_text(content, encoding="latin-1")
    assert lock.is_free(tmp_path) is True
    with lock.trial_lock(tmp_path):
        assert lock.read_holder(tmp_path).pid == os.getpid()


def test_reentrant_in_one_thread_exclusive_across_threads(tmp_path):
    errors = []
    with lock.trial_lock(tmp_path):
        with lock.trial_lock(tmp_path):  # the CLI takes it, then the runner again
            pass
        assert lock.is_free(tmp_path) is False  # still held after the inner block

        def other():
            try:
                with lock.trial_lock(tmp_path):
                    pass
            except TrialLocked as exc:
                errors.append(str(exc))

        t = threading.Thread(target=other)
        t.start()
        t.join()
    assert len(errors) == 1 and "in this process" in errors[0]
    assert lock.is_free(tmp_path) is True


def _wait(pred, timeout=30.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_second_run_trial_while_one_runs_exits_2_and_says_who(tmp_path):
    root = make_study(tmp_path / "study")
    first = spawn("--study", root, "run-trial", "--participant", "P01", "--next", "--realtime")
    try:
        holder = _wait(lambda: (h := lock.read_holder(root)) and h.pid == first.pid and h, what="the first trial to hold the lock")
        _wait(lambda: attempts(root) and samples(root, attempts(root)[0]["id"]), what="the first trial's samples")
        second = subprocess.run(skingrip_cmd("--study", root, "run-trial", "--participant", "P01", "--next"),
                                capture_output=True, text=True, timeout=60)
        assert second.returncode == 2, second.stderr
        err = second.stderr.strip()
        assert len(err.splitlines()) == 1 and err.startswith("error: another trial is running")
        assert f"pid {first.pid} on {socket.gethostname()}" in err and f"since {holder.started_at}" in err
        assert [a["status"] for a in attempts(root)] == ["running"]  # the second wrote nothing
    finally:
        first.send_signal(signal.SIGTERM)  # a terminating process still stops safely
        out, err = first.communicate(timeout=30)
    assert first.returncode == 1, err
    [att] = attempts(root)
    assert att["status"] == "aborted" and att["abort_reason"] == "the process received SIGTERM during the trial"
    # the lock went with it: the slot runs again
    again = subprocess.run(skingrip_cmd("--study", root, "run-trial", "--participant", "P01", "--next"),
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 0, again.stderr
    assert [(a["attempt"], a["status"]) for a in attempts(root)] == [(1, "aborted"), (2, "completed")]


def test_ctrl_c_to_a_running_trial_process_exits_130_after_a_safe_stop(tmp_path):
    root = make_study(tmp_path / "study")
    p = spawn("--study", root, "run-trial", "--participant", "P01", "--next", "--realtime")
    try:
        _wait(lambda: attempts(root) and len(samples(root, attempts(root)[0]["id"])) >= 3, what="samples")
    finally:
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    [att] = attempts(root)
    assert att["status"] == "aborted" and att["abort_reason"] == "operator abort (Ctrl-C)"
    assert "ABORTED" in err and "Traceback" not in err
