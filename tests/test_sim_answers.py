"""The simulated participant's answers follow what the trial did to them (sim/answers.py)."""

from __future__ import annotations

import pytest

from skingrip_cli.sim import answers as A

ITEMS = ["safety", "comfort", "cleaning_area", "reasonable_time"]
EVEN = A.Experience(duration_s=34.0, wait_s=12.0, pressure_peak=0.04, worst_cleaned=0.88)  # fingers wrapped round
LINE = A.Experience(duration_s=44.0, wait_s=11.2, pressure_peak=0.25, worst_cleaned=0.40)  # a rigid face's edge


def test_a_pressure_peak_feels_less_safe_and_less_comfortable():
    even, line = A.centres(EVEN, 7), A.centres(LINE, 7)
    assert even["safety"] - line["safety"] == pytest.approx(A.SAFETY_PER_PEAK * (0.25 - 0.04))
    assert even["comfort"] > line["comfort"] + 1.0


def test_cream_left_anywhere_lowers_the_cleaning_area_answer():
    assert A.centres(EVEN, 7)["cleaning_area"] == pytest.approx(1 + 6 * 0.88)
    assert "cleaning_area" not in A.centres(A.Experience(30.0, 10.0, 0.0, None), 7)  # not scored: the scale's middle
    assert A.likert_answers(["cleaning_area"], A.Experience(30.0, 10.0, 0.0, None), 7, 1)["cleaning_area"] in range(2, 7)


def test_standing_still_reads_as_slow():
    still = A.Experience(34.0, 16.0, 0.04, 0.88)
    assert A.centres(still, 7)["reasonable_time"] == pytest.approx(A.centres(EVEN, 7)["reasonable_time"] - 4.0 * A.TIME_PER_WAIT_S)


def test_a_side_left_mostly_creamy_makes_the_time_read_as_unreasonable():
    rt = {w: A.centres(A.Experience(40.0, 11.2, 0.25, w), 7)["reasonable_time"] for w in (0.35, 0.5, 0.88)}
    assert rt[0.5] == pytest.approx(rt[0.88])  # a job done to at least half everywhere: the time alone counts
    assert rt[0.5] - rt[0.35] == pytest.approx(A.TIME_PER_UNFINISHED * 0.15)  # 1.2 points for 15 % short
    assert "reasonable_time" in A.centres(A.Experience(40.0, 11.2, 0.25, None), 7)  # not scored: no judgement of the job


def test_answers_are_seeded_and_on_the_scale():
    a = A.likert_answers(ITEMS, LINE, 7, 42)
    assert a == A.likert_answers(ITEMS, LINE, 7, 42) and all(1 <= v <= 7 for v in a.values())
    assert A.likert_answers(ITEMS, A.Experience(300.0, 200.0, 2.0, 0.0), 7, 3) == dict.fromkeys(ITEMS, 1)


def test_reasons_are_the_items_the_preferred_tool_won_by_the_margin():
    means = {"skingrip": {"safety": 7.0, "comfort": 6.5, "cleaning_area": 6.0, "reasonable_time": 5.5},
             "baseline": {"safety": 5.5, "comfort": 6.0, "cleaning_area": 3.0, "reasonable_time": 6.0}}
    preferred, reasons, text = A.preference(["safer", "more_comfortable", "larger_area", "less_time", "durable"], means, 0)
    assert preferred == "skingrip" and reasons == ["safer", "larger_area"] and text is None
