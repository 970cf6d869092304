"""The hardware rig's pacing: a board printing at the control rate clocks the loop (each tick
starts as its line arrives, not up to a period after), a silent board does not stop the ticks
(the supervisor's stale count needs them), and a real-time trial adds no sleep of its own."""

from __future__ import annotations

import time
from contextlib import ExitStack

from skingrip_cli.emulators.capboard import CapBoardEmulator
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.capboard import CapBoardReader
from skingrip_cli.rig.hardware import DriverStack, HardwareRig


def _rig(profile, board):
    reader = CapBoardReader.from_profile(profile, port=board.path)
    resources = ExitStack()
    resources.callback(reader.close)
    return HardwareRig(profile, DriverStack(reader, None, robot=object()), resources)  # type: ignore[arg-type]


def test_the_boards_line_clocks_the_hardware_loop():
    profile = load_profile("baseline")  # board and loop both at 10 Hz
    assert profile.capacitance.rate_hz == profile.control.rate_hz
    with CapBoardEmulator.from_profile(profile, lambda: [300.0] * profile.n_electrodes) as board:
        rig = _rig(profile, board)
        try:
            rig.capacitance.wait_new(2.0)
            ages, starts = [], []
            for _ in range(12):
                rig.advance(rig.dt)
                now = time.monotonic()
                sample = rig.capacitance.read()
                assert sample is not None  # every tick has a fresh line
                ages.append(now - sample.t)
                starts.append(now)
            periods = [b - a for a, b in zip(starts, starts[1:])]
        finally:
            rig.close()
    ages.sort()
    # the tick starts as the line arrives: its sample is a moment old, not up to a period (100 ms)
    assert ages[len(ages) // 2] < 0.02, ages
    assert 0.09 < sum(periods[2:]) / len(periods[2:]) < 0.11, periods  # and the loop keeps the board's 10 Hz


def test_a_silent_board_does_not_stop_the_ticks():
    profile = load_profile("baseline")
    with CapBoardEmulator.from_profile(profile, lambda: [300.0] * profile.n_electrodes) as board:
        rig = _rig(profile, board)
        try:
            rig.capacitance.wait_new(2.0)
            rig.advance(rig.dt)
            rig.capacitance.read()
            board.set_stale(True)
            t0 = time.monotonic()
            rig.advance(rig.dt)
            rig.capacitance.read()  # maybe one line was already on its way
            rig.advance(rig.dt)
            waited = time.monotonic() - t0
            assert rig.capacitance.read() is None  # the tick goes ahead without a line
        finally:
            rig.close()
    # at most half a period past each deadline, so the supervisor sees the stale ticks in time
    assert waited < 2 * 1.5 * rig.dt + 0.1, waited


def test_a_real_time_trial_leaves_the_pacing_to_a_self_paced_rig(tmp_path):
    """A sim rig that says it paces itself (and here does not wait at all): the real-time trial adds
    no sleep, so its ~30 simulated seconds pass in far less wall time."""
    from safety_support import make_study
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.study_rig import open_study_rig
    from skingrip_cli.usecases.trial import run_trial

    root = make_study(tmp_path / "study")
    advances = []

    def self_paced(*args, **kwargs):
        rig = open_study_rig(*args, **kwargs)
        rig.self_paced = True
        step = rig.advance

        def advance(dt):
            advances.append(dt)
            step(dt)

        rig.advance = advance
        return rig

    study = open_study(root)
    try:
        t0 = time.monotonic()
        result = run_trial(study, "P01", realtime=True, open_rig=self_paced)  # the next slot
        wall = time.monotonic() - t0
    finally:
        study.close()
    assert result.status == "completed", result.reason
    simulated = len(advances) * 0.1
    assert simulated > 10 and wall < simulated / 3, (simulated, wall)
