"""The Likert and preference questionnaires: library, CLI refusals, and the interactive prompt
driven through a real pseudo-terminal."""

from __future__ import annotations

import json
import os
import sqlite3
import sys

import pexpect
import pytest

from helpers_fakestudy import make_fake_study
from skingrip_cli.cli.app import main
from skingrip_cli.cli.questionnaire_prompt import QuestionnaireStopped, ask_likert, ask_preference
from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.study import questionnaire as Q
from skingrip_cli.study.study import open_study
from terminal import Terminal

ITEMS = ["safety", "comfort", "cleaning_area", "reasonable_time"]


@pytest.fixture
def small(tmp_path):
    """2 participants; slots 1-3 run (P02 slot 3: aborted then completed); no answers yet."""
    fake = make_fake_study(tmp_path / "s", n_participants=2, ticks=10, likert=False, preferences=False, scores=False, slots_run=3)
    fake.root_str = str(fake.root)
    return fake


def rows(root, sql="SELECT participant, slot, attempt, item, response, skipped FROM likert ORDER BY participant, slot, attempt, item"):
    conn = sqlite3.connect(os.path.join(root, "study.sqlite"))
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


# ---------------------------------------------------------------- library


def test_spec_is_the_protocols():
    from skingrip_cli import resources
    from skingrip_cli.protocol import load_protocol

    p = load_protocol(resources.protocol_path("skingrip-study")).protocol

    class S:  # likert_spec only needs .protocol
        protocol = p

    spec = Q.likert_spec(S)
    assert spec.points == 7 and [i.key for i in spec.items] == ITEMS
    assert spec.labels[0] == "Strongly Disagree" and spec.label_of(7) == "Strongly Agree"
    assert spec.items[0].text == "I felt safe during interaction with the robot"


@pytest.mark.parametrize("bad", [0, 8, -1, "6.5", "abc", "", " ", "7,", True, None, 6.0])
def test_validate_response_refuses(bad):
    spec = Q.LikertSpec(7, tuple("abcdefg"), ())
    with pytest.raises(UsageError):
        Q.validate_response(spec, bad)


def test_validate_response_accepts_whole_numbers():
    spec = Q.LikertSpec(7, tuple("abcdefg"), ())
    assert [Q.validate_response(spec, v) for v in (1, "7", " 4 ", "+5")] == [1, 7, 4, 5]


def test_each_answer_is_committed_at_once_and_skips_are_explicit(small):
    with open_study(small.root) as s:
        Q.record_answer(s, "P01", 1, None, "safety", "6")
        # visible to another connection immediately (committed)
        assert rows(small.root_str) == [("P01", 1, 1, "safety", 6, 0)]
        with pytest.raises(UsageError, match="protocol deviation.*--reason"):
            Q.record_skip(s, "P01", 1, None, "comfort", None)  # a skip is a deviation: it needs its reason
        assert len(rows(small.root_str)) == 1
        Q.record_skip(s, "P01", 1, None, "comfort", "participant preferred not to say")
        assert rows(small.root_str)[0] == ("P01", 1, 1, "comfort", None, 1)
        assert rows(small.root_str, "SELECT kind, slot, attempt, reason FROM deviations") == [
            ("skipped_item", 1, 1, "participant preferred not to say")]
        assert Q.missing_items(s, "P01", 1, 1) == ["cleaning_area", "reasonable_time"]


def test_answers_go_to_the_latest_attempt_by_default(small):
    with open_study(small.root) as s:
        Q.record_answers(s, "P02", 3, "7,6,s,5", reason="declined")
        Q.record_answer(s, "P02", 3, 1, "safety", 2)  # an explicit earlier attempt
    got = rows(small.root_str, "SELECT attempt, item, response, skipped FROM likert WHERE participant='P02' ORDER BY attempt, item")
    assert got == [(1, "safety", 2, 0), (2, "cleaning_area", None, 1), (2, "comfort", 6, 0),
                   (2, "reasonable_time", 5, 0), (2, "safety", 7, 0)]


