"""Dynamixel: the emulator's Protocol 2.0 codec, and the real driver (dynamixel-sdk) against the emulator."""

from __future__ import annotations

import time

import dynamixel_sdk as sdk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skingrip_cli.errors import FaultError
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.dynamixel import (
    ADDR_CURRENT_LIMIT,
    ADDR_OPERATING_MODE,
    MotorCommError,
    MotorFault,
    MotorGoalError,
    MotorModelMismatch,
    MotorRefused,
    MotorsDisconnected,
    DynamixelTendonMotors,
    decode_hardware_error,
    decode_present,
    position_bytes,
    to_signed,
)
from skingrip_cli.rig.dynamixel_emulator import (
    Decoder,
    DynamixelBusEmulator,
    crc16,
    encode,
    encode_status,
    stuff,
    unstuff,
)

PROFILE = load_profile("skingrip").motors


def wait_until(pred, timeout=5.0, poll=0.005):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll)
    return bool(pred())


@pytest.fixture
def bus():
    emu = DynamixelBusEmulator.from_profile(PROFILE).start()
    yield emu
    emu.stop()


@pytest.fixture
def motors(bus):
    m = DynamixelTendonMotors.from_profile(PROFILE, port=bus.path)
    yield m
    try:
        m.close()
    except FaultError:
        pass


# ---------------------------------------------------------------- codec (emulator side)


def test_crc_and_packets_match_the_protocol_documents_examples():
    # Ping of ID 1 and its status (model 1030, firmware 0x26), as printed in the Protocol 2.0 manual.
    assert encode(1, 0x01) == bytes.fromhex("ff ff fd 00 01 03 00 01 19 4e")
    assert encode_status(1, 0, bytes([0x06, 0x04, 0x26])) == bytes.fromhex("ff ff fd 00 01 07 00 55 00 06 04 26 65 5d")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64).map(lambda b: b.replace(b"\x00", b"\xff")))
def test_crc_agrees_with_the_sdk(data):
    assert crc16(data) == sdk.PacketHandler(2.0).updateCRC(0, list(data), len(data))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55, 0x01]), max_size=40).map(bytes))
def test_stuffing_round_trip(body):
    stuffed = stuff(body)
    assert unstuff(stuffed) == body
    # after stuffing, every FF FF FD is followed by the stuffed FD
    for i in range(len(stuffed) - 2):
        if stuffed[i:i + 3] == b"\xff\xff\xfd":
            assert stuffed[i + 3:i + 4] == b"\xfd"
    packets = Decoder().feed(b"\x00garbage" + encode(3, 0x03, body) + encode(4, 0x01))
    assert [(p.id, p.instruction, p.params, p.crc_ok) for p in packets] == [(3, 3, body, True), (4, 1, b"", True)]


def test_decoder_flags_bad_crc_and_resynchronises():
    bad = bytearray(encode(1, 0x01))
    bad[-1] ^= 0xFF
    packets = Decoder().feed(bytes(bad) + encode(2, 0x01))
    assert [(p.id, p.crc_ok) for p in packets] == [(1, False), (2, True)]


def test_signed_conversions():
    assert to_signed(0xFFFF, 2) == -1 and to_signed(0x7FFF, 2) == 32767
    assert to_signed(0xFFFDFFFF, 4) == -131073
    assert position_bytes(-131073) == [0xFF, 0xFF, 0xFD, 0xFF]  # contains FF FF FD: stuffed on the wire
    raw = (-5 & 0xFFFF).to_bytes(2, "little") + (-12 & 0xFFFFFFFF).to_bytes(4, "little") + (70000).to_bytes(4, "little")
    assert decode_present(raw) == (-5, -12, 70000)
    assert decode_hardware_error(0x21) == ("input_voltage", "overload")
    assert decode_hardware_error(0x3D) == ("input_voltage", "overheating", "motor_encoder", "electrical_shock", "overload")


# ---------------------------------------------------------------- the driver over the SDK


def test_connect_pings_checks_model_and_configures(bus, motors):
    assert bus.instructions["ping"] == 2
    for mid in (1, 2):
        assert bus.register(mid, "operating_mode") == 5  # current-based position
        assert bus.register(mid, "return_delay_time") == 0
        assert bus.register(mid, "current_limit") == round(900 / 2.69)
        assert bus.register(mid, "goal_current") == round(900 / 2.69)
        assert bus.register(mid, "profile_velocity") == 200
        assert bus.torque_enabled(mid)
        assert bus.goal_position(mid) == bus.present_position(mid)  # no jump at torque on


