"""The guided session: one participant from calibration to the final questionnaire."""

from __future__ import annotations

import sqlite3
import sys

import pexpect
import pytest

from skingrip_cli.cli.app import main
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study, open_study
from skingrip_cli.usecases.session import next_step
from terminal import Terminal, words


def _pilot(tmp_path):
    root = tmp_path / "study"
    with init_study(root, load_protocol(protocol_path("pilot")), seed=3) as s:
        P.enroll(s, "P01", P.validate_demographics(30, "f", 70, 170),
                 [P.validate_limb(s, "arm", 50, "6,7,8,9,10"), P.validate_limb(s, "leg", 40, "8,9,10,11,11")])
    return root


def _run(*args) -> int:
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code
    return 0


def _rows(root, sql, *params):
    con = sqlite3.connect(f"file:{root / 'study.sqlite'}?mode=ro", uri=True)
    try:
        return con.execute(sql, params).fetchall()
    finally:
        con.close()


def test_next_step_walks_the_plan_in_order(tmp_path):
    root = _pilot(tmp_path)
    with open_study(root) as s:
        step = next_step(s, "P01")
        first = s.conn.execute("SELECT effector FROM schedule WHERE participant='P01' AND slot=1").fetchone()[0]
        assert (step.kind, step.slot, step.effector) == ("calibrate", 1, first)
        assert next_step(s, "P02").kind == "enroll"


def test_unattended_session_runs_everything_and_resumes(tmp_path):
    root = _pilot(tmp_path)
    assert _run("--study", root, "session", "--participant", "P01", "--auto") == 0
    assert _rows(root, "SELECT slot, status FROM attempts ORDER BY slot") == [
        (1, "completed"),
        (2, "completed"),
        (3, "completed"),
        (4, "completed"),
    ]
    assert _rows(root, "SELECT COUNT(*) FROM likert WHERE participant='P01' AND skipped=0") == [(16,)]
    assert len(_rows(root, "SELECT preferred FROM preferences WHERE participant='P01'")) == 1
    # running it again finds nothing left to do and changes nothing
    assert _run("--study", root, "session", "--participant", "P01", "--auto") == 0
    assert _rows(root, "SELECT COUNT(*) FROM attempts") == [(4,)]


def test_session_offers_an_aborted_slot_again(tmp_path):
    from skingrip_cli.study import attempts as A
    from skingrip_cli.usecases.calibration import calibrate_auto

    root = _pilot(tmp_path)
    with open_study(root) as s:
        for e in ("skingrip", "baseline"):
            calibrate_auto(s, "P01", e)
        aid, _ = A.start_attempt(s, "P01", 1, None)
        A.finish_attempt(s, aid, "aborted", 3.0, "operator abort (Ctrl-C)")
        step = next_step(s, "P01")
        assert (step.kind, step.slot, step.attempt) == ("trial", 1, 2)


