"""The RE1's two Dynamixel chains (hello-dynamixel-wrist, hello-dynamixel-head) on the project's
Protocol 2.0 bus emulator (:mod:`skingrip_cli.emulators.dynamixel`), configured, not edited.

What stretch_body needs beyond an XM430 control table (from stretch_body 0.7.31):

* ``XL430_ADDR_HELLO_CALIBRATED = 661`` (dynamixel_XL430.py; "Indirect Data 56"): read by
  DynamixelXL430.is_calibrated at every DynamixelHelloXL430.startup; joints with
  ``req_calibration: 1`` (wrist_yaw, stretch_gripper on an RE1) refuse move_to until it reads 1,
  and Robot.is_homed looks at it. The base table stops at 147, so the indirect area
  (168..661) is added here as plain RAM.
* PING's model number must be one of dynamixel_XL430.py MODEL_NUMBERS (1060 XL430-W250,
  1020 XM430-W350); DynamixelHelloXL430.enable_pos_current_ctrl only accepts the XM models, and
  WristPitch (use_pos_current_ctrl: 1) and WristRoll.stop (float_on_stop: enable_pos_current_ctrl)
  call it - on an XL430 WristRoll.stop would raise (its warning's format string lacks an argument),
  so pitch and roll are XM430-W350 here; yaw, gripper and head are XL430-W250.
* XL430-W250 differences from the XM430 table: no Current Limit (38) / Goal Current (102)
  (reserved: writes answer the Access error), operating modes 1, 3, 4, 16 only, address 126 is
  Present Load.
"""

from __future__ import annotations

from skingrip_cli.dynamixel_facts import ERR_ACCESS, ERR_DATA_LENGTH, ERR_DATA_RANGE
from skingrip_cli.emulators import dynamixel as dxe

XL430_W250_MODEL = 1060
HELLO_CALIBRATED_ADDR = 661
EXTENDED_TABLE_END = 662
XL430_MODES = (1, 3, 4, 16)


class StretchServo(dxe.EmulatedXM430):
    """An XM430-W350 / XL430-W250 with the indirect area stretch_body uses."""

    def __init__(self, motor_id: int, *, model_number: int, baud: int, present_position: int, calibrated: bool):
        super().__init__(motor_id, model_number=model_number, baud=baud, present_position=present_position)
        self.extra = bytearray(EXTENDED_TABLE_END - dxe.TABLE_SIZE)
        self.extra[HELLO_CALIBRATED_ADDR - dxe.TABLE_SIZE] = 1 if calibrated else 0
        if model_number == XL430_W250_MODEL:
            self._set("velocity_limit", 265)

    @property
    def is_xl430(self) -> bool:
        return self.get("model_number") == XL430_W250_MODEL

    def read(self, address: int, length: int):
        if address >= dxe.TABLE_SIZE:
            if length < 1:
                return ERR_DATA_LENGTH, b""
            if address + length > EXTENDED_TABLE_END:
                return ERR_ACCESS, b""
            off = address - dxe.TABLE_SIZE
            return 0, bytes(self.extra[off: off + length])
        return super().read(address, length)

    def write(self, address: int, data: bytes) -> int:
        if address >= dxe.TABLE_SIZE:
            if not data or address + len(data) > EXTENDED_TABLE_END:
                return ERR_ACCESS if data else ERR_DATA_LENGTH
            off = address - dxe.TABLE_SIZE
            self.extra[off: off + len(data)] = data
            return 0
        if self.is_xl430:
            if address in (38, 102):
                return ERR_ACCESS
            if address <= 11 < address + len(data) and data[11 - address] not in XL430_MODES:
                return ERR_DATA_RANGE
        return super().write(address, data)

    def reboot(self) -> None:
        extra = bytes(self.extra)
        super().reboot()
        self.extra[:] = extra  # EEPROM-like: survives (stretch_body keeps the calibrated flag)


class StretchDynamixelBus(dxe.DynamixelBusEmulator):
    """A chain of StretchServo on one pty. ``motors``: id -> (model_number, start ticks)."""

    def __init__(self, motors: dict[int, tuple[int, int]], *, baud: int = 115200, calibrated: bool = True, **kwargs):
        super().__init__(tuple(motors), baud=baud, **kwargs)
        self.motors = {
            mid: StretchServo(mid, model_number=model, baud=baud, present_position=ticks, calibrated=calibrated)
            for mid, (model, ticks) in motors.items()
        }
