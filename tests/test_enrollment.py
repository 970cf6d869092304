"""Enrollment (``skingrip participant add``): good values are stored; every bad value is refused
with exit 2 and nothing stored; a person at a terminal is asked for what is missing."""

from __future__ import annotations

import json
import os

import pexpect
import pytest

from conftest import GOOD_ENROLLMENT, db_rows, skingrip_executable
from terminal import Terminal


def _all_rows(root):
    """Everything enrollment could write."""
    return (
        db_rows(root, "SELECT * FROM participants ORDER BY id"),
        db_rows(root, "SELECT * FROM limb_measurements ORDER BY participant, limb"),
    )


def _with(option: str, value: str) -> list[str]:
    """GOOD_ENROLLMENT with one option's value replaced."""
    args = list(GOOD_ENROLLMENT)
    args[args.index(option) + 1] = value
    return args


def _without(*options: str) -> list[str]:
    args = list(GOOD_ENROLLMENT)
    for option in options:
        i = args.index(option)
        del args[i : i + 2]
    return args


def test_good_enrollment_is_stored(study, exe):
    r = exe("--study", study, "participant", "add", "P01", *GOOD_ENROLLMENT)
    assert r.code == 0, r.output
    assert r.out.strip() == "Enrolled P01 (arm, leg measured; no consent recorded)."
    people, limbs = _all_rows(study)
    assert len(people) == 1
    pid, age, sex, weight, height, enrolled_at, *consent = people[0]
    assert consent == [None, None, None, None]  # consent date, form, recorded at, by: not given
    assert (pid, age, sex, weight, height) == ("P01", 27.0, "female", 73.3, 176.6)
    assert enrolled_at.startswith("20")
    assert [(p, limb, length, json.loads(d)) for p, limb, length, d, _ in limbs] == [
        ("P01", "arm", 49.4, [6.2, 7.0, 7.8, 8.6, 9.4]),
        ("P01", "leg", 38.9, [7.8, 9.2, 10.5, 11.2, 11.3]),
    ]


def test_boundary_values_and_sex_shorthand_are_accepted(study, cli):
    args = _with("--arm-diameters", "3,3,30,30,3.0")
    args[args.index("--sex") + 1] = "M"
    args[args.index("--age") + 1] = "18"
    r = cli("--study", study, "participant", "add", "P02", *args)
    assert r.code == 0, r.output
    assert db_rows(study, "SELECT age_years, sex FROM participants") == [(18.0, "male")]
    assert json.loads(db_rows(study, "SELECT diameters_cm FROM limb_measurements WHERE limb='arm'")[0][0]) == [3, 3, 30, 30, 3]


def test_demographics_only_without_prompting(study, cli):
    r = cli("--study", study, "participant", "add", "P03", "--age", "40", "--no-prompt")
    assert r.code == 0, r.output
    assert "no limbs yet" in r.out
    assert db_rows(study, "SELECT id, age_years, sex FROM participants") == [("P03", 40.0, None)]
    assert db_rows(study, "SELECT COUNT(*) FROM limb_measurements") == [(0,)]


def test_no_terminal_means_no_prompt(study, exe):
    """stdin is not a terminal: enroll with what was given, never wait for an answer."""
    r = exe("--study", study, "participant", "add", "P04", *_without("--leg-length", "--leg-diameters"))
    assert r.code == 0, r.output
    assert db_rows(study, "SELECT limb FROM limb_measurements") == [("arm",)]


