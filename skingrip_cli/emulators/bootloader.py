"""An Arduino Nano's bootloader on a pty, for avrdude to flash: Optiboot's STK500v1 subset.

The behaviour is Optiboot 4.4's, read from its source as Debian's ``arduino-core-avr`` ships it
(``hardware/arduino/avr/bootloaders/optiboot/optiboot.c``, ``stk500.h``):

- every command ends with ``CRC_EOP`` (0x20); the bootloader then answers ``STK_INSYNC`` (0x14),
  the command's data, and ``STK_OK`` (0x10). A command without its ``CRC_EOP`` makes the real
  bootloader reset through the watchdog: here it is not answered;
- ``STK_GET_PARAMETER`` (0x41): 0x82 gives the minor version (4), 0x81 the major (4), anything
  else 0x03; ``STK_SET_DEVICE`` (0x42) and ``STK_SET_DEVICE_EXT`` (0x45) are read (20 and 5
  bytes) and ignored; ``STK_LOAD_ADDRESS`` (0x55) takes a little-endian word address;
  ``STK_UNIVERSAL`` (0x56) reads 4 bytes and answers 0x00; ``STK_PROG_PAGE`` (0x64) takes a
  big-endian length (Optiboot uses its low byte), a memory type (ignored) and the bytes, and
  writes them at the address; ``STK_READ_PAGE`` (0x74) sends them back; ``STK_READ_SIGN``
  (0x75) gives the ATmega328P's signature 1E 95 0F; ``Q`` (leave programming mode) ends the
  session (the real one then starts the sketch through the watchdog); anything else (0x30
  ``STK_GET_SYNC``, 0x50 ``STK_ENTER_PROGMODE``, ...) is only answered INSYNC, OK.

The bootloader listens at one baud rate (``baud``: 115200 for the new bootloader, 57600 for the
old one, as boards.txt has them): a client whose port is opened at another rate gets nothing, as
a real board's UART would read it as noise.
"""

from __future__ import annotations

from skingrip_cli.emulators.pty import PtyDevice

STK_OK, STK_INSYNC, CRC_EOP = 0x10, 0x14, 0x20
SIGNATURE_328P = bytes((0x1E, 0x95, 0x0F))
OPTIBOOT_MAJVER, OPTIBOOT_MINVER = 4, 4
FLASH_BYTES = 32768


class OptibootEmulator(PtyDevice):
    """The Nano's bootloader: what avrdude writes lands in :attr:`flash` (see the module's docstring)."""

    thread_name = "optiboot-emulator"

    def __init__(self, baud: int = 115200):
        super().__init__()
        self.baud = int(baud)
        self.flash = bytearray(b"\xff" * FLASH_BYTES)
        self.address = 0
        self.pages_written = 0
        self.sessions_ended = 0  # times the programmer left programming mode ('Q')
        self._buf = bytearray()

    def _need(self, n: int) -> bytes | None:
        """The next ``n`` bytes, waiting for them (None once unplugged or stopped)."""
        while len(self._buf) < n:
            if not self.serving:
                return None
            data = self._pty.read(0.05)
            if data and self._pty.client_baud() in (None, self.baud):
                self._buf += data
        out, self._buf = bytes(self._buf[:n]), self._buf[n:]
        return out

    def serve(self) -> None:
        while self.serving:
            got = self._need(1)
            if got is None:
                return
            answer = self._command(got[0])
            if answer is not None:
                self._pty.write(answer)

    def _command(self, ch: int) -> bytes | None:
        """One command after its first byte: the whole answer, or None (no CRC_EOP: no answer)."""
        data = b""
        if ch == 0x41:  # STK_GET_PARAMETER
            which = self._need(1)
            if which is None:
                return None
            data = bytes((OPTIBOOT_MINVER if which[0] == 0x82 else OPTIBOOT_MAJVER if which[0] == 0x81 else 0x03,))
        elif ch == 0x42:  # STK_SET_DEVICE
            if self._need(20) is None:
                return None
        elif ch == 0x45:  # STK_SET_DEVICE_EXT
            if self._need(5) is None:
                return None
        elif ch == 0x55:  # STK_LOAD_ADDRESS: a word address, little-endian
            a = self._need(2)
            if a is None:
                return None
            self.address = 2 * (a[0] | a[1] << 8)
        elif ch == 0x56:  # STK_UNIVERSAL
            if self._need(4) is None:
                return None
            data = b"\x00"
        elif ch == 0x64:  # STK_PROG_PAGE: length (big-endian, its low byte used), memory type, bytes
            head = self._need(3)
            if head is None:
                return None
            length = head[1] or 256
            page = self._need(length)
            if page is None:
                return None
            if not self._eop():
                return None
            self.flash[self.address:self.address + length] = page
            self.pages_written += 1
            return bytes((STK_INSYNC, STK_OK))
        elif ch == 0x74:  # STK_READ_PAGE
            head = self._need(3)
            if head is None:
                return None
            length = head[1] or 256
            if not self._eop():
                return None
            page = bytes(self.flash[self.address:self.address + length])
            self.address += length
            return bytes((STK_INSYNC,)) + page + bytes((STK_OK,))
        elif ch == 0x75:  # STK_READ_SIGN
            data = SIGNATURE_328P
        elif ch == ord("Q"):  # leave programming mode: the real one starts the sketch
            self.sessions_ended += 1
        if not self._eop():
            return None
        return bytes((STK_INSYNC,)) + data + bytes((STK_OK,))

    def _eop(self) -> bool:
        end = self._need(1)
        if end is None or end[0] != CRC_EOP:
            self._buf.clear()  # the real bootloader resets here (watchdog): what was queued is lost
            return False
        return True
