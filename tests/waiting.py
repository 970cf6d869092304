"""Waiting for something that happens on another thread or process (an emulator, a reader)."""

from __future__ import annotations

import time


def wait_until(pred, timeout: float = 5.0, poll: float = 0.005) -> bool:
    """Poll ``pred`` until it is true or ``timeout`` seconds pass; returns its last answer."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll)
    return bool(pred())


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs; a zombie (exited, not yet reaped by its parent) counts as gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def process_gone(pid: int, timeout: float = 5.0) -> bool:
    """Wait up to ``timeout`` seconds for process ``pid`` to end; whether it did."""
    return wait_until(lambda: not process_alive(pid), timeout, poll=0.02)