def test_session_through_a_terminal(tmp_path):
    root = _pilot(tmp_path)
    child = Terminal(
        sys.executable,
        ["-m", "skingrip_cli", "--study", str(root), "session", "--participant", "P01", "--calibration", "auto"],
        encoding="utf-8",
        timeout=60,
        dimensions=(40, 120),
    )
    prompts = [
        words(r"Start it \(the robot moves\)\? \[y = yes, n = stop the session\]"),
        r"Answer \(1-7, s to skip\): ",
        words(r"Keep these images\? \[r = retake them all, k = keep\] "),
        words(r"typed cleaning scores from your own labelling now\? \[y = yes, n = no\] "),
        r"Preferred end effector",
        r"Reasons \(numbers",
        r"Own reason",
        r"Note for slot \d \(Enter for none\): ",
        words(r"every slot completed; still open: 1 questionnaire item skipped "
              r"\(ask again with skingrip questionnaire --participant P01 --slot N\)\."),
        # the end of the session offers the skipped item again
        words(r"skipped before\.\s+Answer it now, as an amendment\? \[y = yes, n = no\] "),
        words(r"Done, and the robot may move\? \[y = yes, n = stop the session\]"),  # a tool or limb change: by hand first
        pexpect.EOF,
        words(r"First the reference views of P01's bare (\w+): .*\[y = take them, s = skip them"),
    ]
    hands_on = 0
    typed_offered = 0
    references: list[str] = []
    answers = 0
    kept = 0
    starts = 0
    offered = 0
    notes = 0
    while True:
        i = child.expect(prompts)
        if i == 0:
            if starts == 0:  # Enter alone does not start the robot: only y or n answer
                child.sendline("")
                child.expect_exact("type y or n, then Enter")
                child.expect(prompts[0])
            starts += 1
            child.sendline("y")
        elif i == 1:
            answers += 1
            if answers == 1:
                child.sendline("9")  # not on the scale: asked again
                child.expect(r"Not an answer")
                child.expect(prompts[1])
                child.sendline("6")
            elif answers == 2:
                child.sendintr()  # Ctrl-C: recorded as a skip
                child.expect(r"recorded as skipped")
            else:
                child.sendline("7")
        elif i == 2:
            kept += 1
            child.sendline("r" if kept == 1 else "k")  # the first before images are retaken once
        elif i == 3:  # views the images did not score (the skipped reference's limb, in a room the image alone fails in)
            typed_offered += 1
            child.sendline("n")
            child.expect(r"later: skingrip score --participant P01 --slot \d")
        elif i == 4:
            child.sendline("1")
        elif i == 5:
            child.sendline("1,3")
        elif i == 6:
            child.sendline("")
        elif i == 7:
            notes += 1
            if notes == 1:  # a name is caught: refused at the confirmation, asked again
                child.sendline("Mrs Jones came in")
                child.expect(words(r"Store it anyway\? \[y = yes, n = no\] "))
                child.sendline("n")
                child.expect(prompts[7])
                child.sendline("participant asked for a break")
            else:
                child.sendline("")
        elif i == 9:
            offered += 1
            child.sendline("n")  # left skipped, for later
        elif i == 10:
            hands_on += 1
            child.sendline("y")
        elif i == 12:  # before each limb's first cream: taken for the first limb, skipped for the other
            references.append(child.match.group(1))
            if len(references) == 1:
                child.sendline("y")
                child.expect(words(r"Reference images of P01's bare (arm|leg) \(taken for slot \d\):.*"
                                   r"Keep these images\? \[r = retake them all, k = keep\] "))
                child.sendline("k")
            else:
                child.sendline("s")
        else:
            break
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    assert hands_on >= 2  # the first tool and limb, and at least the other tool
    assert _rows(root, "SELECT status FROM attempts") == [("completed",)] * 4
    likert = _rows(root, "SELECT slot, item, response, skipped FROM likert ORDER BY slot, rowid")
    assert len(likert) == 16
    first_slot = [r for r in likert if r[0] == 1]
    assert first_slot[0][2:] == (6, 0)  # the answer after the wrong entry
    assert first_slot[1][2:] == (None, 1)  # the Ctrl-C
    assert sum(r[3] for r in likert) == 1
    assert offered == 1  # the skipped item was offered once at the end, and left skipped
    assert kept == 9  # before and after images of four slots, the first before images twice
    assert sorted(references) == ["arm", "leg"]  # asked once per limb: a skipped one is not asked again
    assert _rows(root, "SELECT view, attempt FROM images WHERE phase='reference' ORDER BY id") == [
        ("top", 0), ("side", 0), ("bottom", 0)]
    assert notes == 4 and _rows(root, "SELECT slot, attempt, attached_to, text FROM notes") == [
        (1, 1, "session", "participant asked for a break")
    ]
    # slot 1's before images were retaken: take 2 of every view, and its scores use take 2
    assert _rows(root, "SELECT view, MAX(take) FROM images WHERE slot=1 AND phase='before' GROUP BY view ORDER BY view") == [
        ("bottom", 2),
        ("side", 2),
        ("top", 2),
    ]
    used = _rows(
        root,
        "SELECT i.take FROM cleaning_scores c JOIN masks m ON m.id = c.mask_before JOIN images i ON i.id = m.image_id"
        " WHERE c.slot=1 AND c.source='automatic'",
    )
    assert used == [(2,), (2,), (2,)]
    # the limb whose reference views were taken: every view scored from its images; the other
    # (P01's simulated room is a green sheet on blue pads, which the image alone fails in): typed scores offered
    scored = dict(_rows(root, "SELECT s.limb || ' ' || s.slot, COUNT(c.view) FROM schedule s LEFT JOIN cleaning_scores c"
                        " ON c.participant = s.participant AND c.slot = s.slot AND c.source = 'automatic' GROUP BY s.slot"))
    assert [n for k, n in scored.items() if k.startswith(references[0])] == [3, 3], scored
    assert typed_offered == sum(1 for k, n in scored.items() if not k.startswith(references[0]) and n < 3), (typed_offered, scored)
    pref = _rows(root, "SELECT preferred, reasons FROM preferences")
    assert pref and pref[0][0] in ("skingrip", "baseline")


def test_session_step_refuses_unattended_enrollment_and_gives_up_on_a_slot_failing_three_times(tmp_path):
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study import attempts as A
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.session import session_step, start_session

    root = _pilot(tmp_path)
    with open_study(root) as s:
        with pytest.raises(UsageError, match="P02 is not enrolled"):
            session_step(s, start_session(s, "P02", auto=True, calibration=None))
        for e in ("skingrip", "baseline"):
            calibrate_auto(s, "P01", e)
        run = start_session(s, "P01", auto=True, calibration=None)
        assert run.calibration == "auto" and run.simulated
        for failed in (1, 2, 3):
            aid, _ = A.start_attempt(s, "P01", 1, None)
            A.finish_attempt(s, aid, "aborted", 3.0, "operator abort (Ctrl-C)")
            step = session_step(s, run)
            assert (step.kind, step.slot, step.attempt) == ("trial", 1, failed + 1)
            assert run.gives_up(1) == (failed == 3)
        attended = start_session(s, "P01", auto=False, calibration=None)
        for _ in range(4):
            session_step(s, attended)
        assert attended.calibration == "operator" and not attended.gives_up(1)  # an operator decides for themselves


def test_missing_images_come_per_attempt_and_phase_before_images_first():
    from types import SimpleNamespace as Item

    from skingrip_cli.usecases.session import MissingImages, missing_images, unscored_attempts

    items = [
        Item(kind="image", slot=2, attempt=1, view="top", items=["after"]),
        Item(kind="image", slot=1, attempt=1, view="side", items=["after", "before"]),
        Item(kind="score", slot=1, attempt=2, view="top", items=[]),
        Item(kind="image", slot=1, attempt=1, view="top", items=["before"]),
        Item(kind="score", slot=1, attempt=2, view="side", items=[]),
    ]
    assert missing_images(items) == [
        MissingImages(1, 1, "before", ["side", "top"]),
        MissingImages(1, 1, "after", ["side"]),
        MissingImages(2, 1, "after", ["top"]),
    ]
    assert unscored_attempts(items) == [(1, 2)]
