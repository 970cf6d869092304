"""The XM430's Bus Watchdog (98): the emulator's behaviour (from the e-Manual), the driver that
arms it (real dynamixel_sdk), and a client process killed with SIGKILL mid-motion."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import dynamixel_sdk as sdk
import pytest

from skingrip_cli.emulators.dynamixel import (
    BROADCAST_ID,
    INST_SYNC_READ,
    INST_SYNC_WRITE,
    INST_WRITE,
    Decoder,
    DynamixelBusEmulator,
    encode,
    velocity_units_to_ticks_per_s,
)
from skingrip_cli.errors import MotorWatchdogTripped
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.dynamixel import (
    ADDR_BUS_WATCHDOG,
    ADDR_GOAL_POSITION,
    DEFAULT_WATCHDOG_TIMEOUT_S,
    DynamixelTendonMotors,
    watchdog_timeout_for_rate,
    watchdog_units,
)
from waiting import wait_until

PROFILE = load_profile("skingrip").motors



# ---------------------------------------------------------------- the emulated device, on a fake clock


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def send(bus, packet_id, inst, params=b"", *, corrupt=False):
    """One instruction packet through the bus's packet handling; the status packets it answers."""
    (packet,) = Decoder().feed(encode(packet_id, inst, bytes(params), corrupt=corrupt))
    return Decoder().feed(bus.handle(packet))


def write(bus, motor_id, address, value, size):
    return send(bus, motor_id, INST_WRITE, address.to_bytes(2, "little") + (value & ((1 << 8 * size) - 1)).to_bytes(size, "little"))


@pytest.fixture
def clocked():
    clock = FakeClock()
    bus = DynamixelBusEmulator((1, 2), clock=clock)  # never started: driven packet by packet
    for mid in (1, 2):
        write(bus, mid, 64, 1, 1)  # torque on (position mode, the default)
    return bus, clock


def test_trip_after_value_times_20ms_stops_the_motor_where_it_is(clocked):
    bus, clock = clocked
    (st,) = write(bus, 1, ADDR_BUS_WATCHDOG, 10, 1)  # 200 ms
    assert st.error == 0
    t0 = clock.t
    write(bus, 1, ADDR_GOAL_POSITION, 4000, 4)  # the last instruction to ID 1
    clock.t = t0 + 0.2
    assert bus.register(1, "bus_watchdog") == 10  # "larger than" the set value: not yet
    clock.t = t0 + 0.2005
    assert bus.register(1, "bus_watchdog") == -1  # Bus Watchdog Error
    assert bus.watchdog_tripped(1) and not bus.watchdog_tripped(2)
    speed = velocity_units_to_ticks_per_s(bus.register(1, "velocity_limit"))  # profile velocity 0
    stopped = round(2048 + speed * 0.2)  # stopped at the instant the interval ran out
    assert abs(bus.register(1, "present_position") - stopped) <= 1
    clock.t += 2.0
    assert abs(bus.register(1, "present_position") - stopped) <= 1  # holds; goal 4000 is far
    assert bus.register(1, "present_velocity") == 0
    assert bus.torque_enabled(1)  # it stops, it does not let go
    assert bus.goal_position(1) == 4000 and abs(bus.target_position(1) - stopped) <= 1
    t_last, mid, _ = bus.motion_log(1)[-1]
    assert mid == 1 and t_last == pytest.approx(t0 + 0.2)
    # ID 2 (watchdog off) kept nothing from this
    assert bus.register(2, "bus_watchdog") == 0


def test_tripped_goal_values_are_read_only_until_0_is_written(clocked):
    bus, clock = clocked
    write(bus, 1, ADDR_BUS_WATCHDOG, 5, 1)
    clock.t += 0.5
    assert bus.register(1, "bus_watchdog") == -1
    held = bus.register(1, "present_position")
    for address, value, size in ((116, 3000, 4), (102, 100, 2), (104, 10, 4), (100, 100, 2)):
        (st,) = write(bus, 1, address, value, size)
        assert st.error == 4, address  # Data Range Error
    assert bus.goal_position(1) == 2048
    # a SYNC_WRITE of Goal Position gets no status and is not applied either
    send(bus, BROADCAST_ID, INST_SYNC_WRITE, bytes([116, 0, 4, 0, 1]) + (3000).to_bytes(4, "little"))
    assert bus.goal_position(1) == 2048
    (st,) = write(bus, 1, ADDR_BUS_WATCHDOG, 5, 1)  # only 0 clears
    assert st.error == 4 and bus.register(1, "bus_watchdog") == -1
    (st,) = write(bus, 1, 65, 1, 1)  # other RAM still writable
    assert st.error == 0 and bus.register(1, "led") == 1
    (st,) = write(bus, 1, ADDR_BUS_WATCHDOG, 0, 1)
    assert st.error == 0 and bus.register(1, "bus_watchdog") == 0
    clock.t += 1.0
    assert bus.register(1, "present_position") == held  # cleared: still holding, no lurch
    (st,) = write(bus, 1, 116, 3000, 4)
    assert st.error == 0
    clock.t += 1.0
    assert bus.register(1, "present_position") == 3000  # a new goal moves it again


