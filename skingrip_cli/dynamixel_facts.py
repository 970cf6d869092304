"""Facts of the Dynamixel X series (XM430-W350-T tendon motors, the Stretch's XL430/XM430 servos)
that the driver, the bus emulator, the safety supervisor and the simulator share.

Sources: the ROBOTIS e-Manual's XM430-W350 control table (emanual.robotis.com/docs/en/dxl/x/xm430-w350/;
"Hardware Error Status(70)", "Bus Watchdog(98)", "Present Current(126)", "Present Velocity(128)")
and its Protocol 2.0 page (emanual.robotis.com/docs/en/dxl/protocol2/,
"Status Packet": the error byte).

Hardware Error Status (address 70, 1 byte, read-only): bit 0 Input Voltage Error, bit 2
Overheating Error, bit 3 Motor Encoder Error, bit 4 Electrical Shock Error, bit 5 Overloaded
Error (bits 1, 6, 7 unused). A set bit stays set until a reboot; the bits that Shutdown (63)
selects turn the torque off. The names here are also the keys of stretch_body's servo status
(``<name>_error``).

Status packet error byte: bit 7 Alert (the device has a hardware error: read address 70);
bits 0-6 the error number.
"""

from __future__ import annotations

HARDWARE_ERROR_BITS = {0: "input_voltage", 2: "overheating", 3: "motor_encoder", 4: "electrical_shock",
                       5: "overload"}
"""Hardware Error Status (70): bit number -> name."""
OVERLOAD_BIT = 1 << 5
"""Hardware Error Status (70) bit 5: Overloaded Error (a persistent load above the motor's maximum)."""

ALERT_BIT = 0x80
"""Status packet error byte, bit 7: the device reports a hardware error."""
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
PACKET_ERRORS = {ERR_RESULT_FAIL: "result fail", ERR_INSTRUCTION: "instruction", ERR_CRC: "CRC",
                 ERR_DATA_RANGE: "data range", ERR_DATA_LENGTH: "data length", ERR_DATA_LIMIT: "data limit",
                 ERR_ACCESS: "access"}
"""Status packet error number (bits 0-6) -> name."""

XM430_W350_MODEL = 1020
"""Model Number (0) of an XM430-W350."""
CURRENT_UNIT_MA = 2.69
"""Present / Goal Current unit, mA."""
VELOCITY_UNIT_RPM = 0.229
"""Present / Profile Velocity unit, rev/min."""
WATCHDOG_UNIT_S = 0.020
"""Bus Watchdog (98) unit: 20 ms."""
WATCHDOG_TRIPPED = -1
"""Bus Watchdog (98) reads -1 (0xFF) after a trip: "Bus Watchdog Error"."""


def decode_hardware_error(bits: int) -> tuple[str, ...]:
    """Names of the set bits of Hardware Error Status (address 70), bit 0 first."""
    return tuple(name for bit, name in HARDWARE_ERROR_BITS.items() if bits & (1 << bit))

BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}
"""Baud Rate (8): the register's value -> bits per second (the XM430's table; factory value 1)."""
BAUD_INDEX = {v: k for k, v in BAUD_RATES.items()}
