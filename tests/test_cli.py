"""The command-line contract: exit codes, one message and no traceback for
expected errors, the demo, a library that never prints, and the README/docs/CI promises."""

from __future__ import annotations

import json
import os
import re
import stat

import pytest

from conftest import REPO, STUDY_PROTOCOL, db_rows
from skingrip_cli import __version__, resources
from skingrip_cli.errors import FaultError, StudyError

README = REPO / "README.md"


def test_help_lists_the_commands(exe):
    r = exe("--help")
    assert r.code == 0, r.output
    for command in ("protocol", "profile", "study", "participant", "demo"):
        assert command in r.out
    assert "--study" in r.out


def test_version(cli):
    r = cli("--version")
    assert r.code == 0 and r.out.strip() == f"skingrip {__version__}"


@pytest.mark.parametrize(
    "args",
    [
        [],  # no command: usage
        ["nosuch"],
        ["protocol"],
        ["protocol", "validate"],
        ["protocol", "schedule", str(STUDY_PROTOCOL), "--seed", "x"],
        ["study", "init", "somewhere"],  # --protocol is required
        ["participant", "add"],
        ["demo", "--participants", "many"],
        ["--study"],
    ],
    ids=lambda a: " ".join(a) or "<none>",
)
def test_bad_usage_exits_2_without_traceback(exe, args):
    r = exe(*args)
    assert r.code == 2, r.output
    assert "Traceback" not in r.output
    assert "Usage" in r.output or "Error" in r.output


def test_expected_errors_map_to_exit_codes(cli, monkeypatch):
    import skingrip_cli.protocol as protocol_mod

    def raiser(exc):
        def f(*a, **k):
            raise exc

        return f

    for exc, code in [(FaultError("motor overload"), 1), (StudyError("nope"), 2), (KeyboardInterrupt(), 130), (EOFError(), 130)]:
        monkeypatch.setattr(protocol_mod, "load_protocol", raiser(exc))
        r = cli("protocol", "validate", STUDY_PROTOCOL)
        assert r.code == code, (exc, r.output)
        assert "Traceback" not in r.output
        if code != 130:
            assert r.err.strip() == f"error: {exc}"
        else:
            assert "interrupted" in r.err


def test_typer_exit_code_is_kept(cli, monkeypatch):
    import typer

    import skingrip_cli.protocol as protocol_mod

    def exit_3(*a, **k):
        raise typer.Exit(3)

    monkeypatch.setattr(protocol_mod, "load_protocol", exit_3)
    assert cli("protocol", "validate", STUDY_PROTOCOL).code == 3


def test_an_operator_abort_in_run_trial_ends_with_its_own_message_and_no_stray_line(tmp_path, cli):
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.resources import protocol_path
    from skingrip_cli.study.study import init_study
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.simulated_participant import enroll_simulated

    with init_study(tmp_path / "s", load_protocol(protocol_path("pilot")), seed=4) as s:
        enroll_simulated(s, "P01")
        for e in s.protocol.effectors:
            calibrate_auto(s, "P01", e)
    r = cli("--study", tmp_path / "s", "run-trial", "--participant", "P01", "--next", "--no-images", "--inject", "operator-abort@2")
    assert r.code == 130
    lines = r.err.strip().splitlines()
    assert "ABORTED" in lines[0] and "interrupted" not in lines, r.err


@pytest.mark.sim_study
def test_demo_creates_a_study_with_three_enrolled_participants(tmp_path, exe):
    out = tmp_path / "demo"
    r = exe("demo", "--out", out, "--participants", "3")
    assert r.code == 0, r.output
    assert "Traceback" not in r.output
    assert (out / "study.yaml").is_file() and (out / "study.sqlite").is_file()
    assert db_rows(out, "SELECT id FROM participants ORDER BY id") == [("P01",), ("P02",), ("P03",)]
    limbs = db_rows(out, "SELECT participant, limb, diameters_cm FROM limb_measurements ORDER BY participant, limb")
    assert [(p, limb) for p, limb, _ in limbs] == [(p, limb) for p in ("P01", "P02", "P03") for limb in ("arm", "leg")]
    for _, _, d in limbs:
        assert len(json.loads(d)) == 5 and all(3 <= x <= 30 for x in json.loads(d))
    assert db_rows(out, "SELECT COUNT(*) FROM schedule") == [(96,)]
    assert "P03" in r.out and "Safety" in r.out and "Cleaning" in r.out and (out / "export" / "summary" / "summary.json").is_file()
    assert "{'" not in r.out and "Preferences of 3 participants: SkinGrip " in " ".join(r.out.split())  # no raw Python dicts
    status = exe("--study", out, "study", "status", "--json")
    assert json.loads(status.out)["enrolled"] == 3


@pytest.mark.sim_study
def test_demo_is_deterministic(tmp_path, cli):
    for name in ("a", "b"):
        assert cli("demo", "--out", tmp_path / name, "--participants", "2").code == 0
    q = "SELECT participant, limb, length_cm, diameters_cm FROM limb_measurements ORDER BY participant, limb"
    assert db_rows(tmp_path / "a", q) == db_rows(tmp_path / "b", q)
    q = "SELECT id, age_years, sex, weight_kg, height_cm FROM participants ORDER BY id"
    assert db_rows(tmp_path / "a", q) == db_rows(tmp_path / "b", q)