def test_what_resets_the_timer(clocked):
    bus, clock = clocked
    write(bus, 1, ADDR_BUS_WATCHDOG, 10, 1)
    write(bus, 2, ADDR_BUS_WATCHDOG, 10, 1)
    for _ in range(5):  # broadcast instructions (SYNC_READ) reach both: 0.5 s with no trip
        clock.t += 0.15
        send(bus, BROADCAST_ID, INST_SYNC_READ, bytes([132, 0, 4, 0, 1, 2]))
    assert bus.register(1, "bus_watchdog") == bus.register(2, "bus_watchdog") == 10
    for _ in range(2):  # packets for ID 2 do not count for ID 1; a bad CRC counts for nobody
        clock.t += 0.15
        write(bus, 2, 65, 0, 1)
        send(bus, 1, INST_WRITE, bytes([65, 0, 1]), corrupt=True)
    assert bus.register(1, "bus_watchdog") == -1 and bus.register(2, "bus_watchdog") == 10
    # torque off: not monitored
    write(bus, 2, 64, 0, 1)
    clock.t += 5.0
    assert bus.register(2, "bus_watchdog") == 10


def test_a_reboot_clears_the_watchdog(clocked):
    bus, clock = clocked
    write(bus, 1, ADDR_BUS_WATCHDOG, 5, 1)
    clock.t += 0.5
    assert bus.watchdog_tripped(1)
    send(bus, 1, 0x08)  # REBOOT: RAM back to defaults
    assert bus.register(1, "bus_watchdog") == 0 and not bus.torque_enabled(1)


def test_motion_log_records_changes_only(clocked):
    bus, clock = clocked
    first = bus.motion_log()
    assert [(m, p) for _, m, p in first] == [(1, 2048), (2, 2048)]
    clock.t += 1.0
    assert bus.motion_log() == first  # nothing moved, nothing logged
    write(bus, 2, ADDR_GOAL_POSITION, 2100, 4)
    for _ in range(10):
        clock.t += 0.01
        bus.register(2, "present_position")
    log = bus.motion_log(2, since=first[-1][0] + 0.001)
    assert log and log[-1][2] == 2100 and all(a[0] < b[0] and a[2] < b[2] for a, b in zip(log, log[1:]))
    assert not bus.motion_log(1, since=first[-1][0] + 0.001)
    bus.set_present(1, position=1500)
    assert bus.motion_log(1)[-1][1:] == (1, 1500)


# ---------------------------------------------------------------- the driver (real SDK over the pty)


def test_timeout_rounding():
    assert watchdog_units(0.5) == 25 and watchdog_units(0.51) == 26 and watchdog_units(0.02) == 1
    assert watchdog_units(0.001) == 1 and watchdog_units(2.54) == 127
    for bad in (0, -1, 2.55):
        with pytest.raises(ValueError):
            watchdog_units(bad)
    assert watchdog_timeout_for_rate(10) == pytest.approx(DEFAULT_WATCHDOG_TIMEOUT_S) == pytest.approx(0.5)
    assert watchdog_timeout_for_rate(30) == pytest.approx(0.18)  # 5/30 s, rounded up to 20 ms
    assert watchdog_timeout_for_rate(100) == pytest.approx(0.1)  # floor
    assert watchdog_timeout_for_rate(1) == pytest.approx(2.54)  # the motor's maximum


