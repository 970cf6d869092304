"""Protocol validation through the real CLI: every malformed protocol exits 2 with one message
naming the file, the line and the key path, and never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PILOT_PROTOCOL, STUDY_PROTOCOL, edit, line_of
from skingrip_cli import yamlfile
from skingrip_cli.errors import ConfigError
from skingrip_cli.protocol import ID_SAFE, Protocol, load_protocol, sha256_text
from skingrip_cli.yamlfile import parse

SRC = STUDY_PROTOCOL.read_text(encoding="utf-8")


def _root_line(text: str) -> int:
    return line_of(text, "name: SkinGrip robot-assisted")


# (case id, the malformed text, the needle whose line the error must name, key path, message part)
# A needle of None means "line 1".
MALFORMED = [
    (
        "unknown-key",
        edit(SRC, "repetitions: 2 ", "repetitons: 2\nrepetitions: 2 "),
        "repetitons: 2",
        "repetitons",
        "unknown key",
    ),
    (
        "unknown-nested-key",
        edit(SRC, "  translation_speed_m_s: 0.04", "  translation_speed_m_s: 0.04\n  speed_cm_s: 4"),
        "speed_cm_s: 4",
        "motion.speed_cm_s",
        "unknown key",
    ),
    (
        "string-for-int",
        edit(SRC, "count: 12", 'count: "12"'),
        'count: "12"',
        "participants.count",
        "valid integer",
    ),
    ("bool-for-int", edit(SRC, "count: 12", "count: true"), "count: true", "participants.count", "valid integer"),
    ("float-for-int", edit(SRC, "count: 12", "count: 12.5"), "count: 12.5", "participants.count", "valid integer"),
    (
        "string-for-float",
        edit(SRC, "translation_speed_m_s: 0.04", 'translation_speed_m_s: "fast"'),
        'translation_speed_m_s: "fast"',
        "motion.translation_speed_m_s",
        "valid number",
    ),
    (
        "out-of-range-speed",
        edit(SRC, "translation_speed_m_s: 0.04", "translation_speed_m_s: 0.5"),
        "translation_speed_m_s: 0.5",
        "motion.translation_speed_m_s",
        "less than or equal to 0.1",
    ),
    (
        "out-of-range-repetitions",
        edit(SRC, "repetitions: 2 ", "repetitions: 0 "),
        "repetitions: 0",
        "repetitions",
        "greater than or equal to 1",
    ),
    (
        "out-of-range-beta",
        edit(SRC, "2: {beta_deg: 60,", "2: {beta_deg: 120,"),
        "beta_deg: 120",
        "trajectories.2.beta_deg",
        "less than or equal to 90",
    ),
    ("negative-seed", edit(SRC, "seed: 20250", "seed: -1"), "seed: -1", "randomization.seed", "greater than or equal to 0"),
    (
        "nan",
        edit(SRC, "translation_speed_m_s: 0.04", "translation_speed_m_s: .nan"),
        "translation_speed_m_s: .nan",
        "motion.translation_speed_m_s",
        "finite number",
    ),
    (
        "bad-choice",
        edit(SRC, "limb_order: fixed", "limb_order: shuffled"),
        "limb_order: shuffled",
        "randomization.limb_order",
        "'fixed' or 'random'",
    ),
    (
        "missing-top-level-field",
        edit(SRC, "repetitions: 2 ", "# repetitions removed "),
        "name: SkinGrip robot-assisted",
        "repetitions",
        "required key is missing",
    ),
    (
        "missing-nested-field",
        edit(SRC, "    label: Baseline rigid flat tool\n", ""),
        "  baseline:",
        "effectors.baseline.label",
        "required key is missing",
    ),
    (
        "list-instead-of-mapping",
        edit(SRC, 'motion:\n  translation_speed_m_s: 0.04    # "constant velocity of 4 cm/s along the central axis"', "motion: [0.04]"),
        "motion: [0.04]",
        "motion",
        "valid dictionary",
    ),
    (
        "duplicate-key",
        edit(SRC, "repetitions: 2 ", "repetitions: 2\nrepetitions: 3 "),
        "repetitions: 3",
        "repetitions",
        "duplicate key",
    ),
    (
        "duplicate-nested-key",
        edit(SRC, "  count: 12", "  count: 12\n  count: 13"),
        "count: 13",
        "participants.count",
        "duplicate key",
    ),
    (
        "labels-count-not-points",
        edit(SRC, "      - Strongly Agree\n", ""),
        "    labels:",
        "likert.scale.labels",
        "labels has 6 entries but the scale has 7 points",
    ),
    (
        "trajectory-not-defined",
        edit(SRC, "trajectories: [1, 2, 3] ", "trajectories: [1, 2, 4] "),
        "trajectories: [1, 2, 4]",
        "effectors.baseline.trajectories.2",
        "trajectory 4 is not defined under trajectories",
    ),
    (
        "cream-beyond-sections",
        edit(SRC, "sections: [2, 3, 4]", "sections: [2, 3, 6]"),
        "sections: [2, 3, 6]",
        "cream.sections.2",
        "beyond measurements.sections (5)",
    ),
    (
        "cream-beyond-fewer-sections",
        edit(SRC, "  sections: 5 ", "  sections: 3 "),
        "sections: [2, 3, 4]",
        "cream.sections.2",
        "beyond measurements.sections (3)",
    ),
    (
        "id-format-path-characters",
        edit(SRC, 'id_format: "P{n:02d}"', 'id_format: "../P{n:02d}"'),
        "id_format:",
        "participants.id_format",
        "should match pattern",
    ),
    (
        "id-format-without-number",
        edit(SRC, 'id_format: "P{n:02d}"', 'id_format: "P01"'),
        "id_format:",
        "participants.id_format",
        "should match pattern",
    ),
    (
        "unknown-effector",
        edit(SRC, "  baseline:\n    label:", "  rigid:\n    label:"),
        "effectors:",
        "effectors",
        "unknown effector 'rigid'",
    ),
    (
        "duplicate-likert-item",
        edit(SRC, "{key: comfort,", "{key: safety,"),
        "  items:",
        "likert.items",
        "item keys must be unique",
    ),
    (
        "trajectory-key-not-a-number",
        edit(SRC, "  1: {beta_deg: 0,", "  one: {beta_deg: 0,"),
        "one: {beta_deg: 0",
        "trajectories.one",
        "valid integer",
    ),
    (
        "yaml-syntax",
        edit(SRC, "  count: 12", "  count: 12: 13"),
        "count: 12: 13",
        "<document>",
        "invalid YAML",
    ),
    ("yaml-tab-indent", edit(SRC, "  count: 12", "\tcount: 12"), "\tcount: 12", "<document>", "invalid YAML"),
    (
        "yaml-boolean-key",
        edit(SRC, "repetitions: 2 ", "yes: 1\nrepetitions: 2 "),
        "yes: 1",
        "yes",
        "keys must be text",
    ),
    (
        "yaml-tag-value-mismatch",
        edit(SRC, "count: 12", "count: !!int twelve"),
        "count: !!int twelve",
        "participants.count",
        "invalid YAML value",
    ),
    (
        "yaml-unsafe-tag",
        edit(SRC, "name: SkinGrip robot-assisted bed bathing study", "name: !!python/object/apply:os.system [ls]"),
        "name: !!python",
        "name",
        "is not supported",
    ),
    (
        "yaml-unsafe-scalar-tag",
        edit(SRC, "name: SkinGrip robot-assisted bed bathing study", "name: !!python/name:os.system"),
        "name: !!python",
        "name",
        "could not determine a constructor",
    ),
    ("yaml-recursive-alias", SRC + "extra: &loop [*loop]\n", "extra: &loop", "extra.0", "recursive alias"),
    (
        "yaml-control-character",
        edit(SRC, "name: SkinGrip robot", "name: Skin\x07Grip robot"),
        "name: Skin\x07Grip",
        "<document>",
        "U+0007 is not allowed",
    ),
    ("yaml-two-documents", SRC + "---\nname: another\n", "---", "<document>", "another document"),
    ("empty-file", "", None, "<document>", "the file is empty"),
    ("only-comments", "# a protocol\n# to be written\n", None, "<document>", "the file is empty"),
    ("list-document", "- skingrip\n- baseline\n", None, "<document>", "must be a mapping"),
    ("scalar-document", "just some text\n", None, "<document>", "must be a mapping"),
]


def _expected_line(text: str, needle: str | None) -> int:
    return 1 if needle is None else line_of(text, needle)


@pytest.mark.parametrize("case,text,needle,key,message", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_protocol_is_refused_with_file_line_and_key(tmp_path, cli, case, text, needle, key, message):
    path = tmp_path / f"{case}.yaml"
    path.write_text(text, encoding="utf-8")
    r = cli("protocol", "validate", path)
    assert r.code == 2, r.output
    assert "Traceback" not in r.output
    assert r.out == ""
    expected = f"{path}:{_expected_line(text, needle)}: {key}: "
    first = r.err.splitlines()[0]
    assert first.startswith("error: " + expected), r.err
    assert message in r.err, r.err


def test_non_utf8_protocol(tmp_path, cli):
    raw = SRC.encode("utf-8")
    assert raw.count(b"{label: Arm,") == 1
    path = tmp_path / "latin1.yaml"
    path.write_bytes(raw.replace(b"{label: Arm,", b"{label: Arm\xe9,"))
    r = cli("protocol", "validate", path)
    assert r.code == 2
    assert "Traceback" not in r.output
    assert r.err.startswith(f"error: {path}:{line_of(SRC, '{label: Arm,')}: <document>: not UTF-8 text"), r.err


def test_each_problem_is_one_line_and_all_are_reported(tmp_path, cli):
    text = edit(edit(SRC, "count: 12", 'count: "12"'), "repetitions: 2 ", "repetitions: 0 ")
    path = tmp_path / "two.yaml"
    path.write_text(text)
    r = cli("protocol", "validate", path)
    assert r.code == 2
    lines = r.err.splitlines()
    assert len(lines) == 2, r.err
    assert lines[0].startswith("error: ")
    assert f"{path}:{line_of(text, 'count:')}: participants.count:" in lines[0] + lines[1]
    assert f"{path}:{line_of(text, 'repetitions: 0')}: repetitions:" in lines[0] + lines[1]


@pytest.mark.parametrize("case", ["string-for-int", "trajectory-not-defined", "empty-file", "yaml-recursive-alias"])
def test_installed_executable_refuses_malformed_protocol(tmp_path, exe, case):
    _, text, needle, key, message = next(c for c in MALFORMED if c[0] == case)
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    r = exe("protocol", "validate", path)
    assert r.code == 2, r.output
    assert "Traceback" not in r.output
    assert f"{path}:{_expected_line(text, needle)}: {key}: " in r.err
    assert message in r.err


def test_missing_file_and_directory_are_refused(tmp_path, cli):
    r = cli("protocol", "validate", tmp_path / "nope.yaml")
    assert r.code == 2 and "nope.yaml" in r.err and "file not found" in r.err and "Traceback" not in r.output
    r = cli("protocol", "validate", tmp_path)
    assert r.code == 2 and str(tmp_path) in r.err and "directory" in r.err


@pytest.mark.parametrize("path,participants,slots", [(STUDY_PROTOCOL, 12, 8), (PILOT_PROTOCOL, 2, 4)])
def test_shipped_protocols_are_valid(exe, path, participants, slots):
    r = exe("protocol", "validate", path)
    assert r.code == 0, r.output
    assert f"{participants} participants x {slots} slots" in r.out
    assert sha256_text(path.read_text(encoding="utf-8"))[:12] in r.out


def test_loaded_protocol_matches_the_paper():
    p = load_protocol(STUDY_PROTOCOL).protocol
    assert p.participants.ids() == [f"P{n:02d}" for n in range(1, 13)]
    assert list(p.effectors) == ["skingrip", "baseline"]
    assert p.effectors["skingrip"].trajectories == [1, 2]
    assert p.effectors["baseline"].trajectories == [1, 2, 3]
    assert {n: t.beta_deg for n, t in p.trajectories.items()} == {1: 0, 2: 60, 3: -60}
    assert p.motion.translation_speed_m_s == pytest.approx(0.04)
    assert p.cream.sections == [2, 3, 4]
    assert [i.key for i in p.likert.items] == ["safety", "comfort", "cleaning_area", "reasonable_time"]
    assert len(p.preference.reasons) == 8
    pilot = load_protocol(PILOT_PROTOCOL).protocol
    assert (pilot.participants.count, pilot.repetitions) == (2, 1)


def test_sha256_is_of_the_exact_text(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(SRC + "# a trailing comment changes the hash\n")
    assert load_protocol(path).sha256 != load_protocol(STUDY_PROTOCOL).sha256
    assert load_protocol(STUDY_PROTOCOL).sha256 == sha256_text(SRC)


@pytest.mark.parametrize("pid", ["P01", "p-1", "A_b"])
def test_id_safe_accepts_pseudonyms(pid):
    assert ID_SAFE.match(pid)


@pytest.mark.parametrize("pid", ["../x", "a/b", "a\\b", "P01\n", "", "P 01", "x" * 33, "P01;rm"])
def test_id_safe_refuses_path_and_odd_characters(pid):
    assert not ID_SAFE.match(pid)


_LINES = SRC.splitlines(keepends=True)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.integers(0, len(_LINES) - 1), min_size=1, max_size=3, unique=True),
    st.sampled_from(["", "x", ": :", "  - 1\n", "\t", "{", "'", "&a *a\n", "!!int q\n", "999999\n", "-1\n"]),
)
def test_mutated_protocol_is_valid_or_a_located_config_error(drop, insert):
    """Whatever damage is done to the shipped protocol, loading it either succeeds or raises a
    ConfigError whose every problem names a line inside the file; nothing else escapes."""
    lines = [line for i, line in enumerate(_LINES) if i not in drop[1:]]
    at = drop[0] % len(lines)
    lines[at] = insert + lines[at]
    text = "".join(lines)
    try:
        data, line_map, _ = parse(text.encode("utf-8"), "mutated.yaml")
        yamlfile.validate(Protocol, data, line_map, "mutated.yaml")
    except ConfigError as exc:
        assert exc.problems
        n_lines = text.count("\n") + 1
        for line, _key, message in exc.problems:
            assert isinstance(line, int) and 1 <= line <= n_lines, (line, message)
            assert message


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_never_escape_as_anything_but_config_error(raw):
    try:
        data, _, _ = parse(raw, "fuzz.yaml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.yaml")
    else:
        assert isinstance(data, dict)


def test_yaml_value_kinds_survive_as_plain_data():
    data, lines, _ = parse(b"a: 1\nb: [x, {c: 2.5}]\nd: null\n", Path("k.yaml"))
    assert data == {"a": 1, "b": ["x", {"c": 2.5}], "d": None}
    assert lines[("a",)] == 1 and lines[("b", 1, "c")] == 2 and lines[("d",)] == 3


def test_the_same_protocol_text_is_validated_once_per_process_and_an_invalid_one_every_time(tmp_path):
    from skingrip_cli.protocol import parse_protocol_text

    a, b = load_protocol(STUDY_PROTOCOL), load_protocol(STUDY_PROTOCOL)
    assert a.protocol is b.protocol and parse_protocol_text(a.text, "x/study.yaml") is parse_protocol_text(a.text, "y/study.yaml")
    changed = tmp_path / "p.yaml"
    changed.write_text(a.text.replace("repetitions: 2", "repetitions: 1"), encoding="utf-8")
    assert load_protocol(changed).protocol.repetitions == 1 != a.protocol.repetitions  # other bytes, parsed anew
    bad = a.text.replace("repetitions: 2", "repetitions: 0")
    for source in ("one/study.yaml", "two/study.yaml"):
        with pytest.raises(ConfigError) as exc:
            parse_protocol_text(bad, source)
        assert source in str(exc.value)  # each time, naming where it came from
