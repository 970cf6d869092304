"""Asking the questionnaires interactively, through ``input``/``output`` callables.

``ask_likert`` is what ``skingrip questionnaire --slot N`` runs at a terminal, and what the
trial runner (``run-trial``, ``session``) calls after each trial::

    from skingrip_cli.cli.questionnaire_prompt import ask_likert, QuestionnaireStopped
    outcome = ask_likert(study, pid, slot)                  # the slot's latest attempt
    outcome = ask_likert(study, pid, slot, attempt, input=my_input, output=my_print)

Keys, as shown to the participant:
* a number from 1 to the scale's points answers the item; it is committed at once;
* ``s`` (or ``skip``) skips the item: stored as a skip (response NULL, skipped = 1);
* a bad answer (``9``, ``abc``, empty) is refused with a message and the item is asked again;
* Ctrl-C skips the item, exactly like ``s``, and moves on;
* Ctrl-C again at the very next item (no answer in between) stops the questionnaire: the items
  not reached stay unanswered (nothing is stored for them, so ``skingrip questionnaire`` can ask
  them later) and ``QuestionnaireStopped`` (an ``OperatorAbort``, exit 130) is raised, carrying
  what was recorded. End of input (Ctrl-D, a closed stdin) stops the same way.

A skip is a protocol deviation and needs its reason: after ``s`` the operator is asked for
it (Enter: "the participant chose not to answer"); a Ctrl-C skip records that reason at once.

Items that already have an answer or a skip for the attempt are not asked again: a skipped item
is offered as an amendment (its answer and the amendment's reason are asked); answers are
amended with ``skingrip questionnaire amend``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from skingrip_cli.cli.prompts import yes_no
from skingrip_cli.errors import OperatorAbort, UsageError
from skingrip_cli.study import questionnaire as Q

if TYPE_CHECKING:
    from skingrip_cli.study.amendments import Amendment


@dataclass
class LikertOutcome:
    participant: str
    slot: int
    attempt: int
    recorded: dict[str, int | None] = field(default_factory=dict)  # asked now: item -> response, None = skipped
    kept: list[str] = field(default_factory=list)  # not asked: already answered or skipped before
    not_reached: list[str] = field(default_factory=list)  # left unanswered when stopped
    amended: list = field(default_factory=list)  # amendments.Amendment: skipped items answered now
    stopped: bool = False


@dataclass
class PreferenceOutcome:
    participant: str
    answer: Q.PreferenceAnswer | None = None
    stopped: bool = False


class QuestionnaireStopped(OperatorAbort):
    """The operator stopped a questionnaire (Ctrl-C twice, or end of input). ``outcome`` says
    what was recorded before."""

    def __init__(self, message: str, outcome):
        super().__init__(message)
        self.outcome = outcome


def scale_lines(spec: Q.LikertSpec, per_line: int = 4) -> list[str]:
    cells = [f"{i} {label}" for i, label in enumerate(spec.labels, 1)]
    return ["  " + "   ".join(cells[k:k + per_line]) for k in range(0, len(cells), per_line)]


def ask_likert(
    study,
    pid: str,
    slot: int,
    attempt: int | None = None,
    *,
    input: Callable[[str], str] = input,
    output: Callable[[str], None] = print,
) -> LikertOutcome:
    """Ask the protocol's Likert items for (pid, slot, attempt) — the latest attempt by default —
    committing each answer or skip as it is given (see module doc for the keys)."""
    attempt = Q.resolve_attempt(study, pid, slot, attempt)
    spec = Q.likert_spec(study)
    row = Q.schedule_slot(study, pid, slot)
    stored = Q.likert_answers(study, pid, slot, attempt)
    outcome = LikertOutcome(pid, slot, attempt)
    todo = [i for i in spec.items if i.key not in stored]
    if not todo:
        outcome.kept = [i.key for i in spec.items]
        skipped = [i for i in spec.items if stored[i.key].skipped]
        if not skipped:
            output(f"{pid} slot {slot} attempt {attempt}: every item is already answered.")
            return outcome
        outcome.amended = _offer_amendments(study, pid, slot, attempt, skipped, input, output)
        return outcome
    outcome.kept = [i.key for i in spec.items if i not in todo]
    output(f"Questionnaire: {pid}, slot {slot} ({row['effector']}, {row['limb']}), attempt {attempt}.")
    output(f"Answer 1-{spec.points}; s skips an item; Ctrl-C skips it too, twice in a row stops.")
    interrupted_last = False
    for n, item in enumerate(todo, 1):
        output("")
        output(f"Item {n} of {len(todo)} — {item.label}")
        output(f'  "{item.text}"')
        for line in scale_lines(spec):
            output(line)
        while True:
            try:
                text = input(f"Answer (1-{spec.points}, s to skip): ")
            except KeyboardInterrupt:
                if interrupted_last:
                    return _stop(outcome, todo, n, "Ctrl-C twice", pid, slot)
                Q.record_skip(study, pid, slot, attempt, item.key, CTRL_C_SKIP_REASON)
                outcome.recorded[item.key] = None
                interrupted_last = True
                output("")
                output(f"  Ctrl-C: {item.label} recorded as skipped (Ctrl-C again now stops the questionnaire).")
                break
            except EOFError:
                return _stop(outcome, todo, n, "input ended", pid, slot)
            interrupted_last = False
            if Q.is_skip(text):
                try:
                    why = _ask_until(input, output, f"  Reason for skipping (a protocol deviation; Enter: {DEFAULT_SKIP_REASON}): ",
                                     lambda t: pseudonymous(t.strip(), input, output))
                except (EOFError, KeyboardInterrupt):
                    why = ""
                Q.record_skip(study, pid, slot, attempt, item.key, why or DEFAULT_SKIP_REASON)
                outcome.recorded[item.key] = None
                output(f"  {item.label}: skipped.")
                break
            try:
                value = Q.validate_response(spec, text)
            except UsageError as exc:
                why = str(exc) if text.strip() else "nothing was typed"
                output(f"  Not an answer: {why}; type a number from 1 to {spec.points}, or s to skip.")
                continue
            Q.record_answer(study, pid, slot, attempt, item.key, value)
            outcome.recorded[item.key] = value
            output(f"  {item.label}: {value} ({spec.label_of(value)}) recorded.")
            break
    return outcome


DEFAULT_SKIP_REASON = "the participant chose not to answer"
CTRL_C_SKIP_REASON = "the participant chose not to answer (skipped with Ctrl-C)"


def _offer_amendments(study, pid: str, slot: int, attempt: int, skipped, input, output) -> list:
    """Items skipped before: offer to answer each now, as an amendment with its reason."""
    from skingrip_cli.study.amendments import amend_likert

    spec = Q.likert_spec(study)
    names = ", ".join(i.label for i in skipped)
    output(f"{pid} slot {slot} attempt {attempt}: every item is answered except {names}, skipped before.")
    done: list[Amendment] = []
    try:
        if not yes_no(f"Answer {'it' if len(skipped) == 1 else 'them'} now, as an amendment?", input=input, output=output):
            output(f"  Left skipped; answer later with `skingrip questionnaire --participant {pid} --slot {slot}`.")
            return done
        for item in skipped:
            output(f'{item.label}: "{item.text}"')
            for line in scale_lines(spec):
                output(line)
            value = _ask_until(input, output, f"Answer (1-{spec.points}): ", lambda t, key=item.key: Q.validate_response(spec, t, key))
            why = _ask_until(input, output, "Reason for the amendment: ",
                             lambda t: pseudonymous(t.strip() or _no("the reason is needed"), input, output))
            done.append(amend_likert(study, pid, slot, attempt, item.key, value, why))
            output(f"  {item.label}: {value} ({spec.label_of(value)}) recorded as an amendment.")
    except (EOFError, KeyboardInterrupt):
        output("  Stopped; what was amended is saved.")
    return done


def pseudonymous(text: str, input, output) -> str:
    """Free text typed at the terminal: if it looks like it identifies a person (a name, an
    e-mail address, a phone number), a warning and y to keep it; otherwise it is asked again."""
    from skingrip_cli.study.pseudonymity import identifying_hints

    hints = identifying_hints(text)
    if hints and not yes_no(f"  warning: this looks like it identifies a person ({', '.join(hints)}); participants are "
                            "pseudonyms only. Store it anyway?", input=input, output=output):
        raise UsageError("not stored; type it again without identifying details")
    return text


def _no(message: str):
    raise UsageError(message)


def _ask_until(input, output, prompt: str, check):
    while True:
        try:
            return check(input(prompt))
        except UsageError as exc:
            output(f"  {exc}; try again.")


def _stop(outcome: LikertOutcome, todo, n: int, why: str, pid: str, slot: int):
    outcome.stopped = True
    outcome.not_reached = [i.key for i in todo[n - 1:] if i.key not in outcome.recorded]
    raise QuestionnaireStopped(
        f"questionnaire stopped ({why}); answers given so far are saved; "
        f"not answered: {', '.join(outcome.not_reached) or 'none'}. "
        f"Finish with `skingrip questionnaire --participant {pid} --slot {slot}`",
        outcome,
    )


def ask_preference(
    study,
    pid: str,
    *,
    input: Callable[[str], str] = input,
    output: Callable[[str], None] = print,
) -> PreferenceOutcome:
    """Ask the final preference questionnaire: preferred effector (number or key; s = none named),
    reasons (numbers or keys, comma separated; Enter for none), the free-text reason. Bad answers
    are asked again. Stored in one go at the end; Ctrl-C or end of input stops with nothing stored."""
    from skingrip_cli.study.participants import require_participant

    require_participant(study, pid)
    if Q.preference(study, pid) is not None:
        raise Q.preference_answered(pid)
    spec = Q.preference_spec(study)
    outcome = PreferenceOutcome(pid)

    def ask(prompt, check):
        while True:
            try:
                text = input(prompt)
            except (KeyboardInterrupt, EOFError):
                outcome.stopped = True
                raise QuestionnaireStopped(
                    f"preference questionnaire stopped; nothing was stored. Ask it again with "
                    f"`skingrip questionnaire --participant {pid} --final`", outcome) from None
            try:
                return check(text)
            except UsageError as exc:
                output(f"  {exc}; try again.")

    output(f"Final questionnaire for {pid}: {spec.question}")
    for n, (key, label) in enumerate(spec.effectors, 1):
        output(f"  {n} {key} — {label}")
    preferred = ask("Preferred end effector (number or name, s if none): ",
                    lambda t: None if Q.is_skip(t) else Q.parse_preferred(spec, t))
    output("Reasons (choose any):")
    for n, (key, text) in enumerate(spec.reasons, 1):
        output(f"  {n} {text} ({key})")
    reasons = ask("Reasons (numbers or keys, comma separated; Enter for none): ", lambda t: Q.parse_reasons(spec, t))
    free = None
    if spec.free_text:
        free = ask("Own reason (Enter for none): ", lambda t: Q.check_free_text(spec, pseudonymous(t, input, output)))
    outcome.answer = Q.record_preference(study, pid, preferred, reasons, free, skipped=preferred is None)
    return outcome
