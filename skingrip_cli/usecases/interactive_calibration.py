"""The operator's calibration (paper Section IV, third paragraph), as a state machine.

Four steps, each shown on screen with what to do and which keys do it:

1. **Open air** — the tool away from the body: C_min (mean) and noise (SD) per electrode over
   ``open_air_samples`` samples. Refuses to go on if an electrode is dead (no valid readings, a
   flat line, or at the floor), noisy beyond ``noise_max_counts`` or drifting (least-squares slope
   × window above ``drift_max_counts``).
2. **Tight contact** — C_max per electrode: the highest level it held (median of the last
   ``window`` samples, so one spike cannot set it). SkinGrip: the operator presses the palm in,
   then the fingers close step by step until capacitance stops rising or the motor current nears
   its limit, hold, and open; the operator can stop at any moment and the fingers open. Baseline:
   the operator presses the tool in and slides it across the limb (rocking it over every
   electrode) to the most the participant finds comfortable.
3. **Thresholds** — the tool held centrally at neutral orientation (no roll, pitch or yaw). SkinGrip:
   the operator tightens and loosens the fingers while the participant speaks; when they confirm
   comfortable *full contact*, one key takes C_th^{s1} (electrodes 1-6), C_th^{s2} (7) and
   C_th^{s3} (8) from the window mean of the last ``window`` samples, normalized. Baseline: at
   comfortable pressure, C_th^r (1-6). The window is taken at rest: pressed while the tool or a
   finger still moves, the key waits until they have been still for a whole window (a window
   of a closing finger holds a pattern no trial's Closure reaches within eta_s).
4. **Review** — C_min, C_max, thresholds and noise per electrode; save, redo a step, or discard.

:class:`Calibrator` is plain: it takes key names (:meth:`Calibrator.key`) and rig readings
(:meth:`Calibrator.tick`) and returns where the tool and fingers should go and what to show
(:meth:`Calibrator.view`). :class:`Session` runs it against a rig through the rig interfaces,
one control tick per call, under the safety supervisor; the terminal lives in
``skingrip_cli/cli/calibrate_tui.py``.
"""

from __future__ import annotations

import math
import re
import warnings
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from skingrip_cli import effectors
from skingrip_cli.calibration.auto import SETTLE_BASE_SPEED, CalibrationResult, set_theta
from skingrip_cli.calibration.checks import (
    OpenAir,
    c_max_problems,
    calibration_problems,
    open_air_stats,
    threshold_problems,
    thresholds_from,
)
from skingrip_cli.control.normalize import normalize
from skingrip_cli.errors import FaultError, UsageError
from skingrip_cli.interfaces import MotorState, Pose
from skingrip_cli.trial.loop import theta_to_goal

QUIT_QUESTION = "quit without saving anything? y: quit · n: carry on"
STEPS = {1: "Open air", 2: "Tight contact", 3: "Thresholds", 4: "Review and save"}
JOG_KEYS = ("up", "down", "pgup", "pgdn")  # the tool's z
FINGER_KEYS = {"+": 1, "=": 1, "-": -1, "_": -1, "]": 5, "[": -5}  # finger steps per key (× finger_step_rad)
MOTOR_TOL_UNITS = 25  # the fingers have arrived once each motor is this close to its goal


# ---------------------------------------------------------------- what the machine sees and says


_THRESHOLD = re.compile(r"C_th\^\w+ of electrode (\d+) is (-?[\d.]+|nan|inf)")


def _threshold_electrodes(problems, high: bool) -> list[int]:
    """Electrodes whose threshold was refused for being too close to 1 (``high``) or to 0."""
    out = []
    for p in problems:
        m = _THRESHOLD.search(p)
        if m:
            v = float(m.group(2))
            if (v >= 0.5) == high:
                out.append(int(m.group(1)))
    return out


def c_max_too_low(problems) -> bool:
    """A threshold at or above 1: comfortable contact read more than tight contact did, so C_max
    (step 2) was recorded with too little contact."""
    return bool(_threshold_electrodes(problems, high=True))


