"""Dynamixel: the emulator's Protocol 2.0 codec, and the real driver (dynamixel-sdk) against the emulator."""

from __future__ import annotations

import dynamixel_sdk as sdk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skingrip_cli.dynamixel_facts import decode_hardware_error
from skingrip_cli.emulators.dynamixel import (
    Decoder,
    DynamixelBusEmulator,
    crc16,
    encode,
    encode_status,
    stuff,
    unstuff,
)
from skingrip_cli.errors import (
    FaultError,
    MotorCommError,
    MotorFault,
    MotorGoalError,
    MotorModelMismatch,
    MotorRefused,
    MotorsDisconnected,
)
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.dynamixel import (
    ADDR_CURRENT_LIMIT,
    ADDR_OPERATING_MODE,
    DynamixelTendonMotors,
    decode_present,
    position_bytes,
    to_signed,
)
from waiting import wait_until

PROFILE = load_profile("skingrip").motors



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


# ---------------------------------------------------------------- BULK_READ / BULK_WRITE (SDK's GroupBulk*)


@pytest.fixture
def sdk_port(bus):
    """The bare SDK on the emulator's port (no driver: torque stays off until a test turns it on)."""
    port, ph = sdk.PortHandler(bus.path), sdk.PacketHandler(2.0)
    assert port.openPort() and port.setBaudRate(PROFILE.baud)
    yield port, ph
    port.closePort()


def test_bulk_read_packets_match_the_protocol_documents_example():
    # e-Manual, Protocol 2.0, Bulk Read (0x92): ID 1 Present Input Voltage (144, 2 bytes) = 119,
    # ID 2 Present Temperature (146, 1 byte) = 36; the instruction and both status packets.
    instruction = bytes.fromhex("ff ff fd 00 fe 0d 00 92 01 90 00 02 00 02 92 00 01 00 1a 05")
    assert encode(0xFE, 0x92, bytes([1, 0x90, 0, 2, 0, 2, 0x92, 0, 1, 0])) == instruction
    emu = DynamixelBusEmulator((1, 2))
    emu.set_register(1, "present_input_voltage", 119)
    emu.set_register(2, "present_temperature", 36)
    (packet,) = Decoder().feed(instruction)
    assert emu.handle(packet) == bytes.fromhex("ff ff fd 00 01 06 00 55 00 77 00 c3 69"
                                               "ff ff fd 00 02 05 00 55 00 24 8b a9")


def test_bulk_write_packet_matches_the_protocol_documents_example():
    # e-Manual, Protocol 2.0, Bulk Write (0x93): ID 1 Max Voltage Limit (32, 2 bytes) = 160,
    # ID 2 Temperature Limit (31, 1 byte) = 80. No status packet.
    instruction = bytes.fromhex("ff ff fd 00 fe 10 00 93 01 20 00 02 00 a0 00 02 1f 00 01 00 50 b7 68")
    assert encode(0xFE, 0x93, bytes([1, 0x20, 0, 2, 0, 0xA0, 0, 2, 0x1F, 0, 1, 0, 0x50])) == instruction
    emu = DynamixelBusEmulator((1, 2))
    emu.set_register(1, "max_voltage_limit", 140)
    emu.set_register(2, "temperature_limit", 70)
    (packet,) = Decoder().feed(instruction)
    assert emu.handle(packet) == b""
    assert emu.register(1, "max_voltage_limit") == 160 and emu.register(2, "temperature_limit") == 80


def test_group_bulk_read_answers_each_id_in_the_listed_order(bus, sdk_port):
    port, ph = sdk_port
    bus.set_present(2, position=3210)
    bus.set_register(1, "present_input_voltage", 118)
    gbr = sdk.GroupBulkRead(port, ph)
    # ID 2 before ID 1, different addresses and lengths: the SDK reads the status packets in this
    # order and drops packets of other IDs, so answers in any other order would time out.
    assert gbr.addParam(2, 132, 4) and gbr.addParam(1, 144, 2)
    assert gbr.txRxPacket() == sdk.COMM_SUCCESS
    assert gbr.getData(2, 132, 4) == 3210 and gbr.getData(1, 144, 2) == 118
    assert bus.instructions["bulk_read"] == 1
    # a whole block of the control table: Model Number (0) .. ID (7) in one 8-byte read
    gbr = sdk.GroupBulkRead(port, ph)
    assert gbr.addParam(1, 0, 8) and gbr.addParam(2, 144, 3)
    assert gbr.txRxPacket() == sdk.COMM_SUCCESS
    assert gbr.getData(1, 0, 2) == 1020 and gbr.getData(1, 6, 1) == 48 and gbr.getData(1, 7, 1) == 1
    assert gbr.getData(2, 146, 1) == 32