def test_arm_read_and_disarm(bus, motors):
    assert motors.watchdog_state() == {1: 0, 2: 0} and motors.watchdog_timeout_s is None
    assert motors.arm_watchdog(0.51) == pytest.approx(0.52)
    assert bus.register(1, "bus_watchdog") == bus.register(2, "bus_watchdog") == 26
    assert motors.watchdog_state() == {1: 26, 2: 26}
    assert motors.watchdog_timeout_s == pytest.approx(0.52)
    for _ in range(8):  # a 10 Hz loop keeps it fed for 0.8 s > 0.52 s
        motors.write_goals(2100, 2000)
        motors.read_state()
        time.sleep(0.1)
    motors.check_watchdog()
    assert not bus.watchdog_tripped(1) and not bus.watchdog_tripped(2)
    assert motors.disarm_watchdog() == ()
    assert motors.watchdog_state() == {1: 0, 2: 0}
    with pytest.raises(ValueError):
        motors.arm_watchdog(3.0)


def test_a_stalled_loop_trips_it_and_the_driver_says_so(bus, motors):
    motors.arm_watchdog(0.1)
    motors.write_goals(2048 + 3000, 2048 - 3000)
    time.sleep(0.35)  # the control loop stalls
    assert bus.watchdog_tripped(1) and bus.watchdog_tripped(2)
    sync_writes = bus.instructions["sync_write"]
    with pytest.raises(MotorWatchdogTripped) as info:
        motors.write_goals(2048, 2048)  # the sync write would be dropped without a word: checked first
    assert info.value.motor_ids == (1, 2) and info.value.sides == ("left", "right")
    assert info.value.exit_code == 1 and "Bus Watchdog tripped" in str(info.value)
    assert bus.instructions["sync_write"] == sync_writes  # raised before sending goals into the void
    with pytest.raises(MotorWatchdogTripped):
        motors.check_watchdog()
    with pytest.raises(MotorWatchdogTripped):
        motors.arm_watchdog(0.5)  # must be cleared first
    assert motors.watchdog_state() == {1: -1, 2: -1}
    assert motors.disarm_watchdog() == (1, 2)
    motors.write_goals(2500, 2500)
    assert wait_until(lambda: motors.read_state().present_left == 2500)


def test_packets_that_queue_while_the_emulator_is_kept_waiting_trip_nothing(bus, motors):
    """The host feeds the watchdog every 50 ms while the emulator's thread is held up for 0.6 s
    (three times its 0.2 s timeout: in a bench process, its other threads holding the
    interpreter): the motor would have taken each packet as it came, so nothing trips. The
    same hold with the host silent does trip it."""
    motors.arm_watchdog(0.2)
    with bus._lock:  # the serving thread waits here with the first packet; the rest queue
        for k in range(12):
            motors.write_goals(2100 + k, 2000)
            time.sleep(0.05)
    motors.write_goals(2200, 2000)
    assert wait_until(lambda: motors.read_state().present_left == 2200)
    assert not bus.watchdog_tripped(1) and not bus.watchdog_tripped(2)
    with bus._lock:
        time.sleep(0.6)
    assert wait_until(lambda: bus.watchdog_tripped(1) and bus.watchdog_tripped(2))


def test_a_long_gap_without_a_trip_is_not_an_error(bus, motors):
    motors.arm_watchdog(0.5)
    time.sleep(0.3)  # over half the timeout: the driver checks, finds it armed, carries on
    motors.write_goals(2100, 2100)
    assert wait_until(lambda: motors.read_state().present_left == 2100)


def test_safe_stop_and_close_open_the_fingers_through_a_trip(bus):
    m = DynamixelTendonMotors.from_profile(PROFILE, port=bus.path)
    m.arm_watchdog(0.1)
    m.write_goals(3000, 1000)
    time.sleep(0.3)
    assert bus.watchdog_tripped(1)
    m.open_fingers()  # a safe stop: clears the trip, keeps the watchdog armed, opens
    # (a sync write gets no reply: wait for the emulator to have taken it)
    assert wait_until(lambda: bus.goal_position(1) == bus.goal_position(2) == PROFILE.open_position)
    assert m.watchdog_state() == {1: 5, 2: 5}
    time.sleep(0.3)
    assert bus.watchdog_tripped(2)  # nobody talking again
    m.close()
    assert m.opened_on_close is True
    assert abs(bus.present_position(1) - PROFILE.open_position) <= 30
    assert bus.register(1, "bus_watchdog") == bus.register(2, "bus_watchdog") == 0
    assert not bus.torque_enabled(1) and not bus.torque_enabled(2)