def test_refusals_store_nothing(small):
    with open_study(small.root) as s:
        with pytest.raises(UsageError):
            Q.record_answers(s, "P01", 1, "7,7,9,5")  # one bad value: none stored
        with pytest.raises(UsageError):
            Q.record_answers(s, "P01", 1, "7,7,6")
        with pytest.raises(StudyError, match="no trial attempt"):
            Q.record_answers(s, "P01", 4, "7,7,6,5")  # slot 4 was never run
        with pytest.raises(StudyError, match="no attempt 3"):
            Q.record_answer(s, "P02", 3, 3, "safety", 7)
        with pytest.raises(UsageError, match="no slot 9"):
            Q.record_answer(s, "P01", 9, None, "safety", 7)
        with pytest.raises(UsageError, match="unknown Likert item"):
            Q.record_answer(s, "P01", 1, None, "speed", 7)
        with pytest.raises(StudyError, match="not enrolled"):
            Q.record_answer(s, "P05", 1, None, "safety", 7)
    assert rows(small.root_str) == []


def test_an_answer_is_never_overwritten_and_a_skip_is_answered_by_an_amendment(small):
    from skingrip_cli.study.amendments import amend_likert

    with open_study(small.root) as s:
        with pytest.raises(UsageError, match="--reason"):
            Q.record_answers(s, "P01", 2, "7,s,6,5")  # the skip needs its reason: nothing stored
        assert Q.likert_answers(s, "P01", 2, 1) == {}
        Q.record_answers(s, "P01", 2, "7,s,6,5", reason="participant preferred not to say")
        with pytest.raises(StudyError, match="already has answers or skips for safety, comfort, cleaning_area, reasonable_time"):
            Q.record_answers(s, "P01", 2, "1,1,1,1")
        with pytest.raises(StudyError, match="already has a skip for comfort.*questionnaire amend"):
            Q.record_answer(s, "P01", 2, None, "comfort", 4)
        with pytest.raises(StudyError, match=r"already has an answer \(7\) for safety"):
            Q.record_answer(s, "P01", 2, None, "safety", 3)
        with pytest.raises(UsageError, match="needs its reason"):
            amend_likert(s, "P01", 2, None, "comfort", 4, " ")
        amend_likert(s, "P01", 2, None, "comfort", 4, "answered after a pause")  # the skip becomes an answer
        amend_likert(s, "P01", 2, None, "comfort", 3, "participant corrected it")
        assert Q.likert_answers(s, "P01", 2, 1)["comfort"].response == 3
        assert Q.likert_answers(s, "P01", 2, 1)["safety"].response == 7
    assert rows(small.root_str, "SELECT old_value, new_value, reason FROM amendments ORDER BY id") == [
        ("null", "4", "answered after a pause"), ("4", "3", "participant corrected it")]


def test_preference_by_key_or_number(small):
    with open_study(small.root) as s:
        a = Q.record_preference(s, "P01", "1", "3,more_comfortable, safer", "soft and warm")
        assert (a.preferred, a.reasons, a.free_text) == ("skingrip", ("safer", "more_comfortable", "larger_area"), "soft and warm")
        with pytest.raises(StudyError, match="already answered"):
            Q.record_preference(s, "P01", "baseline")
        b = Q.record_preference(s, "P02", None, "", None, skipped=True)
        assert b.preferred is None and b.reasons == ()
        from skingrip_cli.study.amendments import amend_preference

        for bad in [("robot", ""), ("3", ""), ("skingrip", "9"), ("skingrip", "nice")]:
            with pytest.raises(UsageError, match="is not one of") as e:
                amend_preference(s, "P01", "a reason", preferred=bad[0], reasons=bad[1])
            assert not isinstance(e.value, StudyError)
        assert Q.preference(s, "P01").preferred == "skingrip"


# ---------------------------------------------------------------- ask_likert through callables


