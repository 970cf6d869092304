"""New tendon motors set up for the SkinGrip, one at a time, over dynamixel-sdk (Protocol 2.0).

An XM430-W350-T comes with ID 1 at 57,600 baud in Position Control Mode, Return Delay Time 250
(500 µs) and Current Limit 1,193 (the e-Manual's initial values). :func:`set_up_motor` takes the
one motor on the bus (as LeRobot's set-up does, the operator connects only that motor), finds
it by a broadcast PING at each baud rate in :data:`SCAN_BAUDS` (the factory's first), and with
its torque off writes what :func:`wanted_settings` gives for its side: Operating Mode, Current
Limit, Return Delay Time, then the ID, then the Baud Rate (last: the motor answers at the new
rate from then on); it then opens the port at the profile's baud rate, pings the new ID and
reads every register back.

It refuses, changing nothing: no motor at any baud rate; more than one motor (two IDs answer);
two motors on one ID (their status packets collide on the wire and arrive corrupt); a motor
that is not the profile's model; a motor that already is the other side's, set up (the operator
left the first one connected, or picked up the wrong one). :func:`check_both` then pings both
IDs at the profile's baud rate with both connected.

Position limits: the e-Manual says Min / Max Position Limit (48, 52) "are not used in Extended
Position Control Mode and Current-based Position Control Mode" (the profile's mode), so they
are left as they came and the tendon's travel is the supervisor's (``theta_max_rad``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from skingrip_cli.dynamixel_facts import BAUD_INDEX
from skingrip_cli.errors import MotorCommError, UsageError
from skingrip_cli.rig.dynamixel import (
    ADDR_BAUD_RATE,
    ADDR_CURRENT_LIMIT,
    ADDR_ID,
    ADDR_OPERATING_MODE,
    ADDR_RETURN_DELAY_TIME,
    ADDR_TORQUE_ENABLE,
    OPERATING_MODES,
    RETURN_DELAY_TIME,
    current_limit_units,
    read_checked,
)

SCAN_BAUDS = (57600, 1_000_000, 115200, 2_000_000, 3_000_000, 4_000_000, 4_500_000, 9600)
"""Where to look for a motor: the factory's rate first, then the ones labs set."""
SIDES = ("left", "right")


class MotorSetupRefused(UsageError):
    """The motors on the bus are not what a set-up step can take; nothing was changed (exit 2)."""


@dataclass(frozen=True)
class Setting:
    name: str
    address: int
    size: int
    value: int


@dataclass(frozen=True)
class Found:
    motor_id: int
    baud: int
    model_number: int
    firmware: int


@dataclass(frozen=True)
class SetUp:
    side: str
    found: Found
    settings: tuple[Setting, ...]
    read_back: dict[str, int]
    changed: tuple[str, ...]