REFUSALS = [
    # (case, participant ID, arguments, message part)
    ("path-dotdot", "../x", GOOD_ENROLLMENT, "not a pseudonym"),
    ("path-slash", "a/b", GOOD_ENROLLMENT, "not a pseudonym"),
    ("path-backslash", "a\\b", GOOD_ENROLLMENT, "not a pseudonym"),
    ("trailing-newline", "P01\n", GOOD_ENROLLMENT, "not a pseudonym"),
    ("space", "P 01", GOOD_ENROLLMENT, "not a pseudonym"),
    ("empty-id", "", GOOD_ENROLLMENT, "not a pseudonym"),
    ("outside-allocation", "P13", GOOD_ENROLLMENT, "not in this study's allocation"),
    ("pattern-no-padding", "P1", GOOD_ENROLLMENT, "not in this study's allocation"),
    ("pattern-lowercase", "p01", GOOD_ENROLLMENT, "not in this study's allocation"),
    ("pattern-a-name", "Alice", GOOD_ENROLLMENT, "not in this study's allocation"),
    ("pattern-zero", "P00", GOOD_ENROLLMENT, "not in this study's allocation"),
    ("four-diameters", "P05", _with("--arm-diameters", "6,7,8,9"), "give 5 values"),
    ("six-diameters", "P05", _with("--leg-diameters", "8,9,10,11,12,13"), "give 5 values"),
    ("trailing-comma", "P05", _with("--arm-diameters", "6,7,8,9,10,"), "give 5 values"),
    ("non-numeric-diameter", "P05", _with("--arm-diameters", "6,7,eight,9,10"), "'eight' is not a number"),
    ("empty-diameter", "P05", _with("--arm-diameters", "6,7,,9,10"), "is not a number"),
    ("diameter-2cm", "P05", _with("--arm-diameters", "2,7,8,9,10"), "implausible"),
    ("diameter-31cm", "P05", _with("--leg-diameters", "8,9,10,11,31"), "implausible"),
    ("diameter-negative", "P05", _with("--leg-diameters", "8,9,-10,11,12"), "implausible"),
    ("diameter-nan", "P05", _with("--arm-diameters", "6,7,nan,9,10"), "implausible"),
    ("non-numeric-age", "P05", _with("--age", "thirty"), "'thirty' is not a number"),
    ("age-5", "P05", _with("--age", "5"), "implausible"),
    ("age-200", "P05", _with("--age", "200"), "implausible"),
    ("weight-500", "P05", _with("--weight", "500"), "implausible"),
    ("weight-infinite", "P05", _with("--weight", "inf"), "implausible"),
    ("height-3m", "P05", _with("--height", "300"), "implausible"),
    ("arm-length-5cm", "P05", _with("--arm-length", "5"), "implausible"),
    ("leg-length-non-numeric", "P05", _with("--leg-length", "long"), "is not a number"),
    ("unknown-sex", "P05", _with("--sex", "robot"), "is not one of female, male, other, undisclosed"),
    ("length-without-diameters", "P05", _without("--arm-diameters"), "give both --arm-length and --arm-diameters"),
    ("diameters-without-length", "P05", _without("--leg-length"), "give both --leg-length and --leg-diameters"),
]


@pytest.mark.parametrize("case,pid,args,message", REFUSALS, ids=[c[0] for c in REFUSALS])
def test_bad_enrollment_is_refused_and_nothing_stored(study, cli, case, pid, args, message):
    before = _all_rows(study)
    r = cli("--study", study, "participant", "add", pid, *args, "--no-prompt")
    assert r.code == 2, r.output
    assert message in r.err, r.err
    assert "Traceback" not in r.output
    assert len(r.err.strip().splitlines()) == 1
    assert _all_rows(study) == before == ([], [])


def test_duplicate_is_refused_and_the_first_record_kept(study, cli):
    assert cli("--study", study, "participant", "add", "P06", *GOOD_ENROLLMENT).code == 0
    before = _all_rows(study)
    r = cli("--study", study, "participant", "add", "P06", *_with("--age", "60"), "--no-prompt")
    assert r.code == 2 and "already enrolled" in r.err
    assert _all_rows(study) == before
    assert db_rows(study, "SELECT age_years FROM participants") == [(27.0,)]


def test_installed_executable_refuses_a_path_like_id(study, exe):
    r = exe("--study", study, "participant", "add", "../../etc", *GOOD_ENROLLMENT)
    assert r.code == 2 and "not a pseudonym" in r.err and "Traceback" not in r.output
    assert _all_rows(study) == ([], [])


def test_refusal_before_any_prompt(study, cli):
    """A bad value on the command line is refused before anything is asked, even with --prompt."""
    r = cli("--study", study, "participant", "add", "P07", "--age", "5", "--prompt")
    assert r.code == 2 and "implausible" in r.err
    assert _all_rows(study) == ([], [])


# ------------------------------------------------------------------ a person at the terminal


def _spawn(study, *args):
    child = Terminal(
        skingrip_executable(),
        ["--study", str(study), "participant", "add", *args],
        encoding="utf-8",
        timeout=15,
        dimensions=(40, 200),
        env={k: v for k, v in os.environ.items() if k != "SKINGRIP_STUDY"} | {"TERM": "dumb"},
    )
    return child


def _converse(child, exchange):
    for prompt, answer in exchange:
        child.expect_exact(prompt)
        child.sendline(answer)