def scripted(answers):
    """An input() stand-in: strings are typed, exception classes are raised."""
    it = iter(answers)
    prompts = []

    def _input(prompt):
        prompts.append(prompt)
        a = next(it)
        if isinstance(a, type) and issubclass(a, BaseException):
            raise a()
        return a

    return _input, prompts


def test_ask_likert_reasks_bad_answers_and_records_skips(small):
    lines = []
    inp, prompts = scripted(["9", "", "abc", "7", "s", "", KeyboardInterrupt, "5"])
    with open_study(small.root) as s:
        out = ask_likert(s, "P01", 1, input=inp, output=lines.append)
    assert out.recorded == {"safety": 7, "comfort": None, "cleaning_area": None, "reasonable_time": 5}
    assert len(prompts) == 8 and prompts[5].startswith("  Reason for skipping")
    # each skip is a deviation with its reason: the default after s (Enter), and the Ctrl-C one
    assert rows(small.root_str, "SELECT detail, reason FROM deviations ORDER BY id") == [
        ("P01 slot 1 attempt 1: Likert item comfort skipped", "the participant chose not to answer"),
        ("P01 slot 1 attempt 1: Likert item cleaning_area skipped", "the participant chose not to answer (skipped with Ctrl-C)")]
    text = "\n".join(lines)
    assert "I felt safe during interaction with the robot" in text and "7 Strongly Agree" in text
    assert text.count("Not an answer:") == 3 and "nothing was typed" in text
    assert "Cleaning Area recorded as skipped" in text
    assert rows(small.root_str) == [("P01", 1, 1, "cleaning_area", None, 1), ("P01", 1, 1, "comfort", None, 1),
                                    ("P01", 1, 1, "reasonable_time", 5, 0), ("P01", 1, 1, "safety", 7, 0)]
    # asked again: two items were skipped; the operator may leave them (n) ...
    lines.clear()
    with open_study(small.root) as s:
        again = ask_likert(s, "P01", 1, input=scripted(["n"])[0], output=lines.append)
    assert again.recorded == {} and again.kept == ITEMS
    assert "every item is answered except Comfort, Cleaning Area, skipped before" in lines[0]
    assert "skingrip questionnaire --participant P01 --slot 1" in lines[-1]
    # ... or answer them now, as amendments: only the skipped ones are asked, each with its reason
    with open_study(small.root) as s:
        inp, prompts = scripted(["y", "6", "", "participant answered later", "x", "4", "participant answered later"])
        now = ask_likert(s, "P01", 1, input=inp, output=lines.append)
    assert now.recorded == {} and [(a.key, a.old, a.new) for a in now.amended] == [("comfort", None, 6), ("cleaning_area", None, 4)]
    assert len(prompts) == 7 and "the reason is needed" in "\n".join(lines)
    assert rows(small.root_str, "SELECT key, reason FROM amendments ORDER BY id") == [
        ("comfort", "participant answered later"), ("cleaning_area", "participant answered later")]
    assert rows(small.root_str) == [("P01", 1, 1, "cleaning_area", 4, 0), ("P01", 1, 1, "comfort", 6, 0),
                                    ("P01", 1, 1, "reasonable_time", 5, 0), ("P01", 1, 1, "safety", 7, 0)]
    with open_study(small.root) as s:
        done = ask_likert(s, "P01", 1, input=scripted([])[0], output=lines.append)
    assert done.recorded == {} and lines[-1].endswith("every item is already answered.")


def test_ask_likert_ctrl_c_twice_stops_and_leaves_the_rest_unanswered(small):
    inp, _ = scripted(["6", KeyboardInterrupt, KeyboardInterrupt])
    with open_study(small.root) as s:
        with pytest.raises(QuestionnaireStopped) as e:
            ask_likert(s, "P01", 2, input=inp, output=lambda m: None)
        assert e.value.exit_code == 130
        assert e.value.outcome.recorded == {"safety": 6, "comfort": None}
        assert e.value.outcome.not_reached == ["cleaning_area", "reasonable_time"]
        assert Q.missing_items(s, "P01", 2, 1) == ["cleaning_area", "reasonable_time"]
        # finishing later asks only what is missing
        inp2, prompts = scripted(["5", "4"])
        ask_likert(s, "P01", 2, input=inp2, output=lambda m: None)
        assert len(prompts) == 2 and Q.missing_items(s, "P01", 2, 1) == []


