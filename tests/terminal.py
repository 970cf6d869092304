"""What tests of the interactive screens share: a prompt's pattern as the screen wraps it."""

from __future__ import annotations


def words(pattern: str) -> str:
    """A regex ``pattern`` that still matches once the prompt is wrapped to the terminal's width at
    word boundaries (``cli.prompts.fit``): every space may be a line break."""
    return pattern.replace(" ", r"\s+").replace(".*", r"[\s\S]*?")
