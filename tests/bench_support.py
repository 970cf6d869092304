"""The emulated bench (``skingrip emulate --robot stretch-re1``) in a child process, and the tool's
command line, for the tests that run the hardware rig against it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from terminal import ALSO_SHOW

PID = "P01"


def _cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "skingrip_cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


class BenchProcess:
    """``skingrip emulate --robot stretch-re1`` in a child process; ``say(line)`` is the operator's hands."""

    def __init__(self, root, fleet, effectors=("skingrip", "baseline"), extra=()):
        args = [sys.executable, "-m", "skingrip_cli", "emulate", "--robot", "stretch-re1", "--study", str(root),
                "--participant", PID, "--fleet", str(fleet), "--json", *extra]
        for e in effectors:
            args += ["--effector", e]
        self.log = Path(fleet).parent / "bench-stderr.log"  # what the bench told (a failed step, a stall's stacks)
        with open(self.log, "w") as err:
            self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err,
                                         text=True, bufsize=1, start_new_session=True)
        ALSO_SHOW.append(self.told)
        lines = []
        while True:
            line = self.proc.stdout.readline()
            assert line, "the bench ended before printing its ports"
            lines.append(line)
            if line == "}\n":
                break
        self.doc = json.loads("".join(lines))

    def told(self, lines: int = 60) -> str:
        """The end of what the bench printed on stderr, for a failed test's report ("" if nothing)."""
        try:
            text = self.log.read_text(errors="replace").strip()
        except FileNotFoundError:
            return ""
        tail = "\n".join(text.splitlines()[-lines:])
        return f"--- the bench's stderr ({self.log}) ---\n{tail}\n--- end of the bench's stderr ---" if tail else ""

    def say(self, line: str) -> dict:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = json.loads(self.proc.stdout.readline())
        assert answer["ok"], answer
        return answer

    def stop(self):
        if self.told in ALSO_SHOW:
            ALSO_SHOW.remove(self.told)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=20)

    def kill(self):
        """Every process of the bench at once (kill -9 of its group): its boards vanish."""
        if self.told in ALSO_SHOW:
            ALSO_SHOW.remove(self.told)
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=20)


def point_at(root, bench) -> dict:
    """``devices set`` for both tools and the cameras of ``bench`` (what ``emulate`` prints to paste);
    returns the environment that points stretch_body at its fleet."""
    eff = bench.doc["effectors"]
    r = _cli("--study", root, "devices", "set", "--effector", "skingrip", "--capacitance-port",
             eff["skingrip"]["capacitance"]["port"], "--motor-port", eff["skingrip"]["motors"]["port"])
    assert r.returncode == 0, r.stderr
    r = _cli("--study", root, "devices", "set", "--effector", "baseline", "--capacitance-port",
             eff["baseline"]["capacitance"]["port"])
    assert r.returncode == 0, r.stderr
    cameras = [a for v, url in bench.doc["cameras"].items() for a in ("--camera", f"{v}={url}")]
    r = _cli("--study", root, "devices", "set", *cameras, "--camera-size", "640x480")  # the bench's network cameras
    assert r.returncode == 0, r.stderr
    return {**os.environ, **bench.doc["robot"]["env"]}