def test_eeprom_is_only_written_when_it_differs(bus):
    DynamixelTendonMotors.from_profile(PROFILE, port=bus.path).close()
    eeprom = {a: n for a, n in bus.writes_by_address.items() if a < 64}
    assert set(eeprom) == {9, 11, 38}  # return delay, operating mode, current limit: they differed
    ram = bus.writes_by_address[64]
    DynamixelTendonMotors.from_profile(PROFILE, port=bus.path).close()
    # second time round the EEPROM already holds the settings: not written again (RAM is)
    assert {a: n for a, n in bus.writes_by_address.items() if a < 64} == eeprom
    assert bus.writes_by_address[64] > ram


def test_wrong_model_is_refused():
    with DynamixelBusEmulator((1, 2), model_number=1060) as emu:
        with pytest.raises(MotorModelMismatch, match="model 1060, the profile expects 1020"):
            DynamixelTendonMotors.from_profile(PROFILE, port=emu.path)


def test_missing_motor_is_named():
    with DynamixelBusEmulator((1,)) as emu:
        with pytest.raises(MotorCommError, match=r"tendon motor 2 \(right\) does not answer"):
            DynamixelTendonMotors.from_profile(PROFILE, port=emu.path, retries=1)


def test_wrong_baud_gets_no_answer():
    with DynamixelBusEmulator((1, 2), baud=1_000_000) as emu:
        with pytest.raises(MotorCommError, match="does not answer .* at 57600 baud"):
            DynamixelTendonMotors.from_profile(PROFILE, port=emu.path, retries=1)
        assert emu.baud_mismatch_bytes > 0


def test_sync_write_and_sync_read_round_trip(bus, motors):
    motors.write_goals(2400, 1700)
    assert wait_until(lambda: bus.goal_position(1) == 2400 and bus.goal_position(2) == 1700)

    def arrived():
        s = motors.read_state()
        return s.present_left == 2400 and s.present_right == 1700

    assert wait_until(arrived)
    state = motors.read_state()
    assert state.hardware_error_left == state.hardware_error_right == 0
    r = motors.last_readings
    assert r[1].velocity == 0 and r[1].error == 0


def test_moving_motor_reports_signed_velocity_and_current(bus, motors):
    motors.write_goals(2048 - 3000, 2048 + 3000)
    seen = []

    def moving():
        motors.read_state()
        r = motors.last_readings
        seen.append((r[1].velocity, r[2].velocity, r[1].current_ma, r[2].current_ma))
        return r[1].velocity < 0 < r[2].velocity

    assert wait_until(moving)
    v1, v2, c1, c2 = seen[-1]
    assert c1 < 0 < c2  # current follows the direction of travel
    assert abs(c1) <= 900 + 2.69 and abs(c2) <= 900 + 2.69  # within the current limit


def test_byte_stuffing_both_ways(bus, motors):
    # -131073 is FF FF FD FF on the wire: the SDK stuffs the sync write, the emulator unstuffs it ...
    motors.write_goals(-131073, 2048)
    assert wait_until(lambda: bus.goal_position(1) == -131073)
    # ... and the emulator stuffs a status packet whose present position is FF FF FD FF; the SDK unstuffs it.
    wire = encode_status(1, 0, bytes(position_bytes(-131073)))
    assert b"\xff\xff\xfd\xfd\xff" in wire and wire[5] == 3 + 4 + 1 + 1  # LEN counts the stuffed byte
    bus.follow_goal = False
    motors.open_wait_s = 0.1  # close() would wait for fingers that no longer follow
    motors.write_goals(2048, 2048)
    bus.set_present(1, position=-131073)
    bus.set_present(2, position=2048)
    assert wait_until(lambda: motors.read_state().present_left == -131073)


def test_eeprom_write_with_torque_on_surfaces_access_error(bus, motors):
    with pytest.raises(MotorRefused, match="access error") as info:
        motors.write_register(1, ADDR_OPERATING_MODE, 1, 3)
    assert info.value.error_name == "access" and info.value.motor_id == 1
    assert bus.register(1, "operating_mode") == 5  # unchanged
    with pytest.raises(MotorRefused, match="access"):
        motors.write_register(2, ADDR_CURRENT_LIMIT, 2, 100)