@pytest.mark.parametrize("n", ["0", "13"])
def test_demo_refuses_impossible_participant_counts(tmp_path, cli, n):
    r = cli("demo", "--out", tmp_path / "d", "--participants", n)
    assert r.code == 2 and "--participants" in r.err
    assert not (tmp_path / "d").exists()


def test_demo_refuses_an_existing_study(study, cli):
    r = cli("demo", "--out", study)
    assert r.code == 2 and "already holds a study" in r.err
    assert db_rows(study, "SELECT COUNT(*) FROM participants") == [(0,)]


def test_demo_default_directory_is_made_in_the_current_directory(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = cli("demo", "--participants", "1")
    assert r.code == 0, r.output
    made = [p for p in tmp_path.iterdir() if p.name.startswith("skingrip-demo-")]
    assert len(made) == 1 and (made[0] / "study.yaml").is_file()


@pytest.mark.sim_study
def test_the_library_never_prints(tmp_path, capsys):
    from skingrip_cli.profiles import load_profile
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.schedule_doc import schedule_document
    from skingrip_cli.study import participants as P
    from skingrip_cli.study.status import study_status
    from skingrip_cli.study.study import init_study
    from skingrip_cli.usecases.demo import run_demo

    loaded = load_protocol(STUDY_PROTOCOL)
    schedule_document(loaded, 5)
    load_profile("skingrip")
    with init_study(tmp_path / "lib", loaded, seed=5) as s:
        P.enroll(s, "P01", P.validate_demographics(age=30), [P.validate_limb(s, "arm", 50, "6,7,8,9,10")])
        study_status(s)
    messages = list(run_demo(out=tmp_path / "demo", participants=2))
    assert messages and messages[-1].kind == "done"
    assert sum(1 for m in messages if m.kind == "trial") == 16
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_shipped_data_is_found():
    assert (resources.data_dir("protocols") / "skingrip-study.yaml").is_file()
    assert (resources.data_dir("profiles") / "skingrip.yaml").is_file()
    assert resources.protocol_path("pilot").is_file()


# ------------------------------------------------------------------ README, docs and CI promises


def _quick_start_commands() -> list[str]:
    text = README.read_text(encoding="utf-8")
    section = re.search(r"^## Quick start\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert section, "README.md has no '## Quick start' section"
    block = re.search(r"```[a-z]*\n(.*?)```", section.group(1), re.S)
    assert block, "the Quick start section has no fenced code block"
    return [line.strip() for line in block.group(1).splitlines() if line.strip() and not line.strip().startswith("#")]


def test_readme_quick_start_holds_exactly_the_two_commands():
    assert _quick_start_commands() == ['pip install . && skingrip demo',
                                       'pip install -e ".[test]" && pip install --no-deps "hello-robot-stretch-body==0.7.31" && pytest']


def test_docs_document_every_designed_command_and_the_exit_codes():
    text = (REPO / "docs" / "operator.md").read_text(encoding="utf-8")  # the commands at a glance, the exit codes
    for command in ("skingrip demo", "protocol validate", "protocol schedule", "study init", "study status",
                    "participant add", "profile validate", "calibrate", "run-trial", "questionnaire", "score",
                    "session", "export", "doctor"):  # fmt: skip
        assert command in text, command
    for code in ("130",):
        assert code in text
    text = (REPO / "docs" / "data.md").read_text(encoding="utf-8")  # JSON output, Randomization
    for key in ("protocol_sha256", "effector_order", "slot_counts", "next_slot", "measured_limbs"):
        assert re.search(rf"`[^`\n]*\b{key}\b[^`\n]*`", text), key  # the --json documents' keys are documented
    assert "## Randomization" in text and "SeedSequence" in text


def test_ci_script_installs_and_runs_the_readme_test_command():
    ci = REPO / ".ci" / "run"
    assert ci.is_file() and os.stat(ci).st_mode & stat.S_IXUSR
    text = ci.read_text()
    assert text.startswith("#!/usr/bin/env bash") or text.startswith("#!/bin/bash")
    assert "set -euo pipefail" in text
    assert "venv" in text
    assert re.search(r'^\s*(python -m )?pip install (--quiet )?-e "\.\[test\]"', text, re.M)
    assert re.search(r"^\s*(\S*/)?(python -m )?pytest\b", text, re.M)


def test_shipped_protocols_and_profiles_are_found_by_name(tmp_path, cli):
    assert cli("protocol", "validate", "pilot").code == 0
    assert cli("protocol", "schedule", "skingrip-study", "--json").code == 0
    assert cli("profile", "validate", "skingrip").code == 0 and cli("profile", "validate", "stretch-re1").code == 0
    r = cli("study", "init", tmp_path / "s", "--protocol", "pilot")
    assert r.code == 0, r.output
    assert "protocol_source" in (tmp_path / "s" / "study.yaml").read_text()
    r = cli("protocol", "validate", "no-such-protocol")
    assert r.code == 2 and "no-such-protocol" in r.err and "file not found" in r.err
