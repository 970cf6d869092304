"""``skingrip export --format redcap``: the study's current values as files REDCap imports.

For labs that keep study data in REDCap (https://projectredcap.org). ``DIR`` gets:

    data_dictionary.csv          the project's instruments, in REDCap's data dictionary format
    records.csv                  the data, in REDCap's flat record format (Data Import Tool, API "Import Records")
    repeating_instruments.csv    form_name,custom_form_label: which instrument repeats (API "Import
                                 Repeating Instruments and Events", or the same set by hand)
    README.txt                   how to import the three
    redcap_export.json           what made it (tool version, the study's protocol sha256, seed and creation time)

Instruments: ``demographics`` (``record_id`` = the pseudonym, age, sex, weight, height, date of
enrolment), ``limb_measurements`` (length and the section diameters of each limb; the camera views
photographed bare as the automatic masks' reference, their files' sha256 and date),
``trial_questionnaire`` (a *repeating* instrument, one instance per counted trial: slot, attempt,
effector, limb, repetition, trajectories, rig, rehearsal flag, the protocol's Likert items, the
items skipped, the cleaning % per camera view and its source) and ``final_preference`` (the
preferred effector, the protocol's reasons as a checkbox field, the participant's own reason).
Only counted attempts (``trials.counted``) are exported; values are the export tables' own
(``skingrip_cli/export/tables.py``), read in one snapshot of the study.

The format follows REDCap's documentation:

* The data dictionary's 18 columns, their order and header spelling, ``record_id`` first, field
  names of lower-case letters, digits and underscores starting with a letter (26 characters
  recommended, 100 at most; never ending in an underscore nor holding three in a row, never
  ``<form>_complete``), forms contiguous, columns read by position, UTF-8, choices as
  ``code, label | code, label``, validation types (``integer``, ``number``, ``date_ymd``) with
  their min/max, ``y`` for "Identifier?" (the dates: left out of REDCap's de-identified exports)
  and "Required Field?", matrix groups of radio fields sharing one set of choices:
  REDCap KB RC-FD-08 "Data Dictionary: Column Reference & Advanced Techniques"
  (https://bdeveer.github.io/REDCap_KB_RAG/RC-FD-08_Data-Dictionary-Column-Reference-and-Advanced-Techniques/)
  and RC-FD-03 "Data Dictionary", section 3.3 "What the Upload Checks"
  (https://bdeveer.github.io/REDCap_KB_RAG/RC-FD-03_Data-Dictionary/);
  the column list of redcapdd's get_dd_cols (https://rdrr.io/github/Sage-Bionetworks/redcapdd/man/get_dd_cols.html);
  Vanderbilt's "Creating a Data Dictionary in REDCap"
  (https://online.documentine.com/examples-of-data-repository/1/pdf-data-dictionary-center-for-research-informatics.html);
  the field-name limits as summarised at https://linkml.io/linkml-redcap/reference/data_dictionary/Field/.
* Records: ``record_id`` the first column, ``redcap_repeat_instrument`` and
  ``redcap_repeat_instance`` (an integer from 1) on the rows of a repeating instrument and empty on
  the others, raw choice codes rather than labels, one ``field___code`` column per checkbox choice
  holding 1 or 0, ``yesno`` as 1/0, blank cells leaving a value unchanged; the optional
  ``<form>_complete`` status columns are left out: REDCap KB RC-IMP-04 "Record Data CSV Import"
  (https://bdeveer.github.io/REDCap_KB_RAG/RC-IMP-04_Record-Data-CSV-Import/) and the Data Import
  Tool guide (https://ccts-bsc.netlify.app/redcap/data-import-tool/); checkbox export names
  ``[field_name]___[coded_value]``: redcapAPI exportFieldNames
  (https://search.r-project.org/CRAN/refmans/redcapAPI/html/exportFieldNames.html).
* Repeating instruments: classic projects take ``form_name`` and ``custom_form_label``
  (redcapAPI importRepeatingInstrumentsEvents,
  https://rdrr.io/cran/redcapAPI/man/repeatingInstrumentMethods.html; the same header is what a
  REDCap server exports, as PHPCap's integration test of exportRepeatingInstrumentsAndEvents
  shows); REDCap KB RC-API-53 "Import Repeating Instruments and Events API"
  (https://bdeveer.github.io/REDCap_KB_RAG/RC-API-53_Import-Repeating-Instruments-and-Events/).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from skingrip_cli import __version__
from skingrip_cli.export import snapshot, study_identity, write_atomically
from skingrip_cli.export import tables as T
from skingrip_cli.export.writers import write_json
from skingrip_cli.rigs import RIGS
from skingrip_cli.study.participants import RANGES, SEXES
from skingrip_cli.study.scores import PREFERRED_SOURCE_ORDER, SOURCE_LEVELS
from skingrip_cli.study.store import now

DICTIONARY_COLUMNS = (
    "Variable / Field Name", "Form Name", "Section Header", "Field Type", "Field Label",
    "Choices, Calculations, OR Slider Labels", "Field Note", "Text Validation Type OR Show Slider Number",
    "Text Validation Min", "Text Validation Max", "Identifier?", "Branching Logic (Show field only if...)",
    "Required Field?", "Custom Alignment", "Question Number (surveys only)", "Matrix Group Name",
    "Matrix Ranking?", "Field Annotation",
)
"""REDCap's data dictionary columns A to R, spelled as REDCap writes them."""
FIELD_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
FIELD_NAME_MAX = 100
FIELD_NAME_RECOMMENDED = 26
REPEAT_COLUMNS = ("redcap_repeat_instrument", "redcap_repeat_instance")
RECORD_ID = "record_id"
DEMOGRAPHICS, LIMBS, TRIAL, PREFERENCE = "demographics", "limb_measurements", "trial_questionnaire", "final_preference"
REPEATING = {TRIAL: "Slot [trial_slot]: [trial_effector], [trial_limb]"}
"""Repeating instruments and their custom labels (REDCap pipes [field] into the label)."""
DESCRIPTION_FILE = "redcap_export.json"
FILES = ("data_dictionary.csv", "records.csv", "repeating_instruments.csv", "README.txt")


