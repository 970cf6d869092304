"""The planned order of trials: reproducible from the study seed, generated once, never changed.

How the order is made (documented in docs/data.md, "Randomization"):

1. Effector blocks. Each participant does all trials of one effector, then all of the next. The
   order of the blocks is counterbalanced across participants: the rows of a balanced Latin
   square over the effectors (k rows for even k, 2k for odd k; for two effectors just
   [skingrip, baseline] and [baseline, skingrip]) are dealt out in permuted blocks, one block of
   rows per consecutive group of participants, shuffled by that group's own stream. With 2
   effectors and 12 participants exactly 6 start with each.
2. Inside an effector block, limbs come in the protocol's order (``limb_order: fixed``) or
   shuffled per block from the participant's stream (``random``); repetitions are grouped
   (``blocked``: arm, arm, leg, leg) or interleaved (``alternating``: arm, leg, arm, leg).

Streams come from ``numpy.random.SeedSequence(seed, spawn_key=...)``: participant n uses key
(1, n), the block of participants b uses key (0, b). Adding participant 13 adds new keys and
changes nothing for participants 1-12.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from skingrip_cli.errors import UsageError
from skingrip_cli.protocol import Protocol

_BLOCK_KEY = 0
_PARTICIPANT_KEY = 1


@dataclass(frozen=True)
class Slot:
    participant: str
    slot: int  # 1-based position in the participant's order
    effector: str
    limb: str
    repetition: int  # 1-based
    trajectories: tuple[int, ...]
    block: int  # 1-based effector block

    def as_dict(self) -> dict:
        d = asdict(self)
        d["trajectories"] = list(self.trajectories)
        return d


def check_seed(seed: int) -> int:
    """A study seed is a non-negative integer below 2^63 (SeedSequence refuses negatives)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise UsageError(f"--seed must be a non-negative integer below 2^63, not {seed!r}")
    return seed


def balanced_latin_square(k: int) -> list[list[int]]:
    """Rows of a Williams design: each item appears once per position and follows each other
    item equally often (k rows for even k; the rows and their mirrors, 2k, for odd k)."""
    first = [0]
    lo, hi = 1, k - 1
    take_lo = True
    while len(first) < k:
        first.append(lo if take_lo else hi)
        if take_lo:
            lo += 1
        else:
            hi -= 1
        take_lo = not take_lo
    rows = [[(x + r) % k for x in first] for r in range(k)]
    if k % 2 == 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def effector_orders(effectors: list[str], n_participants: int, seed: int, method: str) -> list[list[str]]:
    """The effector block order of participants 1..n."""
    if method == "fixed":
        return [list(effectors) for _ in range(n_participants)]
    rows = balanced_latin_square(len(effectors))
    orders: list[list[str]] = []
    block = 0
    while len(orders) < n_participants:
        perm = _rng(seed, _BLOCK_KEY, block).permutation(len(rows))
        orders.extend([effectors[i] for i in rows[j]] for j in perm)
        block += 1
    return orders[:n_participants]


def plan_schedule(protocol: Protocol, seed: int, n_participants: int | None = None) -> list[Slot]:
    """Every participant's ordered slots."""
    ids = protocol.participants.ids()
    n = len(ids) if n_participants is None else n_participants
    if n > len(ids):
        ids = [protocol.participants.id_format.format(n=i) for i in range(1, n + 1)]
    effectors = list(protocol.effectors)
    limbs = list(protocol.limbs)
    rand = protocol.randomization
    orders = effector_orders(effectors, n, seed, rand.effector_order)
    slots: list[Slot] = []
    for p_index, (pid, order) in enumerate(zip(ids[:n], orders), start=1):
        rng = _rng(seed, _PARTICIPANT_KEY, p_index)
        number = 0
        for block, effector in enumerate(order, start=1):
            limb_seq = list(limbs)
            if rand.limb_order == "random":
                limb_seq = [limb_seq[i] for i in rng.permutation(len(limb_seq))]
            if rand.repetition_layout == "blocked":
                pairs = [(limb, r) for limb in limb_seq for r in range(1, protocol.repetitions + 1)]
            else:
                pairs = [(limb, r) for r in range(1, protocol.repetitions + 1) for limb in limb_seq]
            for limb, rep in pairs:
                number += 1
                slots.append(
                    Slot(pid, number, effector, limb, rep, tuple(protocol.effectors[effector].trajectories), block)
                )
    return slots
