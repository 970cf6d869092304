"""Shared by the calibration tests: a study with one simulated participant, an operator who
drives the calibration in process (fast, no terminal), and one who types at a real
pseudo-terminal (pexpect)."""

from __future__ import annotations

import os
import sys

from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.sim.population import simulated_participant
from skingrip_cli.study import participants as P
from skingrip_cli.study.study import init_study
from skingrip_cli.usecases.calibration import start_operator_calibration
from terminal import Terminal

RIGS = ["sim", "emulated"]


def reach_m(rig: str) -> float:
    """How close a rig's tool comes to a target: the sim exactly, the emulated Stretch's steppers
    within their settling distance (as real steppers, they stop near a target, not on it)."""
    from skingrip_cli.emulators.stretch_standin import SETTLE_M

    return SETTLE_M + 1e-6 if rig == "emulated" else 1e-6
PID = "P01"
DOWN, UP, LEFT, RIGHT, PGUP = "\x1b[B", "\x1b[A", "\x1b[D", "\x1b[C", "\x1b[5~"


def make_study(tmp_path, rig: str, seed: int = 5, protocol: str = "skingrip-study"):
    study = init_study(tmp_path / "study", load_protocol(protocol_path(protocol)), rig=rig, seed=seed)
    sp = simulated_participant(PID, 1, seed)
    P.enroll(study, PID, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
             [P.validate_limb(study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
    return study


def stored(study, effector=None):
    sql = "SELECT * FROM calibrations" + (" WHERE effector=?" if effector else "") + " ORDER BY id"
    return [dict(r) for r in study.conn.execute(sql, (effector,) if effector else ())]


# ---------------------------------------------------------------- the in-process operator


def ticks_until(session, pred, keys=(), limit=800):
    """Press ``keys`` on the next tick, then tick until ``pred(machine, view)``."""
    m = session.machine
    v = session.tick(list(keys))
    for _ in range(limit):
        if pred(m, v):
            return v
        v = session.tick()
    raise AssertionError(f"step {m.step} phase {m.st.phase}: {v.doing} | {v.message} | {v.problems} | {v.participant}")


def phase(*names):
    return lambda m, v: m.st.phase in names


def settled(step, ph):
    return lambda m, v: m.step == step and m.st.phase == ph and m.arrived()


def open_session(study, effector, settings=None):
    session, _ = start_operator_calibration(study, PID, effector, settings)
    return session


def do_open_air(s):
    ticks_until(s, settled(1, "ready"))
    return ticks_until(s, phase("done", "refused"), ["enter"])


def do_tight(s, press=10, rock=True):
    """From open air done: tight contact pressing ``press`` mm (baseline rocked across the limb)."""
    ticks_until(s, settled(2, "position"), ["enter"])
    ticks_until(s, lambda m, v: m.arrived(), ["down"] * press if press >= 0 else ["up"] * -press)
    if not s.machine.fingers and rock:
        for k in ["left"] * 4 + ["right"] * 8 + ["left"] * 4:
            ticks_until(s, lambda m, v: m.arrived(), [k])
    return ticks_until(s, phase("done", "refused"), ["enter"])


def do_thresholds(s, press=None):
    """From tight contact done: tighten (SkinGrip) or press (baseline) until the simulated
    participant reports comfort, then take the thresholds."""
    ticks_until(s, settled(3, "adjust"), ["enter"])

    def comfortable(m, v):
        return (v.participant or "").startswith("comfortable")

    if press is not None:
        ticks_until(s, lambda m, v: m.arrived(), ["down"] * press if press >= 0 else ["up"] * -press)
    elif s.machine.fingers:
        ticks_until(s, lambda m, v: m.arrived(), ["down"] * 2 + ["]"] * 7)
        for _ in range(40):
            v = ticks_until(s, lambda m, v: m.arrived(), ["+"])
            v = ticks_until(s, lambda m, v: True)
            if comfortable(s.machine, v):
                break
    else:
        for _ in range(10):
            v = ticks_until(s, lambda m, v: m.arrived(), ["down"])
            v = ticks_until(s, lambda m, v: True)
            if comfortable(s.machine, v):
                break
    return ticks_until(s, phase("done", "refused"), ["enter"])


def operator_calibration(study, effector, settings=None):
    """A whole calibration up to the review, as a careful operator does it."""
    s = open_session(study, effector, settings)
    for step in (do_open_air, do_tight, do_thresholds):
        v = step(s)
        assert s.machine.st.phase == "done", (step.__name__, v.problems)
    ticks_until(s, lambda m, v: m.step == 4, ["enter"])
    return s


# ---------------------------------------------------------------- the operator at a terminal


def spawn_calibrate(study_dir, effector, *extra, rows: int = 40, cols: int = 120):

    env = dict(os.environ, TERM="xterm-256color", COLUMNS=str(cols), LINES=str(rows))
    env.pop("NO_COLOR", None)
    return Terminal(sys.executable, ["-m", "skingrip_cli", "--study", str(study_dir), "calibrate", "--participant", PID,
                                          "--effector", effector, *extra],
                         env=env, dimensions=(rows, cols), encoding="utf-8", timeout=20)


def finish(child) -> int:
    import pexpect

    child.expect(pexpect.EOF)
    child.close()
    return child.exitstatus
