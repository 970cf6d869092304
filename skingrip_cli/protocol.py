"""The study protocol (a YAML file): who, what, in which order, and what to ask.

A protocol is frozen into ``study.yaml`` when a study is created.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from skingrip_cli import effectors, yamlfile
from skingrip_cli.yamlfile import FieldError

LIMBS = ("arm", "leg")
VIEWS = ("top", "side", "bottom")

Text = Annotated[str, Field(min_length=1, max_length=500)]
Key = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]{0,31}$")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Participants(_Strict):
    count: Annotated[int, Field(ge=1, le=999)]
    id_format: Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]*\{n(:0[1-4]d)?\}$", max_length=24)] = "P{n:02d}"
    """Pseudonymous IDs: ``P{n:02d}`` gives P01, P02, ... Letters, digits, _ and - only."""

    def ids(self) -> list[str]:
        return [self.id_format.format(n=n) for n in range(1, self.count + 1)]


class Effector(_Strict):
    label: Text
    profile: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]*$")]
    trajectories: Annotated[list[Annotated[int, Field(ge=1)]], Field(min_length=1)]


class Limb(_Strict):
    label: Text
    start: Text  # where trajectory #1 starts (wrist, ankle)
    end: Text  # where trajectory #1 ends (shoulder, knee)


class Trajectory(_Strict):
    beta_deg: Annotated[float, Field(ge=-90, le=90)]
    """β: rotation of the tool around the limb before this trajectory."""
    direction: Literal["start_to_end", "end_to_start"]


class Motion(_Strict):
    translation_speed_m_s: Annotated[float, Field(gt=0, le=0.1)]
    """Base translation speed along the limb (paper: 4 cm/s; stretch_body caps translate_by at 0.1 m/s)."""


class Measurements(_Strict):
    length: bool = True
    sections: Annotated[int, Field(ge=1, le=10)] = 5
    """Number of equally spaced sections whose diameters are measured."""


class Cream(_Strict):
    sections: Annotated[list[Annotated[int, Field(ge=1)]], Field(min_length=1)]
    """1-based sections of the limb (of ``measurements.sections``) that get a ring of shaving cream."""


class LikertItem(_Strict):
    key: Key
    label: Text
    text: Text


class LikertScale(_Strict):
    points: Annotated[int, Field(ge=2, le=11)]
    labels: list[Text]

    @model_validator(mode="after")
    def _labels_match_points(self):
        if len(self.labels) != self.points:
            raise FieldError(("labels",), f"labels has {len(self.labels)} entries but the scale has {self.points} points")
        return self


class Likert(_Strict):
    scale: LikertScale
    items: Annotated[list[LikertItem], Field(min_length=1)]

    @field_validator("items")
    @classmethod
    def _unique_items(cls, items):
        keys = [i.key for i in items]
        if len(set(keys)) != len(keys):
            raise ValueError("item keys must be unique")
        return items


class Reason(_Strict):
    key: Key
    text: Text


class Preference(_Strict):
    question: Text
    reasons: Annotated[list[Reason], Field(min_length=1)]
    free_text: bool = True

    @field_validator("reasons")
    @classmethod
    def _unique_reasons(cls, reasons):
        keys = [r.key for r in reasons]
        if len(set(keys)) != len(keys):
            raise ValueError("reason keys must be unique")
        return reasons


class Consent(_Strict):
    """Informed consent: whether trials need it recorded first, and the form's version."""

    required: bool = False
    """true: run-trial, calibrate and session refuse a participant without recorded consent."""
    form_version: Annotated[str, Field(min_length=1, max_length=40)] | None = None
    """The consent form's version (e.g. "v2.1"); recorded with each participant's consent."""


class Randomization(_Strict):
    seed: Annotated[int, Field(ge=0, lt=2**63)] | None = None
    """Default study seed; ``--seed`` overrides it. Without either, ``study init`` draws one and records it."""
    effector_order: Literal["counterbalanced", "fixed"] = "counterbalanced"
    """counterbalanced: balanced Latin-square rows dealt in permuted blocks across participants."""
    limb_order: Literal["fixed", "random"] = "fixed"
    """fixed: the protocol's limb order in every block; random: shuffled per block per participant."""
    repetition_layout: Literal["blocked", "alternating"] = "blocked"
    """blocked: arm, arm, leg, leg; alternating: arm, leg, arm, leg."""


