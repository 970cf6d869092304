"""Profile validation through the real CLI (``skingrip profile validate FILE``): malformed
profiles exit 2 naming file, line and key path; the shipped profiles are valid."""

from __future__ import annotations

import math

import pytest

from conftest import PROFILES, edit, line_of
from skingrip_cli.profiles import BaselineGains, SkinGripGains, load_profile, load_robot_profile

SK = (PROFILES / "skingrip.yaml").read_text(encoding="utf-8")
BL = (PROFILES / "baseline.yaml").read_text(encoding="utf-8")
RB = (PROFILES / "stretch-re1.yaml").read_text(encoding="utf-8")

_SK_MOTORS = SK[SK.index("motors:\n") : SK.index("\ncontrol:")]  # the whole motors section
_SK_GAINS = SK[SK.index("    K_theta:") : SK.index("\nsafety:")]
_BL_GAINS = BL[BL.index("    K_r:") : BL.index("\nsafety:")]

# (case, text, needle of the line to be named (None: line 1), key path, message part)
MALFORMED = [
    (
        "skingrip-wrong-electrode-role",
        edit(SK, "{index: 7, name: left_inner, role: inner}", "{index: 7, name: left_inner, role: finger}"),
        "name: left_inner",
        "electrodes.6.role",
        "electrode 7 must be 'inner'",
    ),
    (
        "skingrip-unknown-role",
        edit(SK, "{index: 1, name: left_top, role: finger}", "{index: 1, name: left_top, role: palm}"),
        "name: left_top",
        "electrodes.0.role",
        "'finger', 'inner' or 'grid'",
    ),
    (
        "baseline-with-finger-electrode",
        edit(BL, "{index: 4, name: right_top, role: grid}", "{index: 4, name: right_top, role: finger}"),
        "name: right_top",
        "electrodes.3.role",
        "electrode 4 must be 'grid'",
    ),
    (
        "baseline-five-electrodes",
        edit(BL, "  - {index: 6, name: right_bottom, role: grid}\n", ""),
        "electrodes:",
        "electrodes",
        "6 grid electrodes; this one has 5",
    ),
    (
        "electrodes-out-of-order",
        edit(SK, "{index: 2, name: left_middle", "{index: 3, name: left_middle"),
        "name: left_middle",
        "electrodes.1.index",
        "numbered 1..N in order",
    ),
    (
        "skingrip-without-motors",
        edit(SK, _SK_MOTORS, ""),
        "name: skingrip",
        "motors",
        "needs its tendon motors",
    ),
    (
        "baseline-with-motors",
        edit(BL, "\ncontrol:", "\n" + _SK_MOTORS + "\ncontrol:"),
        "^motors:",
        "motors",
        "has no tendon motors",
    ),
    (
        "skingrip-with-baseline-gains",
        edit(SK, _SK_GAINS, _BL_GAINS),
        "  gains:",
        "control.gains",
        "needs K_theta and K_s",
    ),
    (
        "baseline-with-skingrip-gains",
        edit(BL, _BL_GAINS, _SK_GAINS),
        "  gains:",
        "control.gains",
        "needs K_r",
    ),
    (
        "k-theta-row-too-short",
        edit(SK, "[0.2, 0.2, 0.2, 0.0, 0.0, 0.0]", "[0.2, 0.2, 0.2, 0.0, 0.0]"),
        "[0.2, 0.2, 0.2, 0.0, 0.0]",
        "control.gains.K_theta.0",
        "at least 6 items",
    ),
    (
        "gain-is-nan",
        edit(SK, "[0.0, 0.0, 0.0, 0.2, 0.2, 0.2]", "[0.0, 0.0, 0.0, .nan, 0.2, 0.2]"),
        ".nan, 0.2, 0.2]",
        "control.gains.K_theta.1.3",
        "finite number",
    ),
    (
        "gain-is-infinite",
        edit(BL, "[0.0, -0.0008, 0.0, 0.0]", "[0.0, -.inf, 0.0, 0.0]"),
        "-.inf",
        "control.gains.K_r.1.1",
        "finite number",
    ),
    (
        "baud-as-string",
        edit(SK, "  baud: 115200", '  baud: "115200"'),
        'baud: "115200"',
        "capacitance.baud",
        "valid integer",
    ),
    (
        "unsupported-motor-baud",
        edit(SK, "  baud: 57600", "  baud: 56000"),
        "baud: 56000",
        "motors.baud",
        "Input should be 9600, 57600, 115200",
    ),
    (
        "unknown-safety-key",
        edit(SK, "  backoff_m: 0.08", "  backoff_m: 0.08\n  max_force_n: 3"),
        "max_force_n",
        "safety.max_force_n",
        "unknown key",
    ),
    (
        "tendon-limit-negative",
        edit(SK, "theta_max_rad: 9.0", "theta_max_rad: -1"),
        "theta_max_rad: -1",
        "motors.theta_max_rad",
        "greater than 0",
    ),
    (
        "motor-current-out-of-range",
        edit(SK, "current_limit_ma: 900", "current_limit_ma: 5000"),
        "current_limit_ma: 5000",
        "motors.current_limit_ma",
        "less than or equal to 2300",
    ),
    (
        "motor-spool-radius-missing",
        edit(SK, "  spool_radius_m: 0.01            # tendon displacement = theta x spool radius\n", ""),
        "^motors:",
        "motors.spool_radius_m",
        "required key is missing",
    ),
    (
        "same-motor-ids",
        edit(SK, "{left: 1, right: 2}", "{left: 1, right: 1}"),
        "ids: {left: 1, right: 1}",
        "motors.ids.right",
        "distinct IDs",
    ),
    (
        "close-direction-zero",
        edit(SK, "{left: 1, right: -1}", "{left: 1, right: 0}"),
        "close_direction:",
        "motors.close_direction.right",
        "1 or -1",
    ),
    (
        "missing-effector",
        edit(SK, "effector: skingrip\n", ""),
        "name: skingrip",
        "effector",
        "required key is missing",
    ),
    ("effector-unknown", edit(SK, "effector: skingrip", "effector: sponge"), "effector: sponge", "effector", "'skingrip' or 'baseline'"),
    (
        "duplicate-key",
        edit(SK, "  window: 5 ", "  window: 5\n  window: 6 "),
        "window: 6",
        "control.window",
        "duplicate key",
    ),
    (
        "robot-range-reversed",
        edit(RB, "lift_m: {min: 0.2, max: 1.1}", "lift_m: {min: 1.2, max: 1.1}"),
        "lift_m:",
        "lift_m.max",
        "min must be below max",
    ),
    (
        "robot-unknown-key",
        edit(RB, "lift_speed_m_s: 0.05", "lift_sped_m_s: 0.05"),
        "lift_sped_m_s",
        "lift_sped_m_s",
        "unknown key",
    ),
    (
        "robot-speed-out-of-range",
        edit(RB, "base_speed_max_m_s: 0.1 ", "base_speed_max_m_s: 1.0 "),
        "base_speed_max_m_s: 1.0",
        "base_speed_max_m_s",
        "less than or equal to 0.3",
    ),
    ("yaml-syntax", edit(SK, "  rate_hz: 10 ", "  rate_hz: [10 "), "  window: 5", "<document>", "invalid YAML"),
    ("empty-file", "", None, "<document>", "the file is empty"),
    ("list-document", "- {index: 1}\n", None, "<document>", "must be a mapping"),
]