def test_ask_likert_end_of_input_stops(small):
    inp, _ = scripted(["6", EOFError])
    with open_study(small.root) as s:
        with pytest.raises(QuestionnaireStopped, match="input ended"):
            ask_likert(s, "P01", 3, input=inp, output=lambda m: None)
        assert Q.missing_items(s, "P01", 3, 1) == ["comfort", "cleaning_area", "reasonable_time"]


def test_free_text_that_looks_identifying_is_confirmed_at_the_prompt(small):
    inp, prompts = scripted(["1", "", "my nurse Anna Becker liked it", "n", "it was gentle"])
    with open_study(small.root) as s:
        out = ask_preference(s, "P01", input=inp, output=lambda m: None)
    assert out.answer.free_text == "it was gentle" and "a name (Anna Becker)" in prompts[3]
    inp, _ = scripted(["1", "", "ask Dr Smith", "y"])
    with open_study(small.root) as s:
        assert ask_preference(s, "P02", input=inp, output=lambda m: None).answer.free_text == "ask Dr Smith"  # confirmed: kept


def test_ask_preference(small):
    inp, _ = scripted(["robot", "1", "9", "3,1", "it was gentle"])
    lines = []
    with open_study(small.root) as s:
        out = ask_preference(s, "P01", input=inp, output=lines.append)
        assert out.answer.preferred == "skingrip" and out.answer.reasons == ("safer", "larger_area")
        assert out.answer.free_text == "it was gentle"
        inp, _ = scripted(["2", KeyboardInterrupt])
        with pytest.raises(QuestionnaireStopped, match="nothing was stored"):
            ask_preference(s, "P02", input=inp, output=lines.append)
        assert Q.preference(s, "P02") is None
    assert any("it cleaned off a larger surface area of my limb" in line for line in lines)


# ---------------------------------------------------------------- CLI


def test_cli_answers(small, capsys):
    code, out, err = run(capsys, "--study", small.root_str, "questionnaire", "--participant", "P01", "--slot", "1", "--answers", "7,7,s,5",
                         "--reason", "participant preferred not to say")
    assert code == 0, err
    assert "safety 7, comfort 7, cleaning_area skipped, reasonable_time 5" in out
    assert rows(small.root_str)[0] == ("P01", 1, 1, "cleaning_area", None, 1)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--slot", "1", "--answers", "7,7,8,5"], "outside the scale"),
        (["--slot", "1", "--answers", "7,7,6"], "give 4 answers"),
        (["--slot", "1", "--answers", "7,x,6,5"], "not a whole number"),
        (["--slot", "1", "--answers", "7,s,6,5"], "Give the reason with --reason"),
        (["--slot", "1", "--answers", "7,7,6,5", "--note", "spoke with Mrs Jones"], "a name (Mrs Jones)"),
        (["--slot", "5", "--answers", "7,7,6,5"], "no trial attempt"),
        (["--slot", "12", "--answers", "7,7,6,5"], "no slot 12"),
        (["--slot", "1", "--attempt", "2", "--answers", "7,7,6,5"], "no attempt 2"),
        (["--slot", "1", "--final"], "not both"),
        ([], "give --slot N"),
        (["--slot", "1", "--prefer", "skingrip"], "add --final"),
        (["--final", "--answers", "7,7,7,7"], "belong to the Likert"),
        (["--final", "--prefer", "robot"], "not one of"),
        (["--final", "--prefer", "skingrip", "--reasons", "1,42"], "not one of the protocol's reasons"),
        (["--final", "--reasons", "1"], "give --prefer"),
        (["--slot", "1"], "no terminal"),  # stdin is not a terminal under pytest
        (["--final"], "no terminal"),
    ],
)
def test_cli_refusals_exit_2_and_store_nothing(small, capsys, args, message, monkeypatch):
    monkeypatch.setattr(sys, "stdin", open(os.devnull))
    code, out, err = run(capsys, "--study", small.root_str, "questionnaire", "--participant", "P01", *args)
    assert code == 2
    assert message in err and "Traceback" not in err
    assert err.count("\n") == 1  # one message
    assert rows(small.root_str) == [] and rows(small.root_str, "SELECT * FROM preferences") == []


