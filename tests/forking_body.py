"""A robot body for tests/test_stretch_process.py that forks a worker at startup, as
stretch_body's ``Robot.startup()`` forks its collision worker (robot_collision.py), which loops
until ``Robot.stop()`` tells it to end and keeps the boards' ports the robot had opened."""

from __future__ import annotations

import multiprocessing
import time
from pathlib import Path

from skingrip_cli.emulators.stretch_standin import StretchStandIn


def _worker() -> None:
    while True:
        time.sleep(0.1)


class ForkingStandIn(StretchStandIn):
    def __init__(self, pid_file: str):
        super().__init__()
        self.pid_file = Path(pid_file)
        self.worker = multiprocessing.get_context("fork").Process(target=_worker, daemon=True)

    def startup(self):
        ok = super().startup()
        self.worker.start()
        self.pid_file.write_text(str(self.worker.pid))
        return ok

    def stop(self):
        self.worker.terminate()
        self.worker.join()
        super().stop()


class TakenStandIn(StretchStandIn):
    """A robot whose stretch_body lock another process holds: ``Robot.startup()`` prints its
    message and fails (stretch_body robot.py, ``Robot.startup``)."""

    def startup(self):
        print('Another process is already using Stretch. Try running "stretch_free_robot_process.py"', flush=True)
        return False


class HangingStandIn(StretchStandIn):
    """A robot whose ``startup()`` never returns (a board that keeps stretch_body waiting)."""

    def startup(self):
        import time

        time.sleep(3600)