def test_out_of_range_value_surfaces_data_range_error(bus, motors):
    with pytest.raises(MotorRefused) as info:
        motors.write_register(1, 65, 1, 7)  # LED takes 0/1
    assert info.value.error_name == "data range"


def test_crc_corruption_is_retried_then_raised(bus, motors):
    bus.corrupt_crc(1)
    motors.read_state()
    assert motors.counters.retries >= 1
    bus.corrupt_crc(None)
    with pytest.raises(MotorCommError, match="after 4 attempts") as info:
        motors.read_state()
    assert info.value.attempts == 4 and info.value.result == sdk.COMM_RX_CORRUPT
    bus.clear_faults()
    assert motors.read_state().present_left == 2048


def test_silent_bus_raises_comm_error(bus, motors):
    bus.stop_answering()
    with pytest.raises(MotorCommError) as info:
        motors.read_state()
    assert info.value.result == sdk.COMM_RX_TIMEOUT
    bus.stop_answering(False)
    motors.read_state()


def test_overload_raises_motor_fault_with_decoded_bits(bus, motors):
    bus.inject_overload(2)
    with pytest.raises(MotorFault) as info:
        motors.read_state()
    fault = info.value
    assert fault.motor_id == 2 and fault.side == "right"
    assert fault.bits == 0x20 and fault.names == ("overload",)
    assert fault.state.hardware_error_right == 0x20 and fault.state.hardware_error_left == 0
    assert "overload" in str(fault) and fault.exit_code == 1
    assert not bus.torque_enabled(2)  # the Shutdown register turned torque off
    # reported, not raised, when asked
    motors.raise_on_fault = False
    assert motors.read_state().hardware_error_right == 0x20
    # a reboot clears it; configure brings torque back
    motors.reboot(2)
    motors.configure()
    motors.raise_on_fault = True
    assert motors.read_state().hardware_error_right == 0
    assert bus.torque_enabled(2)


def test_connect_refuses_a_motor_already_in_fault(bus):
    bus.inject_hardware_error(1, 0x04)
    with pytest.raises(MotorFault, match="overheating"):
        DynamixelTendonMotors.from_profile(PROFILE, port=bus.path)


def test_goal_outside_range_is_refused_before_the_wire(motors):
    with pytest.raises(MotorGoalError):
        motors.write_goals(2_000_000, 2048)
    with pytest.raises(MotorGoalError):
        motors.write_goals(2048, 1.5)


def test_close_opens_fingers_then_turns_torque_off(bus):
    m = DynamixelTendonMotors.from_profile(PROFILE, port=bus.path)
    m.write_goals(3000, 1000)
    assert wait_until(lambda: bus.present_position(1) == 3000)
    m.close()
    assert m.opened_on_close is True
    assert bus.goal_position(1) == bus.goal_position(2) == PROFILE.open_position
    assert abs(bus.present_position(1) - PROFILE.open_position) <= 30
    assert not bus.torque_enabled(1) and not bus.torque_enabled(2)
    m.close()  # idempotent
    # the port was released: a new driver can connect
    DynamixelTendonMotors.from_profile(PROFILE, port=bus.path).close()


def test_present_model_drives_the_readings():
    calls = []

    def model(motor_id, goal, dt):
        calls.append(motor_id)
        return goal - 100, 250.0

    with DynamixelBusEmulator.from_profile(PROFILE, present_model=model) as emu:
        m = DynamixelTendonMotors.from_profile(PROFILE, port=emu.path, open_wait_s=0.1)
        try:
            m.write_goals(2600, 2600)
            assert wait_until(lambda: m.read_state().present_left == 2500)
            s = m.read_state()
            assert s.present_right == 2500 and abs(s.current_left_ma - 250.0) < 2.69
            assert set(calls) == {1, 2}
        finally:
            m.close()


def test_unplugged_bus_raises_disconnected(bus, motors):
    bus.unplug()
    with pytest.raises(MotorsDisconnected):
        for _ in range(3):
            motors.read_state()
    with pytest.raises(FaultError):
        motors.close()