@dataclass(frozen=True)
class Choice:
    code: int
    label: str
    key: object  # the study's value this code stands for


@dataclass(frozen=True)
class Field:
    """One row of the data dictionary."""

    name: str
    form: str
    type: str  # text | notes | radio | dropdown | checkbox | yesno
    label: str
    choices: tuple[Choice, ...] = ()
    note: str = ""
    validation: str = ""  # integer | number | date_ymd (text fields only)
    vmin: float | int | None = None
    vmax: float | int | None = None
    section: str = ""
    identifier: bool = False  # dates of a person's visits are identifiers under HIPAA: left out of de-identified exports
    required: bool = False
    matrix: str = ""
    annotation: str = ""

    def choices_text(self) -> str:
        """``1, Strongly Disagree | 2, Disagree | ...`` (a pipe in a label would split it: made a slash)."""
        return " | ".join(f"{c.code}, {c.label.replace('|', '/')}" for c in self.choices)

    def row(self) -> list[str]:
        values = {
            "Variable / Field Name": self.name, "Form Name": self.form, "Section Header": self.section,
            "Field Type": self.type, "Field Label": self.label, "Choices, Calculations, OR Slider Labels": self.choices_text(),
            "Field Note": self.note, "Text Validation Type OR Show Slider Number": self.validation,
            "Text Validation Min": _number_text(self.vmin), "Text Validation Max": _number_text(self.vmax),
            "Identifier?": "y" if self.identifier else "", "Required Field?": "y" if self.required else "",
            "Matrix Group Name": self.matrix,
            "Field Annotation": self.annotation,
        }
        return [values.get(c, "") for c in DICTIONARY_COLUMNS]

    def columns(self) -> list[str]:
        """The field's columns in the records file: one per choice for a checkbox."""
        if self.type == "checkbox":
            return [f"{self.name}___{c.code}" for c in self.choices]
        return [self.name]

    def cells(self, value) -> list[str]:
        """``value`` (the study's own) as REDCap codes it, one cell per column; None is blank."""
        if self.type == "checkbox":
            return [""] * len(self.choices) if value is None else ["1" if c.key in value else "0" for c in self.choices]
        if value is None:
            return [""]
        if self.type in ("radio", "dropdown"):
            return [next((str(c.code) for c in self.choices if c.key == value), "")]
        if self.type == "yesno":
            return ["1" if value else "0"]
        if self.validation == "date_ymd":
            return [str(value)[:10]]
        return [_number_text(value) if isinstance(value, (int, float)) else str(value)]


