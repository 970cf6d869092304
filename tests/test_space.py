"""Room on the study's disk before it runs out (skingrip_cli/study/space.py): each trial's
measured cost, the trials that still fit, doctor's line, and a trial or session refused before
anything moves when the participant's remaining trials would not fit."""

from __future__ import annotations

import sqlite3

import pytest

from skingrip_cli.study import space

MB = 1_000_000


def test_a_trial_costs_the_estimate_until_the_study_has_its_own_then_what_they_measured():
    first = space.room(free_bytes=100 * MB, study_bytes=2 * MB, trials=0, trials_left=8)
    assert (first.per_trial_bytes, first.measured_trials) == (space.ESTIMATE_BYTES_PER_TRIAL, 0)
    assert "estimated: no trial in this study yet" in first.line()
    later = space.room(free_bytes=100 * MB, study_bytes=30 * MB, trials=6, trials_left=2)
    assert (later.per_trial_bytes, later.measured_trials) == (5 * MB, 6)
    assert "measured from this study's 6 trials" in later.line()
    assert later.trials_that_fit == (100 - 20) // 5  # the margin stays free
    assert later.needed_bytes == 2 * 5 * MB + space.MARGIN_BYTES
    assert "the participant's 2 remaining trials need 30 MB" in later.line()


def test_the_room_is_enough_exactly_when_the_remaining_trials_and_the_margin_fit():
    need = 3 * 5 * MB + space.MARGIN_BYTES
    assert space.room(need, 30 * MB, 6, 3).ok
    assert not space.room(need - 1, 30 * MB, 6, 3).ok
    assert space.room(space.MARGIN_BYTES, 30 * MB, 6, 0).ok  # nothing left to run: the margin alone
    assert space.room(0, 0, 0, 0).trials_that_fit == 0


def test_the_study_directory_counts_a_linked_file_once(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "images" / "a.png").write_bytes(b"x" * 1000)
    (tmp_path / "export").mkdir()
    (tmp_path / "export" / "a.png").hardlink_to(tmp_path / "images" / "a.png")  # as the export links the images
    (tmp_path / "study.sqlite").write_bytes(b"y" * 500)
    assert space.directory_bytes(tmp_path) == 1500


def _attempts(root) -> int:
    with sqlite3.connect(root / "study.sqlite") as con:
        return con.execute("SELECT COUNT(*) FROM attempts").fetchone()[0]


def _free(monkeypatch, n_bytes: int) -> None:
    monkeypatch.setattr(space, "free_bytes", lambda root: n_bytes)


def test_a_trial_the_disk_cannot_hold_is_refused_before_anything_moves(calibrated_pilot, cli, monkeypatch):
    _free(monkeypatch, 12 * MB)  # the 12 MB disk: not the pilot's trials and the margin
    r = cli("--study", calibrated_pilot, "run-trial", "--participant", "P01", "--next", "--no-images", "--fast")
    assert r.code == 2, r.output
    [line] = [x for x in r.err.splitlines() if x.strip()]  # one line, no traceback
    assert "Refused: not enough room on the study's disk for P01's trials" in line
    assert "12 MB free" in line and "study backup DEST" in line
    assert _attempts(calibrated_pilot) == 0  # nothing started, nothing moved


def test_a_trial_with_room_says_how_much_is_left_and_runs(calibrated_pilot, cli, monkeypatch):
    _free(monkeypatch, 500 * MB)
    r = cli("--study", calibrated_pilot, "run-trial", "--participant", "P01", "--next", "--no-images", "--fast", "--auto",
            "--no-questionnaire")
    assert r.code == 0, r.output + r.err
    assert "500 MB free on the study's disk: room for 120 trials at about 4.0 MB each (estimated: no trial in this study yet)" \
        in " ".join(r.out.split())
    assert _attempts(calibrated_pilot) == 1
    r = cli("--study", calibrated_pilot, "doctor")  # now measured from the study's own trial
    [disk] = [x for x in r.out.splitlines() if "the study's disk (" in x]
    assert disk.startswith("PASS") and "measured from this study's 1 trial)" in disk


def test_a_session_is_refused_at_its_start_when_the_participants_trials_would_not_fit(calibrated_pilot, cli, monkeypatch):
    _free(monkeypatch, 25 * MB)
    r = cli("--study", calibrated_pilot, "session", "--participant", "P01", "--auto")
    assert r.code == 2, r.output
    assert "Refused: not enough room on the study's disk for P01's trials" in r.err
    assert "remaining trials need" in r.err
    assert _attempts(calibrated_pilot) == 0


@pytest.mark.parametrize("free_mb,status", [(5, "FAIL"), (30, "PASS")])
def test_doctor_fails_the_disk_when_not_one_more_trial_fits(calibrated_pilot, cli, monkeypatch, free_mb, status):
    _free(monkeypatch, free_mb * MB)
    r = cli("--study", calibrated_pilot, "doctor")
    [disk] = [x for x in r.out.splitlines() if "the study's disk (" in x]
    assert disk.startswith(status), r.out
    assert f"{free_mb} MB free on the study's disk: room for {max(0, (free_mb - 20) // 4)} trials" in disk
    assert (r.code != 0) == (status == "FAIL")
    if status == "FAIL":
        assert "study backup DEST" in r.out


def test_the_protocol_sets_its_own_margin(tmp_path, cli, monkeypatch):
    from conftest import edit
    from skingrip_cli.resources import protocol_path

    text = edit(protocol_path("pilot").read_text(), "consent:", "disk:\n  margin_mb: 100\nconsent:")
    (tmp_path / "p.yaml").write_text(text)
    assert cli("study", "init", tmp_path / "s", "--protocol", tmp_path / "p.yaml").code == 0
    _free(monkeypatch, 110 * MB)  # at the estimate: 22 trials beside the 20 MB margin, 2 beside the protocol's 100
    r = cli("--study", tmp_path / "s", "doctor")
    [disk] = [x for x in r.out.splitlines() if "the study's disk (" in x]
    assert disk.startswith("PASS") and "room for 2 trials at about 4.0 MB each" in disk, disk
    bad = edit(protocol_path("pilot").read_text(), "consent:", "disk:\n  margin_mb: -1\nconsent:")
    (tmp_path / "bad.yaml").write_text(bad)
    r = cli("study", "init", tmp_path / "s2", "--protocol", tmp_path / "bad.yaml")
    assert r.code == 2 and "disk.margin_mb" in r.err, r.err
