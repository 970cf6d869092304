"""Interactive prompts for the operator; each re-asks until the answer is valid."""

from __future__ import annotations

import typer

from skingrip_cli.errors import UsageError


def say(text: str, err: bool = False) -> None:
    """``typer.echo`` of ``text`` wrapped at word boundaries to the terminal's width (:func:`fit`)."""
    import sys

    typer.echo(fit(text, sys.stderr if err else sys.stdout), err=err)


def fit(text: str, stream=None) -> str:
    """``text`` wrapped at word boundaries to the terminal's width (when ``stream``, default
    stdout, is a terminal), so that the terminal never breaks a word in two; otherwise as it is."""
    import os
    import shutil
    import sys
    import textwrap

    stream = stream or sys.stdout
    if not stream.isatty():
        return text
    try:  # the terminal's own width (not $COLUMNS, which a parent process may have left behind)
        width = os.get_terminal_size(stream.fileno()).columns - 1  # the cursor's column after a prompt
    except (OSError, ValueError):
        width = shutil.get_terminal_size((0, 0)).columns - 1
    if width < 20 or len(text) <= width:
        return text
    return "\n".join(textwrap.fill(line, width, break_long_words=False, break_on_hyphens=False) for line in text.split("\n"))


def ask_valid(text: str, check, *, optional: bool = False):
    """Prompt until ``check(answer)`` accepts; an empty answer skips an optional value."""
    while True:
        answer = typer.prompt(fit(text + (" (Enter to skip)" if optional else "") + ":")[:-1], default="" if optional else None,
                              show_default=False)
        if optional and not str(answer).strip():
            return None
        try:
            return check(answer)
        except UsageError as exc:
            typer.echo(f"  {exc}; try again")


def enrollment(study, given: dict, limbs_given: dict, ask: bool):
    """Validate the given values, asking for missing ones when ``ask``. Returns (demographics, limbs)."""
    from skingrip_cli.study import participants as P  # numpy and the store: not at import (--help)

    demographics = P.validate_demographics(**given)  # refuses bad given values before any prompt
    limbs = []
    lengths, diameters_given = {}, {}  # one half of a limb given: keep it, ask only for the other
    for limb, (length, diameters) in limbs_given.items():
        if limb not in study.protocol.limbs:
            continue
        if (length is None) != (diameters is None) and not ask:
            raise UsageError(f"give both --{limb}-length and --{limb}-diameters, or neither")
        if length is not None and diameters is not None:
            limbs.append(P.validate_limb(study, limb, length, diameters))
        elif length is not None:
            lengths[limb] = P.check_number(f"{limb}_length_cm", length, "cm")
        elif diameters is not None:
            diameters_given[limb] = P.parse_diameters(diameters, limb, study.protocol.measurements.sections)
    if not ask:
        return demographics, limbs
    fields = {
        "age_years": ("Age (years)", lambda a: P.validate_demographics(age=a)["age_years"]),
        "sex": ("Sex (female/male/other/undisclosed)", lambda a: P.validate_demographics(sex=a)["sex"]),
        "weight_kg": ("Weight (kg)", lambda a: P.validate_demographics(weight=a)["weight_kg"]),
        "height_cm": ("Height (cm)", lambda a: P.validate_demographics(height=a)["height_cm"]),
    }
    for key, (text, check) in fields.items():
        if demographics[key] is None:
            demographics[key] = ask_valid(text, check, optional=True)
    have = {m.limb for m in limbs}
    n = study.protocol.measurements.sections
    for limb, spec in study.protocol.limbs.items():
        if limb in have:
            continue
        length = lengths.get(limb)
        if length is None:
            length = ask_valid(
                f"{spec.label} length, {spec.start} to {spec.end} (cm)",
                lambda a, limb=limb: P.check_number(f"{limb}_length_cm", a, "cm"),
                optional=limb not in diameters_given,
            )
        if length is None:
            continue
        diameters = diameters_given.get(limb) or ask_valid(
            f"{spec.label}: {n} section diameters, {spec.start} to {spec.end} (cm, commas or spaces)",
            lambda a, limb=limb: P.parse_diameters(a, limb, n),
        )
        limbs.append(P.LimbMeasurement(limb, length, diameters))
    return demographics, limbs


def consent(study, date, form, ask: bool):
    """The participant's consent (a ``participants.Consent``) from --consent-date/--consent-form, else
    asked when ``ask`` (Enter: not given yet). None when not recorded."""
    from skingrip_cli.study.participants import check_consent

    if date is not None:
        return check_consent(study, date, form)
    if form is not None:
        raise UsageError("--consent-form needs --consent-date")
    if not ask:
        return None
    version = study.protocol.consent.form_version
    return ask_valid("Consent date, YYYY-MM-DD" + (f" (form {version})" if version else ""),
                     lambda a: check_consent(study, a.strip()), optional=True)


def review_enrollment(pid: str, demographics: dict, limbs: list, consent=None) -> bool:
    """Show what is about to be stored and ask y or n (only y saves)."""
    import typer

    shown = {"age_years": "age {} years", "sex": "sex {}", "weight_kg": "weight {} kg", "height_cm": "height {} cm"}
    typer.echo(f"About to enroll {pid}:")
    typer.echo("  " + (", ".join(fmt.format(f"{demographics[k]:g}" if isinstance(demographics[k], float) else demographics[k])
                                 for k, fmt in shown.items() if demographics.get(k) is not None) or "no demographics"))
    for m in limbs:
        typer.echo(f"  {m.limb}: length {m.length_cm:g} cm, diameters " + ", ".join(f"{d:g}" for d in m.diameters_cm) + " cm")
    typer.echo(
        f"  consent given {consent.date}" + (f", form {consent.form}" if consent.form else "") if consent else "  no consent recorded"
    )
    return yes_no(f"Save {pid}?", yes="save", no="save nothing")


def choose(question: str, keys: dict[str, str], *, input=None, output=None) -> str:
    """One of ``keys`` (letter -> meaning), typed and Enter; nothing else counts as an answer
    (Enter alone neither). The end of input answers with the last key (stop, no, quit)."""
    import builtins

    import typer

    read = input or builtins.input  # looked up at call time (tests replace builtins.input)
    output = output or typer.echo
    shown = ", ".join(f"{k} = {v}" for k, v in keys.items())
    prompt = fit(f"{question} [{shown}]") + " "
    while True:
        try:
            a = read(prompt).strip().lower()
        except EOFError:
            return list(keys)[-1]
        if a in keys:
            return a
        *rest, last = keys
        output("  type " + (", ".join(rest) + " or " if rest else "") + last + ", then Enter")


def yes_no(question: str, *, yes: str = "yes", no: str = "no", input=None, output=None) -> bool:
    """A confirmation: only y or n (and Enter) answer it."""
    return choose(question, {"y": yes, "n": no}, input=input, output=output) == "y"