def _number_text(v) -> str:
    """A number as REDCap's number validation takes it: decimal point, never an exponent; NaN blank."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        text = repr(v)
        return f"{v:.12f}".rstrip("0").rstrip(".") if "e" in text else text
    return str(v)


def _coded(pairs) -> tuple[Choice, ...]:
    """(key, label) pairs coded 1, 2, ... in their order."""
    return tuple(Choice(i, label, key) for i, (key, label) in enumerate(pairs, 1))


@dataclass
class RedcapProject:
    """The dictionary and the records, as plain data."""

    fields: list[Field]
    columns: list[str]
    records: list[list[str]]
    repeating: dict[str, str] = field(default_factory=lambda: dict(REPEATING))

    @property
    def participants(self) -> int:
        return sum(1 for r in self.records if not r[1])

    @property
    def instances(self) -> int:
        return sum(1 for r in self.records if r[1])


# ---------------------------------------------------------------- the dictionary (pure)


def build_dictionary(protocol, ctx: T.ExportContext) -> list[Field]:
    """Every field of the four instruments, in order, ``record_id`` first."""
    return _demographics(ctx) + _limbs(protocol, ctx) + _trial(protocol, ctx) + _preference(protocol, ctx)


def _measure(name, form, label, key, units, section="") -> Field:
    """A measurement of ``participants``, validated against the range enrolment accepts (RANGES[key])."""
    lo, hi = RANGES.get(key, (None, None))
    return Field(name, form, "text", label, note=units, validation="number", vmin=lo, vmax=hi, section=section,
                 annotation=f"skingrip: participants.{name}")


def _demographics(ctx) -> list[Field]:
    f = DEMOGRAPHICS
    return [
        Field(RECORD_ID, f, "text", "Participant pseudonym", note="P01, P02, ... (no names are stored)",
              annotation="skingrip: participants.participant"),
        _measure("age_years", f, "Age", "age_years", "years"),
        Field("sex", f, "radio", "Sex", choices=_coded((s, s) for s in SEXES), annotation="skingrip: participants.sex"),
        _measure("weight_kg", f, "Body weight", "weight_kg", "kg"),
        _measure("height_cm", f, "Body height", "height_cm", "cm"),
        Field("enrolled_date", f, "text", "Date of enrolment", note="YYYY-MM-DD (UTC)", validation="date_ymd", identifier=True,
              annotation="skingrip: participants.enrolled_at"),
    ]


def _limbs(protocol, ctx) -> list[Field]:
    out = []
    for limb in ctx.limbs:
        spec = protocol.limbs[limb]
        out.append(_measure(f"{limb}_length_cm", LIMBS, f"{spec.label}: length, {spec.start} to {spec.end}",
                            f"{limb}_length_cm", "cm", section=f"{spec.label} ({spec.start} to {spec.end})"))
        for i in range(1, ctx.sections + 1):
            out.append(_measure(f"{limb}_diameter_{i}_cm", LIMBS, f"{spec.label}: diameter of section {i} of {ctx.sections}"
                                f"{f' (at the {spec.start})' if i == 1 else ''}", "diameter_cm", "cm"))
        out += _reference_fields(limb, spec.label, ctx)
    return out


def _reference_fields(limb: str, label: str, ctx) -> list[Field]:
    """The reference photos of the bare limb (images.csv, when = reference): which views have one,
    each file's sha256 (the image itself is in the csv export: a CSV import carries no files) and
    the date of the newest."""
    views = _coded((v, f"{v} camera") for v in ctx.views)
    return [
        Field(f"{limb}_reference_views", LIMBS, "checkbox", f"{label}: camera views photographed bare (the reference for the "
              "automatic cream masks)", choices=views, annotation="skingrip: images (when = reference)"),
        Field(f"{limb}_reference_sha256", LIMBS, "notes", f"{label}: the reference images' files",
              note="one line per view: view, sha256 of the image file in the skingrip export's images.csv",
              annotation="skingrip: images.sha256 (when = reference)"),
        Field(f"{limb}_reference_date", LIMBS, "text", f"{label}: date of the newest reference image", note="YYYY-MM-DD (UTC)",
              validation="date_ymd", identifier=True, annotation="skingrip: images.captured_at (when = reference)"),
    ]


def item_fields(ctx) -> dict[str, str]:
    """The field of each Likert item, ``likert_<key>`` made a name REDCap takes whatever the
    protocol's key: no run of underscores (three in a row mark a checkbox's columns, an error),
    none at the end (an error), not ending in ``_complete`` (a form's status field), unique."""
    names: dict[str, str] = {}
    for key, _, _ in ctx.items:
        base = re.sub(r"_{2,}", "_", f"likert_{key}").rstrip("_")
        if base.endswith("_complete"):
            base += "_item"
        name, n = base, 2
        while name in names.values():
            name, n = f"{base}_{n}", n + 1
        names[key] = name
    return names


def _trial(protocol, ctx) -> list[Field]:
    f = TRIAL
    slots = len(protocol.effectors) * len(protocol.limbs) * protocol.repetitions
    effectors = _coded((k, e.label) for k, e in ctx.effectors.items())
    items = _coded((key, label) for key, label, _ in ctx.items)
    scale = _coded((i, label) for i, label in ctx.likert_levels.items())
    out = [
        Field("trial_slot", f, "text", "Slot: position of the trial in the participant's planned order", validation="integer",
              vmin=1, vmax=slots, required=True, annotation="skingrip: trials.slot"),
        Field("trial_attempt", f, "text", "Attempt of the slot this instance records (the counted one)", validation="integer",
              vmin=1, annotation="skingrip: trials.attempt (trials.counted)"),
        Field("trial_effector", f, "radio", "End effector", choices=effectors, annotation="skingrip: trials.effector"),
        Field("trial_limb", f, "radio", "Limb bathed", choices=_coded((k, protocol.limbs[k].label) for k in ctx.limbs),
              annotation="skingrip: trials.limb"),
        Field("trial_repetition", f, "text", "Repetition of this effector and limb", validation="integer", vmin=1,
              vmax=protocol.repetitions, annotation="skingrip: trials.repetition"),
        Field("trial_trajectories", f, "text", "Planned trajectories", note="space separated, e.g. 1 2",
              annotation="skingrip: trials.trajectories"),
        Field("trial_rig", f, "radio", "Rig the trial ran on", choices=_coded((n, n) for n in RIGS), annotation="skingrip: trials.rig"),
        Field("trial_rehearsal", f, "yesno",
              "Rehearsal data (sim or emulated rig, or hardware with emulated devices: the emulated bench), never study data",
              annotation="skingrip: trials.rehearsal"),
    ]
    names = item_fields(ctx)
    for n, (key, label, text) in enumerate(ctx.items):
        out.append(Field(names[key], f, "radio", text, choices=scale, note=label, matrix="trial_likert",
                         section="After the trial: how much do you agree?" if n == 0 else "",
                         annotation=f"skingrip: likert.response (item {key})"))
    out.append(Field("skipped_items", f, "checkbox", "Items the participant skipped", choices=items,
                     annotation="skingrip: likert.skipped"))
    for n, v in enumerate(ctx.views):
        out.append(Field(f"cleaning_{v}", f, "text", f"Cleaning, {v} camera view", note="% of the cream removed, (A_b - A_a) / A_b * 100",
                         validation="number", vmax=100, section="Cleaning scores" if n == 0 else "",
                         annotation=f"skingrip: trials.cleaning_{v}"))
        out.append(Field(f"cleaning_{v}_src", f, "dropdown", f"Source of the {v} view's score",
                         choices=_coded((s, f"{s}: {SOURCE_LEVELS[s]}") for s in PREFERRED_SOURCE_ORDER),
                         annotation=f"skingrip: trials.cleaning_{v}_source"))
    return out


def _preference(protocol, ctx) -> list[Field]:
    f = PREFERENCE
    return [
        Field("preferred", f, "radio", protocol.preference.question, choices=_coded((k, e.label) for k, e in ctx.effectors.items()),
              annotation="skingrip: preferences.preferred"),
        Field("preference_reasons", f, "checkbox", "Because (all that apply)", choices=_coded(ctx.reasons),
              annotation="skingrip: preferences.reason_*"),
        Field("preference_text", f, "notes", "The participant's own reason", annotation="skingrip: preferences.free_text"),
        Field("preference_date", f, "text", "Date answered", note="YYYY-MM-DD (UTC)", validation="date_ymd", identifier=True,
              annotation="skingrip: preferences.answered_at"),
    ]


# ---------------------------------------------------------------- the records (pure)


def build_project(protocol, ctx: T.ExportContext, data: dict[str, list[dict]]) -> RedcapProject:
    """The dictionary and the flat records from the export tables ``data`` (participants,
    trials, likert, preferences, images): one row per participant, then one per counted trial."""
    fields = build_dictionary(protocol, ctx)
    references = _references(data.get("images", []))
    columns = [RECORD_ID, *REPEAT_COLUMNS] + [c for f in fields[1:] for c in f.columns()]
    prefs = {r["participant"]: r for r in data["preferences"]}
    answers: dict[tuple, dict] = {}
    for r in data["likert"]:
        if r["counted"]:
            answers.setdefault((r["participant"], r["slot"], r["attempt"]), {})[r["item"]] = r
    trials: dict[str, list[dict]] = {}
    for t in data["trials"]:
        if t["counted"]:
            trials.setdefault(t["participant"], []).append(t)
    records = []
    for p in data["participants"]:
        pid = p["participant"]
        values = {f"{limb}_reference_views": set() for limb in ctx.limbs} | _participant_values(p, prefs.get(pid), ctx)
        values |= references.get(pid, {})
        records.append(_row(fields, pid, "", "", values))
        for instance, t in enumerate(sorted(trials.get(pid, []), key=lambda t: t["slot"]), 1):
            values = _trial_values(t, answers.get((pid, t["slot"], t["attempt"]), {}), ctx)
            records.append(_row(fields, pid, TRIAL, str(instance), values))
    return RedcapProject(fields, columns, records)


def _row(fields: list[Field], pid: str, instrument: str, instance: str, values: dict) -> list[str]:
    row = [pid, instrument, instance]
    for f in fields[1:]:
        row += f.cells(values.get(f.name))
    return row


def _participant_values(p: dict, pref: dict | None, ctx) -> dict:
    values = {k: p.get(k) for k in ("age_years", "sex", "weight_kg", "height_cm")}
    values["enrolled_date"] = p.get("enrolled_at")
    for limb in ctx.limbs:
        values[f"{limb}_length_cm"] = p.get(f"{limb}_length_cm")
        for i in range(1, ctx.sections + 1):
            values[f"{limb}_diameter_{i}_cm"] = p.get(f"{limb}_diameter_{i}_cm")
    if pref:
        values["preferred"] = pref["preferred"]
        values["preference_reasons"] = {key for key, _ in ctx.reasons if pref.get(f"reason_{key}")}
        values["preference_text"] = pref["free_text"]
        values["preference_date"] = pref["answered_at"]
    return values


def _references(images: list[dict]) -> dict[str, dict]:
    """Per participant, the reference fields' values: of each limb and view the newest current reference."""
    newest: dict[tuple, dict] = {}
    for r in images:
        if r["when"] == "reference" and r["current"]:
            key = (r["participant"], r["limb"], r["view"])
            if key not in newest or r["captured_at"] > newest[key]["captured_at"]:
                newest[key] = r
    by_limb: dict[tuple, list[dict]] = {}
    for (pid, limb, _), r in newest.items():  # in the images' view order
        by_limb.setdefault((pid, limb), []).append(r)
    out: dict[str, dict] = {}
    for (pid, limb), rows in by_limb.items():
        out.setdefault(pid, {}).update({
            f"{limb}_reference_views": {r["view"] for r in rows},
            f"{limb}_reference_sha256": "\n".join(f"{r['view']} {r['sha256']}" for r in rows),
            f"{limb}_reference_date": max(r["captured_at"] for r in rows)})
    return out


def _trial_values(t: dict, answers: dict, ctx) -> dict:
    values = {f"trial_{k}": t[k] for k in ("slot", "attempt", "effector", "limb", "repetition", "trajectories", "rig", "rehearsal")}
    for key, name in item_fields(ctx).items():
        a = answers.get(key)
        values[name] = a["response"] if a and not a["skipped"] else None
    values["skipped_items"] = {key for key, a in answers.items() if a["skipped"]} if answers else None
    for v in ctx.views:
        values[f"cleaning_{v}"] = t.get(f"cleaning_{v}")
        values[f"cleaning_{v}_src"] = t.get(f"cleaning_{v}_source")
    return values


# ---------------------------------------------------------------- the files (shell)


@dataclass
class RedcapResult:
    out: Path
    fields: int
    participants: int
    instances: int
    files: list[str]
    replaced_previous: bool = False


def export_redcap(study, out) -> RedcapResult:
    """Write the REDCap files of ``study`` into ``out`` (new, empty, or an earlier REDCap export of
    this study), written aside and renamed at the end like every export."""
    result, replaced = write_atomically(study, out, lambda tmp: _write(study, tmp), DESCRIPTION_FILE)
    result.out, result.replaced_previous = Path(out), replaced
    return result


def _write(study, root: Path) -> RedcapResult:
    ctx = T.context_for(study)
    wanted = ("participants", "trials", "likert", "preferences", "images")
    with snapshot(study) as conn:
        data = {name: build(conn, ctx)[2] for name, build in T.TABLES if name in wanted}  # trials before likert
    project = build_project(study.protocol, ctx, data)
    _write_csv(root / "data_dictionary.csv", list(DICTIONARY_COLUMNS), [f.row() for f in project.fields])
    _write_csv(root / "records.csv", project.columns, project.records)
    _write_csv(root / "repeating_instruments.csv", ["form_name", "custom_form_label"], [[k, v] for k, v in project.repeating.items()])
    (root / "README.txt").write_text(readme(ctx.protocol_name, project), encoding="utf-8")
    write_json(root / DESCRIPTION_FILE, {
        "GeneratedBy": [{"Name": "skingrip", "Version": __version__, "Description": "skingrip export --format redcap"}],
        "Study": study_identity(study), "Format": "redcap", "ExportedAt": now(), "Files": list(FILES),
        "Fields": len(project.fields), "Records": project.participants, "RepeatingInstances": {TRIAL: project.instances},
    })
    return RedcapResult(root, len(project.fields), project.participants, project.instances, list(FILES))


def _write_csv(path: Path, header: list[str], rows: list[list[str]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def readme(name: str, project: RedcapProject) -> str:
    forms = list(dict.fromkeys(f.form for f in project.fields))
    return f"""REDCap import of: {name}
Written by skingrip {__version__} (skingrip export --format redcap).

Files
  data_dictionary.csv        {len(project.fields)} fields in {len(forms)} instruments: {', '.join(forms)}
  records.csv                {project.participants} records (one per participant, record_id = pseudonym) and
                             {project.instances} instances of the repeating instrument {TRIAL} (one per counted trial)
  repeating_instruments.csv  the repeating instrument and its label (form_name,custom_form_label)

How to import, in a new REDCap project (classic, not longitudinal):
  1. Project Setup > "Upload Data Dictionary" (or Designer > Data Dictionary): upload data_dictionary.csv
     and commit the changes.
  2. Project Setup > "Repeating instruments and events" > Enable: tick "{TRIAL}" and give it the
     custom label "{REPEATING[TRIAL]}" (or import repeating_instruments.csv through the API method
     "Import Repeating Instruments and Events", content=repeatingFormsEvents, format=csv).
  3. Applications > Data Import Tool: upload records.csv (CSV, records in rows, comma delimited,
     dates as Y-M-D), check the preview, then "Import Data".

Values are raw codes (the dictionary's choices give their labels); a checkbox has one column
per choice (field___code, 1 = ticked, 0 = not); yes/no fields are 1/0; blank cells leave a value as
it is. The form status columns (<form>_complete) are not included: set them in REDCap.
Only the attempt of each slot that counts (trials.counted of the skingrip export) is included;
every attempt, the samples and the audit record stay in the study and its csv export.
"""
