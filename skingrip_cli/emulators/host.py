"""The emulated rig's devices in a process of their own, as the real boards and motors are.

Why a process: the Dynamixel SDK waits for a status packet by polling the port in a loop
(``Protocol2PacketHandler.rxPacket`` calls ``PortHandler.readPort``, a pyserial read with
``timeout=0``, until the packet is whole or its packet timeout passes). With the bus emulator's
serving thread in the same process, that loop and the emulator take turns on the interpreter's
lock, and the emulator's answer waits: a sync write and sync read of both motors at 100 Hz took
3.8 ms at the median and 9.8 ms at p99 in one process, 0.7 and 2.6 ms with the emulator in a
child process (1,500 round trips each, same machine). Those waits made the emulated rig's
100 Hz ticks late; the real motors are never in the host's process, so here neither.

:class:`DeviceHost` starts one child (``python -m skingrip_cli.emulators.host``: a fresh
interpreter, so a threaded process is never forked and no caller's ``__main__`` is imported
again) that opens the capacitance board emulator
(:class:`~skingrip_cli.emulators.capboard.CapBoardEmulator`, unpaced: it prints a line when
told, with the counts it is sent) and, for a tool with tendon motors, the Dynamixel bus emulator
(:class:`~skingrip_cli.emulators.dynamixel.DynamixelBusEmulator`) on their pseudo-terminals,
then answers calls over a socket pair (:class:`~skingrip_cli.child.Child`: multiprocessing's ``Connection``, whose end the child
inherits): :meth:`DeviceHost.emit` (this tick's line),
:meth:`DeviceHost.call` / :meth:`DeviceHost.batch` (an emulator's methods, several in one round
trip) and :meth:`DeviceHost.device` (a :class:`RemoteDevice`: the emulator's methods and
attributes seen from here, for the drills). The real drivers open the ports
(:attr:`DeviceHost.paths`) as they would open ``/dev/ttyUSB0``.

The child ends when its pipe closes: when :meth:`DeviceHost.close` closes it (it answers with a
:class:`DeviceReport` of what the devices saw), or when the process that opened it dies, kill -9
included, so no emulator outlives its rig. It ignores SIGINT and SIGTSTP: Ctrl-C and Ctrl-Z in
the operator's terminal reach the whole process group, and what they mean (a safe stop, a
pause) is the trial's to decide, with the devices still answering.
"""

from __future__ import annotations

import functools
import os
import signal
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from skingrip_cli.child import Child, answer, connection_from_argv, sendable
from skingrip_cli.emulators.capboard import CapBoardEmulator, SharedCounts
from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
from skingrip_cli.errors import FaultError
from skingrip_cli.realtime import keep_time_in_this_process

START_TIMEOUT_S = 20.0  # the child starting and opening its ptys
CALL_TIMEOUT_S = 10.0   # one call answered: far longer than any emulator method takes


@dataclass(frozen=True)
class DeviceReport:
    """What the emulated devices saw, taken as they stop: the instructions the bus received by
    name, each motor's last goal and present position, the board's lines printed."""

    lines_sent: int
    bus_instructions: dict[str, int] = field(default_factory=dict)
    goal_positions: dict[int, int] = field(default_factory=dict)
    present_positions: dict[int, int] = field(default_factory=dict)


def _report(devices: dict) -> DeviceReport:
    board, bus = devices["board"], devices.get("bus")
    if bus is None:
        return DeviceReport(board.lines_sent)
    return DeviceReport(board.lines_sent, dict(bus.instructions), {m: bus.goal_position(m) for m in bus.motors},
                        {m: bus.present_position(m) for m in bus.motors})


def _open(board: dict, bus: dict | None) -> tuple[dict, list]:
    """The child's devices: the board and, with ``bus``, the Dynamixel bus; both take the
    emulators' own keyword arguments. The board prints when told (``emit``), the counts last
    sent (``pushed`` holds them), or, given ``shared_counts`` (a
    :class:`~skingrip_cli.emulators.capboard.SharedCounts` path), on its own timer at its rate,
    what the shared counts hold at each line. With ``firmware`` (``{"simulator": PATH, "elf": PATH}``)
    and ``shared_counts``, the board is the firmware itself in the simulator
    (:class:`~skingrip_cli.emulators.firmware_board.FirmwareBoard`), its electrodes' capacitances
    from the shared counts."""
    board = dict(board)
    pushed: list = [[0.0] * board["n_electrodes"]]
    shared = board.pop("shared_counts", None)
    firmware = board.pop("firmware", None)
    emulator: Any
    if firmware is not None and shared is not None:
        from skingrip_cli.emulators.firmware_board import FirmwareBoard, physics_pf

        emulator = FirmwareBoard(physics_pf(SharedCounts(shared, board["n_electrodes"]).read), simulator=firmware["simulator"],
                                 elf=firmware["elf"], n_electrodes=board["n_electrodes"])
    elif shared is None:
        emulator = CapBoardEmulator(lambda: pushed[0], paced=False, **board)
    else:
        emulator = CapBoardEmulator(SharedCounts(shared, board["n_electrodes"]).read, paced=True, **board)
    devices: dict = {"board": emulator.start()}
    if bus is not None:
        devices["bus"] = DynamixelBusEmulator(**bus).start()
    return devices, pushed


