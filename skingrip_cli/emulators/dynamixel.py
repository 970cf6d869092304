"""Dynamixel Protocol 2.0 bus emulator on a pseudo-terminal: XM430-W350-T motors that answer.

This plays the motors, so it has its own packet codec written from the Protocol 2.0 description
(it never imports dynamixel_sdk; the driver side, :mod:`skingrip_cli.rig.dynamixel`, uses the
SDK unpatched, and the tests drive one through the other). The status error numbers, the Alert
bit, the Hardware Error Status bits and the units are the e-Manual's, from
:mod:`skingrip_cli.dynamixel_facts`, which the driver reads too.

Wire format (instruction and status packets)::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM... | CRC_L CRC_H

``LEN`` counts INST, the parameters (after stuffing) and the CRC. A status packet has
``INST = 0x55`` followed by an ERROR byte (bit 7 = Alert: the device has a hardware error, see
Hardware Error Status; bits 0-6 = error number: 1 result fail, 2 instruction, 3 CRC,
4 data range, 5 data length, 6 data limit, 7 access). Byte stuffing: whenever ``FF FF FD``
occurs from INST to the last parameter, an extra ``FD`` follows it; the receiver drops it. The
CRC is CRC-16 with polynomial 0x8005 (initial value 0, not reflected, no final XOR) over every
byte from the header to the last parameter, after stuffing; sent low byte first.

The devices: a stateful XM430 control table per ID (EEPROM area below address 64, writable only
with torque off, else the Access error; RAM from 64), the instructions PING, READ, WRITE,
SYNC_READ, SYNC_WRITE, BULK_READ, BULK_WRITE and REBOOT, the Bus Watchdog (98), Status Return
Level, Return Delay Time, and the baud rate
(a client that opened the port at another baud rate gets no answer, as on a real bus). Present
position follows the goal at the profile velocity; a caller can supply its own
``present_model(id, goal, dt) -> (position, current_ma)`` (the simulator's finger physics),
read goals with :meth:`DynamixelBusEmulator.goal_position` and drive
:meth:`DynamixelBusEmulator.set_present`.

BULK_READ (0x92) / BULK_WRITE (0x93), from the e-Manual's Protocol 2.0 page
(emanual.robotis.com/docs/en/dxl/protocol2/, "Bulk Read (0x92)", "Bulk Write (0x93)") and the
SDK's ``Protocol2PacketHandler.bulkReadTx`` / ``bulkWriteTxOnly`` and ``GroupBulkRead`` /
``GroupBulkWrite`` (ROBOTIS-GIT/DynamixelSDK, python/src/dynamixel_sdk/): both go to the
broadcast ID 0xFE. BULK_READ's parameters are ``[ID, ADDR_L, ADDR_H, LEN_L, LEN_H]`` per device;
"Status Packet will be returned in order, according to input ID in the Instruction Packet", each
device with its own status packet (the SDK's ``GroupBulkRead.rxPacket`` reads them with
``readRx`` in the order it listed them, dropping packets of other IDs). BULK_WRITE's parameters
are ``[ID, ADDR_L, ADDR_H, LEN_L, LEN_H, data x LEN]`` per device and it gets no status packet.
"The same ID cannot be used multiple times": the emulator acts on an ID's first entry only (the
Protocol 1.0 page's Bulk Read says "only the first designated parameter will be processed"; the
2.0 page says nothing more). Each entry is applied with the same rules as a WRITE/READ (EEPROM
locked while torque is on, partial registers refused). A device named in a BULK_READ that is not
on the bus does not answer; the devices after it still answer (the manual does not say what a
real device does when the one before it stays silent; the SDK stops at the first timeout anyway).

Bus Watchdog (98), from the XM430-W350 e-Manual (emanual.robotis.com/docs/en/dxl/x/xm430-w350/,
"Bus Watchdog(98)"; source ROBOTIS-GIT/emanual _includes/en/dxl/control_table_buswatchdog.md):
0 = off (and "Clear Bus Watchdog Error"), 1..127 = on, unit 20 ms, -1 = "Bus Watchdog Error
Status"; available from firmware v38 (this emulator reports 48). "The communication is defined as
all the Instruction Packet in the DYNAMIXEL Protocol"; the function "monitors the communication
interval (time) ... when Torque Enable(64) is '1'"; "If the measured communication interval
(time) is larger than the set value of Bus Watchdog(98), the DYNAMIXEL will stop. Bus
Watchdog(98) will be changed to '-1'". Then "the Goal Value (Goal PWM(100), Goal Current(102),
Goal Velocity(104), Goal Position(116)) will be changed to read-only-access", a write to one gets
"the Data Range Error" (4) in the status packet, and writing 0 to Bus Watchdog clears the error.
The manual's example (velocity mode) adds: "When it stops, the Profile Acceleration(108) and
Profile Velocity(112) are applied as '0'", and after the clear the motor moves again only when
a new goal is written. So here: a trip stops the motor at once where it is (no deceleration
ramp) and it holds that position, torque still on, until a goal value is written after the
clear. What the manual leaves open, and how the emulator decides it (the stricter reading, so a
test against it errs towards a trip): an instruction packet resets a device's timer when its
CRC is good and it is addressed to that device's ID or to the broadcast ID (SYNC/BULK
instructions, broadcast PING/WRITE); a packet for another ID or with a bad CRC does not. Writing
1..127 while in the error state is refused with the Data Range Error (only 0 is documented to
clear it). The watchdog runs on the emulator's clock even when no packet arrives (the serving
thread checks every few milliseconds), and a trip is placed at the exact instant the interval
ran out, so the motion stops there. This process can be kept waiting (for the interpreter, by
its other threads) while the host's packets queue on the port, where the motor would have taken
each as it came: so a watchdog runs out only where the port was seen empty past its timeout
(the serving thread looks every few ms: a host that stalls still trips it within a few ms), and
a packet found waiting resets the timer when it is handled.

:meth:`DynamixelBusEmulator.motion_log` gives the ``(time, id, present position)`` record of
every change of a motor's Present Position (132), thread-safe, for tests that check a motor
stopped (the initial positions are its first entries).

Fault hooks: :meth:`~DynamixelBusEmulator.stop_answering`, :meth:`~DynamixelBusEmulator.corrupt_crc`,
:meth:`~DynamixelBusEmulator.inject_overload` (hardware error bit 5 + Alert; torque off as the
Shutdown register says), :meth:`~DynamixelBusEmulator.inject_hardware_error`,
:meth:`~DynamixelBusEmulator.unplug`.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from skingrip_cli.dynamixel_facts import (
    ALERT_BIT,
    BAUD_INDEX,
    BAUD_RATES,
    CURRENT_UNIT_MA,
    ERR_ACCESS,
    ERR_CRC,
    ERR_DATA_LENGTH,
    ERR_DATA_LIMIT,
    ERR_DATA_RANGE,
    ERR_INSTRUCTION,
    ERR_RESULT_FAIL,
    OVERLOAD_BIT,
    VELOCITY_UNIT_RPM,
    WATCHDOG_TRIPPED,
    WATCHDOG_UNIT_S,
    XM430_W350_MODEL,
)
from skingrip_cli.emulators.pty import PtyDevice

# ---------------------------------------------------------------- codec

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_PACKET = 1024

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REG_WRITE = 0x04
INST_ACTION = 0x05
INST_FACTORY_RESET = 0x06
INST_REBOOT = 0x08
INST_CLEAR = 0x10
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_FAST_SYNC_READ = 0x8A
INST_BULK_READ = 0x92
INST_BULK_WRITE = 0x93
INSTRUCTION_NAMES = {
    INST_PING: "ping", INST_READ: "read", INST_WRITE: "write", INST_REG_WRITE: "reg_write",
    INST_ACTION: "action", INST_FACTORY_RESET: "factory_reset", INST_REBOOT: "reboot",
    INST_CLEAR: "clear", INST_STATUS: "status", INST_SYNC_READ: "sync_read",
    INST_SYNC_WRITE: "sync_write", INST_FAST_SYNC_READ: "fast_sync_read",
    INST_BULK_READ: "bulk_read", INST_BULK_WRITE: "bulk_write",
}

def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16, polynomial 0x8005, MSB first, initial 0, no final XOR (Protocol 2.0's CRC)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def stuff(body: bytes) -> bytes:
    """Insert 0xFD after every FF FF FD in ``body`` (INST..last parameter)."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-2] == 0xFF and out[-3] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Drop the 0xFD that follows every FF FF FD (inverse of :func:`stuff`)."""
    out = bytearray()
    i = 0
    n = len(body)
    while i < n:
        b = body[i]
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-2] == 0xFF and out[-3] == 0xFF and i + 1 < n and body[i + 1] == 0xFD:
            i += 1  # skip the stuffed byte
        i += 1
    return bytes(out)


