"""A real-time loop keeps time with the interpreter (skingrip_cli/realtime.py, issue 17): a short
GIL switch interval, the collector's automatic runs off and its young generation collected
between ticks; all as it was after the loop, and a fast trial leaves the interpreter alone."""

from __future__ import annotations

import gc
import sys
import weakref
from contextlib import contextmanager

import pytest

from safety_support import real_time_permitted
from skingrip_cli import realtime


def test_timekeeping_sets_and_restores_the_interpreter():
    interval = sys.getswitchinterval()
    assert gc.isenabled() and interval > realtime.SWITCH_INTERVAL_S  # CPython's 5 ms
    with realtime.timekeeping():
        assert not gc.isenabled()
        assert sys.getswitchinterval() == pytest.approx(realtime.SWITCH_INTERVAL_S)
        assert gc.get_freeze_count() > 0  # what existed at the start is out of the collector's walks
        with realtime.timekeeping():  # nested: changes nothing, and leaving it turns nothing back on
            pass
        assert not gc.isenabled()
    assert gc.isenabled()
    assert sys.getswitchinterval() == pytest.approx(interval)
    assert gc.get_freeze_count() == 0


def test_timekeeping_restores_the_interpreter_when_the_loop_raises():
    interval = sys.getswitchinterval()
    with pytest.raises(KeyboardInterrupt):
        with realtime.timekeeping():
            raise KeyboardInterrupt
    assert gc.isenabled() and sys.getswitchinterval() == pytest.approx(interval)


class _Node:
    def __init__(self):
        self.other = self  # a cycle: only the collector frees it


def test_tidy_frees_cyclic_garbage_between_ticks_while_automatic_collection_is_off():
    with realtime.timekeeping():
        node = _Node()
        gone = weakref.ref(node)
        del node
        for _ in range(2000):  # allocations that would have set off an automatic collection
            _Node()
        assert gone() is not None  # nothing collects it by itself during the loop
        realtime.tidy(1)
        assert gone() is None


def test_tidy_outside_a_loop_leaves_collection_to_the_interpreter(monkeypatch):
    calls = []
    monkeypatch.setattr(gc, "collect", lambda *a: calls.append(a))
    realtime.tidy(64)
    assert calls == []


def test_an_emulator_process_keeps_time_for_good():
    import subprocess

    out = subprocess.run([sys.executable, "-c", "import sys; from skingrip_cli.realtime import keep_time_in_this_process as k; "
                          "k(); print(sys.getswitchinterval())"], capture_output=True, text=True, check=True).stdout
    assert float(out) == pytest.approx(realtime.SWITCH_INTERVAL_S)


def _trial_state(tmp_path, realtime_run: bool) -> list[tuple[bool, float]]:
    from safety_support import FIRST, make_study, slot_of
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.trial import run_trial

    root = make_study(tmp_path / "s")
    slot = slot_of(root, "skingrip")
    study = open_study(root)
    seen: list[tuple[bool, float]] = []

    def trace(event, data):
        if event == "tick":
            seen.append((gc.isenabled(), sys.getswitchinterval()))

    def observer(snap):
        if snap.tick >= 5:
            raise OperatorAbort("enough")

    try:
        r = run_trial(study, FIRST["skingrip"], slot, realtime=realtime_run, observer=observer, trace=trace)
    finally:
        study.close()
    assert r.status == "aborted" and r.ticks == 5
    return seen


def test_a_real_time_trial_ticks_with_the_interpreter_keeping_time_and_gives_it_back(tmp_path):
    interval = sys.getswitchinterval()
    seen = _trial_state(tmp_path, True)
    assert seen and all(not enabled and s == pytest.approx(realtime.SWITCH_INTERVAL_S) for enabled, s in seen), seen
    assert gc.isenabled() and sys.getswitchinterval() == pytest.approx(interval) and gc.get_freeze_count() == 0


def test_a_fast_trial_leaves_the_interpreter_as_it_is(tmp_path):
    interval = sys.getswitchinterval()
    seen = _trial_state(tmp_path, False)
    assert seen and all(enabled and s == pytest.approx(interval) for enabled, s in seen), seen


def test_priority_raises_the_thread_where_the_system_lets_it_and_gives_it_back():
    import os

    policy, permitted = os.sched_getscheduler(0), real_time_permitted()
    with realtime.priority() as raised:
        assert raised == permitted
        assert os.sched_getscheduler(0) == (os.SCHED_FIFO if raised else policy)
        if raised:
            assert os.sched_getparam(0).sched_priority == realtime.PRIORITY
    assert os.sched_getscheduler(0) == policy


def test_priority_refused_leaves_the_thread_as_it_was(monkeypatch):
    import os

    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    policy = os.sched_getscheduler(0)
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with realtime.priority() as raised:
        assert raised is False
        assert os.sched_getscheduler(0) == policy