def _answer(devices: dict, pushed: list, msg: tuple) -> Any:
    kind = msg[0]
    if kind == "emit":
        pushed[0] = msg[1]
        return devices["board"].emit()
    if kind == "call":
        _, name, method, args, kwargs = msg
        return getattr(devices[name], method)(*args, **kwargs)
    if kind == "batch":
        return [getattr(devices[name], method)(*args, **kwargs) for name, method, args, kwargs in msg[1]]
    if kind == "get":  # ("method",) for a method, else ("value", its value)
        value = getattr(devices[msg[1]], msg[2])
        return ("method",) if callable(value) else ("value", value)
    raise ValueError(f"unknown device host message {kind!r}")


def _serve(conn: Connection) -> None:
    """The child: take the devices' arguments, open them, send their paths, answer until the
    pipe closes or says stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTSTP, signal.SIG_IGN)
    keep_time_in_this_process()  # the board prints on its clock while the bus answers
    devices: dict = {}
    try:
        board, bus = conn.recv()
        devices, pushed = _open(board, bus)
    except BaseException as exc:
        conn.send(("err", sendable(exc)))
        return
    try:
        conn.send(("ok", {name: dev.path for name, dev in devices.items()}))
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):  # the rig's process is gone
                return
            if msg is None:  # close: report and stop
                conn.send(("ok", _report(devices)))
                return
            answer(conn, functools.partial(_answer, devices, pushed, msg))
    finally:
        for dev in reversed(list(devices.values())):
            dev.stop()


class DeviceHost:
    """The child process hosting a tool's emulated board and bus (see the module's docstring).

    ``board``: the :class:`~skingrip_cli.emulators.capboard.CapBoardEmulator`'s keyword arguments
    (:meth:`~skingrip_cli.emulators.capboard.CapBoardEmulator.profile_kwargs`); ``bus``: the
    :class:`~skingrip_cli.emulators.dynamixel.DynamixelBusEmulator`'s, or None for a tool without
    tendon motors."""

    def __init__(self, board: dict, bus: dict | None = None):
        self._methods: set[tuple[str, str]] = set()
        self.report: DeviceReport | None = None
        """What the devices saw, once :meth:`close` has stopped them."""
        self._child = Child(__name__, (board, bus), name="the emulated devices' process", error=FaultError,
                            start_timeout_s=START_TIMEOUT_S)
        self.paths: dict[str, str] = self._child.started

    @property
    def pid(self) -> int | None:
        return self._child.pid

    def _ask(self, msg: tuple, what: str):
        return self._child.ask(msg, CALL_TIMEOUT_S, what)

    def emit(self, counts: list[float]) -> bool:
        """The board prints this tick's line with ``counts``; False if it is stale or unplugged."""
        return self._ask(("emit", counts), "board line")

    def call(self, device: str, method: str, *args, **kwargs):
        """``device.method(*args, **kwargs)`` in the child; its result, or its exception raised here."""
        return self._ask(("call", device, method, args, kwargs), f"{device}.{method}")

    def batch(self, *calls: tuple[str, str, tuple]) -> list:
        """Several ``(device, method, args)`` calls in one round trip, in order; their results."""
        return self._ask(("batch", [(d, m, a, {}) for d, m, a in calls]), "batch")

    def attribute(self, device: str, name: str):
        """An emulator's attribute: a method (called in the child) or its value now."""
        if (device, name) not in self._methods:
            kind = self._ask(("get", device, name), f"{device}.{name}")
            if kind[0] == "value":
                return kind[1]
            self._methods.add((device, name))
        return functools.partial(self.call, device, name)

    def device(self, name: str) -> RemoteDevice | None:
        """The emulator called ``name`` ("board", "bus") seen from here; None if there is none."""
        return RemoteDevice(self, name) if name in self.paths else None

    def close(self) -> DeviceReport | None:
        """Stop the devices (their report kept in :attr:`report`) and end the child. Idempotent."""
        if not self._child.closed:
            self.report = self._child.close(None, CALL_TIMEOUT_S)
        return self.report


class RemoteDevice:
    """An emulator in a :class:`DeviceHost`'s process: its methods run there, its attributes are
    read from there (``bus.goal_position(1)``, ``board.unplug()``, ``bus.instructions``)."""

    def __init__(self, host: DeviceHost, name: str):
        self._host = host
        self._name = name

    def __getattr__(self, attr: str):
        if attr.startswith("_"):
            raise AttributeError(attr)
        return self._host.attribute(self._name, attr)


if __name__ == "__main__":  # the child: its end of the socket pair is the descriptor named
    # run from the module by its name, so what it sends back (DeviceReport) unpickles in the parent
    from skingrip_cli.emulators.host import _serve as serve

    serve(connection_from_argv())
    os._exit(0)
