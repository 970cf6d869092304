"""The SkinGrip's two tendon motors (Dynamixel XM430-W350-T) over dynamixel-sdk, Protocol 2.0.

:class:`DynamixelTendonMotors` implements :class:`~skingrip_cli.interfaces.TendonMotors`. It
uses the SDK as shipped (``PortHandler``, ``PacketHandler(2.0)``, ``GroupSyncWrite``,
``GroupSyncRead``); nothing in it is patched.

Connecting: open the port at the profile's baud rate; ping both IDs and check the model number
(1020 = XM430-W350-T); refuse a motor that already reports a hardware error; with torque off,
set Operating Mode (11), Return Delay Time (9) = 0 and Current Limit (38) (EEPROM, written only
when they differ, to spare the EEPROM), Profile Velocity (112), Goal Current (102) and Goal
Position (116) = Present Position (RAM, so enabling torque does not jerk the tendon); read the
EEPROM values back; then Torque Enable (64) on.

Every control tick: one sync write of Goal Position (116, 4 bytes) to both motors and one sync
read of Present Current (126, 2 bytes) + Present Velocity (128, 4 bytes) + Present Position
(132, 4 bytes), ten contiguous bytes from 126. The sync read is sent with ``GroupSyncRead`` and
each status packet is collected with ``PacketHandler.readRx`` (exactly what
``GroupSyncRead.rxPacket`` does) because that also returns the status error byte: its Alert bit
(0x80) says the motor has a hardware error, which is then read from Hardware Error Status (70),
decoded, and raised as :class:`MotorFault`.

Protocol 2.0 has no transaction numbers, so a status packet that arrives late (a loaded host,
a slow bus) can be taken for the answer to the next instruction. Hence: before every retry the
driver waits ``drain_s`` and flushes the input; single-register reads go through
``PacketHandler.txRxPacket`` and check that the status packet carries exactly the bytes asked
for (``read1ByteTxRx`` would hand back a write acknowledgement's CRC byte as the value); the
sync read checks its ten bytes; EEPROM settings are read back after writing.

Waiting for a status packet: the SDK's ``rxPacket`` polls the port (``ser.read`` with timeout 0)
in a loop until the bytes are there, which keeps a core and the interpreter busy for as long as
the bus takes to answer. Before each status packet of the sync read the driver waits in
``poll`` (:func:`await_status`, interpreter released) until the port is readable or the
SDK's packet timeout has passed, so the SDK's first poll finds the bytes. A sync write gets no
reply: :attr:`DynamixelTendonMotors.write_unconfirmed` says whether an answered sync read has
followed the last one (the bus takes packets in order, so that answer shows it took the write).

Communication failures (no status packet, corrupt status packet) are retried ``retries`` times,
then raised as :class:`MotorCommError`; a lost port (USB unplugged) raises
:class:`MotorsDisconnected` at once. A status packet with an error number (e.g. Access error
for an EEPROM write with torque on) raises :class:`MotorRefused`.

Bus Watchdog (address 98, RAM, 1 byte; XM430-W350 e-Manual, "Bus Watchdog(98)"): with a value
of 1..127 and torque on, a motor that gets no instruction packet for longer than value x 20 ms
stops where it is, Bus Watchdog reads -1 (0xFF, "Bus Watchdog Error"), and Goal PWM / Current /
Velocity / Position turn read-only (a write gets the Data Range Error) until 0 is written to Bus
Watchdog. So if this process dies or hangs mid-trial, the tendons stop within the timeout.
:meth:`DynamixelTendonMotors.arm_watchdog` arms it on both motors (timeout rounded up to 20 ms
units; :data:`DEFAULT_WATCHDOG_TIMEOUT_S` = 0.5 s, five missed ticks of a 10 Hz loop),
:meth:`~DynamixelTendonMotors.disarm_watchdog` writes 0 (which also clears a trip),
:meth:`~DynamixelTendonMotors.watchdog_state` reads it and
:meth:`~DynamixelTendonMotors.check_watchdog` raises :class:`MotorWatchdogTripped`. A sync write
of goals gets no status packet, so a tripped motor would drop goals silently: while armed, a
``write_goals`` or ``read_state`` that comes after a gap of more than half the timeout since the
driver's last instruction checks the watchdog first and raises :class:`MotorWatchdogTripped`.
``configure`` (at connect) clears a watchdog left tripped by an earlier process
(:attr:`~DynamixelTendonMotors.watchdog_tripped_on_connect` names those motors), and re-arms an
armed watchdog after a reboot; ``open_fingers`` clears a trip so a safe stop can still open the
fingers; ``close`` disarms before opening the fingers.
"""

from __future__ import annotations

import contextlib
import math
import select
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterable

from skingrip_cli.dynamixel_facts import (
    ALERT_BIT,
    CURRENT_UNIT_MA,
    PACKET_ERRORS,
    VELOCITY_UNIT_RPM,
    WATCHDOG_TRIPPED,
    WATCHDOG_UNIT_S,
    XM430_W350_MODEL,
)
from skingrip_cli.errors import (
    MotorCommError,
    MotorError,
    MotorFault,
    MotorGoalError,
    MotorModelMismatch,
    MotorRefused,
    MotorsDisconnected,
    MotorWatchdogTripped,
)
from skingrip_cli.interfaces import MotorState

if TYPE_CHECKING:  # dynamixel_sdk ships no types: these name its classes for the reader
    from dynamixel_sdk import GroupSyncRead, GroupSyncWrite, PortHandler
    from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler

# ---------------------------------------------------------------- XM430-W350-T control table

ADDR_MODEL_NUMBER = 0
ADDR_FIRMWARE_VERSION = 6
ADDR_ID = 7
ADDR_BAUD_RATE = 8
ADDR_RETURN_DELAY_TIME = 9
ADDR_OPERATING_MODE = 11
ADDR_CURRENT_LIMIT = 38
ADDR_SHUTDOWN = 63
ADDR_TORQUE_ENABLE = 64
ADDR_HARDWARE_ERROR_STATUS = 70
ADDR_BUS_WATCHDOG = 98
ADDR_GOAL_CURRENT = 102
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_CURRENT = 126
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
LEN_GOAL_POSITION = 4
LEN_PRESENT = 10  # 126..135: current (2) + velocity (4) + position (4)

OPERATING_MODES = {"current": 0, "velocity": 1, "position": 3, "extended_position": 4,
                   "current_based_position": 5, "pwm": 16}
POSITION_MIN, POSITION_MAX = -1_048_575, 1_048_575
WATCHDOG_MAX_UNITS = 127  # 2.54 s
DEFAULT_WATCHDOG_TIMEOUT_S = 0.5
"""Bus Watchdog timeout for a 10 Hz control loop: five missed ticks (25 units of 20 ms)."""
WATCHDOG_MISSED_TICKS = 5


def watchdog_units(timeout_s: float) -> int:
    """A Bus Watchdog timeout in 20 ms units, rounded up (0.5 s -> 25, 0.51 s -> 26); 1..127."""
    timeout_s = float(timeout_s)
    if not timeout_s > 0:
        raise ValueError(f"watchdog timeout must be > 0 s, got {timeout_s!r}")
    units = math.ceil(round(timeout_s / WATCHDOG_UNIT_S, 6))
    if units > WATCHDOG_MAX_UNITS:
        raise ValueError(f"watchdog timeout {timeout_s} s is over the motor's {WATCHDOG_MAX_UNITS * WATCHDOG_UNIT_S:.2f} s")
    return units


def watchdog_timeout_for_rate(rate_hz: float, missed_ticks: int = WATCHDOG_MISSED_TICKS) -> float:
    """The Bus Watchdog timeout (s, a multiple of 20 ms) that tolerates ``missed_ticks`` missed
    ticks of a control loop at ``rate_hz``: 10 Hz -> 0.5 s. At least 0.1 s; at most 2.54 s."""
    if not rate_hz > 0:
        raise ValueError(f"rate must be > 0 Hz, got {rate_hz!r}")
    wanted = min(max(missed_ticks / float(rate_hz), 0.1), WATCHDOG_MAX_UNITS * WATCHDOG_UNIT_S)
    return watchdog_units(wanted) * WATCHDOG_UNIT_S


RETURN_DELAY_TIME = 0
"""Return Delay Time (9) the tendon motors get: answer at once (the factory's 250 is 500 µs)."""


def current_limit_units(current_limit_ma: float) -> int:
    """Current Limit (38) in the motor's units (2.69 mA) for a limit in mA: 900 mA -> 335."""
    return int(round(current_limit_ma / CURRENT_UNIT_MA))


def to_signed(value: int, size: int) -> int:
    """A ``size``-byte register value as two's complement."""
    nbits = 8 * size
    value &= (1 << nbits) - 1
    return value - (1 << nbits) if value & (1 << (nbits - 1)) else value


def position_bytes(value: int) -> list[int]:
    """Goal Position as the four little-endian bytes the sync write carries (two's complement)."""
    return list((int(value) & 0xFFFFFFFF).to_bytes(4, "little"))


# ---------------------------------------------------------------- readings


@dataclass(frozen=True)
class MotorReading:
    """One motor's share of a sync read."""

    motor_id: int
    position: int
    velocity: int
    """Present Velocity in 0.229 rpm units."""
    current: int
    """Present Current in 2.69 mA units."""
    error: int
    """The status packet's error byte (bit 7: Alert)."""
    hardware_error: int = 0

    @property
    def current_ma(self) -> float:
        return self.current * CURRENT_UNIT_MA

    @property
    def velocity_rpm(self) -> float:
        return self.velocity * VELOCITY_UNIT_RPM

    @property
    def alert(self) -> bool:
        return bool(self.error & ALERT_BIT)


