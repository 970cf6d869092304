"""What a participant's session still needs, in order (the guided ``skingrip session``).

:func:`next_step` is a plain function over the study's state; :func:`start_session` opens one
session (its refusals, its :class:`Session` state) and :func:`session_step` asks for the next
step under the session's rules. The CLI does each step (prompts, the trial, rendering) and asks
again, so a session resumes wherever the participant left off."""

from __future__ import annotations

from dataclasses import dataclass, field

from skingrip_cli.errors import UsageError
from skingrip_cli.protocol import VIEWS
from skingrip_cli.study import attempts as A
from skingrip_cli.study import calibrations, participants
from skingrip_cli.study import questionnaire as Q
from skingrip_cli.study.participants import require_consent
from skingrip_cli.study.scores import MASK_SOURCES, attempt_scores
from skingrip_cli.study.space import Room, require_room
from skingrip_cli.study.study import Study

MOVING_STEPS = frozenset({"register", "calibrate", "trial"})  # the robot moves: consent first
GIVE_UP_AFTER_RETRIES = 2  # an unattended session stops when a slot fails a third time


@dataclass(frozen=True)
class Step:
    kind: str  # enroll, measure, register, calibrate, trial, questionnaire, final, done
    slot: int | None = None
    effector: str | None = None
    limb: str | None = None
    attempt: int | None = None  # the attempt a trial step will make, or a questionnaire is for


def next_step(study: Study, pid: str, skipped_questionnaires: frozenset = frozenset()) -> Step:
    """The first thing not yet done for ``pid``. ``skipped_questionnaires`` holds (slot, attempt)
    the operator chose to leave for later in this session."""
    participants.check_participant_id(study, pid)
    if not participants.is_enrolled(study, pid):
        return Step("enroll")
    measured = participants.limb_measurements(study, pid)
    for limb in study.protocol.limbs:
        if limb not in measured:
            return Step("measure", limb=limb)
    conn = study.conn
    # questionnaires of completed attempts first: a trial's answers belong right after it
    for r in conn.execute(
        "SELECT a.slot, a.attempt FROM attempts a WHERE a.participant=? AND a.status='completed' ORDER BY a.slot, a.attempt", (pid,)
    ).fetchall():
        if (r["slot"], r["attempt"]) in skipped_questionnaires:
            continue
        if Q.missing_items(study, pid, r["slot"], r["attempt"]):
            return Step("questionnaire", slot=r["slot"], attempt=r["attempt"])
    slot = A.next_slot(study, pid)
    if slot is not None:
        row = A.slot_row(study, pid, slot)
        unregistered = _unregistered_limb(study, pid, row)
        if unregistered is not None:
            return Step("register", slot=slot, effector=row["effector"], limb=unregistered)
        if calibrations.calibration_for(study, pid, row["effector"], row["limb"]) is None:
            return Step("calibrate", slot=slot, effector=row["effector"], limb=row["limb"])
        return Step("trial", slot=slot, effector=row["effector"], limb=row["limb"], attempt=A.next_attempt_number(study, pid, slot))
    if Q.preference(study, pid) is None:
        return Step("final")
    return Step("done")


def _unregistered_limb(study: Study, pid: str, row) -> str | None:
    """On a rig that needs to know where the limb is (hardware): the limb the next step needs
    registered first (the calibration's limb before a calibration, else the slot's), if it is not."""
    from skingrip_cli.rig.registry import backend
    from skingrip_cli.study.registrations import latest_registration
    from skingrip_cli.usecases.calibration import calibration_limb

    if not backend(study.rig).needs_registration:
        return None
    needs_calibration = calibrations.calibration_for(study, pid, row["effector"], row["limb"]) is None
    limb = calibration_limb(study, pid, calibration_site_limb(study, row["limb"]))[0] if needs_calibration else row["limb"]
    return limb if latest_registration(study, pid, limb) is None else None


def calibration_site_limb(study: Study, limb: str) -> str | None:
    """Where the calibration a trial on ``limb`` needs is taken: on that limb when the protocol
    calibrates per limb, else (None) on the protocol's first measured limb."""
    return limb if study.protocol.calibrates_per_limb else None


