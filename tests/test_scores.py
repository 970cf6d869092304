"""Cleaning scores: percent = (A_b - A_a) / A_b * 100, refusals, operator and simulator kept apart."""

from __future__ import annotations

import math
import os
import sqlite3

import pytest

from helpers_fakestudy import make_fake_study
from skingrip_cli.cli.app import main
from skingrip_cli.errors import StudyError, UsageError
from skingrip_cli.study import scores as SC
from skingrip_cli.study.study import open_study


@pytest.fixture
def small(tmp_path):
    fake = make_fake_study(tmp_path / "s", n_participants=2, ticks=10, likert=False, preferences=False, scores=False, slots_run=3)
    return fake


def score_rows(root):
    conn = sqlite3.connect(os.path.join(root, "study.sqlite"))
    try:
        return conn.execute(
            "SELECT participant, slot, attempt, view, source, area_before, area_after, percent FROM cleaning_scores ORDER BY 1,2,3,4,5"
        ).fetchall()
    finally:
        conn.close()


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


@pytest.mark.parametrize("before, after, pct",
                         [(100, 0, 100.0), (100, 100, 0.0), (1200, 300, 75.0), ("80.5", "8.05", 90.0), (3, 1, 200 / 3)])
def test_percent_cleaned(before, after, pct):
    assert math.isclose(SC.percent_cleaned(before, after), pct, rel_tol=1e-12)


@pytest.mark.parametrize(
    "before, after, message",
    [(100, 120, r"the area after \(120\) is larger than the area before \(100\)"), (0, 0, "positive"), (-5, 0, "positive"),
     (100, -1, "must not be negative"),
     ("abc", 1, "not a number"), (100, "nan", "finite"), ("inf", 1, "finite"), (True, 0, "not an area")],
)
def test_percent_cleaned_refuses(before, after, message):
    with pytest.raises(UsageError, match=message) as err:
        SC.percent_cleaned(before, after)
    assert "--" not in str(err.value)  # the session's prompt asks for the areas too: no flags in the message


def test_record_score_keeps_sources_apart(small):
    with open_study(small.root) as s:
        a = SC.record_score(s, "P01", 1, None, "top", 1000, 100, "typed")
        b = SC.record_score(s, "P01", 1, None, "top", 1000, 250, "simulator")
        assert (a["percent"], b["percent"]) == (90.0, 75.0)
        assert SC.attempt_scores(s, "P01", 1, 1) == {"typed": {"top": 90.0}, "simulator": {"top": 75.0}}
        views = ("top", "side", "bottom")
        assert SC.choose_by_view(SC.attempt_scores(s, "P01", 1, 1), views) == {"top": ("typed", 90.0)}
        assert SC.choose_by_view({"simulator": {"top": 1.0, "side": 2.0}, "automatic": {"side": 3.0}}, views) == {
            "top": ("simulator", 1.0), "side": ("automatic", 3.0)}
        chosen = SC.choose_by_view({"typed": {"top": 5.0}, "reviewed": {"top": 6.0}, "imported": {"top": 7.0}}, views)
        assert chosen == {"top": ("reviewed", 6.0)}
        assert SC.choose_by_view({}, views) == {}
    assert sorted(r[4] for r in score_rows(str(small.root))) == ["simulator", "typed"]


def test_latest_attempt_by_default_and_explicit_attempt(small):
    with open_study(small.root) as s:
        assert SC.record_score(s, "P02", 3, None, "side", 10, 5)["attempt"] == 2  # attempt 1 was aborted
        assert SC.record_score(s, "P02", 3, 1, "side", 10, 8)["attempt"] == 1


def test_a_score_is_amended_never_overwritten(small):
    from skingrip_cli.study.amendments import amend_score

    with open_study(small.root) as s:
        SC.record_score(s, "P01", 2, None, "bottom", 100, 50)
        with pytest.raises(StudyError, match="already has a typed score for the bottom view.*score amend"):
            SC.record_score(s, "P01", 2, None, "bottom", 100, 10)
        assert score_rows(str(small.root))[0][-1] == 50.0
        with pytest.raises(UsageError, match="larger than"):
            amend_score(s, "P01", 2, None, "bottom", 100, 110, "typo")  # validated as a new score is
        with pytest.raises(StudyError, match="no typed score of the top view"):
            amend_score(s, "P01", 2, None, "top", 100, 10, "typo")
        amend_score(s, "P01", 2, None, "bottom", 100, 10, "after area mis-typed")
    assert score_rows(str(small.root))[0][-1] == 90.0
    conn = sqlite3.connect(os.path.join(small.root, "study.sqlite"))
    got = conn.execute("SELECT field, old_value, new_value, reason FROM amendments ORDER BY id").fetchall()
    conn.close()
    assert got == [("area_after", "50.0", "10.0", "after area mis-typed"), ("percent", "50.0", "90.0", "after area mis-typed")]


def test_record_score_refusals_store_nothing(small):
    with open_study(small.root) as s:
        for args, exc, message in [
            (("P01", 1, None, "front", 100, 10, "typed"), UsageError, "unknown view"),
            (("P01", 1, None, "top", 100, 10, "camera"), UsageError, "unknown score source"),
            (("P01", 1, None, "top", 100, 110, "typed"), UsageError, "larger than"),
            (("P01", 5, None, "top", 100, 10, "typed"), StudyError, "no trial attempt"),
            (("P01", 1, 4, "top", 100, 10, "typed"), StudyError, "no attempt 4"),
            (("P01", 9, None, "top", 100, 10, "typed"), UsageError, "no slot 9"),
            (("P07", 1, None, "top", 100, 10, "typed"), StudyError, "not enrolled"),
        ]:
            with pytest.raises(exc, match=message):
                SC.record_score(s, *args)
    assert score_rows(str(small.root)) == []


def test_cli_score(small, capsys):
    code, out, err = run(capsys, "--study", str(small.root), "score", "--participant", "P01", "--slot", "1", "--view", "Top",
                         "--before", "1250", "--after", "125")
    assert code == 0, err
    assert "P01 slot 1 attempt 1 top view: 90.0 % cleaned (typed)" in out
    assert score_rows(str(small.root)) == [("P01", 1, 1, "top", "typed", 1250.0, 125.0, 90.0)]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--slot", "1", "--view", "top", "--before", "100", "--after", "101"], "larger than the area before"),
        (["--slot", "1", "--view", "top", "--before", "0", "--after", "0"], "positive"),
        (["--slot", "1", "--view", "top", "--before", "100", "--after", "-3"], "must not be negative"),
        (["--slot", "1", "--view", "inside", "--before", "100", "--after", "3"], "unknown view"),
        (["--slot", "4", "--view", "top", "--before", "100", "--after", "3"], "no trial attempt"),
        (["--slot", "1", "--view", "top", "--before", "lots", "--after", "3"], "not a number"),
    ],
)
def test_cli_score_refusals(small, capsys, args, message):
    code, out, err = run(capsys, "--study", str(small.root), "score", "--participant", "P01", *args)
    assert code == 2
    assert message in err and "Traceback" not in err
    assert score_rows(str(small.root)) == []
