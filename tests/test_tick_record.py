"""A tick is stored by column name: the row the runner builds (runner.sample_row) and the store's
insert (attempts.record_sample), for a tool with fewer electrodes than the table has columns."""

from __future__ import annotations

import math

import pytest

from safety_support import make_study
from skingrip_cli.interfaces import MotorState, Pose
from skingrip_cli.study import attempts as A
from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.trial import sample_row

NAN = float("nan")


@pytest.fixture()
def study(tmp_path):
    s = open_study(make_study(tmp_path / "study", seed=3, calibrate=False))
    yield s
    s.close()


def test_a_six_electrode_tick_without_motors_leaves_the_rest_null(study):
    raw = (510.0, 520.0, NAN, 540.0, 550.0, 560.0)
    norm = (0.1, 0.2, NAN, 0.4, 0.5, 0.6)
    row = sample_row(7, 0.6, 1, "cleaning", raw, norm, None, None, None, Pose(0.2, 0.01, 0.0, 0.0, 0.0, 0.5))
    assert set(row) >= {"raw_6", "norm_6"} and not set(row) & {"raw_7", "norm_7", "theta_left", "motor_goal_left"}
    assert row["norm_3"] is None and math.isnan(row["raw_3"])
    attempt_id, _ = A.start_attempt(study, "P01", 1, None)
    A.record_sample(study, attempt_id, row)
    [stored] = A.read_samples(study, attempt_id)
    assert list(stored) == A.SAMPLE_COLUMNS
    assert (stored["tick"], stored["phase"], stored["raw_6"], stored["norm_2"]) == (7, "cleaning", 560.0, 0.2)
    assert stored["raw_3"] is None and stored["raw_7"] is None and stored["raw_8"] is None and stored["norm_8"] is None
    assert stored["theta_left"] is None and stored["motor_present_right"] is None
    assert (stored["y_m"], stored["z_m"], stored["beta_rad"]) == (0.2, 0.01, 0.5)


def test_the_motors_columns_of_a_skingrip_tick(study):
    state = MotorState(2100, 1990, 35.5, 40.0)
    row = sample_row(1, 0.0, 1, "closure", (500.0,) * 8, (0.5,) * 8, (0.25, 0.5), (2113, 1983), state, Pose())
    attempt_id, _ = A.start_attempt(study, "P01", 1, None)
    A.record_sample(study, attempt_id, row)
    [stored] = A.read_samples(study, attempt_id)
    assert (stored["raw_8"], stored["norm_8"]) == (500.0, 0.5)
    assert (stored["theta_left"], stored["theta_right"], stored["motor_goal_left"], stored["motor_goal_right"]) == (0.25, 0.5, 2113, 1983)
    assert (stored["motor_present_left"], stored["motor_current_right_ma"]) == (2100, 40.0)


def test_a_column_the_table_does_not_have_is_refused(study):
    attempt_id, _ = A.start_attempt(study, "P01", 1, None)
    with pytest.raises(ValueError, match="raw_9"):
        A.record_sample(study, attempt_id, {"tick": 1, "raw_9": 3.0})
    assert A.read_samples(study, attempt_id) == []