def test_the_emulated_boards_timer_runs_at_real_time_priority_where_permitted_and_the_hosts_reader_does_not():
    import os
    import threading

    from skingrip_cli.emulators.capboard import CapBoardEmulator
    from skingrip_cli.rig.capboard import CapBoardReader

    ordinary = os.sched_getscheduler(0)
    want = os.SCHED_FIFO if real_time_permitted() else ordinary
    with CapBoardEmulator(lambda: [100.0] * 8, n_electrodes=8, rate_hz=50) as emu:
        with CapBoardReader(emu.path, 8, first_line_timeout_s=5) as reader:
            assert reader.wait_new(2.0)
            threads = {t.name: t.native_id for t in threading.enumerate()}
            assert os.sched_getscheduler(threads[f"capboard-emulator {emu.path}"]) == want  # the board's timer
            assert os.sched_getscheduler(threads[f"capboard {emu.path}"]) == ordinary  # the host's reader
    assert os.sched_getscheduler(0) == ordinary  # the test's own thread was never raised


def test_a_real_time_trial_loop_on_the_sim_rig_runs_at_ordinary_priority(tmp_path):
    """Only the hardware rig's ticks ask for real-time priority (HardwareRig.ticking); the
    Dynamixel SDK's own reads poll, and at real-time priority the poll starved the threads that
    deliver the packet (realtime.PRIORITY's note)."""
    import os

    from safety_support import FIRST, make_study, slot_of
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.trial import run_trial

    root = make_study(tmp_path / "s")
    study = open_study(root)
    policies = []

    def observer(snap):
        policies.append(os.sched_getscheduler(0))
        if snap.tick >= 3:
            raise OperatorAbort("enough")

    try:
        run_trial(study, FIRST["skingrip"], slot_of(root, "skingrip"), realtime=True, observer=observer)
    finally:
        study.close()
    assert policies and set(policies) == {os.SCHED_OTHER}


class _Reader:
    """Stands for the board's reader: records whether the caller reads its port."""

    def __init__(self):
        self.caller_reads = False

    @contextmanager
    def read_in_caller(self):
        self.caller_reads = True
        try:
            yield True
        finally:
            self.caller_reads = False


def _hardware_rig(board_rate_hz: float):
    from contextlib import ExitStack

    from skingrip_cli.profiles import load_profile
    from skingrip_cli.rig.hardware import DriverStack, HardwareRig

    profile = load_profile("skingrip")
    profile = profile.model_copy(update={"capacitance": profile.capacitance.model_copy(update={"rate_hz": board_rate_hz})})
    return HardwareRig(profile, DriverStack(reader=_Reader(), motors=None, robot=None), ExitStack())  # type: ignore[arg-type]


def test_the_hardware_rigs_ticks_read_their_line_at_real_time_priority_when_the_boards_lines_clock_them():
    import os

    ordinary, permitted = os.sched_getscheduler(0), real_time_permitted()
    rig = _hardware_rig(10.0)  # the board prints at the control rate: its lines clock the loop
    with rig.ticking() as raised:
        assert raised == permitted
        assert os.sched_getscheduler(0) == (os.SCHED_FIFO if permitted else ordinary)
        assert rig.capacitance.caller_reads  # the tick's thread reads the board's port itself
    assert os.sched_getscheduler(0) == ordinary and not rig.capacitance.caller_reads
    rig = _hardware_rig(40.0)  # paced by the clock instead: nothing asked
    with rig.ticking() as raised:
        assert raised is False and os.sched_getscheduler(0) == ordinary and not rig.capacitance.caller_reads


def test_a_trials_ticks_run_inside_the_rigs_ticking_and_its_safe_stop_after_it(tmp_path):
    from safety_support import FIRST, make_study, slot_of
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.study_rig import open_study_rig
    from skingrip_cli.usecases.trial import run_trial

    root = make_study(tmp_path / "s")
    study = open_study(root)
    seen: list = []
    inside = [False]

    def opener(*args, **kwargs):
        rig = open_study_rig(*args, **kwargs)

        @contextmanager
        def ticking():
            inside[0] = True
            seen.append("ticking")
            try:
                yield True
            finally:
                inside[0] = False
                seen.append("ticked")

        open_fingers = rig.motors.open_fingers

        def opening():
            seen.append(("open_fingers", inside[0]))
            open_fingers()

        rig.ticking = ticking
        rig.motors.open_fingers = opening
        return rig

    def observer(snap):
        seen.append(("tick", inside[0]))
        if snap.tick >= 3:
            raise OperatorAbort("enough")

    try:
        run_trial(study, FIRST["skingrip"], slot_of(root, "skingrip"), realtime=True, observer=observer, open_rig=opener)
    finally:
        study.close()
    assert seen[0] == "ticking" and seen[1:4] == [("tick", True)] * 3 and seen[4] == "ticked"
    assert ("open_fingers", False) in seen[5:] and ("open_fingers", True) not in seen  # the safe stop, after
