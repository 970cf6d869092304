"""The planned order: reproducible from the seed, counterbalanced, and stable when participants
are added (``skingrip protocol schedule`` and ``skingrip_cli.randomization``)."""

from __future__ import annotations

import json
from collections import Counter
from itertools import groupby

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import PILOT_PROTOCOL, STUDY_PROTOCOL, edit
from skingrip_cli.protocol import load_protocol, sha256_text
from skingrip_cli.randomization import balanced_latin_square, effector_orders, plan_schedule

SRC = STUDY_PROTOCOL.read_text(encoding="utf-8")
PROTOCOL = load_protocol(STUDY_PROTOCOL).protocol


def _schedule(cli, path=STUDY_PROTOCOL, *extra) -> dict:
    r = cli("protocol", "schedule", path, "--json", *extra)
    assert r.code == 0, r.output
    return json.loads(r.out)


def _orders(doc) -> list[list[str]]:
    return [[s["effector"] for s in p["slots"]] for p in doc["participants"]]


def test_schedule_json_of_the_study_protocol(exe):
    r = exe("protocol", "schedule", STUDY_PROTOCOL, "--json")
    assert r.code == 0, r.output
    doc = json.loads(r.out)
    assert set(doc) == {"protocol", "protocol_sha256", "seed", "randomization", "participants"}
    assert doc["protocol"] == PROTOCOL.name
    assert doc["protocol_sha256"] == sha256_text(SRC)
    assert doc["seed"] == 20250  # the protocol's randomization.seed
    assert doc["randomization"] == {"effector_order": "counterbalanced", "limb_order": "fixed", "repetition_layout": "blocked"}
    assert [p["id"] for p in doc["participants"]] == [f"P{n:02d}" for n in range(1, 13)]
    starts = Counter()
    for p in doc["participants"]:
        slots = p["slots"]
        assert len(slots) == 8  # 2 effectors x 2 limbs x 2 repetitions
        assert [s["slot"] for s in slots] == list(range(1, 9))
        assert set(slots[0]) == {"slot", "effector", "limb", "repetition", "trajectories", "block"}
        # effectors in two contiguous blocks of 4
        blocks = [(eff, len(list(g))) for eff, g in groupby(s["effector"] for s in slots)]
        assert len(blocks) == 2 and {b[0] for b in blocks} == {"skingrip", "baseline"}
        assert [b[1] for b in blocks] == [4, 4]
        assert p["effector_order"] == [b[0] for b in blocks]
        assert [s["block"] for s in slots] == [1] * 4 + [2] * 4
        # inside a block: limbs in the protocol's order, repetitions grouped (blocked)
        for half in (slots[:4], slots[4:]):
            assert [(s["limb"], s["repetition"]) for s in half] == [("arm", 1), ("arm", 2), ("leg", 1), ("leg", 2)]
        for s in slots:
            assert s["trajectories"] == ([1, 2] if s["effector"] == "skingrip" else [1, 2, 3])
        # every (effector, limb, repetition) exactly once
        assert len({(s["effector"], s["limb"], s["repetition"]) for s in slots}) == 8
        starts[p["effector_order"][0]] += 1
    assert starts == {"skingrip": 6, "baseline": 6}


def test_schedule_is_identical_on_every_run(exe, cli):
    first = exe("protocol", "schedule", STUDY_PROTOCOL, "--json")
    second = exe("protocol", "schedule", STUDY_PROTOCOL, "--json")
    assert first.code == second.code == 0
    assert first.out == second.out
    assert json.loads(cli("protocol", "schedule", STUDY_PROTOCOL, "--json").out) == json.loads(first.out)


def test_explicit_seed_equal_to_the_protocols_gives_the_same_order(cli):
    assert _schedule(cli) == _schedule(cli, STUDY_PROTOCOL, "--seed", "20250")


def test_another_seed_gives_another_order_still_balanced(cli):
    base = _schedule(cli)
    other = _schedule(cli, STUDY_PROTOCOL, "--seed", "7")
    assert other["seed"] == 7
    assert _orders(other) != _orders(base)
    assert Counter(p["effector_order"][0] for p in other["participants"]) == {"skingrip": 6, "baseline": 6}


@pytest.mark.parametrize("seed", ["-1", "abc", str(2**63)])
def test_bad_seed_is_refused(cli, seed):
    r = cli("protocol", "schedule", STUDY_PROTOCOL, "--seed", seed)
    assert r.code == 2, r.output
    assert "Traceback" not in r.output and "seed" in r.err


def test_schedule_table_output(exe):
    r = exe("protocol", "schedule", STUDY_PROTOCOL)
    assert r.code == 0, r.output
    assert "P01" in r.out and "P12" in r.out and "seed 20250" in r.out


