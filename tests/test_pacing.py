"""The real-time loop's process settings (skingrip_cli.trial.pacing): set while a real-time trial
ticks, restored however it ends, and the runner's stages traced in order."""

from __future__ import annotations

import gc
import sys
import time

import pytest

from skingrip_cli.trial import pacing


def test_the_section_sets_and_restores_the_process_settings():
    before = sys.getswitchinterval()
    assert gc.isenabled()
    with pacing.realtime_section():
        assert sys.getswitchinterval() == pytest.approx(pacing.SWITCH_INTERVAL_S)
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0  # what existed at the start is out of the collector's way
    assert sys.getswitchinterval() == before
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_the_section_restores_them_when_the_loop_raises():
    before = sys.getswitchinterval()
    with pytest.raises(KeyboardInterrupt):
        with pacing.realtime_section():
            raise KeyboardInterrupt
    assert sys.getswitchinterval() == before and gc.isenabled() and gc.get_freeze_count() == 0


def test_a_section_not_enabled_changes_nothing():
    before = sys.getswitchinterval()
    with pacing.realtime_section(False):
        assert gc.isenabled() and sys.getswitchinterval() == before


def test_wait_until_collects_the_young_generation_only_in_slack():
    with pacing.realtime_section():
        junk = [[i] for i in range(500)]  # young objects the collector tracks
        del junk
        assert gc.get_count()[0] > 0
        pacing.wait_until(time.perf_counter() + 10 * pacing.COLLECT_SLACK_S)  # slack: collects
        assert gc.get_count()[0] < 5
        junk = [[i] for i in range(500)]
        n = gc.get_count()[0]
        t = time.perf_counter()
        pacing.wait_until(t + pacing.COLLECT_SLACK_S / 4)  # no slack for it: just the sleep
        assert gc.get_count()[0] >= n
        assert time.perf_counter() >= t + pacing.COLLECT_SLACK_S / 4
        del junk  # alive through the wait


def test_a_real_time_trial_traces_its_stages_in_order_and_runs_in_the_section(tmp_path):
    from safety_support import FIRST, make_study, slot_of
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.study import open_study
    from skingrip_cli.trial.runner import TICK_STAGES, run_trial

    root = make_study(tmp_path / "s")
    slot = slot_of(root, "skingrip")
    study = open_study(root)
    events: list[str] = []
    inside = []

    def trace(event, data):
        events.append(event)

    def observer(snap):
        inside.append((gc.isenabled(), sys.getswitchinterval()))
        if snap.tick >= 5:
            raise OperatorAbort("enough")

    try:
        run_trial(study, FIRST["skingrip"], slot, realtime=True, observer=observer, trace=trace)
    finally:
        study.close()
    ticks = [i for i, e in enumerate(events) if e == "tick"]
    first = events[ticks[0] + 1:ticks[1]]
    assert first == [s for s in TICK_STAGES if s in first] and {"sample", "controller", "store", "view", "advance"} <= set(first)
    assert all(not enabled and interval == pytest.approx(pacing.SWITCH_INTERVAL_S) for enabled, interval in inside)
    assert gc.isenabled()
