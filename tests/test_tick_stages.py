"""The runner traces a tick's stages in order (``run_trial``'s trace hook; the benchmarks'
per-stage profile, ``benchmarks/run.py``)."""

from __future__ import annotations


def test_a_real_time_trial_traces_its_stages_in_order(tmp_path):
    from safety_support import FIRST, make_study, slot_of
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.trial import TICK_STAGES, run_trial

    root = make_study(tmp_path / "s")
    slot = slot_of(root, "skingrip")
    study = open_study(root)
    events: list[str] = []

    def trace(event, data):
        events.append(event)

    def observer(snap):
        if snap.tick >= 5:
            raise OperatorAbort("enough")

    try:
        run_trial(study, FIRST["skingrip"], slot, realtime=True, observer=observer, trace=trace)
    finally:
        study.close()
    ticks = [i for i, e in enumerate(events) if e == "tick"]
    assert len(ticks) >= 5
    for k, i in enumerate(ticks[:-1]):  # a SkinGrip tick goes through every stage, in order
        assert events[i + 1:ticks[k + 1]] == list(TICK_STAGES), (k, events[i + 1:ticks[k + 1]])
    # the tick the observer stopped: traced up to the store, then the view never ended
    assert events[ticks[-1] + 1:] == list(TICK_STAGES[:TICK_STAGES.index("view")])
