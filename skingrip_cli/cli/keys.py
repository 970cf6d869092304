"""Reading single keys from the terminal without Enter (POSIX termios, cbreak mode).

Cbreak keeps the terminal's signals: Ctrl-C still raises KeyboardInterrupt, so every caller's
safe stop runs. Keys come back as names: a printable character as itself, else ``enter``,
``space``, ``esc``, ``tab``, ``backspace``, ``up``, ``down``, ``left``, ``right``, ``pgup``,
``pgdn``, ``home``, ``end``.
"""

from __future__ import annotations

import codecs
import os
import select
import termios
import tty
from typing import Any

SEQUENCES = {
    "\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left",
    "\x1bOA": "up", "\x1bOB": "down", "\x1bOC": "right", "\x1bOD": "left",
    "\x1b[5~": "pgup", "\x1b[6~": "pgdn", "\x1b[H": "home", "\x1b[F": "end", "\x1b[1~": "home", "\x1b[4~": "end",
}
SINGLE = {"\r": "enter", "\n": "enter", " ": "space", "\t": "tab", "\x7f": "backspace", "\x08": "backspace"}
ESC_WAIT_S = 0.03  # how long a lone ESC waits for the rest of an escape sequence


def parse_keys(text: str, final: bool = True) -> tuple[list[str], str]:
    """Split terminal input into key names. Returns (keys, rest): ``rest`` is an escape sequence
    cut short at the end of ``text`` (kept for the next read unless ``final``)."""
    keys: list[str] = []
    i = 0
    while i < len(text):
        c = text[i]
        if c != "\x1b":
            keys.append(SINGLE.get(c, c))
            i += 1
            continue
        for seq, name in SEQUENCES.items():
            if text.startswith(seq, i):
                keys.append(name)
                i += len(seq)
                break
        else:
            rest = text[i:]
            if not final and any(seq.startswith(rest) for seq in SEQUENCES):
                return keys, rest  # part of a sequence: wait for the rest
            if len(rest) >= 2 and rest[1] in "[O":  # an escape sequence we do not know: skip it
                j = i + 2
                while j < len(text) and not (text[j].isalpha() or text[j] == "~"):
                    j += 1
                i = j + 1
                continue
            keys.append("esc")
            i += 1
    return keys, ""


class KeyReader:
    """``with KeyReader(fd) as keys: keys.read(timeout)``: the terminal in cbreak mode, restored on exit."""

    def __init__(self, fd: int):
        self.fd = fd
        self._saved: list[Any] | None = None
        self._decoder = codecs.getincrementaldecoder("utf-8")("replace")

    def __enter__(self) -> "KeyReader":
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd, termios.TCSANOW)
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def _ready(self, timeout: float) -> bool:
        return bool(select.select([self.fd], [], [], max(0.0, timeout))[0])

    def _read_available(self, text: str) -> str:
        while self._ready(0.0):
            data = os.read(self.fd, 1024)
            if not data:
                raise EOFError("the terminal closed")
            text += self._decoder.decode(data)
        return text

    def read(self, timeout: float) -> list[str]:
        """Keys pressed within ``timeout`` seconds (returns as soon as any arrive; [] if none)."""
        if not self._ready(timeout):
            return []
        text = self._read_available("")
        keys, rest = parse_keys(text, final=False)
        while rest and self._ready(ESC_WAIT_S):  # the rest of an escape sequence is on its way
            text = self._read_available(text)
            keys, rest = parse_keys(text, final=False)
        if rest:
            keys += parse_keys(rest, final=True)[0]
        return keys
