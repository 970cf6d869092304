"""``skingrip motors setup``: new XM430s, one at a time, from the factory state (ID 1, 57,600
baud, Position Control Mode) to the profile's IDs, baud rate, mode and limits, against the
Dynamixel bus emulator through the ROBOTIS SDK; then doctor passes."""

from __future__ import annotations

import sys

import pexpect
import pytest

from skingrip_cli.emulators.capboard import CapBoardEmulator
from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator, EmulatedXM430
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.motor_setup import MotorSetupRefused, set_up_motor, set_up_tendon_motors
from skingrip_cli.usecases.doctor import PASS, all_passed, run_doctor
from terminal import Terminal, words

SKINGRIP = load_profile("skingrip")
MOTORS = SKINGRIP.motors


@pytest.fixture
def empty_bus():
    bus = DynamixelBusEmulator(()).start()  # nothing connected yet
    yield bus
    bus.stop()


def _profiled(bus, mid: int) -> dict:
    return {name: bus.register(mid, name) for name in ("id", "baud_rate", "operating_mode", "current_limit",
                                                         "return_delay_time", "min_position_limit", "max_position_limit")}


def _one_at_a_time(bus, left, right):
    """The operator's hands: only the left motor, only the right, then both."""
    def ready(step):
        if step == "left":
            bus.connect(left)
        elif step == "right":
            bus.disconnect(left.id)
            bus.connect(right)
        else:
            bus.connect(left)
    return ready


def test_two_factory_motors_take_the_profiles_ids_baud_mode_and_limits_then_doctor_passes(empty_bus):
    left, right = DynamixelBusEmulator.factory_motor(), DynamixelBusEmulator.factory_motor()
    done, models = set_up_tendon_motors(empty_bus.path, MOTORS, _one_at_a_time(empty_bus, left, right))
    assert [d.side for d in done] == ["left", "right"] and models == {"left": 1020, "right": 1020}
    assert all(d.found.motor_id == 1 and d.found.baud == 57600 for d in done)  # both came from the factory
    assert done[0].changed == ("operating mode", "return delay time", "current limit")  # ID 1 already
    assert done[1].changed == ("operating mode", "return delay time", "current limit", "ID")
    want = {"baud_rate": 1, "operating_mode": 5, "current_limit": round(900 / 2.69), "return_delay_time": 0,
            "min_position_limit": 0, "max_position_limit": 4095}  # position limits: unused in mode 5
    assert _profiled(empty_bus, 1) == {"id": 1, **want} and _profiled(empty_bus, 2) == {"id": 2, **want}
    assert done[1].read_back == {"operating mode": 5, "return delay time": 0, "current limit": 335, "ID": 2, "baud rate": 1}
    with CapBoardEmulator.from_profile(SKINGRIP, lambda: [400.0] * 8) as cap:
        checks = run_doctor(SKINGRIP, capacitance_port=cap.path, motor_port=empty_bus.path, check_robot_too=False,
                            sensor_seconds=0.5)
    assert all_passed(checks), [c for c in checks if c.status != PASS]
    assert {c.name for c in checks if c.status == PASS} >= {"motor 1 (left)", "motor 2 (right)"}


def test_a_motor_left_at_another_id_and_baud_rate_is_found_and_set_to_the_profile(empty_bus):
    used = EmulatedXM430(7, baud=1_000_000)  # from another project: ID 7 at 1,000,000 baud
    empty_bus.connect(used)
    done = set_up_motor(empty_bus.path, MOTORS, "right")
    assert (done.found.motor_id, done.found.baud) == (7, 1_000_000)
    assert "ID" in done.changed and "baud rate" in done.changed
    assert _profiled(empty_bus, 2)["baud_rate"] == 1 and _profiled(empty_bus, 2)["operating_mode"] == 5


