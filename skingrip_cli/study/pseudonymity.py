"""Free text that may identify a participant (pseudonyms only).

``identifying_hints(text)`` is a plain function: it names what in a note, a reason or the
preference's own reason looks like a person's name, an e-mail address or a phone number. The
command line warns and asks for a confirmation at a terminal; elsewhere it refuses unless the
operator passed ``--yes`` (see docs/data.md, "Records"). It is a heuristic meant to catch slips, not a
guarantee: it prefers a false alarm to a name stored unnoticed.
"""

from __future__ import annotations

import re

_EMAIL = re.compile(r"[\w.+-]+@[\w-]+(\.[\w-]+)+")
# 7+ digits, allowing spaces, dots, dashes, slashes and brackets between them, and a leading +
_PHONE = re.compile(r"(?<![\w.])\+?\(?\d[\d\s().\-/]{5,}\d(?![\w.])")
_TITLE = re.compile(r"\b(Mr|Mrs|Ms|Miss|Mx|Dr|Prof|Sir|Dame|Herr|Frau|Mme|Mlle)\.?\s+[A-Z][a-z]+")
_CAPITALIZED = re.compile(r"\b[A-Z][a-z]+(?:[-'][A-Z][a-z]+)?\b")
_SENTENCE_END = re.compile(r"[.!?:;]\s*$")

# Capitalized words that are not names although they may follow another capitalized word
_COMMON = frozenset("""
SkinGrip Stretch Baseline Likert Dynamixel Arduino Teensy Hello Robot REDCap CONSORT
Monday Tuesday Wednesday Thursday Friday Saturday Sunday January February March April May June July
August September October November December The This That A An I It We He She They
""".split())


def _digits(text: str) -> int:
    return sum(c.isdigit() for c in text)


def _is_date_or_number(candidate: str) -> bool:
    """2026-01-05, 12.5, 1,2,3: digit runs that are clearly not a phone number."""
    c = candidate.strip()
    return bool(re.fullmatch(r"\d{4}-\d{2}-\d{2}", c) or re.fullmatch(r"[\d.]+", c) and c.count(".") == 1)


def _name_pairs(text: str) -> list[str]:
    """Two capitalized words in a row, the first not at the start of a sentence."""
    found = []
    words = list(_CAPITALIZED.finditer(text))
    for a, b in zip(words, words[1:]):
        between = text[a.end():b.start()]
        if between.strip() or not between:  # adjacent words only, separated by spaces
            continue
        if a.group() in _COMMON or b.group() in _COMMON:
            continue
        before = text[:a.start()]
        if not before.strip() or _SENTENCE_END.search(before):
            continue
        found.append(f"{a.group()} {b.group()}")
    return found


def identifying_hints(text: str | None) -> list[str]:
    """What in ``text`` looks like it identifies a person: ``["a name (Dr Smith)", ...]``;
    empty when nothing does."""
    if not text:
        return []
    hints = [f"an e-mail address ({m.group()})" for m in _EMAIL.finditer(text)]
    rest = _EMAIL.sub(" ", text)
    for m in _PHONE.finditer(rest):
        if _digits(m.group()) >= 7 and not _is_date_or_number(m.group()):
            hints.append(f"a phone number ({m.group().strip()})")
    hints += [f"a name ({m.group()})" for m in _TITLE.finditer(rest)]
    titled = {m.group() for m in _TITLE.finditer(rest)}
    hints += [f"a name ({pair})" for pair in _name_pairs(rest) if not any(pair in t or t.endswith(pair.split()[-1]) for t in titled)]
    return hints
