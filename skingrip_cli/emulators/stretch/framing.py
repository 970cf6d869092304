"""The Hello Robot USB boards' serial framing and RPC transport, from the board's side.

Written from stretch_body 0.7.31 (``cobbs_framing.py`` ``CobbsFraming`` and ``transport.py``
``SyncTransactionHandler`` / ``AsyncTransactionHandler``); no code copied.

Frame on the wire (cobbs_framing.py CobbsFraming.encode_data / decode_data)::

    COBS( payload + CRC_hi + CRC_lo ) + 0x00

The CRC is the Modbus CRC-16 (reflected polynomial 0xA001, initial 0xFFFF) over the payload,
appended high byte first (CobbsFraming._calc_crc, encode_data). 0x00 is the packet marker
(SyncTransactionHandler.packet_marker).

The first payload byte is the transport's frame code. Two transports exist; stretch_body starts
every board in V0 (Transport.__init__ sets RPC_TRANSPORT_VERSION_0), pulls the board info with
it, then switches to V1 when the firmware string's version is above 0.3 (Transport.configure_version).
A board therefore has to answer both, frame by frame:

* V0 (transport.py SyncTransactionHandler.do_transaction_v0): START_NEW_RPC (100) -> ACK (101);
  SEND_BLOCK_MORE (102) + <=32 bytes -> ACK (103); SEND_BLOCK_LAST (104) + bytes -> the RPC runs,
  ACK (105); then GET_BLOCK (106) repeatedly -> ACK_GET_BLOCK_MORE (107) / _LAST (108) + <=32
  reply bytes.
* V1 (do_push_transaction_v1 / do_pull_transaction_v1): a push is PUSH_FRAME_FIRST_ONLY (202), or
  FIRST_MORE (201), MORE (203)..., LAST (204), 58 data bytes at most per frame; each frame is
  answered PUSH_ACK (205), the last one followed by the RPC's reply bytes. A pull is
  PULL_FRAME_FIRST (206) + the request; the board answers PULL_FRAME_ACK_MORE (208) / ACK_LAST
  (209) + <=58 reply bytes; after ACK_MORE the client sends PULL_FRAME_MORE (207) for the next.

Note: stretch_body 0.7.31's ``Transport.do_push_rpc_async`` calls the async handler with
``push=False``, so its asyncio path (Robot.push_command with ``use_asyncio``) sends *commands* as
pull transactions (PULL_FRAME_FIRST + the command RPC). The board runs whatever RPC arrives, so
this works; we serve it the same way.
"""

from __future__ import annotations

from typing import Callable

PACKET_MARKER = 0x00

V0_START_NEW_RPC = 100
V0_ACK_NEW_RPC = 101
V0_SEND_BLOCK_MORE = 102
V0_ACK_SEND_BLOCK_MORE = 103
V0_SEND_BLOCK_LAST = 104
V0_ACK_SEND_BLOCK_LAST = 105
V0_GET_BLOCK = 106
V0_ACK_GET_BLOCK_MORE = 107
V0_ACK_GET_BLOCK_LAST = 108
V0_BLOCK_SIZE = 32

V1_PUSH_FRAME_FIRST_MORE = 201
V1_PUSH_FRAME_FIRST_ONLY = 202
V1_PUSH_FRAME_MORE = 203
V1_PUSH_FRAME_LAST = 204
V1_PUSH_ACK = 205
V1_PULL_FRAME_FIRST = 206
V1_PULL_FRAME_MORE = 207
V1_PULL_FRAME_ACK_MORE = 208
V1_PULL_FRAME_ACK_LAST = 209
V1_FRAME_DATA_MAX = 58


def crc16_modbus(data: bytes) -> int:
    """CRC-16/MODBUS: reflected 0xA001, init 0xFFFF (cobbs_framing.py CobbsFraming._calc_crc)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (no zero in the output; no trailing marker)."""
    out = bytearray([0])
    code_at, code = 0, 1
    for b in data:
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
            continue
        out.append(b)
        code += 1
        if code == 0xFF:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Inverse of :func:`cobs_encode`; None if the block is malformed."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0 or i + code > n + (1 if code == 1 else 0):
            return None
        block = data[i + 1: i + code]
        if len(block) != code - 1:
            return None
        out += block
        i += code
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """Payload -> wire bytes: CRC appended (high byte first), COBS, 0x00 marker."""
    crc = crc16_modbus(payload)
    return cobs_encode(bytes(payload) + bytes([(crc >> 8) & 0xFF, crc & 0xFF])) + b"\x00"


