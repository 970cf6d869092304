"""The SkinGrip board as its firmware: the ELF a lab flashes, running in simavr, on a pty.

:class:`FirmwareBoard` runs the simulator harness (``firmware/sim/nano_sim.c``: the
ATmega328P at 16 MHz, each electrode an RC node on its receive pin) with the built firmware,
copies what the firmware's UART sends to the pty a client opens (as the Nano's USB serial chip
would) and what the client writes to the firmware's UART (the identity query), and feeds the
harness the electrodes' capacitances every ``update_s`` from ``capacitance_pf()`` (the bench's
physics). The harness paces simulated time to real time. What
the client reads is then what the firmware itself prints, its timing, its timeouts and its
counts, not what a Python model of it would print.

The bench's physics speaks counts (:mod:`skingrip_cli.sim.capacitance`: about 220 in open air,
700 touching, 1,500 in tight contact), the scale the profiles' limits are set in (noise, drift,
margins); :data:`PF_PER_COUNT` turns them into the electrode's capacitance: 15 pF in open air to
105 pF in tight contact, inside the range the firmware is built to read, which it reads at about
14.6 counts per pF (firmware/README.md, "Samples and timeout"): the firmware's counts then come
out on the physics' own scale, within a few %.
"""

from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path
from typing import Any, Callable, Sequence

from skingrip_cli.emulators.pty import PtyDevice
from skingrip_cli.errors import UsageError

PF_PER_COUNT = 0.07  # the physics' counts -> pF
MIN_PF = 1.0  # the harness takes positive capacitances only


class FirmwareBoard(PtyDevice):
    """The Nano's firmware in the simulator, its UART on a pty (see the module's docstring).

    ``capacitance_pf``: called every ``update_s``, one capacitance (pF) per electrode;
    ``simulator``, ``elf``: the harness and the firmware (:func:`skingrip_cli.firmware.build_simulator`,
    :func:`skingrip_cli.firmware.build`); ``r_ohm``: each electrode's resistor."""

    thread_name = "firmware-board"

    def __init__(self, capacitance_pf: Callable[[], Sequence[float]], *, simulator: str | Path, elf: str | Path,
                 n_electrodes: int = 8, r_ohm: float = 5e6, update_s: float = 0.01):
        if n_electrodes != 8:
            raise ValueError("the simulated firmware is the SkinGrip's Nano: 8 electrodes")
        super().__init__()
        self.capacitance_pf = capacitance_pf
        self.n_electrodes = n_electrodes
        self.update_s = float(update_s)
        self.lines_sent = 0
        self.error: BaseException | None = None
        self._stale = threading.Event()
        self._proc = subprocess.Popen(
            [str(simulator), str(elf), "--capacitances-from-stdin", "--r-ohm", f"{r_ohm}", "--pf", _pf_list(capacitance_pf())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE,  # its stderr is this process's: a failure is told
            start_new_session=True)  # Ctrl-C in the operator's terminal is the trial's, not the board's
        self._copier = threading.Thread(target=self._copy, name=f"firmware-board uart {self.path}", daemon=True)

    # the drills' hooks a real board has
    def set_stale(self, stale: bool = True) -> None:
        """The board hangs: what the firmware sends stops reaching the port (False: it flows again)."""
        (self._stale.set if stale else self._stale.clear)()

    def _copy(self) -> None:
        """The UART's bytes to the pty, as the board's USB serial chip passes them on."""
        out = self._proc.stdout
        assert out is not None
        while True:
            data = os.read(out.fileno(), 4096)  # what has come, without waiting for more
            if not data:
                return
            if self._stale.is_set() or self._pty.closed:
                continue
            self._pty.write(data)
            self.lines_sent += data.count(b"\n")

    def serve(self) -> None:
        self._copier.start()
        stdin = self._proc.stdin
        assert stdin is not None
        try:
            while self.serving and self._proc.poll() is None:
                sent = self._pty.read(0)  # what the client writes, to the firmware's UART (its '?')
                try:
                    if sent:
                        stdin.write(b"u" + sent.hex().encode("ascii") + b"\n")
                    stdin.write((_pf_list(self.capacitance_pf()) + "\n").encode("ascii"))
                    stdin.flush()
                except BrokenPipeError:
                    return
                except BaseException as exc:  # the physics' source failed: the board goes on with the last
                    self.error = exc
                self._stop.wait(self.update_s)
        finally:
            self._end()

    def _end(self) -> None:
        try:
            if self._proc.stdin is not None:
                self._proc.stdin.close()  # the harness ends when its input does
            self._proc.wait(timeout=2.0)
        except (OSError, subprocess.TimeoutExpired):
            self._proc.kill()
            self._proc.wait()
        self._copier.join(timeout=2.0)

    def stop(self) -> None:
        super().stop()
        if self._proc.poll() is None:  # never served (stop before start)
            self._end()


def _pf_list(pf: Sequence[float]) -> str:
    """Capacitances as the harness reads them (``--pf`` and its input lines): comma-separated pF."""
    return ",".join(f"{max(MIN_PF, float(c)):.3f}" for c in pf)


def built_harness() -> dict[str, Any]:
    """The Nano's firmware and the simulator harness, built (once: the user's cache keeps them):
    ``{"simulator": PATH, "elf": PATH}``."""
    from skingrip_cli import firmware

    built = firmware.build()
    return {"simulator": str(firmware.build_simulator()), "elf": str(built.elf)}


def require_nano(profile) -> None:
    if profile.capacitance.board != "arduino-nano":
        raise UsageError(f"--capacitance-board firmware: the simulated firmware is the Arduino Nano's; the "
                         f"{profile.effector} tool's board is a {profile.capacitance.board} (no simulator for it here)")


def physics_pf(counts: Callable[[], Sequence[float]]) -> Callable[[], list[float]]:
    """The physics' counts as capacitances (pF)."""
    return lambda: [PF_PER_COUNT * float(c) for c in counts()]