def encode(packet_id: int, instruction: int, params: bytes = b"", *, corrupt: bool = False) -> bytes:
    """One packet: header, ID, length, stuffed INST+params, CRC (``corrupt`` flips the CRC)."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([packet_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    if corrupt:
        crc ^= 0xFFFF
    return head + body + bytes([crc & 0xFF, crc >> 8])


def encode_status(packet_id: int, error: int, params: bytes = b"", *, corrupt: bool = False) -> bytes:
    return encode(packet_id, INST_STATUS, bytes([error]) + bytes(params), corrupt=corrupt)


@dataclass(frozen=True)
class Packet:
    """A decoded packet (stuffing removed). ``crc_ok`` False: the bytes arrived but the CRC failed."""

    id: int
    instruction: int
    params: bytes
    crc_ok: bool = True

    @property
    def error(self) -> int:
        """Status packets: the error byte."""
        return self.params[0] if self.instruction == INST_STATUS and self.params else 0

    @property
    def data(self) -> bytes:
        """Status packets: the parameters after the error byte."""
        return self.params[1:] if self.instruction == INST_STATUS else self.params


class Decoder:
    """Splits a byte stream into packets. Feed bytes; get back complete packets."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bytes_skipped = 0

    def feed(self, data: bytes) -> list[Packet]:
        self._buf += data
        out: list[Packet] = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 3 if len(buf) >= 3 else len(buf)  # a header may straddle two reads
                self.bytes_skipped += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.bytes_skipped += start
                del buf[:start]
            if len(buf) < 7:
                break
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > MAX_PACKET:
                self.bytes_skipped += 1
                del buf[:1]
                continue
            total = 7 + length
            if len(buf) < total:
                break
            raw = bytes(buf[:total])
            del buf[:total]
            crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
            body = unstuff(raw[7:-2])
            out.append(Packet(raw[4], body[0], bytes(body[1:]), crc_ok))
        return out


# ---------------------------------------------------------------- XM430 control table


@dataclass(frozen=True)
class Register:
    name: str
    address: int
    size: int
    writable: bool
    default: int
    lo: int = 0
    hi: int = 0
    signed: bool = False
    values: tuple[int, ...] | None = None  # allowed values, if not a range


def _r(name, address, size, default=0, lo=0, hi=0, signed=False, values=None):
    return Register(name, address, size, True, default, lo, hi, signed, values)


def _ro(name, address, size, default=0, signed=False):
    return Register(name, address, size, False, default, signed=signed)