def test_pilot_is_2_participants_by_4_slots(cli):
    doc = _schedule(cli, PILOT_PROTOCOL)
    assert [p["id"] for p in doc["participants"]] == ["P01", "P02"]
    assert all(len(p["slots"]) == 4 for p in doc["participants"])
    assert sorted(p["effector_order"][0] for p in doc["participants"]) == ["baseline", "skingrip"]
    for p in doc["participants"]:
        assert {s["repetition"] for s in p["slots"]} == {1}


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**63 - 1))
def test_any_seed_counterbalances_and_blocks(seed):
    slots = plan_schedule(PROTOCOL, seed)
    assert len(slots) == 96
    firsts = Counter()
    for pid in PROTOCOL.participants.ids():
        mine = [s for s in slots if s.participant == pid]
        effs = [s.effector for s in mine]
        assert len(mine) == 8 and len([k for k, _ in groupby(effs)]) == 2
        firsts[effs[0]] += 1
    assert firsts == {"skingrip": 6, "baseline": 6}


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32), st.integers(13, 30))
def test_adding_participants_changes_nothing_for_the_first_twelve(seed, n):
    twelve = plan_schedule(PROTOCOL, seed)
    more = plan_schedule(PROTOCOL, seed, n_participants=n)
    assert more[: len(twelve)] == twelve
    assert len(more) == 8 * n
    assert more[-1].participant == f"P{n:02d}"


@pytest.mark.parametrize("limb_order", ["fixed", "random"])
def test_protocol_with_13_participants_keeps_1_to_12(tmp_path, cli, limb_order):
    twelve_text = edit(SRC, "limb_order: fixed", f"limb_order: {limb_order}")
    thirteen_text = edit(twelve_text, "count: 12", "count: 13")
    (tmp_path / "12.yaml").write_text(twelve_text)
    (tmp_path / "13.yaml").write_text(thirteen_text)
    twelve = _schedule(cli, tmp_path / "12.yaml")
    thirteen = _schedule(cli, tmp_path / "13.yaml")
    assert thirteen["participants"][:12] == twelve["participants"]
    assert thirteen["participants"][12]["id"] == "P13"
    assert len(thirteen["participants"][12]["slots"]) == 8


def test_random_limb_order_shuffles_per_block_reproducibly(tmp_path, cli):
    path = tmp_path / "random.yaml"
    path.write_text(edit(SRC, "limb_order: fixed", "limb_order: random"))
    doc = _schedule(cli, path)
    assert doc == _schedule(cli, path)
    seen = Counter()
    for p in doc["participants"]:
        for block in (p["slots"][:4], p["slots"][4:]):
            limbs = [s["limb"] for s in block]
            assert limbs in (["arm", "arm", "leg", "leg"], ["leg", "leg", "arm", "arm"])
            assert [s["repetition"] for s in block] == [1, 2, 1, 2]
            seen[limbs[0]] += 1
    assert seen["arm"] > 0 and seen["leg"] > 0  # 24 blocks: both orders occur
    assert Counter(p["effector_order"][0] for p in doc["participants"]) == {"skingrip": 6, "baseline": 6}


def test_alternating_repetition_layout(tmp_path, cli):
    path = tmp_path / "alt.yaml"
    path.write_text(edit(SRC, "repetition_layout: blocked", "repetition_layout: alternating"))
    for p in _schedule(cli, path)["participants"]:
        assert [(s["limb"], s["repetition"]) for s in p["slots"][:4]] == [("arm", 1), ("leg", 1), ("arm", 2), ("leg", 2)]


def test_fixed_effector_order(tmp_path, cli):
    path = tmp_path / "fixed.yaml"
    path.write_text(edit(SRC, "effector_order: counterbalanced", "effector_order: fixed"))
    assert {tuple(p["effector_order"]) for p in _schedule(cli, path)["participants"]} == {("skingrip", "baseline")}


@pytest.mark.parametrize("k", [2, 3, 4, 5, 6])
def test_balanced_latin_square(k):
    rows = balanced_latin_square(k)
    assert len(rows) == (k if k % 2 == 0 else 2 * k)
    for row in rows:
        assert sorted(row) == list(range(k))  # each item once per row
    per_column = len(rows) // k
    for col in range(k):
        assert Counter(row[col] for row in rows) == {i: per_column for i in range(k)}  # once per position
    neighbours = Counter((row[i], row[i + 1]) for row in rows for i in range(k - 1))
    expected = 1 if k % 2 == 0 else 2
    assert set(neighbours) == {(a, b) for a in range(k) for b in range(k) if a != b}
    assert set(neighbours.values()) == {expected}  # each ordered pair of neighbours equally often


@pytest.mark.parametrize("k,n", [(3, 12), (4, 8), (2, 13)])
def test_effector_orders_deal_whole_squares(k, n):
    names = [f"e{i}" for i in range(k)]
    rows = balanced_latin_square(k)
    orders = effector_orders(names, n, seed=99, method="counterbalanced")
    assert len(orders) == n
    block = len(rows)
    for start in range(0, n - n % block, block):  # each complete group uses every row once
        group = sorted(tuple(o) for o in orders[start : start + block])
        assert group == sorted(tuple(names[i] for i in row) for row in rows)
    assert orders == effector_orders(names, n, seed=99, method="counterbalanced")
    assert effector_orders(names, n, seed=99, method="fixed") == [names] * n
