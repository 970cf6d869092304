"""Fuzzing everything that reads outside input on this branch: nothing but the typed errors
(SkingripError subclasses) may escape, whatever the input.

- protocol files: arbitrary bytes, and valid protocols mutated as text and as data
- profile files: the same, through ``profiles.validate_any``
- enrollment values: ``check_number``, ``parse_diameters``, ``check_participant_id``,
  ``validate_demographics``
- fault-drill specs: ``faults.parse_spec``
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skingrip_cli import yamlfile
from skingrip_cli.errors import ConfigError, SkingripError, UsageError
from skingrip_cli.profiles import validate_any
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import data_dir, protocol_path
from skingrip_cli.safety.faults import FAULTS, parse_spec
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study

pytestmark = pytest.mark.fuzz  # the examples per test: HYPOTHESIS_PROFILE (tests/conftest.py)
FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # the test's own writing only; the library parses as it always does


def _dump(doc, **kw) -> bytes:
    return yaml.dump(doc, Dumper=_DUMPER, sort_keys=False, **kw).encode("utf-8")


def _small_protocol() -> bytes:
    """The pilot protocol cut to its bones (still valid): one Likert item, two reasons, a 2-point
    scale. Parsing is the cost of each example, and it grows with the file."""
    doc = yaml.safe_load(protocol_path("pilot").read_bytes())
    doc["likert"] = {"scale": {"points": 2, "labels": ["No", "Yes"]}, "items": [{"key": "safety", "label": "Safety", "text": "Safe"}]}
    doc["preference"] = {"question": "Which?", "reasons": [{"key": "safer", "text": "safer"}, {"key": "faster", "text": "faster"}]}
    for e in doc["effectors"].values():
        e["label"] = e["label"].split()[0]
    for limb in doc["limbs"].values():
        limb["label"] = limb["start"]
    del doc["measurements"]  # its defaults
    return _dump(doc, default_flow_style=None)


PROTOCOL = _small_protocol()
PROFILES = [_dump(yaml.safe_load((data_dir("profiles") / f"{n}.yaml").read_bytes()), default_flow_style=None)
            for n in ("skingrip", "baseline", "stretch-re1")]

_tmp = tempfile.TemporaryDirectory(prefix="skingrip-fuzz-")
_FILE = Path(_tmp.name) / "fuzzed.yaml"


def _write(data: bytes) -> Path:
    _FILE.write_bytes(data)
    return _FILE


# ------------------------------------------------------------------ inputs

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=40),
    st.sampled_from(["", "P{n:02d}", "skingrip", "baseline", "arm", "leg", "start_to_end", "1e400", ".nan", "~", "0x10", "yes"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8) | st.integers(-3, 3), inner, max_size=3),
    max_leaves=5)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _set(obj, path, value, op):
    if not path:
        return value if op == "replace" else obj
    parent = obj
    for p in path[:-1]:
        parent = parent[p]
    last = path[-1]
    if op == "delete":
        del parent[last]
    else:
        parent[last] = value
    return obj


_PARSED: dict[bytes, object] = {}


@st.composite
def data_mutations(draw, source: bytes):
    """A valid document with one to three of its values replaced, deleted or made up."""
    import copy

    if source not in _PARSED:
        _PARSED[source] = yaml.safe_load(source)
    doc = copy.deepcopy(_PARSED[source])
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if op == "delete" and not path:
            op = "replace"
        if op == "add":
            container = doc
            for p in path:
                container = container[p]
            if isinstance(container, dict):
                container[draw(st.text(max_size=12))] = draw(values)
                continue
            op = "replace"
        doc = _set(doc, path, draw(values), op)
    return _dump(doc, allow_unicode=draw(st.booleans()))


@st.composite
def text_mutations(draw, source: bytes):
    """The valid file's bytes with a few lines deleted, duplicated, swapped, re-indented or
    overwritten, or random bytes spliced in."""
    lines = source.split(b"\n")
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "swap", "indent", "dedent", "overwrite", "splice", "truncate"]))
        if op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "indent":
            lines[i] = b"  " + lines[i]
        elif op == "dedent":
            lines[i] = lines[i].lstrip()
        elif op == "overwrite":
            head = lines[i].split(b":", 1)[0]
            lines[i] = head + b": " + draw(st.text(max_size=20)).encode("utf-8", "surrogatepass")
        elif op == "splice":
            at = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:at] + draw(st.binary(max_size=12)) + lines[i][at:]
        else:
            lines = lines[: i + 1]
    return b"\n".join(lines)


_TOKENS = [
    "a", "b", "count", "-", "- ", ": ", ":", ", ", "\n", "\n  ", "\n    ", "[", "]", "{", "}", "? ", "'", '"', "#",
    "!!int ", "!!float ", "!!str ", "!!bool ", "!!null ", "!!timestamp ", "!!binary ", "!!set ", "!!omap ", "!!map ", "!!seq ",
    "!!python/object:os.system ", "!custom ", "&x ", "*x", "&y ", "*y", "<<: ", "~", "null", "true", "yes", ".nan", ".inf",
    "-.inf", "0x1F", "0o17", "1_000", "190:20:30", "2001-12-14", "2001-13-45", "2001-12-14t21:59:43.10-05:00", "1e400",
    "12345678901234567890123456789", "9" * 4400, '"\\ud800"', '"\\x00"', "\t", "|\n  ", ">\n  ", "---\n", "...\n",
    "%YAML 1.1\n", "abc", "P{n:02d}", "é", "\u2028",
]


@st.composite
def yaml_like(draw):
    """Documents built from YAML's own tokens (tags, anchors, aliases, flow and block nesting,
    odd scalars): the constructs random bytes almost never hit."""
    parts = draw(st.lists(st.sampled_from(_TOKENS), max_size=30))
    text = "a: " + "".join(parts)
    if draw(st.booleans()):
        depth = draw(st.integers(0, 100))  # around MAX_DEPTH; far deeper: test_hostile_yaml_is_refused
        text += "\nb: " + "[" * depth + "]" * depth
    return text.encode("utf-8", "surrogatepass")


def _only_typed(call):
    try:
        call()
    except SkingripError as exc:
        assert str(exc)  # a message to show
        return exc
    return None


# ------------------------------------------------------------------ YAML, protocols, profiles


@FUZZ
@given(st.one_of(st.binary(max_size=400), yaml_like()))
def test_yaml_parse_on_arbitrary_bytes(raw):
    exc = _only_typed(lambda: yamlfile.parse(raw, "fuzz.yaml"))
    assert exc is None or isinstance(exc, ConfigError)


@FUZZ
@given(st.one_of(st.binary(max_size=300), text_mutations(PROTOCOL), data_mutations(PROTOCOL)))
def test_load_protocol_on_arbitrary_and_mutated_files(raw):
    exc = _only_typed(lambda: load_protocol(_write(raw)))
    assert exc is None or isinstance(exc, ConfigError)


@FUZZ
@given(st.one_of(st.binary(max_size=300), *(text_mutations(p) for p in PROFILES), *(data_mutations(p) for p in PROFILES)))
def test_validate_any_profile_on_arbitrary_and_mutated_files(raw):
    exc = _only_typed(lambda: validate_any(_write(raw)))
    assert exc is None or isinstance(exc, ConfigError)


@pytest.mark.parametrize("source,load", [(PROTOCOL, load_protocol), (PROFILES[0], validate_any), (PROFILES[2], validate_any)],
                         ids=["protocol", "skingrip-profile", "robot-profile"])
def test_the_mutations_reach_the_validators(source, load):
    """The fuzzers above exercise the validators, not only the YAML parser: the unmutated files are
    valid, and mutated ones come out valid, invalid by schema, and invalid as YAML."""
    assert _only_typed(lambda: load(_write(source))) is None
    outcomes = set()

    @settings(max_examples=200, deadline=None, database=None)
    @given(st.one_of(text_mutations(source), data_mutations(source)))
    def run(raw):
        exc = _only_typed(lambda: load(_write(raw)))
        outcomes.add("valid" if exc is None else "yaml" if "invalid YAML" in str(exc) or "not UTF-8" in str(exc) else "schema")

    run()
    assert outcomes == {"valid", "yaml", "schema"}


HOSTILE = {
    "recursive alias": b"a: &x [*x]\n",
    "deep flow nesting": b"a: " + b"[" * 5000 + b"]" * 5000 + b"\n",
    "deep block nesting": b"".join(b" " * i + b"k:\n" for i in range(3000)),
    "nested past MAX_DEPTH": b"a: " + b"[" * 100 + b"]" * 100 + b"\n",
    "billion laughs": b"a: &a [1,1,1,1,1,1,1,1,1,1]\n" + b"".join(
        b"%s: &%s [%s]\n" % (bytes([98 + i]), bytes([98 + i]), b",".join([b"*" + bytes([97 + i])] * 10)) for i in range(7)),
    "5000-digit int": b"count: " + b"1" * 5000 + b"\n",
    "bad !!int": b"a: !!int abc\n",
    "empty !!float": b"(: !!float",
    "bad !!timestamp": b"a: !!timestamp 2001-13-45\n",
    "lone surrogate": b'a: "\\ud800"\n',
    "boolean key": b"on: 1\n",
    "python tag": b"a: !!python/object:os.system ls\n",
}


@pytest.mark.parametrize("raw", HOSTILE.values(), ids=HOSTILE.keys())
def test_hostile_yaml_is_refused_quickly_with_a_typed_error(raw):
    """What the fuzzers found (and the nesting too deep for them to reach quickly)."""
    with pytest.raises(ConfigError) as info:
        yamlfile.parse(raw, "hostile.yaml")
    assert str(info.value).startswith("hostile.yaml") and len(str(info.value)) < 300


# ------------------------------------------------------------------ enrollment values

numbers_as_given = st.one_of(
    st.text(max_size=30), st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.none(), st.booleans(),
    st.binary(max_size=20), st.lists(st.integers(), max_size=3), st.decimals(allow_nan=True, allow_infinity=True),
    st.fractions(), st.sampled_from(["1e400", "-1e400", "nan", "inf", "1_000", " 50 ", "٣٥", "10**400", "0x20", "5e-324"]),
    st.integers(min_value=10**300, max_value=10**400), st.integers(min_value=10**4400, max_value=10**4500),
)


@FUZZ
@given(st.sampled_from(sorted(P.RANGES) + ["arm_length_cm", "whatever"]), numbers_as_given)
def test_check_number(name, value):
    try:
        x = P.check_number(name, value, "cm")
    except UsageError as e:
        exc = e
    else:
        lo, hi = P.RANGES.get(name, P.RANGES["diameter_cm"])
        assert isinstance(x, float) and math.isfinite(x) and lo <= x <= hi
        return
    assert len(str(exc)) < 200  # one short message, whatever was typed


@FUZZ
@given(st.one_of(st.text(max_size=60), st.lists(numbers_as_given, max_size=7), st.from_regex(r"\A[0-9., e+-]{0,40}\Z")),
       st.sampled_from(["arm", "leg"]), st.integers(1, 10))
def test_parse_diameters(text, limb, sections):
    try:
        d = P.parse_diameters(text, limb, sections)
    except UsageError as exc:
        assert str(exc)
    else:
        assert len(d) == sections and all(3.0 <= x <= 30.0 for x in d)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    s = init_study(tmp_path_factory.mktemp("fuzz") / "study", load_protocol(protocol_path("pilot")), seed=1)
    yield s
    s.close()


@FUZZ
@given(pid=st.one_of(st.text(max_size=40), st.from_regex(r"\AP[0-9]{1,3}\n?\Z"), st.none()))
def test_check_participant_id(study, pid):
    try:
        got = P.check_participant_id(study, pid)
    except UsageError as exc:
        assert str(exc)
    else:
        assert got in ("P01", "P02") and got == pid


@FUZZ
@given(numbers_as_given, st.one_of(st.text(max_size=20), st.sampled_from(["F", " male ", "Other", "x"]), st.none(), st.integers()),
       numbers_as_given, numbers_as_given)
def test_validate_demographics(age, sex, weight, height):
    try:
        d = P.validate_demographics(age, sex, weight, height)
    except UsageError as exc:
        assert str(exc)
    else:
        assert d["sex"] in P.SEXES + (None,)
        for k in ("age_years", "weight_kg", "height_cm"):
            assert d[k] is None or (math.isfinite(d[k]) and P.RANGES[k][0] <= d[k] <= P.RANGES[k][1])


# ------------------------------------------------------------------ fault-drill specs

@FUZZ
@given(st.one_of(
    st.text(max_size=40),
    st.builds(lambda f, sep, t: f"{f}{sep}{t}", st.sampled_from(sorted(FAULTS) + ["Motor-CRC", "x"]),
              st.sampled_from(["@", "@@", " @", ""]),
              st.one_of(st.text(max_size=12), st.floats().map(repr), st.integers().map(str))),
    st.none(), st.integers(),
))
def test_parse_spec(text):
    try:
        inj = parse_spec(text)
    except UsageError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert inj.fault in FAULTS and 0.0 <= inj.at_s <= 3600.0