EEPROM_END = 64
TABLE_SIZE = 148
XM430_REGISTERS: tuple[Register, ...] = (
    _ro("model_number", 0, 2, XM430_W350_MODEL),
    _ro("model_information", 2, 4),
    _ro("firmware_version", 6, 1, 48),
    _r("id", 7, 1, 1, 0, 252),
    _r("baud_rate", 8, 1, 1, 0, 7),
    _r("return_delay_time", 9, 1, 250, 0, 254),
    _r("drive_mode", 10, 1, 0, 0, 13),
    _r("operating_mode", 11, 1, 3, values=(0, 1, 3, 4, 5, 16)),
    _r("secondary_id", 12, 1, 255, 0, 255),
    _r("protocol_type", 13, 1, 2, 1, 2),
    _r("homing_offset", 20, 4, 0, -1_044_479, 1_044_479, signed=True),
    _r("moving_threshold", 24, 4, 10, 0, 1023),
    _r("temperature_limit", 31, 1, 80, 0, 100),
    _r("max_voltage_limit", 32, 2, 160, 95, 160),
    _r("min_voltage_limit", 34, 2, 95, 95, 160),
    _r("pwm_limit", 36, 2, 885, 0, 885),
    _r("current_limit", 38, 2, 1193, 0, 1193),
    _r("velocity_limit", 44, 4, 200, 0, 1023),
    _r("max_position_limit", 48, 4, 4095, 0, 4095),
    _r("min_position_limit", 52, 4, 0, 0, 4095),
    _r("startup_configuration", 60, 1, 0, 0, 3),
    _r("shutdown", 63, 1, 52, 0, 255),
    _r("torque_enable", 64, 1, 0, 0, 1),
    _r("led", 65, 1, 0, 0, 1),
    _r("status_return_level", 68, 1, 2, 0, 2),
    _ro("registered_instruction", 69, 1),
    _ro("hardware_error_status", 70, 1),
    _r("velocity_i_gain", 76, 2, 1920, 0, 16383),
    _r("velocity_p_gain", 78, 2, 100, 0, 16383),
    _r("position_d_gain", 80, 2, 0, 0, 16383),
    _r("position_i_gain", 82, 2, 0, 0, 16383),
    _r("position_p_gain", 84, 2, 800, 0, 16383),
    _r("feedforward_2nd_gain", 88, 2, 0, 0, 16383),
    _r("feedforward_1st_gain", 90, 2, 0, 0, 16383),
    _r("bus_watchdog", 98, 1, 0, 0, 127, signed=True),  # -1 (0xFF): Bus Watchdog Error
    _r("goal_pwm", 100, 2, 885, -885, 885, signed=True),
    _r("goal_current", 102, 2, 1193, -1193, 1193, signed=True),
    _r("goal_velocity", 104, 4, 0, -1023, 1023, signed=True),
    _r("profile_acceleration", 108, 4, 0, 0, 32767),
    _r("profile_velocity", 112, 4, 0, 0, 32767),
    _r("goal_position", 116, 4, 2048, -1_048_575, 1_048_575, signed=True),
    _ro("realtime_tick", 120, 2),
    _ro("moving", 122, 1),
    _ro("moving_status", 123, 1),
    _ro("present_pwm", 124, 2, signed=True),
    _ro("present_current", 126, 2, signed=True),
    _ro("present_velocity", 128, 4, signed=True),
    _ro("present_position", 132, 4, 2048, signed=True),
    _ro("velocity_trajectory", 136, 4, signed=True),
    _ro("position_trajectory", 140, 4, signed=True),
    _ro("present_input_voltage", 144, 2, 120),
    _ro("present_temperature", 146, 1, 32),
    _ro("backup_ready", 147, 1),
)
REGISTERS_BY_ADDRESS = {r.address: r for r in XM430_REGISTERS}
REGISTERS_BY_NAME = {r.name: r for r in XM430_REGISTERS}
POSITION_MODES = (3, 4, 5)  # position, extended position, current-based position
UNITS_PER_REV = 4096
GOAL_VALUES = frozenset({"goal_pwm", "goal_current", "goal_velocity", "goal_position"})
"""Read-only while the Bus Watchdog Error is set (e-Manual, Bus Watchdog(98))."""


def velocity_units_to_ticks_per_s(units: float) -> float:
    return units * VELOCITY_UNIT_RPM / 60.0 * UNITS_PER_REV


# byte address -> register covering it
_OWNER: list[Register | None] = [None] * TABLE_SIZE
for _reg in XM430_REGISTERS:
    for _a in range(_reg.address, _reg.address + _reg.size):
        _OWNER[_a] = _reg