def decode_frame(block: bytes) -> bytes | None:
    """Wire bytes between markers -> payload, or None on a COBS or CRC failure."""
    raw = cobs_decode(block)
    if raw is None or len(raw) < 2:
        return None
    payload, crc = raw[:-2], (raw[-2] << 8) | raw[-1]
    return payload if crc16_modbus(payload) == crc else None


RpcHandler = Callable[[bytes], bytes]
"""Runs one RPC (its id byte + data) and returns the reply (reply id + data)."""


class RpcServer:
    """The board side of both transports. Feed decoded frames; get the frames to send back.

    Keeps the partial state of the current transaction (blocks received so far, reply not yet
    read). A frame that belongs to no transaction gets no answer, as a firmware that drops an
    unknown frame code; the client then times out (transport.py receiveFramedData, 1 s).
    """

    def __init__(self, handler: RpcHandler):
        self.handler = handler
        self._rx = bytearray()
        self._reply = b""
        self._reply_at = 0
        self.rpcs = 0
        self.bad_frames = 0

    def _run(self, rpc: bytes) -> bytes:
        self.rpcs += 1
        return self.handler(bytes(rpc)) if rpc else b""

    def _next_reply_chunk(self, size: int) -> tuple[bytes, bool]:
        chunk = self._reply[self._reply_at: self._reply_at + size]
        self._reply_at += len(chunk)
        return chunk, self._reply_at >= len(self._reply)

    def on_frame(self, payload: bytes) -> bytes | None:
        """One decoded frame in, the payload of the answer out (None: no answer)."""
        if not payload:
            return None
        code, data = payload[0], payload[1:]
        # ----- V0
        if code == V0_START_NEW_RPC:
            self._rx = bytearray()
            self._reply, self._reply_at = b"", 0
            return bytes([V0_ACK_NEW_RPC])
        if code == V0_SEND_BLOCK_MORE:
            self._rx += data
            return bytes([V0_ACK_SEND_BLOCK_MORE])
        if code == V0_SEND_BLOCK_LAST:
            self._rx += data
            self._reply, self._reply_at = self._run(bytes(self._rx)), 0
            self._rx = bytearray()
            return bytes([V0_ACK_SEND_BLOCK_LAST])
        if code == V0_GET_BLOCK:
            chunk, last = self._next_reply_chunk(V0_BLOCK_SIZE)
            return bytes([V0_ACK_GET_BLOCK_LAST if last else V0_ACK_GET_BLOCK_MORE]) + chunk
        # ----- V1 push
        if code == V1_PUSH_FRAME_FIRST_ONLY:
            self._rx = bytearray()
            return bytes([V1_PUSH_ACK]) + self._run(data)
        if code == V1_PUSH_FRAME_FIRST_MORE:
            self._rx = bytearray(data)
            return bytes([V1_PUSH_ACK])
        if code == V1_PUSH_FRAME_MORE:
            self._rx += data
            return bytes([V1_PUSH_ACK])
        if code == V1_PUSH_FRAME_LAST:
            self._rx += data
            reply = self._run(bytes(self._rx))
            self._rx = bytearray()
            return bytes([V1_PUSH_ACK]) + reply
        # ----- V1 pull
        if code == V1_PULL_FRAME_FIRST:
            self._reply, self._reply_at = self._run(data), 0
            chunk, last = self._next_reply_chunk(V1_FRAME_DATA_MAX)
            return bytes([V1_PULL_FRAME_ACK_LAST if last else V1_PULL_FRAME_ACK_MORE]) + chunk
        if code == V1_PULL_FRAME_MORE:
            chunk, last = self._next_reply_chunk(V1_FRAME_DATA_MAX)
            return bytes([V1_PULL_FRAME_ACK_LAST if last else V1_PULL_FRAME_ACK_MORE]) + chunk
        self.bad_frames += 1
        return None


class FrameSplitter:
    """Splits the client's byte stream at the 0x00 markers."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        out: list[bytes] = []
        while True:
            i = self._buf.find(b"\x00")
            if i < 0:
                if len(self._buf) > 4096:  # garbage (e.g. menu-mode text); keep it bounded
                    del self._buf[:-64]
                return out
            out.append(bytes(self._buf[:i]))
            del self._buf[: i + 1]