def refusal_advice(step: int, problems) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """What to do after a refusal: which step to redo and what to do differently (the problems
    are listed above it)."""
    redo = (("r", "redo this step"),)
    if step == 1:
        return (("Check the electrodes and cables (a dead, noisy or drifting electrode is named above), "
                 "then redo open air (r), or quit (q): nothing is saved.",), redo)
    if step == 2:
        return (("C_max must rise clearly above open air on every electrode: press or slide further into tight contact "
                 "so every electrode named above presses on the skin, then redo tight contact (r).",), redo)
    high = _threshold_electrodes(problems, high=True)
    low = _threshold_electrodes(problems, high=False)
    lines = []
    keys: tuple[tuple[str, str], ...] = redo
    if high:
        names = " and ".join(str(e) for e in high)
        lines.append(f"Electrode{'s' if len(high) > 1 else ''} {names} read{'' if len(high) > 1 else 's'} as much at comfortable contact "
                     f"as at tight contact: C_max from step 2 was too low. Redo step 2 (2): press or slide further so electrode"
                     f"{'s' if len(high) > 1 else ''} {names} press{'' if len(high) > 1 else 'es'}, then take the thresholds again.")
        keys = (("2", "redo tight contact (step 2)"),) + redo
    if low:
        names = " and ".join(str(e) for e in low)
        lines.append(f"Electrode{'s' if len(low) > 1 else ''} {names} barely change{'' if len(low) > 1 else 's'} at comfortable contact: "
                     "bring the tool into comfortable full contact, then redo this step (r).")
    return tuple(lines) or ("Redo this step (r), or quit (q): nothing is saved.",), keys


@dataclass(frozen=True)
class Site:
    """Where the calibration happens. ``y`` along the limb (m); ``clear_z``: the tool well away from
    the body; ``touch_z``: the tool's face just touching the skin at neutral orientation. Either
    may be None when the rig cannot know (hardware): then the tool stays where the operator put it
    and the operator jogs it onto the limb."""

    y: float
    clear_z: float | None = None
    touch_z: float | None = None


@dataclass(frozen=True)
class Reading:
    raw: tuple[float, ...] | None  # the newest capacitance sample, None if none arrived
    pose: Pose
    motors: MotorState | None = None
    participant: str | None = None  # what the participant says, when the rig can tell (sim)


@dataclass(frozen=True)
class Command:
    pose: Pose
    theta: tuple[float, float] | None  # tendon angles θ (rad from open); None without motors


@dataclass(frozen=True)
class ElectrodeRow:
    index: int
    name: str
    raw: float  # newest sample
    mean: float  # window mean
    norm: float  # window mean normalized (NaN until C_min and C_max are known)
    scale: float  # full scale of the raw bar (counts, shared by every electrode)
    c_min: float
    c_max: float  # recorded, or the highest level so far during tight contact
    noise: float


@dataclass(frozen=True)
class View:
    step: int
    title: str
    doing: str  # what is happening now
    todo: tuple[str, ...]  # what the operator should do next
    keys: tuple[tuple[str, str], ...]
    electrodes: tuple[ElectrodeRow, ...]
    pose: Pose
    theta: tuple[float, float] | None
    motor_present: tuple[int, int] | None
    motor_current: tuple[float, float] | None
    participant: str | None
    message: str | None
    problems: tuple[str, ...]
    progress: tuple[int, int] | None = None  # samples recorded / needed
    review: dict | None = None  # {"rows": [...], "problems": [...]} in step 4


@dataclass
class _StepState:
    phase: str
    samples: list = field(default_factory=list)
    levels: deque = field(default_factory=deque)
    hold: int = 0