class EmulatedXM430:
    """One motor's control table and behaviour (no I/O)."""

    def __init__(self, motor_id: int, *, model_number: int = XM430_W350_MODEL, baud: int = 57600,
                 present_position: int = 2048):
        self.table = bytearray(TABLE_SIZE)
        self._defaults(model_number)
        self._set("id", motor_id)
        self._set("baud_rate", BAUD_INDEX[baud])
        self._set("present_position", present_position)
        self._set("goal_position", present_position)
        self.present_exact = float(present_position)
        self.current_exact_ma = 0.0
        self.watchdog_hold: float | None = None
        """After a Bus Watchdog trip: the position the motor holds until a new goal value is written."""
        self.last_instruction_t: float | None = None
        """Bus clock time of the last instruction packet that reached this device (Bus Watchdog)."""

    def _defaults(self, model_number: int) -> None:
        for reg in XM430_REGISTERS:
            self._set(reg.name, reg.default)
        self._set("model_number", model_number)

    # raw access (no access rules)
    def get(self, name: str) -> int:
        reg = REGISTERS_BY_NAME[name]
        return int.from_bytes(self.table[reg.address: reg.address + reg.size], "little", signed=reg.signed)

    def _set(self, name: str, value: int) -> None:
        reg = REGISTERS_BY_NAME[name]
        if reg.signed:
            lo, hi = -(1 << (8 * reg.size - 1)), (1 << (8 * reg.size - 1)) - 1
        else:
            lo, hi = 0, (1 << (8 * reg.size)) - 1
        value = max(lo, min(hi, int(value)))
        self.table[reg.address: reg.address + reg.size] = value.to_bytes(reg.size, "little", signed=reg.signed)

    @property
    def id(self) -> int:
        return self.get("id")

    @property
    def torque(self) -> bool:
        return self.get("torque_enable") == 1

    @property
    def hardware_error(self) -> int:
        return self.get("hardware_error_status")

    def error_byte(self, error: int = 0) -> int:
        return error | (ALERT_BIT if self.hardware_error else 0)

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        if length < 1:
            return ERR_DATA_LENGTH, b""
        if address < 0 or address + length > TABLE_SIZE:
            return ERR_ACCESS, b""
        self._set("realtime_tick", int(time.monotonic() * 1000) % 32768)
        return 0, bytes(self.table[address: address + length])

    def write(self, address: int, data: bytes) -> int:
        """Apply a write with the device's rules; returns the error number (0 = done)."""
        if not data:
            return ERR_DATA_LENGTH
        end = address + len(data)
        if address < 0 or end > TABLE_SIZE:
            return ERR_ACCESS
        regs: list[Register] = []
        for a in range(address, end):
            reg = _OWNER[a]
            if reg is None or not reg.writable:
                return ERR_ACCESS
            if not regs or regs[-1] is not reg:
                regs.append(reg)
        if regs[0].address != address or regs[-1].address + regs[-1].size != end:
            return ERR_DATA_LENGTH  # a register written in part
        if self.torque and address < EEPROM_END:
            return ERR_ACCESS  # EEPROM is locked while torque is on
        tripped = self.get("bus_watchdog") == WATCHDOG_TRIPPED
        if tripped and any(reg.name in GOAL_VALUES for reg in regs):
            return ERR_DATA_RANGE  # Bus Watchdog Error: goal values are read-only (e-Manual, Bus Watchdog(98))
        values = {}
        for reg in regs:
            off = reg.address - address
            v = int.from_bytes(data[off: off + reg.size], "little", signed=reg.signed)
            if reg.values is not None:
                if v not in reg.values:
                    return ERR_DATA_RANGE
            elif not reg.lo <= v <= reg.hi:
                return ERR_DATA_RANGE
            values[reg.name] = v
        err = self._limits(values)
        if err:
            return err
        if tripped and values.get("bus_watchdog", 0) != 0:
            return ERR_DATA_RANGE  # in the error state only 0 (clear) is documented
        if values.get("torque_enable") == 1 and self.hardware_error & self.get("shutdown"):
            return ERR_RESULT_FAIL  # in shutdown: only a reboot clears it
        for name, v in values.items():
            self._set(name, v)
        if GOAL_VALUES.intersection(values):
            self.watchdog_hold = None  # a new goal after a cleared trip: move again
        if "current_limit" in values and abs(self.get("goal_current")) > values["current_limit"]:
            self._set("goal_current", values["current_limit"])
        return 0

    def _limits(self, values: dict) -> int:
        mode = values.get("operating_mode", self.get("operating_mode"))
        if "goal_position" in values and mode == 3:
            lo, hi = self.get("min_position_limit"), self.get("max_position_limit")
            if not lo <= values["goal_position"] <= hi:
                return ERR_DATA_LIMIT
        if "goal_current" in values and abs(values["goal_current"]) > self.get("current_limit"):
            return ERR_DATA_LIMIT
        if "goal_velocity" in values and abs(values["goal_velocity"]) > self.get("velocity_limit"):
            return ERR_DATA_LIMIT
        if "goal_pwm" in values and abs(values["goal_pwm"]) > self.get("pwm_limit"):
            return ERR_DATA_LIMIT
        return 0

    def reboot(self) -> None:
        """RAM back to defaults (torque off, hardware error cleared); the shaft stays put."""
        present = self.get("present_position")
        eeprom = bytes(self.table[:EEPROM_END])
        self._defaults(self.get("model_number"))
        self.table[:EEPROM_END] = eeprom
        self._set("present_position", present)
        self._set("goal_position", present)
        self._set("goal_current", self.get("current_limit"))
        self._set("goal_pwm", self.get("pwm_limit"))
        self.present_exact = float(present)
        self.current_exact_ma = 0.0
        self.watchdog_hold = None

    @property
    def goal(self) -> int:
        """The position the motor is driving to: Goal Position, or where a Bus Watchdog trip stopped it."""
        if self.watchdog_hold is not None:
            return int(round(self.watchdog_hold))
        return self.get("goal_position")

    def watchdog_expired(self, now: float) -> float | None:
        """The instant the Bus Watchdog runs out, if it is armed, torque is on and ``now`` is past it."""
        units = self.get("bus_watchdog")
        if units <= 0 or not self.torque or self.last_instruction_t is None:
            return None
        t_trip = self.last_instruction_t + units * WATCHDOG_UNIT_S
        return t_trip if now > t_trip else None

    def watchdog_trip(self) -> None:
        """No instruction for longer than Bus Watchdog x 20 ms: stop here, hold, report -1."""
        self._set("bus_watchdog", WATCHDOG_TRIPPED)
        self.watchdog_hold = self.present_exact
        self.set_present(velocity_units=0)

    def set_hardware_error(self, bits: int) -> None:
        self._set("hardware_error_status", bits)
        if bits & self.get("shutdown"):
            self._set("torque_enable", 0)

    def set_present(self, position: float | None = None, current_ma: float | None = None,
                    velocity_units: float | None = None) -> None:
        if position is not None:
            self.present_exact = float(position)
            self._set("present_position", int(round(position)))
        if current_ma is not None:
            self.current_exact_ma = float(current_ma)
            self._set("present_current", int(round(current_ma / CURRENT_UNIT_MA)))
        if velocity_units is not None:
            self._set("present_velocity", int(round(velocity_units)))
        goal, present = self.goal, self.get("present_position")
        moving = abs(goal - present) > self.get("moving_threshold")
        self._set("moving", 1 if moving else 0)
        self._set("moving_status", 0 if moving else 1)

    def step_default(self, dt: float) -> tuple[float, float]:
        """Default model: move toward the goal at the profile velocity (velocity limit if 0)."""
        goal = float(self.watchdog_hold) if self.watchdog_hold is not None else float(self.get("goal_position"))
        pv = self.get("profile_velocity") or self.get("velocity_limit")
        speed = velocity_units_to_ticks_per_s(pv)
        err = goal - self.present_exact
        step = max(-speed * dt, min(speed * dt, err))
        position = self.present_exact + step
        limit_units = min(self.get("current_limit"), abs(self.get("goal_current")) or self.get("current_limit"))
        current_units = max(-limit_units, min(limit_units, (goal - position) * 0.5 + (8 if step > 0 else -8 if step < 0 else 0)))
        return position, current_units * CURRENT_UNIT_MA