def wanted_settings(motors, side: str) -> tuple[Setting, ...]:
    """The registers a profile's ``motors:`` section sets on one side's motor, in the order they
    are written (ID and Baud Rate last: the motor answers at them from then on)."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}")
    if motors.baud not in BAUD_INDEX:
        raise UsageError(f"the profile's motor baud rate {motors.baud} is not one an XM430 has ({sorted(BAUD_INDEX)})")
    settings = [Setting("operating mode", ADDR_OPERATING_MODE, 1, OPERATING_MODES[motors.operating_mode]),
                Setting("return delay time", ADDR_RETURN_DELAY_TIME, 1, RETURN_DELAY_TIME)]
    if motors.current_limit_ma is not None:  # what the driver's connect also ensures
        settings.append(Setting("current limit", ADDR_CURRENT_LIMIT, 2, current_limit_units(motors.current_limit_ma)))
    settings += [Setting("ID", ADDR_ID, 1, getattr(motors.ids, side)),
                 Setting("baud rate", ADDR_BAUD_RATE, 1, BAUD_INDEX[motors.baud])]
    return tuple(settings)


class _Bus:
    """The SDK's port and packet handler, at one baud rate at a time."""

    def __init__(self, port: str):
        import dynamixel_sdk as sdk

        self.sdk = sdk
        self.name = port
        self.ph = sdk.PacketHandler(2.0)
        self.port = sdk.PortHandler(port)
        try:
            opened = self.port.openPort()
        except Exception as exc:  # noqa: BLE001 - pyserial's or the OS's
            raise MotorCommError(f"cannot open {port}: {exc}") from None
        if not opened:
            raise MotorCommError(f"cannot open {port}")

    def baud(self, baud: int, *, must: bool = True) -> bool:
        """Run the port at ``baud``; False (or, if ``must``, :class:`MotorCommError`) where the
        port cannot (a pseudo-terminal has no 4.5 Mbaud; a U2D2 has)."""
        try:
            ok = self.port.setBaudRate(baud)
        except Exception:  # noqa: BLE001 - pyserial refusing the rate
            ok = False
        if not ok:
            if must:
                raise MotorCommError(f"{self.name}: cannot run at {baud} baud")
            return False
        time.sleep(0.02)
        self.port.clearPort()
        return True

    def broadcast_ping(self) -> tuple[dict, int]:
        self.port.is_using = False
        return self.ph.broadcastPing(self.port)

    def ping(self, motor_id: int) -> int | None:
        for _ in range(3):
            self.port.is_using = False
            model, result, _ = self.ph.ping(self.port, motor_id)
            if result == self.sdk.COMM_SUCCESS:
                return int(model)
            time.sleep(0.03)
            self.port.clearPort()
        return None

    def read(self, motor_id: int, address: int, size: int) -> int:
        for _ in range(3):
            self.port.is_using = False
            value, result, error = read_checked(self.ph, self.port, motor_id, address, size)
            if result == self.sdk.COMM_SUCCESS and not error & 0x7F:
                return int(value)
            time.sleep(0.03)
            self.port.clearPort()
        raise MotorCommError(f"motor {motor_id}: no answer reading address {address}", motor_id=motor_id)

    def write(self, motor_id: int, address: int, size: int, value: int) -> None:
        if address in (ADDR_ID, ADDR_BAUD_RATE):
            # no status packet awaited: it may come as the new ID or at the new rate, where the
            # SDK would not take it; the ping at the new ID and rate after it is the check
            self.port.is_using = False
            result = self.ph.write1ByteTxOnly(self.port, motor_id, address, value)
            if result != self.sdk.COMM_SUCCESS:
                raise MotorCommError(f"motor {motor_id}: writing {value} to address {address}: "
                                     f"{self.ph.getTxRxResult(result)}", motor_id=motor_id)
            time.sleep(0.05)  # the motor stores it in EEPROM and switches
            self.port.clearPort()
            return
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[size]
        self.port.is_using = False
        result, error = fn(self.port, motor_id, address, value)
        if result != self.sdk.COMM_SUCCESS or error & 0x7F:
            why = self.ph.getTxRxResult(result) if result != self.sdk.COMM_SUCCESS else self.ph.getRxPacketError(error)
            raise MotorCommError(f"motor {motor_id}: writing {value} to address {address}: {why}", motor_id=motor_id)

    def close(self) -> None:
        try:
            self.port.closePort()
        except Exception:  # noqa: BLE001 - closing what may already be gone
            pass


def find_motor(bus: _Bus, bauds=SCAN_BAUDS) -> Found:
    """The one motor on the bus, at the first baud rate where anything answers."""
    skipped = []
    for baud in bauds:
        if not bus.baud(baud, must=False):
            skipped.append(baud)
            continue
        found, result = bus.broadcast_ping()
        if len(found) > 1:
            ids = ", ".join(str(i) for i in sorted(found))
            raise MotorSetupRefused(f"{len(found)} motors answer at {baud} baud (IDs {ids}): connect only the one "
                                    "to set up, then run this again")
        if result == bus.sdk.COMM_RX_CORRUPT:
            raise MotorSetupRefused(f"answers at {baud} baud arrive corrupt: two motors on one ID answer at once. "
                                    "Connect only the one to set up, then run this again")
        if found:
            ((motor_id, (model, firmware)),) = found.items()
            return Found(int(motor_id), baud, int(model), int(firmware))
    rates = ", ".join(f"{b:,}" for b in bauds if b not in skipped)
    untried = f"; the port cannot run at {', '.join(f'{b:,}' for b in skipped)}" if skipped else ""
    raise MotorSetupRefused(f"no motor answers on {bus.name} at any baud rate ({rates}{untried}): is it connected to "
                            "the U2D2 and powered (12 V)?")


