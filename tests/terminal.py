"""What tests of the interactive screens share: a prompt's pattern as the screen wraps it, and a
pseudo-terminal whose failures show the screen the operator would have seen."""

from __future__ import annotations

import pexpect
import pyte


def words(pattern: str) -> str:
    """A regex ``pattern`` that still matches once the prompt is wrapped to the terminal's width at
    word boundaries (``cli.prompts.fit``): every space may be a line break."""
    return pattern.replace(" ", r"\s+").replace(".*", r"[\s\S]*?")


class _Screen:
    """What the program drew, as a terminal of its size shows it (pyte renders the escape codes)."""

    def __init__(self, rows: int, cols: int) -> None:
        self.screen = pyte.Screen(cols, rows)
        self.stream = pyte.Stream(self.screen)

    def write(self, text: str) -> None:
        self.stream.feed(text)

    def flush(self) -> None:
        pass

    def text(self) -> str:
        lines = [line.rstrip() for line in self.screen.display]
        while lines and not lines[-1]:
            lines.pop()
        return "\n".join(lines)


ALSO_SHOW: list = []
"""Callables returning text a failed expect shows after the screen (what a device behind the
program printed meanwhile: the emulated bench's stderr, tests/bench_support.py)."""


class Terminal(pexpect.spawn):
    """``pexpect.spawn`` whose expect, when it times out or meets the end, says what was on the
    screen then (the last 100 characters of a full-screen view are mostly spaces), and what
    :data:`ALSO_SHOW` has to say."""

    def __init__(self, *args, dimensions=(24, 80), **kwargs) -> None:
        kwargs.setdefault("encoding", "utf-8")
        super().__init__(*args, dimensions=dimensions, **kwargs)
        self.shown = _Screen(*dimensions)
        self.logfile_read = self.shown

    def _with_screen(self, e):
        also = "".join(f"\n{text}" for text in (show() for show in ALSO_SHOW) if text)
        return type(e)(f"{e}\n--- the screen then ---\n{self.shown.text()}\n--- end of screen ---{also}")

    def expect_list(self, *args, **kwargs):
        try:
            return super().expect_list(*args, **kwargs)
        except (pexpect.TIMEOUT, pexpect.EOF) as e:
            raise self._with_screen(e) from None

    def expect_exact(self, *args, **kwargs):
        try:
            return super().expect_exact(*args, **kwargs)
        except (pexpect.TIMEOUT, pexpect.EOF) as e:
            raise self._with_screen(e) from None
