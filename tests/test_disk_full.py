"""A disk that refuses a write anyway (full, read-only): mid-trial the safe stop, the samples
already written kept, one line with what the study holds (counted) and exit 1, never a
traceback; the next command marks the attempt whose end could not be recorded interrupted.

The refusals are SQLite's and the kernel's own exceptions (``database or disk is full``,
ENOSPC), raised where the study writes; a whole study on a full tmpfs was walked by hand (the
closing note of the issue of a study day's reliability)."""

from __future__ import annotations

import errno
import sqlite3

from skingrip_cli.errors import disk_trouble
from skingrip_cli.study.study import Study

FULL = "database or disk is full"


def _refuse_after(monkeypatch, method: str, n: int) -> None:
    """``Study.<method>`` works ``n`` times, then the disk is full."""
    real = getattr(Study, method)
    calls = {"n": 0}

    def write(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > n:
            raise sqlite3.OperationalError(FULL)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Study, method, write)


def _attempt(root) -> tuple[str, int]:
    with sqlite3.connect(root / "study.sqlite") as con:
        aid, status = con.execute("SELECT id, status FROM attempts ORDER BY id DESC LIMIT 1").fetchone()
        return status, con.execute("SELECT COUNT(*) FROM samples WHERE attempt_id=?", (aid,)).fetchone()[0]


def test_what_the_disk_refused_is_told_in_a_few_words_and_nothing_else_is_taken_for_it():
    assert disk_trouble(OSError(errno.ENOSPC, "No space left on device", "images/P01/a.png")) == \
        "No space left on device: images/P01/a.png"
    assert disk_trouble(OSError(errno.EROFS, "Read-only file system")) == "Read-only file system"
    assert disk_trouble(sqlite3.OperationalError(FULL)) == f"the study's database: {FULL}"
    assert disk_trouble(sqlite3.OperationalError("database is locked")) is None
    assert disk_trouble(OSError(errno.ENOENT, "No such file or directory")) is None
    try:  # raised while handling the refusal, the chain cut (`from None`): not the disk
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError:
            raise RuntimeError("while cleaning up") from None
    except RuntimeError as exc:
        assert disk_trouble(exc) is None
    try:  # raised while handling the refusal: still the disk's doing
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError:
            raise ValueError("a later step")  # noqa: B904 - the context is the point
    except ValueError as exc:
        assert disk_trouble(exc) == "No space left on device"


def test_a_disk_full_mid_trial_stops_safely_keeps_the_samples_and_says_so_in_one_line(calibrated_pilot, cli, monkeypatch):
    _refuse_after(monkeypatch, "record_tick", 40)  # the 41st tick's sample, and every write after it
    _refuse_after(monkeypatch, "flush", 0)
    r = cli("--study", calibrated_pilot, "run-trial", "--participant", "P01", "--next", "--no-images", "--fast", "--auto",
            "--no-questionnaire")
    assert r.code == 1, r.output
    assert "Traceback" not in r.err
    [line] = [x for x in r.err.splitlines() if x.strip()]
    assert line.startswith("error: slot 1 attempt 1 ended early: the study's disk refused a sample's write "
                           f"(the study's database: {FULL})"), line
    assert "the tool backed away" in line or "the robot stopped" in line.lower()
    status, stored = _attempt(calibrated_pilot)
    assert stored == 40 and f"The study holds {stored} of its 41 samples" in line
    assert status == "running" and "its end could not be recorded: the next run-trial or session marks it interrupted" in line
    monkeypatch.undo()  # room again: the next trial finds the attempt whose end was refused
    r = cli("--study", calibrated_pilot, "run-trial", "--participant", "P01", "--next", "--no-images", "--fast", "--auto",
            "--no-questionnaire")
    assert r.code == 0, r.output
    with sqlite3.connect(calibrated_pilot / "study.sqlite") as con:
        assert con.execute("SELECT attempt, status FROM attempts ORDER BY id").fetchall() == [(1, "interrupted"), (2, "completed")]
    r = cli("--study", calibrated_pilot, "incident", "list", "--open")
    assert "P01 slot 1 · draft" in r.out and "interrupted: process ended during the trial" in r.out, r.out


def test_a_disk_full_at_a_completed_trials_end_says_what_is_and_is_not_recorded(calibrated_pilot, cli, monkeypatch):
    def full(*args, **kwargs):
        raise sqlite3.OperationalError(FULL)

    monkeypatch.setattr("skingrip_cli.study.attempts.finish_attempt", full)  # the attempt's end: refused
    r = cli("--study", calibrated_pilot, "run-trial", "--participant", "P01", "--next", "--no-images", "--fast", "--auto",
            "--no-questionnaire")
    assert r.code == 1, r.output
    [line] = [x for x in r.err.splitlines() if x.strip()]
    status, stored = _attempt(calibrated_pilot)
    assert status == "running" and stored > 100
    assert line.startswith("error: slot 1 attempt 1 completed. ") and f"The study holds {stored} of its {stored} samples" in line
    assert f"The study's disk then refused a write (the study's database: {FULL})" in line


def test_a_refused_write_outside_a_trial_is_one_line_and_exit_1(calibrated_pilot, cli, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(calibrated_pilot / "study.sqlite-wal"))

    monkeypatch.setattr("skingrip_cli.study.participants.enroll", full)
    r = cli("--study", calibrated_pilot, "participant", "add", "P02", "--age", "40", "--sex", "f", "--weight", "70",
            "--height", "170", "--arm-length", "55", "--arm-diameters", "6,7,8,9,10", "--leg-length", "40",
            "--leg-diameters", "8,9,10,11,12", "--no-prompt")
    assert r.code == 1, r.output
    [line] = [x for x in r.err.splitlines() if x.strip()]
    assert line == (f"error: the study's disk refused a write (No space left on device: {calibrated_pilot}/study.sqlite-wal); "
                    "what was written before it is kept. Free space on that disk (skingrip doctor shows it), then run the "
                    "command again")


def test_an_image_the_disk_refuses_part_way_leaves_neither_file_nor_row(calibrated_pilot, monkeypatch):
    import numpy as np
    import pytest

    from skingrip_cli.study import images as store
    from skingrip_cli.study.study import open_study

    def full(fd):  # where a filling disk refuses a buffered write: at the sync
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(store.os, "fsync", full)
    image = np.full((48, 64, 3), 128, np.uint8)
    with open_study(calibrated_pilot) as s:
        with pytest.raises(OSError) as refused:
            store.add_image(s, "P01", 1, 0, "top", "reference", image, camera_source="sim:top", camera_settings={})
        assert disk_trouble(refused.value) == "No space left on device"
        assert s.conn.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 0
    assert [p for p in (calibrated_pilot / "images").rglob("*") if p.is_file()] == []
    monkeypatch.undo()
    with open_study(calibrated_pilot) as s:  # room again: the same image stores
        row = store.add_image(s, "P01", 1, 0, "top", "reference", image, camera_source="sim:top", camera_settings={})
        assert (calibrated_pilot / row.path).is_file()