def test_prompting_through_a_terminal_asks_again_after_a_wrong_answer(study):
    child = _spawn(study, "P02", "--prompt")
    _converse(child, [("Age (years)", "5")])  # implausible: asked again
    child.expect_exact("implausible (expected 18 to 110 years); try again")
    _converse(
        child,
        [
            ("Age (years)", "31"),
            ("Sex (female/male/other/undisclosed)", "alien"),  # not a sex: asked again
        ],
    )
    child.expect_exact("is not one of female, male, other, undisclosed; try again")
    _converse(
        child,
        [
            ("Sex (female/male/other/undisclosed)", "m"),
            ("Weight (kg)", "80"),
            ("Height (cm)", ""),  # optional: skipped
            ("Arm length, wrist to shoulder (cm)", "50"),
            ("Arm: 5 section diameters, wrist to shoulder", "6,7,8"),  # three values: asked again
        ],
    )
    child.expect_exact("give 5 values (one per section, cm, separated by commas or spaces), got 3; try again")
    _converse(
        child,
        [
            ("Arm: 5 section diameters, wrist to shoulder", "6 7 8 9 10"),  # spaces, as people type them
            ("Lower leg length, ankle to knee (cm)", ""),  # skipped: the leg is measured later
            ("Consent date, YYYY-MM-DD (form v1.0)", "05/01/2026"),  # not a date: asked again
        ],
    )
    child.expect_exact("is not a date YYYY-MM-DD; try again")
    _converse(child, [("Consent date, YYYY-MM-DD (form v1.0)", "")])  # skipped: recorded later (participant consent)
    child.expect_exact("About to enroll P02:")
    child.expect_exact("age 31 years, sex male, weight 80 kg")
    child.expect_exact("arm: length 50 cm, diameters 6, 7, 8, 9, 10 cm")
    child.expect_exact("no consent recorded")
    _converse(child, [("Save P02? [y = save, n = save nothing]", "maybe"), ("type y or n, then Enter", "y")])  # only y or n
    child.expect_exact("Enrolled P02 (arm measured; no consent recorded).")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert db_rows(study, "SELECT id, age_years, sex, weight_kg, height_cm FROM participants") == [("P02", 31.0, "male", 80.0, None)]
    rows = db_rows(study, "SELECT participant, limb, length_cm, diameters_cm FROM limb_measurements")
    assert [(p, limb, length, json.loads(d)) for p, limb, length, d in rows] == [("P02", "arm", 50.0, [6, 7, 8, 9, 10])]


@pytest.mark.parametrize("text", ["6,7,8,9,10", "6 7 8 9 10", "6, 7, 8, 9, 10", " 6  7 8 9\t10 "])
def test_diameters_are_separated_by_commas_or_spaces(text):
    from skingrip_cli.study.participants import parse_diameters

    assert parse_diameters(text, "arm", 5) == (6.0, 7.0, 8.0, 9.0, 10.0)


def test_prompting_asks_only_for_what_is_missing(study):
    """Given values are kept: only the arm's diameters and the leg are asked for."""
    child = _spawn(study, "P03", "--age", "44", "--sex", "female", "--weight", "60", "--height", "165", "--arm-length", "48")
    _converse(
        child,
        [
            ("Arm: 5 section diameters, wrist to shoulder", "6,6.5,7,7.5,8"),
            ("Lower leg length, ankle to knee (cm)", "37"),
            ("Lower leg: 5 section diameters, ankle to knee", "8,9,10,11,11"),
            ("Consent date, YYYY-MM-DD (form v1.0)", "2026-01-05"),
        ],
    )
    child.expect_exact("consent given 2026-01-05, form v1.0")  # shown in the review
    _converse(child, [("Save P03? [y = save, n = save nothing]", "y")])
    child.expect_exact("Enrolled P03 (arm, leg measured; consent 2026-01-05).")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert db_rows(study, "SELECT age_years, sex, weight_kg, height_cm FROM participants") == [(44.0, "female", 60.0, 165.0)]
    assert db_rows(study, "SELECT consent_date, consent_form FROM participants") == [("2026-01-05", "v1.0")]
    assert db_rows(study, "SELECT limb, length_cm FROM limb_measurements ORDER BY limb") == [("arm", 48.0), ("leg", 37.0)]


def test_the_review_before_saving_can_refuse_and_nothing_is_stored(study):
    child = _spawn(study, "P05", "--age", "50", "--sex", "male", "--weight", "90", "--height", "180", "--arm-length", "52",
                   "--arm-diameters", "6,7,8,9,10", "--leg-length", "40", "--leg-diameters", "8 9 10 11 11", "--prompt",
                   "--consent-date", "2026-01-05")
    _converse(child, [("Save P05? [y = save, n = save nothing]", "n")])
    child.expect_exact("Nothing was saved; enroll P05 again with `skingrip participant add P05`.")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert db_rows(study, "SELECT COUNT(*) FROM participants") == [(0,)]


def test_ctrl_c_at_a_prompt_exits_130_and_stores_nothing(study):
    child = _spawn(study, "P04", "--prompt")
    _converse(child, [("Age (years)", "30"), ("Sex", "f")])
    child.expect_exact("Weight (kg)")
    child.sendintr()
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 130
    assert "Traceback" not in (child.before or "")
    assert _all_rows(study) == ([], [])