class Calibrator:
    """The calibration's state machine. Feed it :meth:`key` for every key the operator presses and
    :meth:`tick` once per control tick with the rig's readings; send the returned
    :class:`Command` to the rig; show :meth:`view`. ``outcome`` becomes ``save`` or ``discard``."""

    def __init__(self, profile, site: Site, start: Pose):
        self.profile = profile
        self.site = site
        self.lim = profile.calibration
        self.n = profile.n_electrodes
        self.tool = effectors.get(profile.effector)
        self.fingers = self.tool.motors  # tendon-driven fingers: they close onto the limb for contact
        self.dt = 1.0 / profile.control.rate_hz
        self.names = [e.name for e in profile.electrodes]
        self.recent: deque = deque(maxlen=profile.control.window)  # C_{t-4:t}
        self.z_floor = site.touch_z - profile.safety.max_press_m if site.touch_z is not None else None
        self.theta = np.zeros(2)  # the tendon angles θ (left, right), rad: they stay 0 on a tool without fingers
        self.target = Pose(y=site.y, z=start.z, x=start.x)
        self.reading: Reading | None = None
        self._motors_before: MotorState | None = None  # the previous tick's, to tell a still finger
        self.raw_scale: float | None = None  # the raw bars' common full scale, counts
        # results
        self.air: OpenAir | None = None
        self.c_max: np.ndarray | None = None
        self.th_raw: np.ndarray | None = None
        self.outcome: str | None = None
        self.message: str | None = None
        self.problems: tuple[str, ...] = ()
        self.confirm_quit = False
        self.tight_reason: str | None = None  # why the fingers stopped closing
        self.back_to_review = False
        self.step = 0
        self.st = _StepState("")
        self._enter(1)

    @property
    def _air(self) -> OpenAir:
        """Open air's statistics, for the steps after step 1 (which does not let them start without)."""
        assert self.air is not None, "open air (step 1) is recorded first"
        return self.air

    # ------------------------------------------------------------ step changes
    def _enter(self, step: int) -> None:
        self.step = step
        self.problems = ()
        self.st = _StepState({1: "ready", 2: "position", 3: "adjust", 4: "review"}[step])
        self.c_max_run = self.held_level()
        if self.fingers:
            self.theta = np.zeros(2)  # every step starts with the fingers open
        s = self.site
        if step in (1, 4):
            self._go(z=s.clear_z, x=0.0)
        else:  # contact steps start at the skin, centred, at neutral orientation
            self._go(z=s.touch_z, x=0.0)

    def _go(self, z: float | None = None, x: float | None = None) -> None:
        """Send the tool to (z, x) at neutral orientation; None keeps that coordinate."""
        t = self.target
        self.target = Pose(y=self.site.y, z=t.z if z is None else z, x=t.x if x is None else x)

    @property
    def full(self) -> bool:
        return len(self.recent) == self.recent.maxlen

    def window_mean(self) -> np.ndarray:
        """Mean of the last ``window`` samples, ignoring invalid ones (as the controllers'
        :class:`~skingrip_cli.control.normalize.Window`)."""
        if not self.recent:
            return np.full(self.n, np.nan)
        with warnings.catch_warnings():  # a dead electrode's column is all NaN: its mean is NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(np.vstack(self.recent), axis=0)

    def held_level(self) -> np.ndarray:
        """The level each electrode holds now: the median of the last ``window`` samples, so one
        spike cannot set C_max (-inf before any sample)."""
        if not self.recent:
            return np.full(self.n, -np.inf)
        with warnings.catch_warnings():  # a dead electrode's column is all NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmedian(np.vstack(self.recent), axis=0)

    def _finish_step(self) -> None:
        if self.back_to_review or self.step == 3:
            self.back_to_review = False
            self._enter(4)
        else:
            self._enter(self.step + 1)

    # ------------------------------------------------------------ inputs
    def key(self, k: str) -> None:
        """One key press: a character, or ``enter``, ``esc``, ``space``, ``up``, ``down``,
        ``left``, ``right``, ``pgup``, ``pgdn``. A key that does nothing now says so."""
        if self.outcome is not None:
            return
        before = self._state()
        self._key(k)
        if self.message is None and self._state() == before:
            self.message = f"{k}: nothing to do now ({'wait: the tool is moving' if not self.arrived() else 'the keys are below'})"

    def _state(self) -> tuple:
        return (self.step, id(self.st), self.st.phase, self.target, tuple(self.theta), self.outcome, self.confirm_quit,
                self.back_to_review)

    def _key(self, k: str) -> None:
        self.message = None
        if self.confirm_quit:  # a confirmation takes only y or n: nothing else typed now acts (nor moves anything)
            if k == "y":
                self.confirm_quit = False
                self.outcome = "discard"
            elif k == "n":
                self.confirm_quit = False
                self.message = "not quitting: carry on"
            else:
                self.message = QUIT_QUESTION
            return
        if k == "q":
            self.confirm_quit = True
            self.message = QUIT_QUESTION
            return
        phase = self.st.phase
        if phase == "refused":
            if k == "r":
                self._enter(self.step)
            elif k == "2" and self.step == 3 and c_max_too_low(self.problems):
                self._enter(2)
            return
        if phase == "settling" and (k in FINGER_KEYS or k in JOG_KEYS or k == "esc"):
            self.st.phase = phase = "adjust"  # the operator adjusts again: the thresholds wait for Enter
            if k == "esc":
                self.message = "not taken: adjust, then Enter"
                return
        if k in JOG_KEYS:
            self._jog_z(k)
            return
        getattr(self, f"_key_{self.step}")(k, phase)

    def _jog_z(self, k: str) -> None:
        if self.step not in (2, 3) or self.st.phase not in ("position", "adjust"):
            self.message = ("wait until the fingers have opened, or stop them with Esc" if self.st.phase in ("closing", "holding")
                            else "the tool moves with the arrows only while you position it in steps 2 and 3")
            return
        d = self.lim.jog_z_m * (5 if k in ("pgup", "pgdn") else 1) * (1 if k in ("up", "pgup") else -1)
        z = self.target.z + d
        if self.z_floor is not None and z < self.z_floor:
            z = self.z_floor
            self.message = f"the tool may press at most {self.profile.safety.max_press_m * 1000:.0f} mm into the limb"
        self.target = replace(self.target, z=z)
        self.st.hold = 0  # the tool moves now

    def _tool_arrived(self, r: Reading) -> bool:
        tol = self.lim.arrive_tol_m
        p, t = r.pose, self.target
        return abs(p.z - t.z) <= tol and abs(p.x - t.x) <= tol and abs(p.y - t.y) <= tol

    def _fingers_at_goal(self, r: Reading) -> bool:
        if not self.fingers or r.motors is None:
            return True
        m = self.profile.motors
        return all(abs(present - theta_to_goal(th, side, m)) <= MOTOR_TOL_UNITS
                   for present, side, th in ((r.motors.present_left, "left", self.theta[0]),
                                             (r.motors.present_right, "right", self.theta[1])))

    def arrived(self) -> bool:
        """The tool (and the fingers) have reached where they were sent."""
        r = self.reading
        return r is not None and self._tool_arrived(r) and self._fingers_at_goal(r)

    def _at_rest(self, r: Reading) -> bool:
        """The tool has arrived and each finger is still: at its goal, or held against the limb
        short of it, moved at most ``MOTOR_TOL_UNITS`` since the last tick."""
        if not self._tool_arrived(r):
            return False
        if self._fingers_at_goal(r):
            return True
        m, before = r.motors, self._motors_before
        if m is None or before is None:
            return False
        return (abs(m.present_left - before.present_left) <= MOTOR_TOL_UNITS
                and abs(m.present_right - before.present_right) <= MOTOR_TOL_UNITS)

    def _key_1(self, k: str, phase: str) -> None:
        if k == "enter":
            if phase == "ready":
                if not self.arrived():
                    self.message = "wait: the tool is still moving away from the body"
                    return
                self.st = _StepState("recording")
            elif phase == "done":
                self._finish_step()
        elif k == "r" and phase == "done":
            self._enter(1)

    def _key_2(self, k: str, phase: str) -> None:
        if self.fingers:
            if k in ("esc", "space", "s") and phase in ("closing", "holding"):
                self._open_fingers("position")
                self.message = "stopped: the fingers open; Enter closes them again"
            elif k == "enter" and phase == "position":
                if not self.arrived():
                    self.message = "wait: the tool is still moving"
                    return
                self.c_max_run = self.held_level()
                self.st = _StepState("closing")
            elif k == "enter" and phase == "done":
                self._finish_step()
            elif k == "r" and phase == "done":
                self._enter(2)
            return
        # baseline: the operator presses and rocks the tool; Enter records
        if k in ("left", "right") and phase == "position":
            x = self.target.x + self.lim.jog_x_m * (1 if k == "right" else -1)
            if abs(x) > self.lim.rock_max_m + 1e-12:
                self.message = f"at most {self.lim.rock_max_m * 100:.0f} cm from the centre"
                return
            self.target = replace(self.target, x=x)
        elif k == "enter" and phase == "position":
            self._record_c_max()
        elif k == "enter" and phase == "done":
            self._finish_step()
        elif k == "r" and phase == "done":
            self._enter(2)

    def _key_3(self, k: str, phase: str) -> None:
        if phase == "adjust":
            if k in FINGER_KEYS and self.fingers:
                r = self.reading
                step = self.lim.finger_step_rad * FINGER_KEYS[k]
                if step > 0 and r is not None and r.motors is not None and self._current_high(r.motors):
                    self.message = "the motors are near their current limit: loosen with -"
                    return
                self.theta = np.clip(self.theta + step, 0.0, self.profile.motors.theta_max_rad)
                self.st.hold = 0  # the fingers move now: the samples before this are not of where they go
            elif k in ("enter", "space"):
                if not self.full:
                    self.message = "wait: too few samples yet"
                    return
                if self.st.hold < self.profile.control.window:
                    self.st.phase = "settling"  # taken by the tick that completes a still window
                    return
                self._take_thresholds()
        elif phase == "done":
            if k == "enter":
                self._finish_step()
            elif k == "r":
                self._enter(3)

    def _take_thresholds(self) -> None:
        self.th_raw = self.window_mean()
        th = thresholds_from(self.th_raw, self._air.c_min, self.c_max, self.profile.effector)
        problems = threshold_problems(th, self._air.c_min, self.c_max, self._air.noise, self.lim, self.profile.effector)
        self._leave_contact()
        if problems:
            self.problems = tuple(problems)
            self.th_raw = None
            self.st = _StepState("refused")
        else:
            self.st = _StepState("done")

    def _tick_3(self, r: Reading) -> None:
        if self.st.phase == "settling" and self.st.hold >= self.profile.control.window:
            self._take_thresholds()

    def _key_4(self, k: str, phase: str) -> None:
        if k in ("enter", "s"):
            problems = calibration_problems(self.result(), self.lim, self._air.problems)
            if problems:
                self.problems = tuple(problems)
                self.message = "cannot save: redo a step (1, 2 or 3) or quit with q"
                return
            self.outcome = "save"
        elif k in ("1", "2", "3"):
            self.back_to_review = True
            self._enter(int(k))

    # ------------------------------------------------------------ ticks
    def tick(self, reading: Reading) -> Command:
        """One control tick: take the readings, advance the step, say where the tool and fingers go."""
        self.reading = reading
        if reading.raw is not None:
            raw = np.asarray(reading.raw, float)
            self.recent.append(raw)
            # the raw bars share one scale: the highest count so far, at least 4x the first reading
            highest = float(np.nanmax(raw)) if np.isfinite(raw).any() else 0.0
            self.raw_scale = max(4.0 * highest if self.raw_scale is None else self.raw_scale, highest)
            if self.step == 2:
                self.c_max_run = np.fmax(self.c_max_run, self.held_level())
            if self.step == 3:
                self.st.hold = self.st.hold + 1 if self._at_rest(reading) else 0  # samples taken still
        self._motors_before = reading.motors
        getattr(self, f"_tick_{self.step}", lambda r: None)(reading)
        return Command(self.target, (float(self.theta[0]), float(self.theta[1])) if self.fingers else None)

    def _tick_1(self, r: Reading) -> None:
        st = self.st
        if st.phase != "recording":
            return
        if r.raw is not None:
            st.samples.append(r.raw)
        if len(st.samples) >= self.lim.open_air_samples:
            self.air = open_air_stats(st.samples, self.lim, self.dt)
            if self.air.problems:
                self.problems = self.air.problems
                self.st = _StepState("refused")
            else:
                self.st = _StepState("done")

    def _current_high(self, m: MotorState) -> bool:
        limit = self.lim.current_stop_fraction * self.profile.motors.current_limit_ma
        return max(abs(m.current_left_ma), abs(m.current_right_ma)) >= limit

    def _tick_2(self, r: Reading) -> None:
        st = self.st
        if not self.fingers or st.phase not in ("closing", "holding", "opening"):
            return
        if st.phase == "opening":
            if self.arrived():
                self._check_c_max()
            return
        if st.phase == "holding":
            st.hold += r.raw is not None
            if st.hold >= self.lim.hold_samples:
                self._record_c_max()
            return
        # closing: step by step until capacitance stops rising or the current nears its limit
        why = None
        if self.full:
            # every finger electrode (1-6) touching (risen by the C_max margin) and levelled off
            level = self.window_mean()[:6]
            st.levels.append(level)
            k = self.lim.plateau_ticks
            if len(st.levels) > k:
                rise_total = level - self._air.c_min[:6]
                rise = level - st.levels[-k - 1]
                touching = rise_total > self.lim.margin_sigma * self._air.noise[:6]
                if np.all(touching) and np.all(rise < self.lim.plateau_fraction * rise_total):
                    why = "capacitance stopped rising"
        if why is None and r.motors is not None and self._current_high(r.motors):
            why = f"the motor current reached {self.lim.current_stop_fraction * 100:.0f}% of its limit"
        if why is None and self.theta[0] >= self.profile.motors.theta_max_rad:
            why = "the fingers reached their tendon limit"
        if why is None:
            self.theta = np.minimum(self.theta + self.lim.close_step_rad, self.profile.motors.theta_max_rad)
            return
        self.message = f"tight contact: {why}; holding"
        self.tight_reason = why
        self.st = _StepState("holding")

    def _record_c_max(self) -> None:
        """Take C_max from the highest level each electrode held; SkinGrip then opens the fingers."""
        self.c_max = self.c_max_run.copy()
        if self.fingers:
            self._open_fingers("opening")
        else:
            self._check_c_max()

    def _check_c_max(self) -> None:
        problems = c_max_problems(self._air.c_min, self.c_max, self._air.noise, self.lim)
        if problems:
            self.problems = tuple(problems)
            self.c_max = None
            self.st = _StepState("refused")
        else:
            self.st = _StepState("done")
            self.message = f"C_max recorded ({self.tight_reason})" if self.fingers else "C_max recorded"
        self._leave_contact(rest=not problems)

    def _open_fingers(self, phase: str) -> None:
        self.theta = np.zeros(2)
        self.st = _StepState(phase)

    def _leave_contact(self, rest: bool = False) -> None:
        """Once a contact step has its reading the fingers open and the tool stops pressing: with
        ``rest`` (tight contact recorded) it rests on the skin, where the thresholds step starts;
        else it goes away from the body. Without a known limb it backs away."""
        if self.fingers:
            self.theta = np.zeros(2)
        s = self.site
        if rest and s.touch_z is not None:
            self._go(z=s.touch_z, x=0.0)
        elif s.clear_z is not None:
            self._go(z=s.clear_z, x=0.0)
        else:
            self._go(z=self.target.z + self.profile.safety.backoff_m, x=0.0)

    # ------------------------------------------------------------ results
    def result(self) -> CalibrationResult:
        if self.air is None or self.c_max is None or self.th_raw is None:
            raise UsageError("the calibration is not complete: every step needs its reading")
        th = thresholds_from(self.th_raw, self.air.c_min, self.c_max, self.profile.effector)
        return CalibrationResult(self.profile.effector, tuple(map(float, self.air.c_min)), tuple(map(float, self.c_max)),
                                 tuple(map(float, self.air.noise)), th, self.site.y)

    def _threshold_symbols(self) -> str:
        return ", ".join(f"C_th^{t.key}" for t in self.tool.threshold_keys)

    def review_rows(self, res: CalibrationResult) -> list[dict]:
        th = res.thresholds
        per = self.tool.per_electrode(th)
        keys = {i: t.key for t in self.tool.threshold_keys for i in t.electrodes}
        return [
            {"electrode": i + 1, "name": self.names[i], "c_min": res.c_min[i], "c_max": res.c_max[i], "noise": res.noise[i],
             "drift": float(self._air.drift[i]), "threshold": per[i], "symbol": f"C_th^{keys[i]}"}
            for i in range(self.n)
        ]

    # ------------------------------------------------------------ what to show
    def view(self) -> View:
        r = self.reading
        mean = self.window_mean()
        c_min = self.air.c_min if self.air is not None else np.full(self.n, np.nan)
        if self.step == 2 and self.st.phase in ("position", "closing", "holding"):
            c_max = self.c_max_run  # the highest level so far
        else:
            c_max = self.c_max if self.c_max is not None else np.full(self.n, np.nan)
        noise = self.air.noise if self.air is not None else np.full(self.n, np.nan)
        norm = normalize(mean, c_min, self.c_max) if (self.air is not None and self.c_max is not None) else np.full(self.n, np.nan)
        raw = r.raw if r is not None and r.raw is not None else (np.nan,) * self.n
        rows = tuple(
            ElectrodeRow(i + 1, self.names[i], float(raw[i]), float(mean[i]), float(norm[i]), self.raw_scale or math.nan,
                         float(c_min[i]), float(c_max[i]) if np.isfinite(c_max[i]) else math.nan, float(noise[i]))
            for i in range(self.n)
        )
        doing, todo, keys = self._guide()
        if self.confirm_quit:
            keys = (("y", "quit, save nothing"), ("n", "carry on"))
        progress = None
        if self.step == 1 and self.st.phase == "recording":
            progress = (len(self.st.samples), self.lim.open_air_samples)
        if self.step == 2 and self.st.phase == "holding":
            progress = (self.st.hold, self.lim.hold_samples)
        review = None
        if self.step == 4:
            res = self.result()
            review = {"rows": self.review_rows(res), "problems": calibration_problems(res, self.lim, self._air.problems)}
        motors = r.motors if r is not None else None
        return View(
            self.step, STEPS[self.step], doing, todo, keys, rows, r.pose if r is not None else Pose(),
            (float(self.theta[0]), float(self.theta[1])) if self.fingers else None,
            (motors.present_left, motors.present_right) if motors else None,
            (motors.current_left_ma, motors.current_right_ma) if motors else None,
            r.participant if r is not None and self.st.phase in ("position", "closing", "holding", "adjust", "settling") else None,
            self.message, self.problems, progress, review,
        )

    def _guide(self):
        """(what is happening, what to do next, keys) for the current step and phase."""
        ph = self.st.phase
        moving = not self.arrived()
        quit_key = ("q", "quit without saving")
        mm = self.lim.jog_z_m * 1000
        jog = [("↑/↓", f"raise/lower the tool {mm:g} mm"), ("PgUp/PgDn", f"{5 * mm:g} mm")]
        if ph == "refused":
            advice, keys = refusal_advice(self.step, self.problems)
            return ("Refused: these readings cannot make a calibration.", advice, keys + (quit_key,))
        if self.step == 1:
            if ph == "ready":
                if moving:
                    return ("The tool is moving away from the body" + ("; the fingers open." if self.fingers else "."),
                            ("Wait until the tool stops.",), (quit_key,))
                return ("The tool is away from the body (open air).",
                        ("Check that nothing touches or comes near the electrodes: no hands, no limb, no cloth.",
                         f"Press Enter to record open air ({self.lim.open_air_samples} samples)."),
                        (("Enter", "record open air"), quit_key))
            if ph == "recording":
                return ("Recording open air: keep everything away from the tool.", ("Wait.",), (quit_key,))
            return ("Open air recorded: C_min and noise for every electrode.",
                    ("Press Enter to go on to tight contact.",), (("Enter", "next step"), ("r", "redo open air"), quit_key))
        if self.step == 2:
            if self.fingers:
                if ph == "position":
                    return (("The tool is moving onto the limb." if moving else "The palm rests on the limb; the fingers are open."),
                            ("Press the palm into the limb with ↓ as firmly as the participant accepts (electrodes 7, 8),",
                             "then press Enter: the fingers close step by step until capacitance stops rising or the motor current limit."),
                            (*jog, ("Enter", "close the fingers"), quit_key))
                if ph == "closing":
                    return ("Closing the fingers step by step (tight contact)…",
                            ("Watch the participant. Esc or space stops and opens the fingers.",),
                            (("Esc/space", "STOP: open the fingers"), quit_key))
                if ph == "holding":
                    return ("Holding tight contact to record C_max…", ("Esc or space stops and opens the fingers.",),
                            (("Esc/space", "STOP: open the fingers"), quit_key))
                if ph == "opening":
                    return ("C_max recorded; the fingers are opening.", ("Wait.",), (quit_key,))
            else:
                if ph == "position":
                    return ("The tool is moving onto the limb." if moving
                            else "The tool rests on the limb, centred, neutral orientation.",
                            ("Press the tool in with ↓ to the most the participant finds comfortable, and slide it across the limb",
                             "with ← and → so every electrode presses; the highest level of each is C_max. Then press Enter."),
                            (*jog, ("←/→", f"slide {self.lim.jog_x_m * 1000:.0f} mm across the limb"), ("Enter", "record C_max"), quit_key))
            return ("Tight contact recorded: C_max for every electrode.", ("Press Enter to go on to the thresholds.",),
                    (("Enter", "next step"), ("r", "redo tight contact"), quit_key))
        if self.step == 3:
            if ph == "settling":
                what = "the fingers and tool are" if self.fingers else "the tool is"
                return (f"Taking the thresholds once {what} still ({self.profile.control.window} samples)…",
                        ("They are taken from readings at rest, not from " + ("a finger still closing." if self.fingers
                                                                                  else "a tool still moving."),
                         "A key that adjusts (" + ("+/-, " if self.fingers else "") + "the arrows) or Esc cancels; then Enter again."),
                        (("Esc", "cancel: adjust again"), quit_key))
            if ph == "adjust":
                if self.fingers:
                    return ("The tool is moving onto the limb." if moving
                            else "The palm rests on the limb; tighten the fingers around it.",
                            ("Tighten (+) and loosen (-) the fingers while the participant speaks. When they confirm",
                             "comfortable FULL CONTACT all around the limb, press Enter to take " + self._threshold_symbols() + "."),
                            (("+/-", f"tighten/loosen the fingers {self.lim.finger_step_rad:g} rad"),
                             ("]/[", f"{5 * self.lim.finger_step_rad:g} rad"), *jog,
                             ("Enter", "participant confirms: take thresholds"), quit_key))
                return (("The tool is moving onto the limb." if moving else "The tool rests centrally on the limb at neutral orientation."),
                        ("Lower (↓) or raise (↑) the tool while the participant speaks. At comfortable pressure,",
                         f"press Enter to take {self._threshold_symbols()} ({self.n} electrodes)."),
                        (*jog, ("Enter", "participant confirms: take thresholds"), quit_key))
            return ("Thresholds taken; " + ("the fingers open and " if self.fingers else "") + "the tool goes away from the body.",
                    ("Press Enter to review.",),
                    (("Enter", "review"), ("r", "redo the thresholds"), quit_key))
        return ("Review the calibration below.",
                ("Enter saves it as a new version; 1, 2 or 3 redoes that step; q discards it.",),
                (("Enter", "save"), ("1/2/3", "redo a step"), ("q", "discard, save nothing")))


