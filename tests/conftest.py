"""Shared helpers: run the real CLI (in process through ``main`` or as the installed executable),
build malformed files from the shipped ones, and read a study's database directly."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import settings as hypothesis_settings

from skingrip_cli.cli.app import main

# The property tests' examples (the fuzz marker's): a few hundred in the fast tier, 2,000 in CI's
# fuzz tier (HYPOTHESIS_PROFILE=ci, .ci/run). Tests that name their own max_examples keep it.
hypothesis_settings.register_profile("dev", max_examples=300)
hypothesis_settings.register_profile("ci", max_examples=2000)
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

# stretch_body's robot lock (and the Stretch bench's fleet) is one per machine: the modules whose
# tests start the real stretch_body's Robot, or a bench or doctor run that may (the list errs on
# the side of more: a module here only loses parallelism), run one test after another on one
# xdist worker (--dist loadgroup), never two at once
ROBOT_MODULES = frozenset({
    "test_stretch_adapter", "test_stretch_boards", "test_stretch_process", "test_stretch_versions", "test_stretch",
    "test_doctor", "test_registration_screen", "test_registration", "test_bench_rehearsal", "test_hardware_rig",
    "test_hardware_releases", "test_hardware_firmware", "test_hardware_pacing", "test_ways_out", "test_devices",
    "test_records", "test_benchmarks_smoke",
})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module is not None and item.module.__name__.rsplit(".", 1)[-1] in ROBOT_MODULES:
            item.add_marker(pytest.mark.xdist_group("stretch_robot"))

REPO = Path(__file__).resolve().parent.parent
PROTOCOLS = REPO / "protocols"
PROFILES = REPO / "profiles"
STUDY_PROTOCOL = PROTOCOLS / "skingrip-study.yaml"
PILOT_PROTOCOL = PROTOCOLS / "pilot.yaml"

# Enrollment values that are all plausible (the paper's cohort means, Section IV).
GOOD_ENROLLMENT = [
    "--age", "27", "--sex", "female", "--weight", "73.3", "--height", "176.6",
    "--arm-length", "49.4", "--arm-diameters", "6.2,7.0,7.8,8.6,9.4",
    "--leg-length", "38.9", "--leg-diameters", "7.8,9.2,10.5,11.2,11.3",
]  # fmt: skip


@dataclass
class Result:
    code: int
    out: str
    err: str

    @property
    def output(self) -> str:
        return self.out + self.err


@pytest.fixture
def cli(capsys):
    """Run ``skingrip ARGS`` in process through the console entry point ``main`` (which maps
    errors to exit codes) and return its exit code and output."""

    def run(*args: str | os.PathLike) -> Result:
        capsys.readouterr()  # drop anything printed before
        try:
            main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        else:  # pragma: no cover - main always exits
            raise AssertionError("main() returned without sys.exit")
        captured = capsys.readouterr()
        return Result(code, captured.out, captured.err)

    return run


def skingrip_executable() -> str:
    """The console script installed with the package (next to this Python, else on PATH)."""
    beside = Path(sys.executable).parent / "skingrip"
    if beside.is_file():
        return str(beside)
    found = shutil.which("skingrip")
    assert found, "the skingrip console script is not installed (pip install -e '.[test]')"
    return found


@pytest.fixture
def exe(tmp_path):
    """Run the INSTALLED ``skingrip`` executable in a subprocess."""

    def run(*args: str | os.PathLike, cwd: Path | None = None, env: dict | None = None) -> Result:
        full_env = {k: v for k, v in os.environ.items() if k != "SKINGRIP_STUDY"}
        full_env.update({"COLUMNS": "200", "NO_COLOR": "1"})
        full_env.update(env or {})
        proc = subprocess.run(
            [skingrip_executable(), *map(str, args)],
            cwd=cwd or tmp_path,
            env=full_env,
            capture_output=True,
            text=True,
            timeout=60,
            stdin=subprocess.DEVNULL,
        )
        return Result(proc.returncode, proc.stdout, proc.stderr)

    return run


@pytest.fixture(autouse=True)
def _no_ambient_study(monkeypatch):
    """No test sees the developer's $SKINGRIP_STUDY."""
    monkeypatch.delenv("SKINGRIP_STUDY", raising=False)


TEST_OPERATOR = "test operator"


_OPERATOR_BEFORE = os.environ.get("SKINGRIP_OPERATOR")


def pytest_configure(config):
    """Every write names its operator: the whole test session (collection, module and session
    fixtures too, and the commands the tests spawn) runs as TEST_OPERATOR. The tests of the
    refusal and of the prompt delete it (with monkeypatch)."""
    os.environ["SKINGRIP_OPERATOR"] = TEST_OPERATOR


def pytest_unconfigure(config):
    if _OPERATOR_BEFORE is None:
        os.environ.pop("SKINGRIP_OPERATOR", None)
    else:
        os.environ["SKINGRIP_OPERATOR"] = _OPERATOR_BEFORE


