"""``skingrip export --format redcap``, checked against REDCap's documented import formats.

Written from the documentation, not from the module: the expectations below are REDCap's, as
stated in
* REDCap KB RC-FD-08 "Data Dictionary: Column Reference & Advanced Techniques"
  (https://bdeveer.github.io/REDCap_KB_RAG/RC-FD-08_Data-Dictionary-Column-Reference-and-Advanced-Techniques/):
  exactly 18 columns A-R, record ID the first variable of the first form and of type text, variable
  names of lower-case letters, digits and underscores not starting with a digit (26 characters
  recommended), forms contiguous, the field type codes, ``code, label | code, label`` choices for
  dropdown/radio/checkbox (no comma inside a code), validation codes only on text fields with
  min/max matching them, ``y`` or blank for Identifier? and Required Field?, the four alignment
  codes, matrix groups of sequential radio/checkbox fields sharing one set of choices;
* the column list of redcapdd's get_dd_cols (https://rdrr.io/github/Sage-Bionetworks/redcapdd/man/get_dd_cols.html);
* REDCap KB RC-FD-03 "Data Dictionary", section 3.3 "What the Upload Checks"
  (https://bdeveer.github.io/REDCap_KB_RAG/RC-FD-03_Data-Dictionary/): variable names never start
  with a digit or underscore, end with an underscore, hold three underscores in a row, exceed 100
  characters or end in a form's name plus ``_complete``; form names at most 64 characters;
* REDCap KB RC-IMP-04 "Record Data CSV Import" (https://bdeveer.github.io/REDCap_KB_RAG/RC-IMP-04_Record-Data-CSV-Import/):
  record ID the first column, ``redcap_repeat_instrument`` (the instrument's name, empty on other
  rows) and ``redcap_repeat_instance`` (an integer from 1), raw codes not labels, one
  ``field___code`` column per checkbox choice holding 1 or 0;
* redcapAPI's exportFieldNames (``[field_name]___[coded_checkbox_value]``, exactly three
  underscores) and importRepeatingInstrumentsEvents (``form_name``, ``custom_form_label`` for a
  classic project), https://search.r-project.org/CRAN/refmans/redcapAPI/html/exportFieldNames.html,
  https://rdrr.io/cran/redcapAPI/man/repeatingInstrumentMethods.html;
* the Data Import Tool guide (https://ccts-bsc.netlify.app/redcap/data-import-tool/).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import re
from collections import defaultdict
from pathlib import Path

import pytest

from helpers_fakestudy import make_fake_study, read_csv
from skingrip_cli import resources
from skingrip_cli.cli.app import main
from skingrip_cli.export import tables as T
from skingrip_cli.export.redcap import build_dictionary
from skingrip_cli.protocol import load_protocol
from skingrip_cli.study.study import open_study

# REDCap's data dictionary columns A..R, as REDCap spells them (RC-FD-08 section 4.2; get_dd_cols).
COLUMNS = [
    "Variable / Field Name", "Form Name", "Section Header", "Field Type", "Field Label",
    "Choices, Calculations, OR Slider Labels", "Field Note", "Text Validation Type OR Show Slider Number",
    "Text Validation Min", "Text Validation Max", "Identifier?", "Branching Logic (Show field only if...)",
    "Required Field?", "Custom Alignment", "Question Number (surveys only)", "Matrix Group Name",
    "Matrix Ranking?", "Field Annotation",
]
FIELD_TYPES = {"text", "notes", "dropdown", "radio", "checkbox", "calc", "file", "descriptive", "slider", "yesno", "truefalse"}
CHOICE_TYPES = {"dropdown", "radio", "checkbox"}
VALIDATIONS = {"date_ymd", "date_mdy", "date_dmy", "datetime_ymd", "number", "integer", "email", "phone", "zipcode"}
ALIGNMENTS = {"", "RV", "LV", "LH", "RH"}
NAME = re.compile(r"^[a-z][a-z0-9_]*$")
PROTOCOL = load_protocol(resources.protocol_path("skingrip-study")).protocol


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def rows_of(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


class Project:
    """An export read back: the dictionary by field, the records, the repeating instruments."""

    def __init__(self, root: Path):
        self.root = root
        dd = rows_of(root / "data_dictionary.csv")
        self.header, self.dd_rows = dd[0], dd[1:]
        self.fields = [dict(zip(self.header, r)) for r in self.dd_rows]
        self.by_name = {f["Variable / Field Name"]: f for f in self.fields}
        rec = rows_of(root / "records.csv")
        self.columns, self.records = rec[0], [dict(zip(rec[0], r)) for r in rec[1:]]
        self.record_rows = rec[1:]
        self.repeating = rows_of(root / "repeating_instruments.csv")

    def choices(self, name) -> dict[str, str]:
        text = self.by_name[name]["Choices, Calculations, OR Slider Labels"]
        out = {}
        for part in text.split("|"):
            code, label = part.split(",", 1)
            out[code.strip()] = label.strip()
        return out

    def label(self, name, code):
        return self.choices(name)[code] if code else None


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """A fake study of 4 participants (P02 slot 3 aborted then completed; P03 skipped an item in
    slot 2; P01's scores typed), its REDCap export and its csv export."""
    base = tmp_path_factory.mktemp("redcap")
    study = make_fake_study(base / "study", n_participants=4, ticks=10)
    for argv in (["export", "--format", "redcap", "--out", base / "redcap"], ["export", "--out", base / "csv", "--no-plots"]):
        with pytest.raises(SystemExit) as e:
            main(["--study", str(study.root)] + [str(a) for a in argv])
        assert e.value.code == 0
    return study, Project(base / "redcap"), base / "csv"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """`skingrip demo --participants 2` (its own export included) and a REDCap export of it."""
    base = tmp_path_factory.mktemp("redcap-demo")
    for argv in (["demo", "--participants", "2", "--out", base / "study"],
                 ["--study", base / "study", "export", "--format", "redcap", "--out", base / "redcap"]):
        with pytest.raises(SystemExit) as e:
            main([str(a) for a in argv])
        assert e.value.code == 0
    return Project(base / "redcap"), base / "study" / "export"


# ---------------------------------------------------------------- the data dictionary


def test_dictionary_has_redcaps_18_columns_in_order(fake):
    _, p, _ = fake
    assert p.header == COLUMNS and len(p.header) == 18
    assert p.dd_rows and all(len(r) == 18 for r in p.dd_rows)


def test_record_id_first_and_names_follow_redcaps_rules(fake):
    _, p, _ = fake
    first = p.fields[0]
    assert first["Variable / Field Name"] == "record_id" and first["Field Type"] == "text"
    assert first["Text Validation Type OR Show Slider Number"] == ""  # the pseudonyms are text (P01...)
    names = [f["Variable / Field Name"] for f in p.fields]
    forms = [f["Form Name"] for f in p.fields]
    assert len(set(names)) == len(names)
    for n in names:
        check_name(n, set(forms))
        assert len(n) <= 26, n  # above REDCap's recommended maximum the upload warns
    assert list(dict.fromkeys(forms)) == ["demographics", "limb_measurements", "trial_questionnaire", "final_preference"]
    seen, last = set(), None
    for form in forms:  # contiguous: a form never comes back once another began
        if form != last:
            assert form not in seen, form
            seen.add(form)
            last = form
        assert NAME.match(form) and len(form) <= 64
    groups = [f["Matrix Group Name"] for f in p.fields if f["Matrix Group Name"]]
    assert not set(groups) & set(names)


def check_name(name: str, forms: set[str]) -> None:
    """REDCap's upload errors (RC-FD-03 section 3.3): a digit or underscore first, an underscore
    last, three underscores in a row (a checkbox's export columns), over 100 characters, a
    form's status field name; RC-FD-08: lower-case letters, digits, underscores, 2 at least."""
    assert NAME.match(name) and 2 <= len(name) <= 100, name
    assert not name.endswith("_") and "___" not in name, name
    assert not any(name.endswith(f"{form}_complete") for form in forms), name


def test_protocol_keys_that_redcap_would_refuse_still_make_valid_unique_names(fake):
    study, p, _ = fake
    with open_study(study.root) as s:
        ctx, protocol = T.context_for(s), s.protocol
    awkward = [("comfort_", "A", "a"), ("comfort", "B", "b"), ("a__b", "C", "c"), ("a_b", "D", "d"),
               ("trial_questionnaire_complete", "E", "e"), ("skipped", "F", "f"), ("items", "G", "g")]
    fields = build_dictionary(protocol, dataclasses.replace(ctx, items=awkward))
    names = [f.name for f in fields]
    assert len(set(names)) == len(names) and len([n for n in names if n.startswith("likert_")]) == len(awkward)
    groups = {f.matrix for f in fields if f.matrix}
    assert not groups & set(names)
    for n in names:
        check_name(n, {f.form for f in fields})


def test_dates_are_flagged_as_identifiers(fake):
    _, p, _ = fake
    flagged = {f["Variable / Field Name"] for f in p.fields if f["Identifier?"] == "y"}
    dates = {f["Variable / Field Name"] for f in p.fields if f["Text Validation Type OR Show Slider Number"].startswith("date")}
    assert dates == {"enrolled_date", "preference_date", "arm_reference_date", "leg_reference_date"} and flagged == dates


def test_every_choice_field_is_well_coded(fake):
    _, p, _ = fake
    n_choice = 0
    for f in p.fields:
        name, ftype, choices = f["Variable / Field Name"], f["Field Type"], f["Choices, Calculations, OR Slider Labels"]
        assert ftype in FIELD_TYPES, name
        assert f["Field Label"], name
        if ftype in CHOICE_TYPES:
            n_choice += 1
            parts = [x.strip() for x in choices.split("|")]
            codes = []
            for part in parts:
                m = re.fullmatch(r"([A-Za-z0-9]+), (.+)", part)
                assert m, (name, part)
                codes.append(m.group(1))
            assert len(set(codes)) == len(codes) >= 2, name
        else:
            assert choices == "", name  # yesno and text take no choices
        for col in ("Identifier?", "Required Field?", "Matrix Ranking?"):
            assert f[col] in ("", "y"), (name, col)
        assert f["Custom Alignment"] in ALIGNMENTS
    assert n_choice >= 4 + 4 + 3  # sex, effector, limb, rig, the 4 Likert items, skipped, preferred, reasons...
    # the Likert items: the protocol's 7-point scale, codes 1..7
    for item in PROTOCOL.likert.items:
        assert p.choices(f"likert_{item.key}") == {str(i): lab for i, lab in enumerate(PROTOCOL.likert.scale.labels, 1)}
        assert p.by_name[f"likert_{item.key}"]["Field Label"] == item.text
    assert list(p.choices("preference_reasons").values()) == [r.text for r in PROTOCOL.preference.reasons]
    assert p.by_name["preference_reasons"]["Field Type"] == "checkbox"


def test_validation_types_and_their_limits(fake):
    _, p, _ = fake
    validated = 0
    for f in p.fields:
        v, lo, hi = f["Text Validation Type OR Show Slider Number"], f["Text Validation Min"], f["Text Validation Max"]
        if not v:
            assert lo == hi == "", f["Variable / Field Name"]
            continue
        validated += 1
        assert v in VALIDATIONS and f["Field Type"] == "text", f["Variable / Field Name"]
        for bound in (lo, hi):
            if bound:
                assert _valid(v, bound), (f["Variable / Field Name"], bound)
        if lo and hi:
            assert float(lo) <= float(hi)
    assert validated >= 15
    assert p.by_name["trial_slot"]["Text Validation Type OR Show Slider Number"] == "integer"
    assert p.by_name["trial_slot"]["Text Validation Max"] == "8"  # 2 effectors x 2 limbs x 2 repetitions
    assert p.by_name["enrolled_date"]["Text Validation Type OR Show Slider Number"] == "date_ymd"
    assert p.by_name["arm_diameter_3_cm"]["Text Validation Type OR Show Slider Number"] == "number"


def test_matrix_groups_are_sequential_radios_sharing_their_choices(fake):
    _, p, _ = fake
    groups = defaultdict(list)
    for i, f in enumerate(p.fields):
        if f["Matrix Group Name"]:
            groups[f["Matrix Group Name"]].append((i, f))
    assert groups
    for name, members in groups.items():
        idx = [i for i, _ in members]
        assert idx == list(range(idx[0], idx[0] + len(idx))), name
        assert {f["Field Type"] for _, f in members} <= {"radio", "checkbox"}
        assert len({f["Choices, Calculations, OR Slider Labels"] for _, f in members}) == 1


# ---------------------------------------------------------------- the records


def _valid(validation: str, value: str) -> bool:
    if validation == "integer":
        return re.fullmatch(r"-?\d+", value) is not None
    if validation == "number":
        return re.fullmatch(r"-?\d+(\.\d+)?", value) is not None
    if validation == "date_ymd":
        try:
            dt.date.fromisoformat(value)
        except ValueError:
            return False
        return re.fullmatch(r"\d{4}-\d{2}-\d{2}", value) is not None
    raise AssertionError(validation)


def _column_field(p: Project, column: str):
    """The dictionary field a records column belongs to, and the checkbox code if it is one."""
    if column in p.by_name:
        assert p.by_name[column]["Field Type"] != "checkbox", column
        return p.by_name[column], None
    name, sep, code = column.partition("___")
    assert sep and name in p.by_name and p.by_name[name]["Field Type"] == "checkbox", column
    assert code in p.choices(name), column
    return p.by_name[name], code


def test_records_columns_are_dictionary_fields(fake):
    _, p, _ = fake
    assert p.columns[:3] == ["record_id", "redcap_repeat_instrument", "redcap_repeat_instance"]
    assert len(set(p.columns)) == len(p.columns)
    covered = set()
    for col in p.columns[3:]:
        assert not col.startswith("redcap_"), col
        f, code = _column_field(p, col)
        covered.add(f["Variable / Field Name"])
    assert covered | {"record_id"} == set(p.by_name)  # every field can be imported
    for name, f in p.by_name.items():  # each checkbox has one column per choice
        if f["Field Type"] == "checkbox":
            assert {c for c in p.columns if c.startswith(f"{name}___")} == {f"{name}___{k}" for k in p.choices(name)}
    assert all(len(r) == len(p.columns) for r in p.record_rows)


def _check_values(p: Project):
    """Every cell of every record against its field: codes, checkboxes, validation, min/max, and
    only the fields of the row's own instruments filled."""
    repeating = {r[0] for r in p.repeating[1:]}
    instances = defaultdict(list)
    for rec in p.records:
        inst, n = rec["redcap_repeat_instrument"], rec["redcap_repeat_instance"]
        assert rec["record_id"]
        if inst:
            assert inst in repeating and re.fullmatch(r"[1-9]\d*", n), (inst, n)
            instances[(rec["record_id"], inst)].append(int(n))
        else:
            assert n == ""
        for col in p.columns[3:]:
            value = rec[col]
            if value == "":
                continue
            f, code = _column_field(p, col)
            form = f["Form Name"]
            assert (form == inst) if form in repeating else not inst, (col, inst)
            ftype, v = f["Field Type"], f["Text Validation Type OR Show Slider Number"]
            if code is not None or ftype == "yesno":
                assert value in ("0", "1"), (col, value)
            elif ftype in CHOICE_TYPES:
                assert value in p.choices(col), (col, value)  # a code, never a label
            elif v:
                assert _valid(v, value), (col, value)
                if f["Text Validation Min"]:
                    assert float(value) >= float(f["Text Validation Min"]), (col, value)
                if f["Text Validation Max"]:
                    assert float(value) <= float(f["Text Validation Max"]), (col, value)
    for key, ns in instances.items():
        assert sorted(ns) == list(range(1, len(ns) + 1)), key
    ids = [r["record_id"] for r in p.records if not r["redcap_repeat_instrument"]]
    assert len(ids) == len(set(ids))
    return instances


def test_repeating_rows_carry_instrument_and_instance_and_values_respect_the_dictionary(fake):
    _, p, _ = fake
    instances = _check_values(p)
    assert {k: len(v) for k, v in instances.items()} == {(pid, "trial_questionnaire"): 8 for pid in ("P01", "P02", "P03", "P04")}
    assert [r["record_id"] for r in p.records if not r["redcap_repeat_instrument"]] == ["P01", "P02", "P03", "P04"]
    # a record's rows are adjacent (REDCap's background import wants them grouped by record)
    order = [r["record_id"] for r in p.records]
    assert order == sorted(order, key=order.index) and len([k for i, k in enumerate(order) if i == 0 or order[i - 1] != k]) == 4


def test_repeating_instruments_setup(fake):
    _, p, _ = fake
    assert p.repeating[0] == ["form_name", "custom_form_label"]
    assert [r[0] for r in p.repeating[1:]] == ["trial_questionnaire"]
    for form, label in p.repeating[1:]:
        assert form in {f["Form Name"] for f in p.fields}
        for piped in re.findall(r"\[([a-z0-9_]+)\]", label):
            assert p.by_name[piped]["Form Name"] == form
    readme = (p.root / "README.txt").read_text()
    for step in ("Data Dictionary", "Repeating instruments", "Data Import Tool", "trial_questionnaire"):
        assert step in readme


# ---------------------------------------------------------------- round trip against the export's own tables


def test_round_trip_matches_the_csv_export(fake):
    study, p, csv_dir = fake
    people = {r["participant"]: r for r in read_csv(csv_dir / "participants.csv")}
    for rec in (r for r in p.records if not r["redcap_repeat_instrument"]):
        src = people[rec["record_id"]]
        assert float(rec["age_years"]) == float(src["age_years"]) and float(rec["weight_kg"]) == float(src["weight_kg"])
        assert p.label("sex", rec["sex"]) == src["sex"]
        assert rec["enrolled_date"] == src["enrolled_at"][:10]
        for limb in ("arm", "leg"):
            assert float(rec[f"{limb}_length_cm"]) == float(src[f"{limb}_length_cm"])
            for i in range(1, 6):
                assert float(rec[f"{limb}_diameter_{i}_cm"]) == float(src[f"{limb}_diameter_{i}_cm"])
    prefs = {r["participant"]: r for r in read_csv(csv_dir / "preferences.csv")}
    labels = {k: e.label for k, e in PROTOCOL.effectors.items()}
    for rec in (r for r in p.records if not r["redcap_repeat_instrument"]):
        src = prefs[rec["record_id"]]
        assert p.label("preferred", rec["preferred"]) == labels[src["preferred"]]
        for code, text in p.choices("preference_reasons").items():
            key = next(r.key for r in PROTOCOL.preference.reasons if r.text == text)
            assert rec[f"preference_reasons___{code}"] == src[f"reason_{key}"]
        assert rec["preference_text"] == src["free_text"]
    p03 = next(r for r in p.records if r["record_id"] == "P03" and not r["redcap_repeat_instrument"])
    assert p03["preference_text"] == "the fingers hugged my arm"


def test_only_the_counted_attempt_with_its_answers(fake):
    study, p, csv_dir = fake
    trials = [t for t in read_csv(csv_dir / "trials.csv") if t["counted"] == "true"]
    likert = defaultdict(dict)
    for r in read_csv(csv_dir / "likert.csv"):
        if r["counted"] == "true":
            likert[(r["participant"], r["slot"], r["attempt"])][r["item"]] = r
    rows = [r for r in p.records if r["redcap_repeat_instrument"] == "trial_questionnaire"]
    assert len(rows) == len(trials) == 32
    labels = {k: e.label for k, e in PROTOCOL.effectors.items()}
    items = {r.label: r.key for r in PROTOCOL.likert.items}  # the skipped checkbox's choices are the items' labels
    for rec in rows:
        t = next(t for t in trials if t["participant"] == rec["record_id"] and t["slot"] == rec["trial_slot"])
        assert rec["trial_attempt"] == t["attempt"]
        assert p.label("trial_effector", rec["trial_effector"]) == labels[t["effector"]]
        assert p.label("trial_rig", rec["trial_rig"]) == t["rig"]
        assert rec["trial_trajectories"] == t["trajectories"] and rec["trial_repetition"] == t["repetition"]
        assert rec["trial_rehearsal"] == "1"
        for view in ("top", "side", "bottom"):
            assert float(rec[f"cleaning_{view}"]) == float(t[f"cleaning_{view}"])
            assert p.label(f"cleaning_{view}_src", rec[f"cleaning_{view}_src"]).split(":")[0] == t[f"cleaning_{view}_source"]
        answers = likert[(t["participant"], t["slot"], t["attempt"])]
        skipped = {items[p.choices("skipped_items")[c]] for c in p.choices("skipped_items") if rec[f"skipped_items___{c}"] == "1"}
        for item in PROTOCOL.likert.items:
            a = answers[item.key]
            assert rec[f"likert_{item.key}"] == a["response"]  # the code is the scale point
            assert (item.key in skipped) == (a["skipped"] == "true")
    # P02 slot 3: attempt 1 aborted (answers of 1s and 7s), attempt 2 completed and counted
    p02 = next(r for r in rows if r["record_id"] == "P02" and r["trial_slot"] == "3")
    assert p02["trial_attempt"] == "2" and len([r for r in rows if r["record_id"] == "P02" and r["trial_slot"] == "3"]) == 1
    # P03 slot 2 skipped the comfort item: blank answer, ticked as skipped
    p03 = next(r for r in rows if r["record_id"] == "P03" and r["trial_slot"] == "2")
    comfort = next(c for c, text in p.choices("skipped_items").items() if items[text] == "comfort")
    assert p03["likert_comfort"] == "" and p03[f"skipped_items___{comfort}"] == "1"
    # P01's scores were typed by the operator, the others' came from the simulator
    p01 = next(r for r in rows if r["record_id"] == "P01")
    assert p.label("cleaning_top_src", p01["cleaning_top_src"]).startswith("typed")


def test_the_demo_study_exports_and_round_trips(demo):
    p, csv_dir = demo
    instances = _check_values(p)
    assert set(instances) == {("P01", "trial_questionnaire"), ("P02", "trial_questionnaire")}
    trials = {(t["participant"], t["slot"]): t for t in read_csv(csv_dir / "trials.csv") if t["counted"] == "true"}
    rows = [r for r in p.records if r["redcap_repeat_instrument"]]
    assert len(rows) == len(trials) == 16
    for rec in rows:
        t = trials[(rec["record_id"], rec["trial_slot"])]
        assert rec["trial_attempt"] == t["attempt"]
        for view in ("top", "side", "bottom"):
            assert (rec[f"cleaning_{view}"] == "") == (t[f"cleaning_{view}"] == "")
            if t[f"cleaning_{view}"]:
                assert float(rec[f"cleaning_{view}"]) == float(t[f"cleaning_{view}"])
    answered = [r for r in rows if r["likert_safety"]]
    assert len(answered) == 16


def test_the_reference_images_are_carried_by_their_limb(calibrated_pilot, cli, tmp_path):
    """The bare limb's reference photos (taken twice for the top view: the newer counts) reach
    the limb_measurements instrument: the views ticked, each file's sha256 as images.csv has it."""
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference")
    assert r.code == 0, r.output
    r = cli("--study", calibrated_pilot, "capture", "--participant", "P01", "--slot", "1", "--when", "reference", "--view", "top")
    assert r.code == 0, r.output
    for argv in (["export", "--format", "redcap", "--out", tmp_path / "rc"], ["export", "--no-plots", "--out", tmp_path / "csv"]):
        assert cli("--study", calibrated_pilot, *argv).code == 0
    p = Project(tmp_path / "rc")
    _check_values(p)
    images = [i for i in read_csv(tmp_path / "csv" / "images.csv") if i["when"] == "reference"]
    limb = images[0]["limb"]
    other = next(k for k in ("arm", "leg") if k != limb)
    assert {i["limb"] for i in images} == {limb} and len(images) == 4
    current = {i["view"]: i for i in images if i["current"] == "true"}
    rec = next(r for r in p.records if r["record_id"] == "P01" and not r["redcap_repeat_instrument"])
    ticked = {p.choices(f"{limb}_reference_views")[c].split()[0] for c in p.choices(f"{limb}_reference_views")
              if rec[f"{limb}_reference_views___{c}"] == "1"}
    assert ticked == {"top", "side", "bottom"}
    assert all(rec[f"{other}_reference_views___{c}"] == "0" for c in p.choices(f"{other}_reference_views"))  # none taken
    assert rec[f"{other}_reference_sha256"] == "" and rec[f"{other}_reference_date"] == ""
    assert rec[f"{limb}_reference_sha256"].splitlines() == [f"{v} {current[v]['sha256']}" for v in ("top", "side", "bottom")]
    assert rec[f"{limb}_reference_date"] == max(i["captured_at"] for i in current.values())[:10]
    assert p.by_name[f"{limb}_reference_date"]["Identifier?"] == "y"
    assert p.by_name[f"{limb}_reference_views"]["Form Name"] == "limb_measurements"


# ---------------------------------------------------------------- refusals


def test_bad_input_exit_2_one_message_nothing_written(tmp_path, capsys):
    study = make_fake_study(tmp_path / "s", n_participants=1, ticks=5, slots_run=1)
    out = tmp_path / "rc"
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "redcap", "--plots", "--out", out)
    assert code == 2 and "--plots" in err and len(err.strip().splitlines()) == 1 and not out.exists()
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "redcap", "--out", blocker / "sub" / "rc")
    assert code == 2 and "cannot write" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert blocker.read_text() == "x" and [x.name for x in tmp_path.iterdir() if x.name.startswith(".")] == []
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("keep me")
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "redcap", "--out", other)
    assert code == 2 and "not empty" in err and sorted(x.name for x in other.iterdir()) == ["keep.txt"]
    # a csv export is not a REDCap export: not replaced by one
    code, o, err = run(capsys, "--study", study.root, "export", "--no-plots", "--out", tmp_path / "csv")
    assert code == 0
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "redcap", "--out", tmp_path / "csv")
    assert code == 2 and (tmp_path / "csv" / "trials.csv").exists()
    # an earlier REDCap export of this study is replaced whole
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "redcap", "--out", out)
    assert code == 0 and "records.csv (1 records, 1 trial instances)" in o
    (out / "stray.txt").write_text("x")
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "redcap", "--out", out)
    assert code == 0 and "replacing the previous REDCap export" in o and not (out / "stray.txt").exists()
    assert (out / "records.csv").exists() and (out / "data_dictionary.csv").exists()
    code, o, err = run(capsys, "--study", study.root, "export", "--format", "xlsx", "--out", tmp_path / "x")
    assert code == 2 and "redcap" in err and not (tmp_path / "x").exists()