@dataclass
class Session:
    """One guided session: whose, how it runs, and what it has done so far."""

    participant: str
    auto: bool  # unattended: the simulated participant calibrates and answers (sim and emulated rigs)
    calibration: str  # auto (the simulated participant) or operator
    simulated: bool  # the rig has a simulated world (sim, emulated)
    realtime: bool | None = None  # trials paced to the wall clock (None: the rig's default)
    later: set[tuple[int, int]] = field(default_factory=set)  # (slot, attempt) whose questionnaire waits for the end
    retries: dict[int, int] = field(default_factory=dict)  # slot: how often it was offered again
    registered: set[str] = field(default_factory=set)  # limbs this session registered
    no_reference: set[str] = field(default_factory=set)  # limbs whose reference views the operator skipped
    mounted: str | None = None  # the tool on the robot, as far as the session knows
    placed: str | None = None  # the participant's limb in place, as far as the session knows
    interrupted: list = field(default_factory=list)  # draft incidents opened at the start for attempts a dead process left
    room: Room | None = None  # the study's disk at the start, against the participant's remaining trials

    def leave_for_later(self, step: Step) -> None:
        """The questionnaire of ``step`` is not asked again in this session (it was answered, or left)."""
        assert step.slot is not None and step.attempt is not None, "a questionnaire step names its slot and attempt"
        self.later.add((step.slot, step.attempt))

    def gives_up(self, slot: int) -> bool:
        """An unattended session stops when a slot has failed three times."""
        return self.auto and self.retries.get(slot, 0) > GIVE_UP_AFTER_RETRIES


def start_session(study: Study, pid: str, *, auto: bool, calibration: str | None, realtime: bool | None = None) -> Session:
    """A session for ``pid`` (under the study's trial lock): the simulated participant only on a
    rig with a simulated world; attempts a dead process left running marked interrupted; a
    withdrawn participant refused; so is one whose remaining trials would not fit on the study's
    disk (:func:`~skingrip_cli.study.space.require_room`). ``calibration`` is auto, operator or None (auto when ``auto``)."""
    from skingrip_cli.rig import registry

    simulated = registry.backend(study.rig).simulated_world
    if (auto or calibration == "auto") and not simulated:
        raise UsageError("the simulated participant only exists on the sim and emulated rigs; drop --auto / --calibration auto")
    participants.check_participant_id(study, pid)
    from skingrip_cli.study.incidents import draft_interrupted

    A.mark_interrupted(study, lock_held=True)
    interrupted = draft_interrupted(study, pid)
    if participants.withdrawal(study, pid) is not None:
        participants.require_active(study, pid)  # refused: one line, exit 2
    room = require_room(study, pid)  # refused (exit 2) when the rest of the participant's trials would not fit
    mounted, placed = last_setup(study, pid)
    return Session(pid, auto, calibration or ("auto" if auto else "operator"), simulated, realtime, mounted=mounted,
                   placed=placed, interrupted=interrupted, room=room)


def session_step(study: Study, session: Session) -> Step:
    """The next step of ``session`` (:func:`next_step`, skipping the questionnaires left for
    later). An unattended session cannot enroll or measure (refused); nothing that moves the robot
    without the consent the protocol requires (refused); a slot offered again is counted."""
    pid = session.participant
    step = next_step(study, pid, frozenset(session.later))
    if session.auto and step.kind == "enroll":
        raise UsageError(f"{pid} is not enrolled; add them with `skingrip participant add {pid}`")
    if session.auto and step.kind == "measure":
        raise UsageError(f"{pid} has no {step.limb} measurements; add them with `skingrip participant add`")
    if step.kind in MOVING_STEPS:
        require_consent(study, pid)
    if step.kind == "trial" and step.slot is not None and step.attempt is not None and step.attempt > 1:
        session.retries[step.slot] = session.retries.get(step.slot, 0) + 1
    return step