PresentModel = Callable[[int, int, float], "tuple[float, float]"]


def _garbled(status: bytes) -> bytes:
    """Two motors' status packets at once on one wire: the header survives, the rest does not
    add up (the CRC fails)."""
    return status[:-2] + bytes([status[-2] ^ 0x5A, status[-1] ^ 0xA5]) if len(status) > 2 else status


class DynamixelBusEmulator(PtyDevice):
    """A Dynamixel bus on a pty: XM430-W350-T motors at ``ids``, answering Protocol 2.0.

    Args:
        ids: the motor IDs on the bus.
        baud: the motors' baud rate (Baud Rate register); clients at another rate get no answer.
        model_number: answered to PING / address 0 (1020 = XM430-W350-T).
        present_position: every motor's starting position (motor units).
        present_model: optional ``(id, goal, dt) -> (position, current_ma)`` that replaces the
            default "move toward the goal at the profile velocity" while torque is on.
        follow_goal: without ``present_model``, move present toward goal (False: present only
            changes through :meth:`set_present`, for a simulator that drives the fingers itself).
        clock: time source for the motion (default ``time.monotonic``).
        check_baud: ignore bytes sent at a baud rate other than the motors'.
        wire_time: delay each answer by the time its bytes and the instruction's would take on
            a real bus at the baud rate (10 bits a byte), for realistic tick timing.
        motion_log_size: how many entries :meth:`motion_log` keeps (the oldest are dropped).
    """

    thread_name = "dynamixel-emulator"

    def __init__(
        self,
        ids: Iterable[int] = (1, 2),
        *,
        baud: int = 57600,
        model_number: int = XM430_W350_MODEL,
        present_position: int | dict[int, int] = 2048,
        present_model: PresentModel | None = None,
        follow_goal: bool = True,
        clock: Callable[[], float] = time.monotonic,
        check_baud: bool = True,
        wire_time: bool = False,
        motion_log_size: int = 200_000,
    ):
        if baud not in BAUD_INDEX:
            raise ValueError(f"baud must be one of {sorted(BAUD_INDEX)}")
        super().__init__()
        self._lock = threading.RLock()
        self.motors: dict[int, EmulatedXM430] = {}
        for i in ids:
            pos = present_position.get(i, 2048) if isinstance(present_position, dict) else present_position
            self.motors[int(i)] = EmulatedXM430(int(i), model_number=model_number, baud=baud, present_position=pos)
        self.present_model = present_model
        self.follow_goal = follow_goal
        self.clock = clock
        self.check_baud = check_baud
        self.wire_time = wire_time
        self.baud = baud
        self._last_t = clock()
        self._decoder = Decoder()
        self._silent = False
        self._sharing: dict[int, list[EmulatedXM430]] = {}  # motors connected on an ID already taken
        self._mute = False
        self._corrupt_left: int | None = 0  # None: until cleared
        self.packets_received = 0
        self.status_sent = 0
        self.crc_errors_received = 0
        self.baud_mismatch_bytes = 0
        self.instructions: collections.Counter[str] = collections.Counter()
        self.write_errors: collections.Counter[int] = collections.Counter()
        self.writes_by_address: collections.Counter[int] = collections.Counter()
        """WRITE / SYNC_WRITE instructions received, by start address (applied or refused)."""
        self.model_errors: list[BaseException] = []
        self.poll_s = 0.005
        """The serving thread moves the motors and checks the Bus Watchdog at least this often."""
        self._motion: collections.deque[tuple[float, int, int]] = collections.deque(maxlen=motion_log_size)
        now = clock()
        for mid, m in self.motors.items():
            m.last_instruction_t = now
            self._motion.append((now, mid, m.get("present_position")))

    @staticmethod
    def profile_kwargs(motors_profile) -> dict:
        """The keyword arguments for motors as a profile's ``motors:`` section describes them,
        starting at the open position (plain values, to hand to another process)."""
        return {"ids": (motors_profile.ids.left, motors_profile.ids.right), "baud": motors_profile.baud,
                "model_number": motors_profile.model_number, "present_position": motors_profile.open_position}

    @classmethod
    def from_profile(cls, motors_profile, **kwargs) -> "DynamixelBusEmulator":
        """Motors as a profile's ``motors:`` section describes them, starting at the open position."""
        return cls(**{**cls.profile_kwargs(motors_profile), **kwargs})

    # -------------------------------------------------------------- state for a simulator

    def goal_position(self, motor_id: int) -> int:
        with self._lock:
            return self.motors[motor_id].get("goal_position")

    def target_position(self, motor_id: int) -> int:
        """Where the motor is driving to: Goal Position, or, after a Bus Watchdog trip, the
        position it stopped at and holds (a simulator driving :meth:`set_present` should follow this)."""
        with self._lock:
            self._advance()
            return self.motors[motor_id].goal

    def present_position(self, motor_id: int) -> int:
        with self._lock:
            self._advance()
            return self.motors[motor_id].get("present_position")

    def torque_enabled(self, motor_id: int) -> bool:
        with self._lock:
            return self.motors[motor_id].torque

    def set_present(self, motor_id: int, position: float | None = None, current_ma: float | None = None,
                    velocity_units: float | None = None) -> None:
        """Drive a motor's present values from outside (a simulator moving the fingers)."""
        with self._lock:
            m = self.motors[motor_id]
            before = m.get("present_position")
            m.set_present(position, current_ma, velocity_units)
            self._log_motion(self.clock(), motor_id, before, m)

    def register(self, motor_id: int, name_or_address: str | int) -> int:
        """A register's value by name (``"operating_mode"``) or address (11), brought up to date
        (motion, Bus Watchdog). Signed registers come back signed: Bus Watchdog reads -1 after a trip."""
        name = name_or_address if isinstance(name_or_address, str) else REGISTERS_BY_ADDRESS[name_or_address].name
        with self._lock:
            self._advance()
            return self.motors[motor_id].get(name)

    def watchdog_tripped(self, motor_id: int) -> bool:
        """Bus Watchdog (98) is in its error state (-1)."""
        return self.register(motor_id, "bus_watchdog") == WATCHDOG_TRIPPED

    def motion_log(self, motor_id: int | None = None, since: float | None = None) -> list[tuple[float, int, int]]:
        """``(time, motor id, present position)`` for every change of Present Position, oldest first.

        Times are the bus clock's (``time.monotonic`` unless ``clock`` was given) at which the
        position was reached; the first entry per motor is its position when the bus was made.
        ``motor_id`` / ``since`` filter by motor and by time (``t >= since``). Thread-safe: a
        copy taken under the bus lock, after bringing the motion up to date.
        """
        with self._lock:
            self._advance()
            return [e for e in self._motion
                    if (motor_id is None or e[1] == motor_id) and (since is None or e[0] >= since)]

    def set_register(self, motor_id: int, name_or_address: str | int, value: int) -> None:
        """Set a register directly, bypassing the access rules (test setup)."""
        name = name_or_address if isinstance(name_or_address, str) else REGISTERS_BY_ADDRESS[name_or_address].name
        with self._lock:
            self.motors[motor_id]._set(name, value)

    # -------------------------------------------------------------- fault hooks

    def stop_answering(self, silent: bool = True, *, still_obey: bool = False) -> None:
        """The bus goes quiet (power lost): packets are ignored. False: answer again.

        ``still_obey``: the motors still act on every instruction but their status packets are
        lost (a broken return line): reads time out while writes still land."""
        with self._lock:
            self._silent = silent and not still_obey
            self._mute = silent and still_obey

    def corrupt_crc(self, n: int | None = 1) -> None:
        """The next ``n`` status packets carry a wrong CRC (None: every one until cleared)."""
        with self._lock:
            self._corrupt_left = n

    def inject_overload(self, motor_id: int) -> None:
        """Hardware error bit 5 (overload): Alert bit in every status; torque off (Shutdown)."""
        self.inject_hardware_error(motor_id, OVERLOAD_BIT)

    def inject_hardware_error(self, motor_id: int, bits: int) -> None:
        with self._lock:
            m = self.motors[motor_id]
            m.set_hardware_error(m.hardware_error | bits)

    def disconnect(self, motor_id: int) -> "EmulatedXM430":
        """Unplug one motor from the bus (its registers go with it, as on the real one)."""
        with self._lock:
            m = self.motors.pop(motor_id)
            if self._sharing.get(motor_id):
                self.motors[motor_id] = self._sharing[motor_id].pop(0)
            return m

    def connect(self, motor: "EmulatedXM430") -> None:
        """Plug a motor into the bus. One whose ID is already on the bus shares it: both take
        each instruction to that ID, and their status packets, sent at once on the one wire,
        arrive as garbage (a corrupt CRC), as on a TTL bus with two drivers."""
        with self._lock:
            motor.last_instruction_t = self.clock()
            if motor.id in self.motors:
                self._sharing.setdefault(motor.id, []).append(motor)
            else:
                self.motors[motor.id] = motor

    @staticmethod
    def factory_motor(model_number: int = XM430_W350_MODEL) -> "EmulatedXM430":
        """A motor as it comes out of the box: ID 1, 57600 baud, position mode, torque off
        (the e-Manual's initial values, which :class:`EmulatedXM430` starts from)."""
        return EmulatedXM430(1, model_number=model_number, baud=57600)

    def clear_faults(self) -> None:
        """Answer again, stop corrupting CRCs. Hardware errors stay until a REBOOT, as on the motor."""
        with self._lock:
            self._silent = False
            self._corrupt_left = 0

    # -------------------------------------------------------------- motion

    def _advance(self, until: float | None = None) -> None:
        """Move the motors and run their Bus Watchdogs up to ``until`` (default: now)."""
        now = self.clock() if until is None else until
        start = self._last_t
        if now - start <= 0:
            return
        self._last_t = now
        for mid, m in self.motors.items():
            t_trip = m.watchdog_expired(now)
            if t_trip is not None:
                # move up to the instant the Bus Watchdog ran out, stop there, hold for the rest
                if t_trip > start:
                    self._step(mid, m, t_trip - start, t_trip)
                m.watchdog_trip()
                start_m = max(start, t_trip)
            else:
                start_m = start
            if now > start_m:
                self._step(mid, m, now - start_m, now)

    def _log_motion(self, t: float, mid: int, before: int, m: EmulatedXM430) -> None:
        after = m.get("present_position")
        if after != before:
            self._motion.append((t, mid, after))

    def _step(self, mid: int, m: EmulatedXM430, dt: float, t: float) -> None:
        """Move one motor over ``dt`` seconds ending at bus time ``t``."""
        if not m.torque or m.get("operating_mode") not in POSITION_MODES:
            m.set_present(velocity_units=0, current_ma=0.0 if not m.torque else None)
            return
        before = m.present_exact
        before_reg = m.get("present_position")
        if self.present_model is None and not self.follow_goal:
            return
        if self.present_model is not None:
            try:
                position, current_ma = self.present_model(mid, m.goal, dt)
            except Exception as exc:  # keep serving; the caller can look at model_errors
                self.model_errors.append(exc)
                position, current_ma = m.step_default(dt)
        else:
            position, current_ma = m.step_default(dt)
        ticks_per_s = (position - before) / dt
        vel_units = ticks_per_s * 60.0 / UNITS_PER_REV / VELOCITY_UNIT_RPM
        m.set_present(position, current_ma, vel_units)
        self._log_motion(t, mid, before_reg, m)

    # -------------------------------------------------------------- serving

    def _tick(self, until: float | None = None) -> None:
        """Between packets: keep the motion and the Bus Watchdog running on the clock (up to
        ``until``, the port seen empty then; default now).

        A caller's ``present_model`` (a simulator) is only stepped between packets while a
        watchdog is armed, so its call pattern is otherwise what it always was (once a packet)."""
        with self._lock:
            if self.present_model is None or any(m.get("bus_watchdog") > 0 for m in self.motors.values()):
                self._advance(until)

    def serve(self) -> None:
        looked = self.clock()  # when the port was last found with nothing waiting
        while self.serving:
            entered = self.clock()
            data = self._pty.read(self.poll_s)
            if not data:
                # it waited poll_s at most: seen empty then, even if this thread ran again later
                looked = min(entered + self.poll_s, self.clock())
                self._tick(looked)
                continue
            arrived = looked  # the bytes came after the last look found the port empty
            if self.check_baud:
                client = self._pty.client_baud()
                with self._lock:
                    bus = BAUD_RATES.get(next(iter(self.motors.values())).get("baud_rate")) if self.motors else None
                if client is not None and bus is not None and client != bus:
                    self.baud_mismatch_bytes += len(data)  # framing garbage on a real bus
                    continue
            pending = len(data)
            for packet in self._decoder.feed(data):
                out = self.handle(packet, arrived=arrived)
                if self.wire_time:
                    time.sleep((pending + len(out)) * 10.0 / self.baud)
                    pending = 0
                if out:
                    self._pty.write(out)

    def handle(self, packet: Packet, arrived: float | None = None) -> bytes:
        """The bytes the bus answers to one instruction packet (empty: no answer).

        ``arrived``: the last bus time the port was seen empty before it (the serving thread's):
        a Bus Watchdog may have run out only up to then; the packet itself resets the timer
        now. (Default: it arrived now.)"""
        with self._lock:
            self.packets_received += 1
            if self._silent:
                return b""
            now = self.clock()
            self._advance(None if arrived is None else min(arrived, now))
            if not packet.crc_ok:
                self.crc_errors_received += 1
                self._advance()
                m = self.motors.get(packet.id)
                return self._status(m, ERR_CRC) if m is not None else b""
            self.instructions[INSTRUCTION_NAMES.get(packet.instruction, hex(packet.instruction))] += 1
            # Bus Watchdog: a good instruction packet for this device (its ID or broadcast) resets its timer
            for m in self.motors.values():
                if packet.id in (BROADCAST_ID, m.id):
                    m.last_instruction_t = now
            self._advance()
            if packet.id == BROADCAST_ID:
                for twins in self._sharing.values():
                    for twin in twins:
                        self._broadcast_to(twin, packet)
                out = self._broadcast(packet)
                return b"" if self._mute else out
            m = self.motors.get(packet.id)
            if m is None:
                return b""
            for twin in self._sharing.get(packet.id, ()):
                self._unicast(twin, packet)
            out = self._unicast(m, packet)
            if out and self._sharing.get(packet.id):
                out = _garbled(out)
            return b"" if self._mute else out

    def _rekey(self) -> None:
        """A WRITE to the ID register moves the motor to its new ID."""
        everyone = [*self.motors.items(), *((mid, m) for mid, twins in self._sharing.items() for m in twins)]
        if any(mid != m.id for mid, m in everyone):
            self.motors, self._sharing = {}, {}
            for _, m in everyone:
                if m.id in self.motors:
                    self._sharing.setdefault(m.id, []).append(m)
                else:
                    self.motors[m.id] = m

    def _status(self, m: EmulatedXM430, error: int = 0, data: bytes = b"", kind: str = "other") -> bytes:
        level = m.get("status_return_level")
        if kind != "ping" and level == 0:
            return b""
        if kind not in ("ping", "read") and level == 1:
            return b""
        corrupt = False
        if self._corrupt_left is None:
            corrupt = True
        elif self._corrupt_left > 0:
            corrupt = True
            self._corrupt_left -= 1
        delay = m.get("return_delay_time") * 2e-6
        if delay > 0:
            time.sleep(delay)
        self.status_sent += 1
        return encode_status(m.id, m.error_byte(error), data, corrupt=corrupt)

    def _ping_data(self, m: EmulatedXM430) -> bytes:
        return m.get("model_number").to_bytes(2, "little") + bytes([m.get("firmware_version")])

    def _unicast(self, m: EmulatedXM430, p: Packet) -> bytes:
        inst, params = p.instruction, p.params
        if inst == INST_PING:
            return self._status(m, 0, self._ping_data(m), kind="ping")
        if inst == INST_READ:
            if len(params) != 4:
                return self._status(m, ERR_DATA_LENGTH, kind="read")
            addr, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            err, data = m.read(addr, length)
            return self._status(m, err, data, kind="read")
        if inst == INST_WRITE:
            if len(params) < 3:
                return self._status(m, ERR_DATA_LENGTH)
            addr = params[0] | params[1] << 8
            self.writes_by_address[addr] += 1
            err = m.write(addr, params[2:])
            if err:
                self.write_errors[err] += 1
            out = self._status(m, err)
            self._rekey()
            return out
        if inst == INST_REBOOT:
            out = self._status(m, 0)
            m.reboot()
            return out
        return self._status(m, ERR_INSTRUCTION)

    def _bulk_read(self, params: bytes) -> bytes:
        """BULK_READ: each listed device answers with its own status packet, in the listed order."""
        entries = _bulk_read_entries(params)
        if entries is None:
            return b""
        out = []
        for mid, addr, length in entries:
            m = self.motors.get(mid)
            if m is None:
                continue  # not on the bus: no answer (the next device still answers)
            err, data = m.read(addr, length)
            out.append(self._status(m, err, data, kind="read"))
        return b"".join(out)

    def _bulk_write(self, params: bytes) -> None:
        """BULK_WRITE: each listed device applies its own (address, data) like a WRITE; no answer."""
        entries = _bulk_write_entries(params)
        if entries is None:
            return
        for mid, addr, data in entries:
            m = self.motors.get(mid)
            if m is None:
                continue
            self.writes_by_address[addr] += 1
            err = m.write(addr, data)
            if err:
                self.write_errors[err] += 1
        self._rekey()

    def _broadcast_to(self, m: EmulatedXM430, p: Packet) -> None:
        """A broadcast instruction as a motor sharing its ID takes it (its answer is lost in the other's)."""
        if p.instruction in (INST_WRITE, INST_REG_WRITE, INST_ACTION):
            self._unicast(m, p)

    def _broadcast(self, p: Packet) -> bytes:
        inst, params = p.instruction, p.params
        if inst == INST_PING:
            return b"".join(_garbled(out) if self._sharing.get(mid) else out
                            for mid, m in sorted(self.motors.items())
                            for out in [self._status(m, 0, self._ping_data(m), kind="ping")])
        if inst == INST_SYNC_READ:
            if len(params) < 5:
                return b""
            addr, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            out = []
            for mid in params[4:]:
                m = self.motors.get(mid)
                if m is None:
                    continue
                err, data = m.read(addr, length)
                out.append(self._status(m, err, data, kind="read"))
            return b"".join(out)
        if inst == INST_SYNC_WRITE:
            if len(params) < 4:
                return b""
            addr, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            rest = params[4:]
            if length < 1 or len(rest) % (length + 1):
                return b""
            self.writes_by_address[addr] += 1
            for i in range(0, len(rest), length + 1):
                m = self.motors.get(rest[i])
                if m is None:
                    continue
                err = m.write(addr, rest[i + 1: i + 1 + length])
                if err:
                    self.write_errors[err] += 1
            self._rekey()
            return b""
        if inst == INST_BULK_READ:
            return self._bulk_read(params)
        if inst == INST_BULK_WRITE:
            self._bulk_write(params)
            return b""
        if inst == INST_WRITE and len(params) >= 3:
            addr = params[0] | params[1] << 8
            for m in self.motors.values():
                m.write(addr, params[2:])
            return b""
        if inst == INST_REBOOT:
            for m in self.motors.values():
                m.reboot()
        return b""