def test_watchdog_armed_context(bus, motors):
    with motors.watchdog_armed(0.2):
        assert bus.register(1, "bus_watchdog") == 10
    assert motors.watchdog_state() == {1: 0, 2: 0}
    with pytest.raises(RuntimeError):
        with motors.watchdog_armed(0.2):
            raise RuntimeError("trial failed")
    assert bus.register(2, "bus_watchdog") == 0


# ---------------------------------------------------------------- a client killed with SIGKILL

CLIENT = textwrap.dedent("""
    import sys, time
    from skingrip_cli.rig.dynamixel import DynamixelTendonMotors
    port, left, right, baud, arm, goal = sys.argv[1:7]
    m = DynamixelTendonMotors(port, left_id=int(left), right_id=int(right), baud=int(baud),
                              operating_mode="current_based_position", current_limit_ma=900,
                              profile_velocity=20)
    if arm == "1":
        m.arm_watchdog(0.5)
    goal = int(goal)
    m.write_goals(goal, goal)
    print("moving", flush=True)
    while True:  # a 10 Hz control loop
        m.write_goals(goal, goal)
        m.read_state()
        time.sleep(0.1)
""")


def run_and_kill(bus, *, arm: bool):
    """Start a client, let it move the tendons slowly, SIGKILL it; return (kill time, goal)."""
    goal = PROFILE.open_position + 20000  # about a minute at profile velocity 20
    proc = subprocess.Popen(
        [sys.executable, "-c", CLIENT, bus.path, str(PROFILE.ids.left), str(PROFILE.ids.right),
         str(PROFILE.baud), "1" if arm else "0", str(goal)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "moving", proc.stderr.read() if proc.poll() is not None else line
        time.sleep(0.8)
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    time.sleep(1.6)
    return t_kill, goal


def test_killed_client_the_watchdog_stops_the_tendons_within_1s(bus):
    t_kill, goal = run_and_kill(bus, arm=True)
    for mid in (PROFILE.ids.left, PROFILE.ids.right):
        log = bus.motion_log(mid)
        before = [e for e in log if t_kill - 0.3 <= e[0] <= t_kill]
        assert len(before) >= 5, "the tendon was not moving when the client died"
        after = [e for e in log if e[0] > t_kill + 1.0]
        assert after == [], f"motor {mid} still moved {after[-1][0] - t_kill:.2f} s after the kill"
        t_last, _, p_last = log[-1]
        assert t_last > t_kill  # it went on until the watchdog ran out ...
        assert t_last <= t_kill + 0.5 + 0.1  # ... and that is 0.5 s after the last instruction
        assert bus.present_position(mid) == p_last  # constant since
        assert abs(goal - p_last) > 10000  # stopped, far from where it was told to go
        assert bus.register(mid, "bus_watchdog") == -1
        assert bus.torque_enabled(mid)
    # the real SDK, as any client: a goal write now gets the Data Range Error ...
    port, ph = sdk.PortHandler(bus.path), sdk.PacketHandler(2.0)
    assert port.openPort() and port.setBaudRate(PROFILE.baud)
    try:
        result, error = ph.write4ByteTxRx(port, PROFILE.ids.left, ADDR_GOAL_POSITION, 2048)
        assert result == sdk.COMM_SUCCESS and error == 4
        value, result, error = ph.read1ByteTxRx(port, PROFILE.ids.left, ADDR_BUS_WATCHDOG)
        assert (result, error, value) == (sdk.COMM_SUCCESS, 0, 0xFF)
    finally:
        port.closePort()
    # ... and the next driver to connect finds the trip, clears it and can command again
    m = DynamixelTendonMotors.from_profile(PROFILE, port=bus.path)
    try:
        assert m.watchdog_tripped_on_connect == (PROFILE.ids.left, PROFILE.ids.right)
        assert m.watchdog_state() == {PROFILE.ids.left: 0, PROFILE.ids.right: 0}
        m.write_goals(PROFILE.open_position, PROFILE.open_position)
        assert wait_until(lambda: bus.goal_position(PROFILE.ids.left) == PROFILE.open_position)
    finally:
        m.close()


def test_killed_client_without_the_watchdog_the_tendons_keep_going(bus):
    """The control for the test above: the same kill, watchdog off, and the motion goes on."""
    t_kill, _ = run_and_kill(bus, arm=False)
    for mid in (PROFILE.ids.left, PROFILE.ids.right):
        assert [e for e in bus.motion_log(mid) if e[0] > t_kill + 1.0]
        assert bus.register(mid, "bus_watchdog") == 0