# ---------------------------------------------------------------- running it on a rig


class Session:
    """Runs a :class:`Calibrator` on a rig, one control tick per :meth:`tick`, through the rig
    interfaces only; the safety supervisor checks motor goals, current, hardware errors and the
    press depth every tick. Sim and emulated rigs can say what the simulated participant feels
    (``participant``: a function of the calibration step)."""

    def __init__(self, rig, machine: Calibrator, participant=None):
        from skingrip_cli.safety.supervisor import Limits, Supervisor

        self.rig = rig
        self.machine = machine
        self.participant = participant
        p = rig.profile
        floor = machine.z_floor if machine.z_floor is not None else -0.2
        self.sup = Supervisor(Limits.from_profile(p, z_min=floor))
        if machine.site.touch_z is not None:
            self.sup.touched(machine.site.touch_z)
        self.stale = 0
        self.ticks = 0
        self.stop_report: dict | None = None  # the safe stop's, once it ran

    def tick(self, keys=()) -> View:
        rig, m = self.rig, self.machine
        for k in keys:
            m.key(k)
        sample = rig.capacitance.read()
        self.stale = 0 if sample is not None else self.stale + 1
        if self.stale >= rig.profile.safety.stale_ticks:
            raise FaultError(f"the capacitance board sent nothing for {self.stale} ticks")
        state = rig.motors.read_state() if rig.motors is not None else None
        why = self.sup.motors(state)
        if why:
            raise FaultError(why)
        said = None
        if self.participant is not None and m.step in (2, 3):
            said = self.participant("thresholds" if m.step == 3 else "tight")
        cmd = m.tick(Reading(sample.raw if sample is not None else None, rig.robot.pose(), state, said))
        why = self.sup.command(cmd.theta, cmd.pose.z)
        if why:
            raise FaultError(why)
        if cmd.theta is not None:
            set_theta(rig, cmd.theta)
        rig.robot.command(cmd.pose, SETTLE_BASE_SPEED)  # the base moves to the calibration site, then holds
        rig.advance(rig.dt)
        self.ticks += 1
        return m.view()

    def abort(self) -> dict:
        """Every way out of the calibration but a save (Ctrl-C, a safety stop, a discard, a
        refusal, a lost device): stop the robot, open the fingers, back the tool away (the safe
        stop of :mod:`skingrip_cli.safety.stop`), once. Returns its report, measured."""
        from skingrip_cli.safety.stop import safe_stop

        if self.stop_report is None:
            self.stop_report = safe_stop(self.rig, self.rig.profile)
        return self.stop_report