def edit(text: str, old: str, new: str) -> str:
    """Replace exactly one occurrence of ``old`` (fails loudly if the shipped file changed)."""
    assert text.count(old) == 1, f"expected exactly one {old!r} in the shipped file"
    return text.replace(old, new)


def line_of(text: str, needle: str) -> int:
    """1-based line number of the only line containing ``needle`` (``^needle``: starting with it)."""
    if needle.startswith("^"):
        hits = [i for i, line in enumerate(text.splitlines(), start=1) if line.startswith(needle[1:])]
    else:
        hits = [i for i, line in enumerate(text.splitlines(), start=1) if needle in line]
    assert len(hits) == 1, f"{needle!r} found on lines {hits}"
    return hits[0]


@pytest.fixture
def study(tmp_path, cli) -> Path:
    """A fresh study of the paper's protocol (12 participants, seed 20250) on the sim rig."""
    root = tmp_path / "study"
    r = cli("study", "init", root, "--protocol", STUDY_PROTOCOL)
    assert r.code == 0, r.output
    return root


@pytest.fixture
def calibrated_pilot(tmp_path) -> Path:
    """A pilot-protocol study on the sim rig (seed 11) with P01 enrolled as a simulated participant
    and both tools calibrated by them: ready for captures and trials."""
    from skingrip_cli.protocol import load_protocol
    from skingrip_cli.resources import protocol_path
    from skingrip_cli.study.study import init_study
    from skingrip_cli.usecases.calibration import calibrate_auto
    from skingrip_cli.usecases.simulated_participant import enroll_simulated

    root = tmp_path / "study"
    with init_study(root, load_protocol(protocol_path("pilot")), seed=11) as s:
        enroll_simulated(s, "P01")
        for effector in s.protocol.effectors:
            calibrate_auto(s, "P01", effector)
    return root


@pytest.fixture
def bus():
    """The SkinGrip profile's two tendon motors on an emulated Dynamixel bus, served."""
    from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator
    from skingrip_cli.profiles import load_profile

    with DynamixelBusEmulator.from_profile(load_profile("skingrip").motors) as emu:
        yield emu


@pytest.fixture
def motors(bus):
    """The real driver (dynamixel-sdk) connected to :func:`bus`; closed afterwards."""
    from skingrip_cli.errors import FaultError
    from skingrip_cli.profiles import load_profile
    from skingrip_cli.rig.dynamixel import DynamixelTendonMotors

    m = DynamixelTendonMotors.from_profile(load_profile("skingrip").motors, port=bus.path)
    yield m
    try:
        m.close()
    except FaultError:
        pass


def db_rows(root: Path, sql: str, params=()) -> list[tuple]:
    """Read the study database directly (read-only), bypassing the library."""
    conn = sqlite3.connect(f"file:{root / 'study.sqlite'}?mode=ro", uri=True)
    try:
        return conn.execute(sql, params).fetchall()
    finally:
        conn.close()


def run_trial_any_order(study, pid: str, slot: int, **kw):
    """The trial runner for tests that pick slots by effector and limb (out of the planned
    order) or run a slot twice: with the reason those protocol deviations need."""
    from skingrip_cli.usecases.trial import run_trial

    return run_trial(study, pid, slot, reason="test: slots run in any order, and again", **kw)


def snapshot(root: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``root`` with its bytes and mtime (ns)."""
    return {
        str(p.relative_to(root)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# ------------------------------------------------------------------ long tests must say why
LONG_TEST_S = 30.0
LONG_MARKERS = ("slow", "sim_study")  # pyproject.toml's markers: each says what makes its tests long
_unmarked_long: list[tuple[str, float]] = []


def pytest_runtest_logreport(report):
    """Note each test whose run took over LONG_TEST_S without a marker that says why."""
    if report.when == "call" and report.duration > LONG_TEST_S and not any(m in report.keywords for m in LONG_MARKERS):
        _unmarked_long.append((report.nodeid, report.duration))


def pytest_terminal_summary(terminalreporter):
    if _unmarked_long:
        terminalreporter.section(f"tests over {LONG_TEST_S:g} s without a marker that says why ({', '.join(LONG_MARKERS)})")
        for nodeid, duration in _unmarked_long:
            terminalreporter.write_line(f"{duration:7.1f}s {nodeid}")


@pytest.fixture(scope="module")
def releases(tmp_path_factory):
    """Each supported stretch_body release's interpreter, by version: the one installed here
    (0.7.31), the others each in an environment of its own, made on first use (tests/stretch_venvs.py)."""
    import sys

    from stretch_venvs import stretch_body_venv

    base = tmp_path_factory.mktemp("releases")
    made: dict = {"0.7.31": sys.executable}

    def python(version):
        if version not in made:
            made[version] = stretch_body_venv(base, version)
        return made[version]

    return python
