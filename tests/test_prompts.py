"""The operator's one-key prompts (skingrip_cli.cli.prompts)."""

from __future__ import annotations


def test_a_wrong_answer_names_every_key_once_in_a_sentence():
    from skingrip_cli.cli.prompts import choose

    said: list[str] = []
    answers = iter(["k", "r"])
    keys = {"y": "yes", "r": "register again", "q": "stop"}
    assert choose("Still there?", keys, input=lambda _: next(answers), output=said.append) == "r"
    assert said == ["  type y, r or q, then Enter"]
    said.clear()
    answers = iter(["x", "n"])
    assert choose("Go?", {"y": "yes", "n": "no"}, input=lambda _: next(answers), output=said.append) == "n"
    assert said == ["  type y or n, then Enter"]