def test_group_bulk_read_with_a_missing_id(bus, sdk_port):
    port, ph = sdk_port
    gbr = sdk.GroupBulkRead(port, ph)
    assert gbr.addParam(1, 132, 4) and gbr.addParam(7, 132, 4) and gbr.addParam(2, 128, 4)
    sent = bus.status_sent
    assert gbr.txRxPacket() == sdk.COMM_RX_TIMEOUT  # ID 7 never answers
    assert bus.status_sent - sent == 2  # IDs 1 and 2 did, each with its own status packet
    assert not gbr.isAvailable(1, 132, 4)


def test_group_bulk_write_different_addresses_missing_id_and_the_eeprom_rule(bus, sdk_port):
    port, ph = sdk_port
    assert ph.write1ByteTxRx(port, 1, 64, 1)[0] == sdk.COMM_SUCCESS  # torque on for ID 1 only
    gbw = sdk.GroupBulkWrite(port, ph)
    assert gbw.addParam(1, 116, 4, position_bytes(2500))  # RAM, 4 bytes
    assert gbw.addParam(2, 31, 1, [70])  # EEPROM, torque off: allowed
    assert gbw.addParam(9, 65, 1, [1])  # nobody at ID 9
    assert gbw.txPacket() == sdk.COMM_SUCCESS
    assert wait_until(lambda: bus.goal_position(1) == 2500 and bus.register(2, "temperature_limit") == 70)
    assert wait_until(lambda: bus.present_position(1) == 2500)
    # torque on: EEPROM is locked (Access error, silently: no status for a bulk write); RAM is not
    errors = bus.write_errors[7]
    gbw = sdk.GroupBulkWrite(port, ph)
    assert gbw.addParam(1, 31, 1, [60]) and gbw.addParam(2, 65, 1, [1])
    assert gbw.txPacket() == sdk.COMM_SUCCESS
    assert wait_until(lambda: bus.register(2, "led") == 1)
    assert bus.register(1, "temperature_limit") == 80
    assert bus.write_errors[7] == errors + 1
    assert ph.write1ByteTxRx(port, 1, 64, 0)[0] == sdk.COMM_SUCCESS
    assert gbw.txPacket() == sdk.COMM_SUCCESS
    assert wait_until(lambda: bus.register(1, "temperature_limit") == 60)


def test_malformed_bulk_packets_change_nothing():
    emu = DynamixelBusEmulator((1, 2))
    for params in (b"", bytes([1, 116, 0]), bytes([1, 116, 0, 4, 0, 1, 2]), bytes([1, 65, 0, 0, 0])):
        (packet,) = Decoder().feed(encode(0xFE, 0x93, params))  # short, truncated data, length 0
        assert emu.handle(packet) == b""
    for params in (b"", bytes([1, 116, 0]), bytes([1, 116, 0, 4, 0, 1, 2])):  # not 5 bytes an entry
        (packet,) = Decoder().feed(encode(0xFE, 0x92, params))
        assert emu.handle(packet) == b""
    assert emu.goal_position(1) == 2048 and emu.register(1, "led") == 0
    # a well-formed entry asking for 0 bytes: that device answers with the Data Length error
    (packet,) = Decoder().feed(encode(0xFE, 0x92, bytes([1, 65, 0, 0, 0])))
    assert [(p.id, p.error) for p in Decoder().feed(emu.handle(packet))] == [(1, 5)]
    # the same ID twice: only its first entry counts
    (packet,) = Decoder().feed(encode(0xFE, 0x93, bytes([1, 65, 0, 1, 0, 1, 1, 65, 0, 1, 0, 0])))
    emu.handle(packet)
    assert emu.register(1, "led") == 1
    (packet,) = Decoder().feed(encode(0xFE, 0x92, bytes([2, 132, 0, 4, 0, 2, 0, 0, 2, 0])))
    assert [(p.id, len(p.data)) for p in Decoder().feed(emu.handle(packet))] == [(2, 4)]


def test_the_sync_read_waits_for_each_status_packet_instead_of_polling_the_port(motors, monkeypatch):
    # the SDK's rxPacket reads the port (timeout 0) in a loop until a status packet is complete;
    # after await_status has waited for the bytes, a packet takes a read or two, not one per spin
    import serial

    reads = []
    real_read = serial.Serial.read

    def counted(self, size=1):
        reads.append(size)
        return real_read(self, size)

    monkeypatch.setattr(serial.Serial, "read", counted)
    motors.write_goals(2100, 2000)
    assert motors.write_unconfirmed
    for _ in range(20):
        reads.clear()
        motors.read_state()
        assert len(reads) <= 6, len(reads)  # two status packets: header, then the rest, each
    assert not motors.write_unconfirmed


def test_await_status_gives_up_at_the_sdk_packet_timeout(bus):
    from skingrip_cli.rig.dynamixel import await_status

    port = sdk.PortHandler(bus.path)
    assert port.openPort() and port.setBaudRate(PROFILE.baud)
    try:
        bus.stop_answering(True)
        port.setPacketTimeout(11)  # as an instruction sets it; nobody answers
        await_status(port)
        assert port.isPacketTimeout()  # it returned at the SDK's own timeout, not before
    finally:
        bus.stop_answering(False)
        port.closePort()