def set_up_motor(port: str, motors, side: str) -> SetUp:
    """Set up the one motor on ``port`` as the ``side`` tendon motor of a profile's ``motors:``
    section (see the module's docstring); returns what it found, wrote and read back."""
    settings = wanted_settings(motors, side)
    other = SIDES[1 - SIDES.index(side)]
    bus = _Bus(port)
    try:
        found = find_motor(bus)
        if found.model_number != motors.model_number:
            raise MotorSetupRefused(f"the motor at ID {found.motor_id} is model {found.model_number}, not the "
                                    f"{motors.model} ({motors.model_number}) the profile names")
        current = {s.name: bus.read(found.motor_id, s.address, s.size) for s in settings}
        as_other = wanted_settings(motors, other)
        if found.baud == motors.baud and all(current[s.name] == s.value for s in as_other) and as_other != settings:
            raise MotorSetupRefused(f"this motor is already set up as the {other} one (ID {found.motor_id} at "
                                    f"{found.baud:,} baud): connect only the {side} motor")
        bus.write(found.motor_id, ADDR_TORQUE_ENABLE, 1, 0)  # EEPROM is written with torque off only
        changed = []
        motor_id = found.motor_id
        for s in settings:
            if current[s.name] == s.value:
                continue
            bus.write(motor_id, s.address, s.size, s.value)
            changed.append(s.name)
            if s.address == ADDR_ID:
                motor_id = s.value
        bus.baud(motors.baud)
        new_id = getattr(motors.ids, side)
        if bus.ping(new_id) is None:
            raise MotorCommError(f"the {side} motor does not answer as ID {new_id} at {motors.baud} baud after its set-up",
                                 motor_id=new_id)
        read_back = {s.name: bus.read(new_id, s.address, s.size) for s in settings}
    finally:
        bus.close()
    wrong = [f"{s.name} reads {read_back[s.name]}, not {s.value}" for s in settings if read_back[s.name] != s.value]
    if wrong:
        raise MotorCommError(f"the {side} motor after its set-up: " + "; ".join(wrong), motor_id=new_id)
    return SetUp(side, found, settings, read_back, tuple(changed))


def check_both(port: str, motors) -> dict[str, int]:
    """Both motors connected: each answers at its ID at the profile's baud rate, as the profile's
    model, and nothing else answers. Returns ``{side: model number}``."""
    bus = _Bus(port)
    try:
        bus.baud(motors.baud)
        found, result = bus.broadcast_ping()
        wanted = {getattr(motors.ids, side): side for side in SIDES}
        if result == bus.sdk.COMM_RX_CORRUPT or set(found) != set(wanted):
            ids = ", ".join(str(i) for i in sorted(found)) or "none"
            raise MotorSetupRefused(f"with both motors connected, IDs {ids} answer at {motors.baud} baud"
                                    + (" (and some answers arrive corrupt: two motors on one ID)"
                                       if result == bus.sdk.COMM_RX_CORRUPT else "")
                                    + f"; the profile wants {' and '.join(str(i) for i in sorted(wanted))}")
        models = {wanted[mid]: int(model) for mid, (model, _) in found.items()}
    finally:
        bus.close()
    other = {side: model for side, model in models.items() if model != motors.model_number}
    if other:
        raise MotorSetupRefused("with both motors connected, " + ", ".join(
            f"the {side} one is model {model}" for side, model in other.items())
            + f", not the {motors.model} ({motors.model_number}) the profile names")
    return models


def set_up_tendon_motors(port: str, motors, ready) -> tuple[list[SetUp], dict[str, int]]:
    """The whole set-up: ``ready(step)`` (``"left"``, ``"right"``, then ``"both"``) returns once
    the operator has connected only that motor (then both); each side is set up in turn, then
    both are checked together. Returns each side's :class:`SetUp` and the models of
    :func:`check_both`."""
    done = []
    for side in SIDES:
        ready(side)
        done.append(set_up_motor(port, motors, side))
    ready("both")
    return done, check_both(port, motors)
