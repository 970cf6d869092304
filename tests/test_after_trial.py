"""What follows a trial is one flow for ``run-trial`` and ``session`` (``cli.trial.after_trial``):
the same steps in the same order on both screens, and the same rule for an operator's stop."""

from __future__ import annotations

from dataclasses import replace

import pytest

from skingrip_cli.cli import trial as cli_trial
from skingrip_cli.safety.faults import parse_specs
from skingrip_cli.usecases.trial import TrialResult

STOPPED = TrialResult(participant="P01", slot=2, attempt=1, attempt_id=7, effector="skingrip", limb="arm", status="aborted",
                      reason="operator abort (q)", ticks=40, duration_s=4.0, wall_s=4.0, by_operator=True,
                      safe_stop={"robot_stop": "ok", "open_fingers": "ok", "back_away": "ok"})


def _record(monkeypatch) -> list[str]:
    steps: list[str] = []
    monkeypatch.setattr(cli_trial, "offer_back_away", lambda study, result: steps.append("back-away offer"))
    monkeypatch.setattr(cli_trial, "offer_recalibration", lambda study, result, ask: steps.append("recalibration offer"))
    import skingrip_cli.cli.capture as capture

    monkeypatch.setattr(capture, "take_images", lambda study, pid, slot, phase, ask, **kw: steps.append(f"{phase} images"))
    return steps


def test_after_a_stop_the_back_away_then_the_images_then_the_recalibration(monkeypatch):
    steps = _record(monkeypatch)
    cli_trial.after_trial(None, STOPPED, ask=True)
    assert steps == ["back-away offer", "after images", "recalibration offer"]


def test_a_stop_before_the_first_tick_takes_no_after_images(monkeypatch):
    steps = _record(monkeypatch)
    cli_trial.after_trial(None, replace(STOPPED, ticks=0), ask=True)
    assert steps == ["back-away offer", "recalibration offer"]


def test_a_completed_trial_takes_its_after_images_and_offers_nothing(monkeypatch):
    steps = _record(monkeypatch)
    cli_trial.after_trial(None, replace(STOPPED, status="completed", reason=None, by_operator=False), ask=True)
    assert steps == ["after images"]
    steps.clear()
    cli_trial.after_trial(None, replace(STOPPED, status="completed", reason=None, by_operator=False), ask=True, images=False)
    assert steps == []


@pytest.mark.parametrize("screen", ["run-trial", "session"])
def test_both_screens_end_a_stopped_trial_through_the_one_flow(calibrated_pilot, monkeypatch, cli, screen):
    """An operator's stop (the drill of the q key) on each screen goes through ``after_trial``
    with the stopped trial's result."""
    seen = []
    real = cli_trial.after_trial

    def after(study, result, **kw):
        seen.append(result)
        real(study, result, **kw)

    monkeypatch.setattr(cli_trial, "after_trial", after)
    if screen == "run-trial":
        r = cli("--study", calibrated_pilot, "run-trial", "--participant", "P01", "--fast", "--no-questionnaire",
                "--inject", "operator-abort@0.5")
        assert r.code == 130, r.output
    else:
        # the session's trial with the same drill: watched_trial runs it as run-trial does
        real_watch = cli_trial.watched_trial

        def watched(*a, **kw):
            return real_watch(*a, **{**kw, "faults": parse_specs(["operator-abort@0.5"])})

        monkeypatch.setattr(cli_trial, "watched_trial", watched)
        r = cli("--study", calibrated_pilot, "session", "--participant", "P01", "--auto")
        assert r.code == 1, r.output  # --auto offers no slot again: three stopped attempts end the session
    assert seen and all(r.status == "aborted" and r.by_operator for r in seen), seen
    assert seen[0].reason.startswith("operator abort")
