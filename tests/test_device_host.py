"""The emulated rig's devices in their own process (skingrip_cli.emulators.host): the real
drivers reach them over their ptys, calls and drills cross the pipe, and the child never
outlives its rig nor dies of the operator's Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from skingrip_cli.emulators.capboard import CapBoardEmulator
from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
from skingrip_cli.emulators.host import DeviceHost
from skingrip_cli.errors import FaultError
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.capboard import CapBoardReader
from skingrip_cli.rig.dynamixel import DynamixelTendonMotors
from waiting import process_alive, process_gone


@pytest.fixture()
def skingrip():
    return load_profile("skingrip")


def _host(profile) -> DeviceHost:
    return DeviceHost(CapBoardEmulator.profile_kwargs(profile),
                      {**DynamixelBusEmulator.profile_kwargs(profile.motors), "follow_goal": False})


def _read_line(reader, host, counts):
    assert host.emit(counts)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        sample = reader.read()
        if sample is not None:
            return sample
        time.sleep(0.001)
    raise AssertionError("no sample crossed the pty")


def test_the_real_drivers_reach_the_devices_in_the_child(skingrip):
    host = _host(skingrip)
    try:
        assert host.pid != os.getpid() and process_alive(host.pid)
        reader = CapBoardReader.from_profile(skingrip, port=host.paths["board"], first_line_timeout_s=None)
        motors = DynamixelTendonMotors.from_profile(skingrip.motors, port=host.paths["bus"], open_wait_s=0.0)
        try:
            sample = _read_line(reader, host, [101.0, 202.0, 303.0, 404.0, 505.0, 606.0, 707.0, 808.0])
            assert sample.raw == (101, 202, 303, 404, 505, 606, 707, 808)
            ids = skingrip.motors.ids
            motors.write_goals(1500, 2600)
            motors.read_state()  # a round trip: the sync write before it has been taken
            assert host.batch(("bus", "goal_position", (ids.left,)), ("bus", "goal_position", (ids.right,))) == [1500, 2600]
            bus = host.device("bus")
            bus.set_present(ids.left, 1234, 321.0)
            state = motors.read_state()
            assert state.present_left == 1234
            assert bus.instructions["sync_read"] >= 2  # an attribute, read from the child
        finally:
            motors.close()
            reader.close()
    finally:
        report = host.close()
    assert report is not None and report.bus_instructions["sync_write"] >= 2
    assert report.goal_positions[skingrip.motors.ids.left] == skingrip.motors.open_position  # closing opened them
    assert report.lines_sent == 1
    assert process_gone(host.pid, 10.0)
    with pytest.raises(FaultError, match="process is gone"):
        host.emit([0.0] * 8)
    assert host.close() is report  # idempotent


def test_an_emulators_error_is_raised_in_the_caller(skingrip):
    host = _host(skingrip)
    try:
        with pytest.raises(ValueError, match="electrode must be 1..8"):
            host.device("board").timeout_reading(9)
        assert host.emit([1.0] * 8)  # still serving
        assert host.device("nothing") is None
    finally:
        host.close()


def test_the_child_ignores_the_terminals_ctrl_c_and_ctrl_z(skingrip):
    host = _host(skingrip)
    try:
        os.kill(host.pid, signal.SIGINT)
        os.kill(host.pid, signal.SIGTSTP)
        time.sleep(0.3)
        assert process_alive(host.pid)
        assert host.emit([1.0] * 8)
    finally:
        host.close()


def test_the_child_ends_when_its_rigs_process_is_killed(tmp_path):
    """kill -9 of the process that opened the devices: the child sees its pipe close and ends."""
    script = textwrap.dedent("""
        import sys, time
        from skingrip_cli.emulators.capboard import CapBoardEmulator
        from skingrip_cli.emulators.host import DeviceHost
        from skingrip_cli.profiles import load_profile

        host = DeviceHost(CapBoardEmulator.profile_kwargs(load_profile("baseline")))
        print(host.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert process_alive(child)
        parent.kill()
        parent.wait(timeout=10)
        assert process_gone(child, 10.0), "the emulated devices outlived the rig's process"
    finally:
        parent.kill()


def test_a_board_on_its_own_timer_prints_the_shared_counts(skingrip):
    from skingrip_cli.emulators.capboard import SharedCounts

    shared = SharedCounts.create(skingrip.n_electrodes)
    host = DeviceHost({**CapBoardEmulator.profile_kwargs(skingrip), "shared_counts": shared.path})
    reader = CapBoardReader.from_profile(skingrip, port=host.paths["board"])
    try:
        for counts in ([float(100 + 10 * i) for i in range(8)], [float(900 - 10 * i) for i in range(8)]):
            shared.write(counts)
            time.sleep(0.25)  # the line in flight may still carry the last counts
            reader.read()
            deadline = time.monotonic() + 2.0
            sample = None
            while sample is None and time.monotonic() < deadline:  # nobody calls emit: the board's own timer prints
                sample = reader.read()
                time.sleep(0.01)
            assert sample is not None and list(sample.raw) == counts
        arrivals = []
        while len(arrivals) < 6:
            s = reader.read()
            if s is not None:
                arrivals.append(s.t)
            time.sleep(0.005)
        periods = [b - a for a, b in zip(arrivals, arrivals[1:])]
        assert all(abs(p - 1.0 / skingrip.capacitance.rate_hz) < 0.03 for p in periods), periods  # at its rate
    finally:
        reader.close()
        host.close()
        shared.close(unlink=True)
    assert not os.path.exists(shared.path)


def _write_steps(path: str) -> None:
    from skingrip_cli.emulators.capboard import SharedCounts

    w = SharedCounts(path, 8)
    for k in range(200_000):
        w.write([float(k)] * 8)


def _start_writer(path: str):
    """Another process writing 200,000 steps (step k: every electrode reads k) as fast as it can."""
    import multiprocessing

    writer = multiprocessing.get_context("fork").Process(target=_write_steps, args=(path,))
    writer.start()
    return writer


def test_shared_counts_are_never_read_half_written(skingrip):
    from skingrip_cli.emulators.capboard import SharedCounts

    shared = SharedCounts.create(8)
    writer = _start_writer(shared.path)
    try:
        torn = 0
        reads = 0
        while writer.is_alive() and reads < 100_000:
            values = shared.read()
            reads += 1
            torn += len(set(values)) != 1
        assert reads > 1000 and torn == 0
    finally:
        writer.join()
        shared.close(unlink=True)


def test_the_shared_sequence_number_never_goes_back_while_written(skingrip):
    """The sequence word is stored whole. It once went through struct.pack_into, which zeroes
    its target before it writes: a reader then saw 0 (even) now and then, and when it saw 0 both
    before and after a write, it took the half-written line as whole (2 lines in 7,447 in a CI
    run). Readings going back show the same fault thousands of times more often."""
    from skingrip_cli.emulators.capboard import SharedCounts

    shared = SharedCounts.create(8)
    writer = _start_writer(shared.path)
    try:
        seen = []
        while writer.is_alive() and len(seen) < 500_000:
            seen.append(shared.sequence)
        backwards = sum(b < a for a, b in zip(seen, seen[1:]))
        assert len(seen) > 10_000 and seen[-1] > seen[0] and backwards == 0
    finally:
        writer.join()
        shared.close(unlink=True)