def last_setup(study: Study, pid: str) -> tuple[str | None, str | None]:
    """(effector, limb) of the participant's last trial or calibration, whichever came last: the
    tool that was on the robot and the limb that was placed then (None: nothing yet)."""
    row = study.conn.execute(
        "SELECT effector, limb FROM (SELECT s.effector, s.limb, a.started_at AS at FROM attempts a JOIN schedule s"
        " ON s.participant=a.participant AND s.slot=a.slot WHERE a.participant=?"
        " UNION ALL SELECT effector, limb, created_at AS at FROM calibrations WHERE participant=?) ORDER BY at DESC LIMIT 1",
        (pid, pid)).fetchone()
    return (row["effector"], row["limb"]) if row is not None else (None, None)


def robot_limb(study: Study, pid: str, step: Step) -> str | None:
    """The limb the robot goes to in ``step``: a calibration's site (the protocol's first
    measured limb, unless it calibrates per limb), else the step's own."""
    from skingrip_cli.usecases.calibration import calibration_limb

    if step.kind == "calibrate" and step.limb is not None:
        return calibration_limb(study, pid, calibration_site_limb(study, step.limb))[0]
    return step.limb


def hands_on(session: Session, effector: str | None, limb: str | None, label: dict[str, str]) -> list[str]:
    """What the operator must do by hand before the robot moves with ``effector`` to ``limb``:
    mount the tool, place the participant's limb, when either differs from what the session
    last used (or nothing is known yet). ``label`` names each limb for the screen."""
    if effector is None or limb is None:
        return []
    todo = []
    if effector != session.mounted:
        off = f" (take the {session.mounted} off)" if session.mounted else ""
        todo.append(f"mount the {effector} tool on the robot's wrist{off}")
    if limb != session.placed:
        name = label.get(limb, limb).lower()
        todo.append(f"place {session.participant}'s {name}{'' if name == limb else f' ({limb})'} on its holder, "
                    "under the robot's arm")
    return todo


def setup_done(session: Session, effector: str | None, limb: str | None) -> None:
    """The operator confirmed the tool and the limb."""
    session.mounted, session.placed = effector, limb


def answer_simulated_questionnaire(study: Study, pid: str, slot: int, attempt: int) -> dict:
    """The simulated participant answers the Likert items of an attempt, from the simulator's
    cleaning scores of it (if any); returns the stored answers."""
    from skingrip_cli.usecases.simulated_participant import answer_likert

    cleaning = attempt_scores(study, pid, slot, attempt).get("simulator") or None
    return answer_likert(study, pid, slot, attempt, A.slot_row(study, pid, slot)["effector"], cleaning)


def views_without_image_score(study: Study, pid: str, slot: int, attempt: int) -> list[str]:
    """The views of an attempt no mask (automatic, reviewed, imported) scored: a camera that
    failed, or no cameras set."""
    by_source = attempt_scores(study, pid, slot, attempt)
    return [v for v in VIEWS if not any(v in by_source.get(s, {}) for s in MASK_SOURCES)]


@dataclass(frozen=True)
class MissingImages:
    """The views of one attempt and phase (before, after) that have no image."""

    slot: int
    attempt: int
    phase: str
    views: list[str]


def missing_images(items: list) -> list[MissingImages]:
    """The open image items (study.completeness.open_items) per attempt and phase, in slot and
    attempt order, the before images of an attempt first."""
    images: dict[tuple[int, int, str], list[str]] = {}
    for item in items:
        for phase in item.items if item.kind == "image" else ():
            images.setdefault((item.slot, item.attempt, phase), []).append(item.view)
    order = sorted(images, key=lambda k: (k[0], k[1], k[2] != "before"))
    return [MissingImages(slot, attempt, phase, images[slot, attempt, phase]) for slot, attempt, phase in order]


def unscored_attempts(items: list) -> list[tuple[int, int]]:
    """(slot, attempt) of the open score items, each once, in their order."""
    return list(dict.fromkeys((i.slot, i.attempt) for i in items if i.kind == "score"))