def test_what_it_refuses_changing_nothing(empty_bus):
    a, b = DynamixelBusEmulator.factory_motor(), DynamixelBusEmulator.factory_motor()
    empty_bus.connect(a)
    empty_bus.connect(b)  # both out of the box on the bus: two motors on ID 1
    with pytest.raises(MotorSetupRefused, match="arrive corrupt: two motors on one ID answer at once"):
        set_up_motor(empty_bus.path, MOTORS, "left")
    assert a.get("operating_mode") == b.get("operating_mode") == 3  # untouched
    empty_bus.disconnect(1)
    empty_bus.connect(EmulatedXM430(3, baud=57600))  # two motors, two IDs
    with pytest.raises(MotorSetupRefused, match=r"2 motors answer at 57600 baud \(IDs 1, 3\): connect only the one"):
        set_up_motor(empty_bus.path, MOTORS, "left")
    empty_bus.disconnect(3)
    set_up_motor(empty_bus.path, MOTORS, "left")
    with pytest.raises(MotorSetupRefused, match="already set up as the left one .*: connect only the right motor"):
        set_up_motor(empty_bus.path, MOTORS, "right")  # the operator left the first one connected
    assert empty_bus.register(1, "id") == 1
    empty_bus.disconnect(1)
    with pytest.raises(MotorSetupRefused, match="no motor answers .* at any baud rate"):
        set_up_motor(empty_bus.path, MOTORS, "right")


def test_motors_setup_at_a_terminal(empty_bus, tmp_path):
    """The command as the operator runs it: a prompt per motor, the motors swapped between them."""
    left, right = DynamixelBusEmulator.factory_motor(), DynamixelBusEmulator.factory_motor()
    child = Terminal(sys.executable, ["-m", "skingrip_cli", "motors", "setup", "--port", empty_bus.path],
                     timeout=60, encoding="utf-8", dimensions=(24, 80))
    try:
        child.expect(words("Connect ONLY the left tendon motor"))
        empty_bus.connect(left)
        child.sendline("")
        child.expect(words("Now connect ONLY the right tendon motor"))
        empty_bus.disconnect(1)
        empty_bus.connect(right)
        child.sendline("")
        child.expect(words("Connect both motors"))
        empty_bus.connect(left)
        child.sendline("")
        child.expect(words(r"both motors answer at 57,600 baud: left ID 1, right ID 2"))
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert child.exitstatus == 0
    shown = "".join(child.shown.text().split())  # the screen wraps at 80 columns, mid-word
    for line in ("left motor (found as ID 1 at 57,600 baud; set operating mode, return delay time, current limit): "
                 "reads back operating mode 5, return delay time 0, current limit 335, ID 1, baud rate 1",
                 "right motor (found as ID 1 at 57,600 baud; set operating mode, return delay time, current limit, ID)",
                 "Next: skingrip devices set --effector skingrip --motor-port"):
        assert "".join(line.split()) in shown, child.shown.text()
    assert empty_bus.register(2, "operating_mode") == 5 and empty_bus.register(1, "operating_mode") == 5
    assert empty_bus.register(2, "id") == 2 and empty_bus.register(1, "id") == 1


def test_motors_setup_refusal_is_one_line_exit_2(empty_bus):
    a, b = DynamixelBusEmulator.factory_motor(), DynamixelBusEmulator.factory_motor()
    empty_bus.connect(a)
    empty_bus.connect(b)
    child = Terminal(sys.executable, ["-m", "skingrip_cli", "motors", "setup", "--port", empty_bus.path],
                     timeout=60, encoding="utf-8", dimensions=(24, 80))
    try:
        child.expect(words("Connect ONLY the left tendon motor"))
        child.sendline("")
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert child.exitstatus == 2
    shown = child.shown.text()
    assert "two motors on one ID" in " ".join(shown.split()) and "Traceback" not in shown
    assert a.get("operating_mode") == 3


def test_both_together_must_be_the_profiles_model(empty_bus):
    from skingrip_cli.rig.motor_setup import check_both

    empty_bus.connect(EmulatedXM430(1, baud=57600))
    empty_bus.connect(EmulatedXM430(2, baud=57600, model_number=1060))  # an XL430 plugged in as the right one
    with pytest.raises(MotorSetupRefused, match=r"the right one is model 1060, not the XM430-W350-T \(1020\)"):
        check_both(empty_bus.path, MOTORS)