def _bulk_read_entries(params: bytes) -> list[tuple[int, int, int]] | None:
    """BULK_READ parameters -> [(id, address, length)], first entry per ID; None if malformed."""
    if not params or len(params) % 5:
        return None
    out, seen = [], set()
    for i in range(0, len(params), 5):
        mid = params[i]
        if mid in seen:
            continue  # "The same ID cannot be used multiple times": the first entry counts
        seen.add(mid)
        out.append((mid, params[i + 1] | params[i + 2] << 8, params[i + 3] | params[i + 4] << 8))
    return out


def _bulk_write_entries(params: bytes) -> list[tuple[int, int, bytes]] | None:
    """BULK_WRITE parameters -> [(id, address, data)], first entry per ID; None if malformed."""
    out, seen, i, n = [], set(), 0, len(params)
    while i < n:
        if n - i < 6:
            return None
        mid, addr, length = params[i], params[i + 1] | params[i + 2] << 8, params[i + 3] | params[i + 4] << 8
        if length < 1 or i + 5 + length > n:
            return None
        if mid not in seen:
            seen.add(mid)
            out.append((mid, addr, bytes(params[i + 5: i + 5 + length])))
        i += 5 + length
    return out or None


def signed(value: int, size: int) -> int:
    """Two's complement of an unsigned ``size``-byte register value."""
    bits = 8 * size
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >= 1 << (bits - 1) else value