class Disk(_Strict):
    margin_mb: Annotated[int, Field(ge=0, le=1_000_000)] = 20
    """MB kept free on the study's disk beyond the participant's remaining trials: a trial or
    session is refused before anything moves when they and this margin would not fit
    (:mod:`skingrip_cli.study.space`)."""


class Protocol(_Strict):
    name: Text
    version: Annotated[int, Field(ge=1)] = 1
    participants: Participants
    effectors: Annotated[dict[str, Effector], Field(min_length=1)]
    limbs: Annotated[dict[str, Limb], Field(min_length=1)]
    repetitions: Annotated[int, Field(ge=1, le=10)]
    trajectories: Annotated[dict[int, Trajectory], Field(min_length=1)]
    motion: Motion
    measurements: Measurements = Measurements()
    cream: Cream
    likert: Likert
    preference: Preference
    randomization: Randomization = Randomization()
    calibration: Literal["per_effector", "per_effector_and_limb"] = "per_effector"
    """per_effector (the paper): one calibration per participant and effector, taken on the first
    limb, used for both limbs unless the operator calibrates on a limb too; per_effector_and_limb:
    every limb's trials need a calibration taken on that limb."""

    @property
    def calibrates_per_limb(self) -> bool:
        """Each limb needs a calibration taken on it (``calibration: per_effector_and_limb``)."""
        return self.calibration == "per_effector_and_limb"
    consent: Consent = Consent()
    disk: Disk = Disk()

    @field_validator("effectors")
    @classmethod
    def _known_effectors(cls, listed):
        known = effectors.names()
        for name in listed:
            if name not in known:
                raise ValueError(f"unknown effector {name!r} (known: {', '.join(known)})")
        return listed

    @field_validator("limbs")
    @classmethod
    def _known_limbs(cls, limbs):
        for name in limbs:
            if name not in LIMBS:
                raise ValueError(f"unknown limb {name!r} (known: {', '.join(LIMBS)})")
        return limbs

    @model_validator(mode="after")
    def _references(self):
        for name, eff in self.effectors.items():
            for i, n in enumerate(eff.trajectories):
                if n not in self.trajectories:
                    raise FieldError(("effectors", name, "trajectories", i), f"trajectory {n} is not defined under trajectories")
        for i, s in enumerate(self.cream.sections):
            if s > self.measurements.sections:
                raise FieldError(("cream", "sections", i), f"section {s} is beyond measurements.sections ({self.measurements.sections})")
        return self


class LoadedProtocol(BaseModel):
    """A validated protocol with where it came from and the sha256 of its exact text."""

    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)
    protocol: Protocol
    path: str
    text: str
    sha256: str


def load_protocol(path: str | Path) -> LoadedProtocol:
    protocol, text = _validated(yamlfile.read(path), Path(path), path)
    return LoadedProtocol(protocol=protocol, path=str(path), text=text, sha256=sha256_text(text))


def parse_protocol_text(text: str, source: str = "study.yaml") -> Protocol:
    """Validate protocol text (as frozen into a study)."""
    return _validated(text.encode("utf-8"), source, source)[0]


_VALIDATED: dict[bytes, tuple[Protocol, str]] = {}
_VALIDATED_MAX = 16


def _validated(raw: bytes, source, named) -> tuple[Protocol, str]:
    """The protocol in ``raw`` (``source``, ``named``: where it came from, in messages) and its
    text. Kept per process for the same bytes, wherever they came from (a Protocol is frozen and
    does not depend on its file's name): a simulated participant loads the protocol, creates a
    study and opens it, the same text each time. An invalid one is not kept (its ConfigError,
    naming its own source, is raised every time)."""
    hit = _VALIDATED.get(raw)
    if hit is None:
        data, lines, text = yamlfile.parse(raw, source)
        hit = yamlfile.validate(Protocol, data, lines, named), text
        if len(_VALIDATED) >= _VALIDATED_MAX:
            del _VALIDATED[next(iter(_VALIDATED))]  # the oldest
        _VALIDATED[raw] = hit
    return hit


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


ID_SAFE = re.compile(r"\A[A-Za-z0-9_-]{1,32}\Z")  # \Z: "$" would let a trailing newline through