def test_cli_unknown_participant(small, capsys):
    code, _, err = run(capsys, "--study", small.root_str, "questionnaire", "--participant", "Bob", "--slot", "1", "--answers", "7,7,7,7")
    assert code == 2 and "not in this study's allocation" in err


def test_cli_final(small, capsys):
    code, out, err = run(capsys, "--study", small.root_str, "questionnaire", "--participant", "P02", "--final", "--prefer", "skingrip",
                         "--reasons", "larger_area,2", "--free-text", "soft")
    assert code == 0, err
    assert "skingrip; reasons: more_comfortable, larger_area; own reason: soft" in out
    got = rows(small.root_str, "SELECT participant, preferred, reasons, free_text FROM preferences")
    assert got == [("P02", "skingrip", json.dumps(["more_comfortable", "larger_area"]), "soft")]
    code, _, err = run(capsys, "--study", small.root_str, "questionnaire", "--participant", "P02", "--final", "--prefer", "baseline")
    assert code == 2 and "already answered" in err and "questionnaire amend" in err
    code, _, err = run(capsys, "--study", small.root_str, "questionnaire", "--participant", "P02", "--final", "--prefer", "baseline",
                       "--replace")
    assert code == 2 and "No such option: --replace" in err  # --replace is gone: answers are amended


# ---------------------------------------------------------------- a real pseudo-terminal


def spawn(root, *args):
    return Terminal(sys.executable, ["-m", "skingrip_cli", "--study", root, "questionnaire", "--participant", "P01", *args],
                         encoding="utf-8", timeout=20, env=os.environ | {"COLUMNS": "120"})


def test_interactive_questionnaire_in_a_pty(small):
    child = spawn(small.root_str, "--slot", "1")
    child.expect("Item 1 of 4 — Safety")
    child.expect("I felt safe during interaction with the robot")
    child.expect("7 Strongly Agree")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendline("9")  # wrong: asked again
    child.expect("Not an answer: 9 is outside the scale")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendline("7")
    child.expect("Safety: 7 \\(Strongly Agree\\) recorded")
    child.expect("Item 2 of 4 — Comfort")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendline("s")
    child.expect("Reason for skipping")
    child.sendline("participant preferred not to say")
    child.expect("Comfort: skipped")
    child.expect("Item 3 of 4 — Cleaning Area")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendintr()  # Ctrl-C: a skip
    child.expect("Cleaning Area recorded as skipped")
    child.expect("Item 4 of 4 — Reasonable Time")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendline("5")
    child.expect("Recorded P01 slot 1 attempt 1: safety 7, comfort skipped, cleaning_area skipped, reasonable_time 5")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert rows(small.root_str) == [("P01", 1, 1, "cleaning_area", None, 1), ("P01", 1, 1, "comfort", None, 1),
                                    ("P01", 1, 1, "reasonable_time", 5, 0), ("P01", 1, 1, "safety", 7, 0)]


def test_interactive_ctrl_c_twice_stops_with_exit_130(small):
    child = spawn(small.root_str, "--slot", "2")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendintr()
    child.expect("Safety recorded as skipped")
    child.expect(r"Answer \(1-7, s to skip\): ")
    child.sendintr()
    child.expect("questionnaire stopped")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 130
    assert rows(small.root_str) == [("P01", 2, 1, "safety", None, 1)]