def _expected_line(text, needle):
    return 1 if needle is None else line_of(text, needle)


@pytest.mark.parametrize("case,text,needle,key,message", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_profile_is_refused_with_file_line_and_key(tmp_path, cli, case, text, needle, key, message):
    path = tmp_path / f"{case}.yaml"
    path.write_text(text, encoding="utf-8")
    r = cli("profile", "validate", path)
    assert r.code == 2, r.output
    assert "Traceback" not in r.output
    assert r.out == ""
    first = r.err.splitlines()[0]
    assert first.startswith(f"error: {path}:{_expected_line(text, needle)}: {key}: "), r.err
    assert message in r.err, r.err
    assert len(r.err.splitlines()) == 1, "one problem, one message"


def test_non_utf8_profile(tmp_path, cli):
    path = tmp_path / "bytes.yaml"
    path.write_bytes(edit(SK, "name: left_top", "name: left_XX").encode().replace(b"left_XX", b"left\xfftop"))
    r = cli("profile", "validate", path)
    assert r.code == 2 and "Traceback" not in r.output
    assert r.err.startswith(f"error: {path}:{line_of(SK, 'name: left_top')}: <document>: not UTF-8 text"), r.err


@pytest.mark.parametrize("case", ["skingrip-wrong-electrode-role", "skingrip-without-motors", "gain-is-nan"])
def test_installed_executable_refuses_malformed_profile(tmp_path, exe, case):
    _, text, needle, key, message = next(c for c in MALFORMED if c[0] == case)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    r = exe("profile", "validate", path)
    assert r.code == 2 and "Traceback" not in r.output
    assert f"{path}:{_expected_line(text, needle)}: {key}: " in r.err and message in r.err


@pytest.mark.parametrize("name", ["skingrip", "baseline", "stretch-re1"])
def test_shipped_profiles_are_valid(exe, name):
    r = exe("profile", "validate", PROFILES / f"{name}.yaml")
    assert r.code == 0, r.output
    assert f"valid profile '{name}'" in r.out


def test_shipped_profiles_load_by_name_and_match_the_paper():
    sk = load_profile("skingrip")
    assert sk.effector == "skingrip" and sk.n_electrodes == 8
    assert [e.role for e in sk.electrodes] == ["finger"] * 6 + ["inner"] * 2
    assert isinstance(sk.control.gains, SkinGripGains)
    assert sk.motors is not None and sk.motors.model == "XM430-W350-T" and sk.motors.ids.left != sk.motors.ids.right
    assert sk.control.step_m == pytest.approx(0.003) and sk.control.window == 5
    bl = load_profile("baseline")
    assert bl.effector == "baseline" and bl.n_electrodes == 6 and bl.motors is None
    assert isinstance(bl.control.gains, BaselineGains)
    robot = load_robot_profile()
    assert robot.model == "stretch-re1" and robot.base_speed_max_m_s <= 0.1
    assert robot.beta_rad.max >= math.radians(60)