def decode_present(data: Iterable[int]) -> tuple[int, int, int]:
    """(current, velocity, position) from the ten bytes read from address 126."""
    b = bytes(data)
    if len(b) != LEN_PRESENT:
        raise ValueError(f"expected {LEN_PRESENT} bytes, got {len(b)}")
    current = to_signed(int.from_bytes(b[0:2], "little"), 2)
    velocity = to_signed(int.from_bytes(b[2:6], "little"), 4)
    position = to_signed(int.from_bytes(b[6:10], "little"), 4)
    return current, velocity, position


def await_status(port) -> None:
    """Block, with the interpreter released, until ``port`` (an SDK ``PortHandler`` whose
    instruction has just set its packet timeout) has bytes to read or that timeout has passed."""
    left_ms = port.packet_timeout - (port.getCurrentTime() - port.packet_start_time)
    if left_ms > 0:
        poller = select.poll()  # not select.select: it refuses descriptors past 1024
        poller.register(port.ser.fileno(), select.POLLIN)
        poller.poll(left_ms)


def read_checked(ph, port, motor_id: int, address: int, size: int):
    """READ instruction through ``PacketHandler.txRxPacket``, checking the answer's length.

    Returns ``(value | None, result, error)`` like the SDK's read functions. ``read1/2/4ByteTxRx``
    slice the data out of whatever status packet came back; a late answer to an earlier
    instruction (a write's, no data bytes) would give its CRC bytes as the value. Here the status
    packet's LEN must be exactly INST + ERROR + ``size`` + CRC, else the answer counts as corrupt.
    """
    import dynamixel_sdk as sdk

    tx = [0] * 14
    tx[4] = motor_id
    tx[5], tx[6] = 7, 0  # LEN: INST + 4 parameters + CRC
    tx[7] = sdk.INST_READ
    tx[8], tx[9], tx[10], tx[11] = address & 0xFF, address >> 8, size & 0xFF, size >> 8
    rx, result, error = ph.txRxPacket(port, tx)
    if result != sdk.COMM_SUCCESS:
        return None, result, error
    if (rx[5] | rx[6] << 8) != size + 4:
        return None, sdk.COMM_RX_CORRUPT, 0
    return int.from_bytes(bytes(rx[9:9 + size]), "little"), result, error


@dataclass(frozen=True)
class ProbeResult:
    """What ``probe`` found at one ID (doctor)."""

    motor_id: int
    side: str
    answered: bool
    model_number: int | None = None
    firmware: int | None = None
    hardware_error: int | None = None
    detail: str = ""


@dataclass
class _Counters:
    retries: int = 0
    failures: int = 0
    ticks: int = 0
    faults: dict = field(default_factory=dict)


# ---------------------------------------------------------------- the driver


