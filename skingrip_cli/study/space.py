"""Room on the study's disk, before it runs out: what a trial costs this study, how many more fit,
and the refusal of a trial that the rest of the participant's trials would not fit after.

A trial writes its samples (every tick, committed as it happens), its events and its before and
after images with their masks; a disk that fills mid-trial ends it with a safe stop (issue: a
trial that completed its motion died taking the after images, ``No space left on device``). So
the room is checked before anything moves, against this study's own measured cost per trial.

The functional core (:func:`per_trial`, :func:`room`) works on plain numbers; :func:`study_room`
measures them from the study's directory and file system."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.study.attempts import open_slots
from skingrip_cli.study.study import Study

ESTIMATE_BYTES_PER_TRIAL = 4_000_000
"""What a trial is taken to cost before this study has one of its own: 3.2 MB measured per trial
of the demo's simulated participant (``skingrip demo --participants 1``: 8 trials, their samples
and 54 images of 640x480 with the references, the export beside them, 25.6 MB in all), with room
to spare. Once the study has trials, their measured cost is used."""

MARGIN_BYTES = 20_000_000
"""Kept free beyond the participant's remaining trials unless the protocol sets its own
(``disk: margin_mb``): a stop's record, the audit log, an export, SQLite's journal."""

MB = 1_000_000


@dataclass(frozen=True)
class Room:
    """The study's disk against what its trials need."""

    free_bytes: int
    per_trial_bytes: int
    measured_trials: int  # the trials per_trial_bytes was measured from (0: the estimate)
    trials_left: int  # the participant's slots still to complete (0 when no participant is named)
    margin_bytes: int = MARGIN_BYTES  # kept free beyond them

    @property
    def needed_bytes(self) -> int:
        """What the participant's remaining trials need, with the margin."""
        return self.trials_left * self.per_trial_bytes + self.margin_bytes

    @property
    def trials_that_fit(self) -> int:
        return max(0, (self.free_bytes - self.margin_bytes) // self.per_trial_bytes)

    @property
    def ok(self) -> bool:
        return self.free_bytes >= self.needed_bytes

    def line(self) -> str:
        """One line for doctor and the start of a trial or session."""
        basis = (f"measured from this study's {self.measured_trials} trial{'s' * (self.measured_trials != 1)}"
                 if self.measured_trials else "estimated: no trial in this study yet")
        text = (f"{self.free_bytes / MB:,.0f} MB free on the study's disk: room for {self.trials_that_fit} trials "
                f"at about {self.per_trial_bytes / MB:.1f} MB each ({basis})")
        if self.trials_left:
            text += (f"; the participant's {self.trials_left} remaining trial{'s' * (self.trials_left != 1)} "
                     f"need {self.needed_bytes / MB:,.0f} MB with a {self.margin_bytes / MB:,.0f} MB margin")
        return text

    def sentence(self) -> str:
        """:meth:`line` as a sentence of its own (the start of a trial or session)."""
        text = self.line()
        return text[0].upper() + text[1:] + "."


def per_trial(study_bytes: int, trials: int) -> tuple[int, int]:
    """What each trial has cost: the study directory's bytes over its trials (everything in it
    counted, calibrations and references too, so it errs on the side of room), and how many it was
    measured from; the estimate before the first trial."""
    if trials <= 0:
        return ESTIMATE_BYTES_PER_TRIAL, 0
    return max(1, study_bytes // trials), trials


def room(free_bytes: int, study_bytes: int, trials: int, trials_left: int, margin_bytes: int = MARGIN_BYTES) -> Room:
    cost, measured = per_trial(study_bytes, trials)
    return Room(int(free_bytes), cost, measured, int(trials_left), int(margin_bytes))


def directory_bytes(root: Path) -> int:
    """The bytes of every file under ``root`` (what the study holds on its disk), each file once
    however many names it has (the export links the study's images rather than copy them)."""
    total, seen = 0, set()
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            try:
                st = os.lstat(os.path.join(dirpath, name))
            except FileNotFoundError:  # removed while walking (a journal)
                continue
            if (st.st_dev, st.st_ino) not in seen:
                seen.add((st.st_dev, st.st_ino))
                total += st.st_size
    return total


def free_bytes(root: Path) -> int:
    """What the study's file system has free for the tool (as an unprivileged writer sees it)."""
    return shutil.disk_usage(root).free


def study_room(study: Study, pid: str | None = None) -> Room:
    """The study's disk now: free bytes, each trial's measured cost (attempts that recorded
    samples), the protocol's margin, and, for ``pid``, their slots still to complete."""
    con = study.conn
    trials = con.execute("SELECT COUNT(*) FROM attempts a WHERE EXISTS (SELECT 1 FROM samples s "
                         "WHERE s.attempt_id = a.id)").fetchone()[0]
    left = open_slots(study, pid) if pid is not None else 0
    return room(free_bytes(study.root), directory_bytes(study.root), trials, left, study.protocol.disk.margin_mb * MB)


def more_room(study: Study) -> str:
    """What to do about a disk too small for the study: for doctor's fix and the refusal."""
    return (f"Free space on that disk, or copy the study to a larger one (skingrip --study {study.root} study backup DEST) "
            "and go on there")


def require_room(study: Study, pid: str) -> Room:
    """The room for the rest of ``pid``'s trials, or a refusal (exit 2) before anything moves."""
    from skingrip_cli.errors import UsageError

    r = study_room(study, pid)
    if not r.ok:
        raise UsageError(f"Refused: not enough room on the study's disk for {pid}'s trials. {r.line()}. {more_room(study)}")
    return r
