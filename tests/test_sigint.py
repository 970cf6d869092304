"""Ctrl-C is one of the safe stop's keys on every moving screen, however the tool was started: a
process started with SIGINT ignored (a background job of a shell without job control passes
that on) but at a terminal still stops a trial on Ctrl-C."""

from __future__ import annotations

import signal
import sys

import pexpect


def test_ctrl_c_stops_a_trial_when_the_tool_was_started_with_sigint_ignored(calibrated_pilot):
    child = pexpect.spawn(sys.executable, ["-m", "skingrip_cli", "--study", str(calibrated_pilot), "run-trial", "--participant",
                                           "P01", "--realtime", "--no-images", "--no-questionnaire"],
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN), encoding="utf-8", timeout=60,
                          dimensions=(40, 100))
    child.expect("q, Esc or Ctrl-C: safe stop")
    child.expect("approach")
    child.sendintr()
    child.expect(r"ABORTED after [\d.]+ s: operator abort \(Ctrl-C\)")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 130