class DynamixelTendonMotors:
    """Both tendon motors on one bus. Implements ``TendonMotors``.

    Args:
        port: serial device (U2D2), e.g. ``/dev/ttyUSB1`` or an emulator's ``/dev/pts/N``.
        left_id, right_id: motor IDs.
        baud: bus baud rate.
        model_number: expected at address 0 (1020 = XM430-W350-T).
        operating_mode: a key of :data:`OPERATING_MODES`.
        current_limit_ma: Current Limit (38); also Goal Current (102) in current-based position mode.
        profile_velocity: Profile Velocity (112), 0.229 rpm units.
        open_position: goal of both motors with the fingers open (``open_fingers``, ``close``).
        retries: extra attempts after a communication failure.
        drain_s: before each retry, wait this long for a late status packet and drop it.
        open_wait_s: how long :meth:`close` waits for the fingers to reach the open position.
        raise_on_fault: ``read_state`` raises :class:`MotorFault` on a hardware error (False:
            report it in ``MotorState.hardware_error_*`` only).
        connect: connect and configure now (else call :meth:`connect`).
    """

    def __init__(
        self,
        port: str,
        *,
        left_id: int = 1,
        right_id: int = 2,
        baud: int = 57600,
        model_number: int = XM430_W350_MODEL,
        operating_mode: str = "current_based_position",
        current_limit_ma: float | None = None,
        profile_velocity: int | None = None,
        open_position: int = 2048,
        retries: int = 3,
        raise_on_fault: bool = True,
        open_wait_s: float = 1.5,
        drain_s: float = 0.03,
        connect: bool = True,
    ):
        import dynamixel_sdk as sdk

        if operating_mode not in OPERATING_MODES:
            raise ValueError(f"operating_mode must be one of {sorted(OPERATING_MODES)}")
        if left_id == right_id:
            raise ValueError("left and right motors need distinct IDs")
        self._sdk = sdk
        self.port_name = port
        self.left_id = int(left_id)
        self.right_id = int(right_id)
        self.baud = int(baud)
        self.model_number = int(model_number)
        self.operating_mode = operating_mode
        self.current_limit_ma = current_limit_ma
        self.profile_velocity = profile_velocity
        self.open_position = int(open_position)
        self.retries = max(0, int(retries))
        self.raise_on_fault = raise_on_fault
        self.open_wait_s = open_wait_s
        self.drain_s = drain_s
        self.counters = _Counters()
        self.last_readings: dict[int, MotorReading] = {}
        self._lock = threading.RLock()
        self._port: PortHandler | None = None
        self._ph: Protocol2PacketHandler = sdk.PacketHandler(2.0)  # stateless: one for the object's life
        self._sync_write: GroupSyncWrite | None = None
        self._sync_read: GroupSyncRead | None = None
        self._closed = False
        self._torque = False
        self.opened_on_close: bool | None = None
        """After :meth:`close`: whether both motors reached the open position before torque off."""
        self._watchdog_units: int | None = None
        self._last_tx = time.monotonic()
        self.write_unconfirmed = False
        """True after a sync write of goals that no answered sync read has followed yet."""
        self.watchdog_tripped_on_connect: tuple[int, ...] = ()
        """Motors whose Bus Watchdog was found tripped (an earlier process died) and was cleared by :meth:`configure`."""
        import termios

        import serial

        # a hung-up port shows up as any of these (termios.error is not an OSError)
        self._serial_errors = (serial.SerialException, OSError, termios.error)
        if connect:
            self.connect()

    @classmethod
    def from_profile(cls, motors, port: str | None = None, **kwargs) -> "DynamixelTendonMotors":
        """From a profile's ``motors:`` section (``profiles.TendonMotors``); ``port`` overrides its port."""
        return cls(
            port or motors.port,
            left_id=motors.ids.left,
            right_id=motors.ids.right,
            baud=motors.baud,
            model_number=motors.model_number,
            operating_mode=motors.operating_mode,
            current_limit_ma=motors.current_limit_ma,
            profile_velocity=motors.profile_velocity,
            open_position=motors.open_position,
            **kwargs,
        )

    @property
    def ids(self) -> tuple[int, int]:
        return (self.left_id, self.right_id)

    def side(self, motor_id: int) -> str:
        return "left" if motor_id == self.left_id else "right" if motor_id == self.right_id else "?"

    # -------------------------------------------------------------- low level

    def _open_port(self) -> None:
        sdk = self._sdk
        port = self._port = sdk.PortHandler(self.port_name)
        try:
            opened = port.openPort() and port.setBaudRate(self.baud)
        except self._serial_errors as exc:
            raise MotorCommError(f"tendon motors: cannot open {self.port_name}: {exc}") from None
        if not opened:
            raise MotorCommError(f"tendon motors: cannot open {self.port_name} at {self.baud} baud")
        self._sync_write = sdk.GroupSyncWrite(port, self._ph, ADDR_GOAL_POSITION, LEN_GOAL_POSITION)
        sync_read = self._sync_read = sdk.GroupSyncRead(port, self._ph, ADDR_PRESENT_CURRENT, LEN_PRESENT)
        for mid in self.ids:
            sync_read.addParam(mid)

    def _lost(self, exc: BaseException, what: str) -> MotorsDisconnected:
        return MotorsDisconnected(f"tendon motors: port {self.port_name} lost during {what}: {exc}")

    def _drain(self) -> None:
        """Before a retry: let a late status packet (a busy host or bus) arrive, then drop it.

        Protocol 2.0 has no transaction numbers; a status packet that arrives after the SDK gave
        up waiting would otherwise be taken as the answer to the next instruction.
        """
        time.sleep(self.drain_s)
        assert self._port is not None, "callers check for a closed port first"
        try:
            self._port.clearPort()
        except self._serial_errors:
            pass

    def _txrx(self, what: str, motor_id: int, fn, *args, check_alert: bool = True, address: int | None = None):
        """Call an SDK TxRx function with retries; returns (value | None, error byte)."""
        sdk = self._sdk
        result = None
        for attempt in range(1, self.retries + 2):
            if self._port is None:
                raise MotorCommError(f"tendon motors: {what}: the port is closed", motor_id=motor_id)
            if attempt > 1:
                self._drain()
            self._port.is_using = False  # a previous exception may have left the SDK's flag set
            self._last_tx = time.monotonic()
            try:
                out = fn(self._port, motor_id, *args)
            except self._serial_errors as exc:
                raise self._lost(exc, what) from None
            except (IndexError, ValueError):  # a status packet too short for what was asked
                out = (None, sdk.COMM_RX_CORRUPT, 0)
            if len(out) == 3:
                value, result, error = out
            else:
                value, (result, error) = None, out
            if result == sdk.COMM_SUCCESS:
                number = error & ~ALERT_BIT
                if number == 3 and attempt <= self.retries:  # the motor got a corrupt instruction: resend
                    self.counters.retries += 1
                    continue
                if number:
                    raise MotorRefused(
                        f"tendon motor {motor_id} ({self.side(motor_id)}) refused {what}: "
                        f"{PACKET_ERRORS.get(number, number)} error"
                        + (" (EEPROM is writable only with torque off)" if number == 7 and address is not None
                           and address < 64 else ""),
                        motor_id=motor_id, address=address, error_number=number,
                    )
                if check_alert and error & ALERT_BIT:
                    self._raise_fault(motor_id)
                return value, error
            if attempt <= self.retries:
                self.counters.retries += 1
        self.counters.failures += 1
        raise MotorCommError(
            f"tendon motor {motor_id} ({self.side(motor_id)}) on {self.port_name}: {what} failed after "
            f"{self.retries + 1} attempts: {self._ph.getTxRxResult(result)}",
            motor_id=motor_id, result=result, attempts=self.retries + 1,
        )

    def _read_tx_rx(self, port, motor_id: int, address: int, size: int):
        return read_checked(self._ph, port, motor_id, address, size)

    def _raise_fault(self, motor_id: int, state: MotorState | None = None) -> None:
        bits = self.hardware_error(motor_id)
        self.counters.faults[motor_id] = bits
        raise MotorFault(motor_id, self.side(motor_id), bits, state)

    def hardware_error(self, motor_id: int) -> int:
        """Hardware Error Status (70) of one motor."""
        with self._lock:
            value, _ = self._txrx("read of Hardware Error Status", motor_id, self._read_tx_rx,
                                  ADDR_HARDWARE_ERROR_STATUS, 1, check_alert=False)
            return int(value)

    def read_register(self, motor_id: int, address: int, size: int, *, signed: bool = False,
                      check_alert: bool = True) -> int:
        """Read a 1-, 2- or 4-byte register (with retries)."""
        if size not in (1, 2, 4):
            raise ValueError("size must be 1, 2 or 4")
        with self._lock:
            value, _ = self._txrx(f"read of address {address}", motor_id, self._read_tx_rx, address, size,
                                  check_alert=check_alert, address=address)
        return to_signed(value, size) if signed else int(value)

    def write_register(self, motor_id: int, address: int, size: int, value: int, *, check_alert: bool = True) -> None:
        """Write a 1-, 2- or 4-byte register and check the status (with retries)."""
        if size not in (1, 2, 4):
            raise ValueError("size must be 1, 2 or 4")
        data = list((int(value) & ((1 << (8 * size)) - 1)).to_bytes(size, "little"))
        with self._lock:
            self._txrx(f"write of {value} to address {address}", motor_id, self._ph.writeTxRx, address, size, data,
                       check_alert=check_alert, address=address)

    def ping(self, motor_id: int) -> int:
        """Ping; returns the model number."""
        with self._lock:
            value, _ = self._txrx("ping", motor_id, self._ph.ping, check_alert=False)
        return int(value)

    def reboot(self, motor_id: int) -> None:
        """REBOOT instruction: clears a hardware error; the motor comes back with torque off."""
        with self._lock:
            self._txrx("reboot", motor_id, self._ph.reboot, check_alert=False)
            self._torque = False

    # -------------------------------------------------------------- connect / configure

    def connect(self) -> None:
        """Open, ping and check both motors, configure them, enable torque."""
        with self._lock:
            self._open_port()
            try:
                for mid in self.ids:
                    try:
                        model = self.ping(mid)
                    except MotorsDisconnected:
                        raise
                    except MotorCommError as exc:
                        raise MotorCommError(
                            f"tendon motor {mid} ({self.side(mid)}) does not answer on {self.port_name} at "
                            f"{self.baud} baud (powered? right ID and baud rate?)",
                            motor_id=mid, result=exc.result, attempts=exc.attempts,
                        ) from None
                    if model != self.model_number:
                        self._drain()
                        model = self.ping(mid)  # a late packet can look like a ping answer: ask again
                    if model != self.model_number:
                        raise MotorModelMismatch(
                            f"tendon motor {mid} ({self.side(mid)}) is model {model}, the profile expects "
                            f"{self.model_number} (XM430-W350-T)"
                        )
                    bits = self.hardware_error(mid)
                    if bits:
                        raise MotorFault(mid, self.side(mid), bits)
                self.configure()
            except BaseException:
                self._close_port()
                raise

    def configure(self) -> None:
        """Torque off, settings, read back, torque on (also after a :meth:`reboot`)."""
        mode = OPERATING_MODES[self.operating_mode]
        with self._lock:
            for mid in self.ids:
                self.write_register(mid, ADDR_TORQUE_ENABLE, 1, 0)
            self._torque = False
            tripped = []
            for mid in self.ids:
                # Goal Position is read-only while a Bus Watchdog Error is set (an earlier process died)
                state = self.read_register(mid, ADDR_BUS_WATCHDOG, 1, signed=True)
                if state == WATCHDOG_TRIPPED:
                    tripped.append(mid)
                if state != 0:
                    self.write_register(mid, ADDR_BUS_WATCHDOG, 1, 0)
            if tripped:
                self.watchdog_tripped_on_connect = tuple(sorted(set(self.watchdog_tripped_on_connect) | set(tripped)))
            for mid in self.ids:
                self._ensure(mid, ADDR_OPERATING_MODE, 1, mode)
                self._ensure(mid, ADDR_RETURN_DELAY_TIME, 1, RETURN_DELAY_TIME)
                if self.current_limit_ma is not None:
                    units = current_limit_units(self.current_limit_ma)
                    self._ensure(mid, ADDR_CURRENT_LIMIT, 2, units)
                    if mode in (0, 5):
                        self.write_register(mid, ADDR_GOAL_CURRENT, 2, units)
                if self.profile_velocity is not None:
                    self.write_register(mid, ADDR_PROFILE_VELOCITY, 4, int(self.profile_velocity))
                present = self.read_register(mid, ADDR_PRESENT_POSITION, 4, signed=True)
                self.write_register(mid, ADDR_GOAL_POSITION, 4, present)
            for mid in self.ids:
                self.write_register(mid, ADDR_TORQUE_ENABLE, 1, 1)
            self._torque = True
            if self._watchdog_units:  # after a reboot (RAM back to 0): arm it again
                for mid in self.ids:
                    self.write_register(mid, ADDR_BUS_WATCHDOG, 1, self._watchdog_units)

    def _ensure(self, motor_id: int, address: int, size: int, value: int) -> None:
        """Write an EEPROM register only if it differs, then read it back."""
        if self.read_register(motor_id, address, size) == value:
            return
        self.write_register(motor_id, address, size, value)
        got = self.read_register(motor_id, address, size)
        if got != value:
            self._drain()
            got = self.read_register(motor_id, address, size)
        if got != value:
            raise MotorCommError(
                f"tendon motor {motor_id} ({self.side(motor_id)}): address {address} reads {got} after writing {value}",
                motor_id=motor_id,
            )

    # -------------------------------------------------------------- Bus Watchdog (98)

    @property
    def watchdog_timeout_s(self) -> float | None:
        """The armed Bus Watchdog timeout (a multiple of 20 ms), None when disarmed."""
        return self._watchdog_units * WATCHDOG_UNIT_S if self._watchdog_units else None

    def watchdog_state(self) -> dict[int, int]:
        """Bus Watchdog (98) of each motor: 0 off, 1..127 armed (20 ms units), -1 tripped."""
        with self._lock:
            return {mid: self.read_register(mid, ADDR_BUS_WATCHDOG, 1, signed=True, check_alert=False)
                    for mid in self.ids}

    def check_watchdog(self) -> None:
        """Raise :class:`MotorWatchdogTripped` if a motor's Bus Watchdog has tripped."""
        state = self.watchdog_state()
        tripped = [mid for mid in self.ids if state[mid] == WATCHDOG_TRIPPED]
        if tripped:
            raise MotorWatchdogTripped(tripped, [self.side(mid) for mid in tripped], self.watchdog_timeout_s)

    def arm_watchdog(self, timeout_s: float = DEFAULT_WATCHDOG_TIMEOUT_S) -> float:
        """Arm the Bus Watchdog of both motors; returns the timeout set (rounded up to 20 ms).

        From now on the motors stop if no instruction reaches them for longer than that (keep
        the control loop talking to them: every ``write_goals`` / ``read_state`` counts). Raises
        :class:`MotorWatchdogTripped` if one is already tripped (:meth:`disarm_watchdog` first).
        """
        units = watchdog_units(timeout_s)
        with self._lock:
            self.check_watchdog()
            for mid in self.ids:
                self.write_register(mid, ADDR_BUS_WATCHDOG, 1, units)
            self._watchdog_units = units
        return units * WATCHDOG_UNIT_S

    def disarm_watchdog(self) -> tuple[int, ...]:
        """Write 0 to Bus Watchdog on both motors (off, and clears a trip); returns the IDs that
        had tripped. Both motors are tried; the first failure is raised afterwards."""
        with self._lock:
            self._watchdog_units = None
            tripped: list[int] = []
            problems: list[MotorError] = []
            for mid in self.ids:
                try:
                    if self.read_register(mid, ADDR_BUS_WATCHDOG, 1, signed=True, check_alert=False) == WATCHDOG_TRIPPED:
                        tripped.append(mid)
                    self.write_register(mid, ADDR_BUS_WATCHDOG, 1, 0, check_alert=False)
                except MotorError as exc:
                    problems.append(exc)
            if problems:
                raise problems[0]
            return tuple(tripped)

    @contextlib.contextmanager
    def watchdog_armed(self, timeout_s: float = DEFAULT_WATCHDOG_TIMEOUT_S):
        """``with motors.watchdog_armed(0.5):`` arms the Bus Watchdog for the block (a trial, a
        calibration) and disarms it after, also on an exception."""
        self.arm_watchdog(timeout_s)
        try:
            yield self
        finally:
            if self._port is not None:
                self.disarm_watchdog()

    def _watchdog_gap_check(self) -> None:
        """While armed: after a gap of over half the timeout since the last instruction, the
        watchdog may have tripped (and a sync write would then be dropped without a word)."""
        if self._watchdog_units and time.monotonic() - self._last_tx > 0.5 * self._watchdog_units * WATCHDOG_UNIT_S:
            self.check_watchdog()

    # -------------------------------------------------------------- TendonMotors

    def write_goals(self, left: int, right: int) -> None:
        """Goal Position of both motors in one sync write (motor units)."""
        for name, v in (("left", left), ("right", right)):
            if isinstance(v, bool) or int(v) != v or not POSITION_MIN <= int(v) <= POSITION_MAX:
                raise MotorGoalError(f"{name} goal position {v!r} is outside {POSITION_MIN}..{POSITION_MAX}")
        sdk = self._sdk
        with self._lock:
            if self._port is None:
                raise MotorCommError("tendon motors: write_goals on a closed port")
            self._watchdog_gap_check()
            gsw = self._sync_write
            assert gsw is not None, "made with the port"
            gsw.clearParam()
            gsw.addParam(self.left_id, position_bytes(left))
            gsw.addParam(self.right_id, position_bytes(right))
            result = None
            for attempt in range(1, self.retries + 2):
                self._port.is_using = False
                self._last_tx = time.monotonic()
                try:
                    result = gsw.txPacket()
                except self._serial_errors as exc:
                    raise self._lost(exc, "sync write") from None
                if result == sdk.COMM_SUCCESS:
                    self.write_unconfirmed = True
                    return
                if attempt <= self.retries:
                    self.counters.retries += 1
            self.counters.failures += 1
            raise MotorCommError(f"tendon motors: sync write of goal positions failed: {self._ph.getTxRxResult(result)}",
                                 result=result, attempts=self.retries + 1)

    def _sync_read_once(self) -> tuple[int, dict[int, MotorReading] | None]:
        sdk = self._sdk
        port, sync_read = self._port, self._sync_read
        assert port is not None and sync_read is not None, "read_readings checks for a closed port first"
        port.is_using = False
        self._last_tx = time.monotonic()
        try:
            result = sync_read.txPacket()
            if result != sdk.COMM_SUCCESS:
                return result, None
            readings = {}
            for mid in self.ids:
                await_status(port)
                data, result, error = self._ph.readRx(port, mid, LEN_PRESENT)
                if result != sdk.COMM_SUCCESS:
                    return result, None
                if len(data) != LEN_PRESENT:  # someone else's (late) status packet
                    return sdk.COMM_RX_CORRUPT, None
                current, velocity, position = decode_present(data)
                readings[mid] = MotorReading(mid, position, velocity, current, error)
            self.write_unconfirmed = False
        except self._serial_errors as exc:
            raise self._lost(exc, "sync read") from None
        finally:
            port.is_using = False
        return sdk.COMM_SUCCESS, readings

    def read_readings(self, *, raise_on_fault: bool | None = None) -> dict[int, MotorReading]:
        """Sync read of both motors (with retries). Hardware errors are read when the Alert bit is set."""
        raise_on_fault = self.raise_on_fault if raise_on_fault is None else raise_on_fault
        with self._lock:
            if self._port is None:
                raise MotorCommError("tendon motors: read on a closed port")
            self._watchdog_gap_check()
            result = None
            readings = None
            for attempt in range(1, self.retries + 2):
                if attempt > 1:
                    self._drain()
                result, readings = self._sync_read_once()
                if readings is not None:
                    break
                if attempt <= self.retries:
                    self.counters.retries += 1
            if readings is None:
                self.counters.failures += 1
                hint = " (corrupt status packets: CRC or framing errors on the bus)" if result == self._sdk.COMM_RX_CORRUPT else ""
                raise MotorCommError(
                    f"tendon motors on {self.port_name}: sync read failed after {self.retries + 1} attempts: "
                    f"{self._ph.getTxRxResult(result)}{hint}", result=result, attempts=self.retries + 1)
            for mid, r in list(readings.items()):
                number = r.error & ~ALERT_BIT
                if number:
                    raise MotorRefused(f"tendon motor {mid} ({self.side(mid)}) refused the sync read: "
                                       f"{PACKET_ERRORS.get(number, number)} error",
                                       motor_id=mid, address=ADDR_PRESENT_CURRENT, error_number=number)
                if r.alert:
                    bits = self.hardware_error(mid)
                    self.counters.faults[mid] = bits
                    readings[mid] = MotorReading(mid, r.position, r.velocity, r.current, r.error, bits)
            self.counters.ticks += 1
            self.last_readings = readings
            if raise_on_fault:
                for mid in self.ids:
                    if readings[mid].hardware_error:
                        raise MotorFault(mid, self.side(mid), readings[mid].hardware_error, self._state(readings))
            return readings

    def _state(self, readings: dict[int, MotorReading]) -> MotorState:
        left, right = readings[self.left_id], readings[self.right_id]
        return MotorState(
            present_left=left.position,
            present_right=right.position,
            current_left_ma=left.current_ma,
            current_right_ma=right.current_ma,
            hardware_error_left=left.hardware_error,
            hardware_error_right=right.hardware_error,
        )

    def read_state(self) -> MotorState:
        """Present position, current and hardware error of both motors (one sync read).

        Raises :class:`MotorFault` (with the decoded bits) if a motor reports a hardware error
        and ``raise_on_fault`` is set.
        """
        return self._state(self.read_readings())

    def open_fingers(self) -> None:
        """Both goals to the profile's open position (θ = 0).

        A motor in a hardware error has turned its torque off (its Shutdown setting) and would
        not move: it is rebooted and configured again first, so a safe stop can still open the
        fingers. If the motors cannot be read the goals are written anyway (a sync write needs
        no reply)."""
        try:
            faulted = [mid for mid in self.ids if self.hardware_error(mid)]
        except MotorCommError:
            faulted = []
        if faulted:
            for mid in faulted:
                self.reboot(mid)
            self.configure()
        if self._watchdog_units:
            # a tripped Bus Watchdog refuses goals: clear it, arm it again, then open
            units = self._watchdog_units
            try:
                tripped = [mid for mid, v in self.watchdog_state().items() if v == WATCHDOG_TRIPPED]
            except MotorCommError:
                tripped = []
            for mid in tripped:
                self.write_register(mid, ADDR_BUS_WATCHDOG, 1, 0, check_alert=False)
                self.write_register(mid, ADDR_BUS_WATCHDOG, 1, units, check_alert=False)
        self.write_goals(self.open_position, self.open_position)

    def _wait_open(self, tolerance: int = 30) -> bool:
        deadline = time.monotonic() + self.open_wait_s
        while time.monotonic() < deadline:
            readings = self.read_readings(raise_on_fault=False)
            if any(r.hardware_error for r in readings.values()):
                return False  # in shutdown: it will not move
            if all(abs(r.position - self.open_position) <= tolerance for r in readings.values()):
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        """Open the fingers, wait briefly for them, torque off, release the port. Idempotent.

        Every step is tried even if an earlier one failed; the port is always released. The
        first failure is raised afterwards.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            problems: list[BaseException] = []
            if self._port is not None:
                if self._watchdog_units:
                    try:
                        self.disarm_watchdog()  # a tripped watchdog would refuse the open goals
                    except MotorError as exc:
                        problems.append(exc)
                try:
                    self.open_fingers()
                    self.opened_on_close = self._wait_open()
                except MotorError as exc:
                    problems.append(exc)
                if not isinstance(problems[0] if problems else None, MotorsDisconnected):
                    for mid in self.ids:
                        try:
                            self.write_register(mid, ADDR_TORQUE_ENABLE, 1, 0, check_alert=False)
                        except MotorError as exc:
                            problems.append(exc)
                self._torque = False
            self._close_port()
            if problems:
                raise problems[0]

    def _close_port(self) -> None:
        if self._port is not None:
            try:
                self._port.closePort()
            except Exception:
                pass
        self._port = None

    def __enter__(self) -> "DynamixelTendonMotors":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------- probe (doctor)


def probe(port: str, ids: dict[str, int], *, baud: int, model_number: int = XM430_W350_MODEL,
          retries: int = 1) -> list[ProbeResult]:
    """Ping each motor, read its model, firmware and hardware error. Changes nothing on the motors.

    Raises :class:`MotorCommError` if the port cannot be opened.
    """
    import termios

    import dynamixel_sdk as sdk
    import serial

    ph = sdk.PacketHandler(2.0)
    port_h = sdk.PortHandler(port)
    errors = (serial.SerialException, OSError, termios.error)
    try:
        if not (port_h.openPort() and port_h.setBaudRate(baud)):
            raise MotorCommError(f"cannot open {port} at {baud} baud")
    except errors as exc:
        raise MotorCommError(f"cannot open {port}: {exc}") from None
    def call(fn, mid, *args):
        out = None
        for attempt in range(retries + 1):
            if attempt:
                time.sleep(0.03)
                port_h.clearPort()  # drop a late answer before asking again
            port_h.is_using = False
            out = fn(ph, port_h, mid, *args) if fn is read_checked else fn(port_h, mid, *args)
            if out[-2] == sdk.COMM_SUCCESS:
                return out
        return out

    results = []
    try:
        for side, mid in ids.items():
            try:
                model, result, _ = call(ph.ping, mid)
                if result != sdk.COMM_SUCCESS:
                    results.append(ProbeResult(mid, side, False, detail=ph.getTxRxResult(result)))
                    continue
                fw, r2, _ = call(read_checked, mid, ADDR_FIRMWARE_VERSION, 1)
                hw, r3, _ = call(read_checked, mid, ADDR_HARDWARE_ERROR_STATUS, 1)
            except errors as exc:
                results.append(ProbeResult(mid, side, False, detail=f"port lost: {exc}"))
                break
            results.append(ProbeResult(
                mid, side, True, model_number=model,
                firmware=fw if r2 == sdk.COMM_SUCCESS else None,
                hardware_error=hw if r3 == sdk.COMM_SUCCESS else None,
                detail="model matches" if model == model_number else f"model {model}, expected {model_number}",
            ))
    finally:
        try:
            port_h.closePort()
        except Exception:
            pass
    return results
