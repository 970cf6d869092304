"""The performance figures of the Benchmarks issue, in one run.

    .venv/bin/python benchmarks/run.py [--quick] [--json]

* ``loop_jitter_p99_ms_10hz`` / ``_100hz``: p99 of |tick period - nominal| over a real-time
  trial on the emulated rig (the real pyserial reader and dynamixel-sdk driver over
  pseudo-terminals), at the paper's 10 Hz and at 100 Hz. A tick's period is measured between
  the starts of consecutive ticks (``run_trial``'s ``trace("tick")``, right after the pacing sleep).
* ``loop_drift_ms_10hz``: mean period error at 10 Hz (ticks are paced to deadlines
  ``start + k*dt``, so it must be ~0).
* ``loop_lateness_p99_ms_10hz`` / ``_100hz``: p99 of a tick's start past its place on the
  trial's grid ``t0 + k*dt`` (:func:`lateness_ms`), against the goal max(1 ms, 1.5 x the
  same run's bare sleep loop lateness p99, ``sleep_floor_lateness_*``).
* ``sense_to_command_p99_ms``: from a capacitance sample's arrival at the host
  (``CapSample.t``, stamped by the reader thread) to the motor goals having been written
  (``trace("goals")``), pooled over the 10 Hz and 100 Hz trials.
* ``hardware_loop_lateness_p99_ms_10hz``, ``hardware_sense_to_command_p99_ms`` (and the
  other ``hardware_*`` figures): the same at 10 Hz on the ``hardware`` rig against the emulated
  bench (:class:`HardwareStudy`: ``skingrip emulate --robot stretch-re1`` in a child process,
  the real drivers and the unmodified stretch_body in the trial's), whose board's lines clock
  the loop.
* ``sim_realtime_factor``: simulated trial seconds per wall second, every slot of the paper's
  protocol in ``--fast`` mode, the participants in parallel processes, one per core
  (``benchmarks/sim_speed.py``; the wall time runs from handing the participants to a warm pool
  until the last is back, their calibrations included).
* ``cli_help_ratio``: ``skingrip --help`` wall time over a minimal typer app's ``--help``,
  fresh processes, interleaved, median.
* ``export_ratio``: ``skingrip export --no-plots`` of a demo study over a plain sqlite3 CSV
  dump of the same rows (``benchmarks/bench_export.py``), interleaved, median.

Each real-time trial runs in a throw-away emulated study (one simulated participant, its
SkinGrip arm slot, calibrated once); the observer ends the trial (an operator abort) once the
window is over. At 100 Hz the profile's per-tick approach step and gains are scaled by 1/10 so the
tool moves as it does at 10 Hz. Right after each trial the same deadline pacing runs around no
work at all for as long (``sleep_floor``): the machine's own scheduling floor, which a shared
machine makes noisy. The full run repeats this in rounds (10 Hz then 100 Hz, then the other
order) and reports the median over rounds (also pooled p99s); the per-round values come along.
``--quick`` is one short round of each (well under two minutes on 2 cores; CI runs it as a
smoke check). Without ``--json`` it prints progress and a table of the figures against the goals.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_export  # noqa: E402
import sim_speed  # noqa: E402
from bench_emulated_tick import percentile  # noqa: E402
from unattended import name_the_operator  # noqa: E402

GOALS = {
    "loop_jitter_p99_ms_10hz": ("<=", 1.0),
    "loop_jitter_p99_ms_100hz": ("<=", 1.0),
    "loop_drift_ms_10hz": ("~0", 0.1),
    # lateness of a tick's start past its deadline, against the same run's bare sleep loop
    "loop_lateness_p99_ms_10hz": ("<=floor", (1.0, 1.5)),
    "loop_lateness_p99_ms_100hz": ("<=floor", (1.0, 1.5)),
    "sense_to_command_p99_ms": ("<=", 5.0),
    # the hardware rig (real drivers, unmodified stretch_body) against the emulated bench
    "hardware_loop_lateness_p99_ms_10hz": ("<=floor", (1.0, 1.5)),
    "hardware_sense_to_command_p99_ms": ("<=", 5.0),
    "sim_realtime_factor": (">=", 1000.0),
    "cli_help_ratio": ("<=", 1.5),
    "export_ratio": ("<=", 5.0),
}

MODES = {
    #          10 Hz s, 100 Hz s, loop rounds, sim participants, sim repeats, help pairs, demo participants, export runs
    "quick": dict(t10=100, t100=300, rounds=1, sim_participants=2, sim_repeats=1, help_runs=7, demo_participants=12, export_runs=3),
    # full: a 10 Hz trial is ~320 ticks, so each 10 Hz round of 600 ticks is two trials, one whole.
    # (The emulated rig makes one round trip on the bus before its physics reads the goals, so a
    # sync-written goal always lands first: calibration and trials match the sim rig.)
    "full": dict(t10=600, t100=3000, rounds=3, sim_participants=12, sim_repeats=3, help_runs=21, demo_participants=12, export_runs=7),
}

MINIMAL_TYPER_APP = '''import typer

app = typer.Typer(SETTINGS)


@app.command()
def hello(name: str = "world"):
    """Say hello."""
    print(f"hello {name}")


@app.command()
def bye(name: str = "world"):
    """Say goodbye."""
    print(f"bye {name}")


if __name__ == "__main__":
    app()
'''


def _r(x, nd=3):
    return None if x is None else round(float(x), nd)


# ---------------------------------------------------------------- machine


def machine_info() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(terse=True)}
    try:
        info["loadavg_start"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info


# ---------------------------------------------------------------- the real-time loop


class EmulatedStudy:
    """A throw-away study on the emulated rig with one calibrated simulated participant."""

    def __init__(self, work: Path, seed: int = 5):
        from skingrip_cli.protocol import load_protocol
        from skingrip_cli.resources import protocol_path
        from skingrip_cli.sim.population import simulated_participant
        from skingrip_cli.study import participants as P
        from skingrip_cli.study.study import init_study
        from skingrip_cli.usecases.calibration import calibrate_auto

        self.study = init_study(work / "emulated-study", load_protocol(protocol_path("skingrip-study")), rig="emulated", seed=seed)
        self.pid = "P01"
        sp = simulated_participant(self.pid, 1, seed)
        P.enroll(self.study, self.pid, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
                 [P.validate_limb(self.study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
        calibrate_auto(self.study, self.pid, "skingrip")
        self.slot = self.study.conn.execute(
            "SELECT slot FROM schedule WHERE participant=? AND effector='skingrip' AND limb='arm' ORDER BY slot LIMIT 1",
            (self.pid,)).fetchone()[0]

    def close(self) -> None:
        self.study.close()


class HardwareStudy:
    """A throw-away study on the ``hardware`` rig whose devices are the emulated bench
    (``skingrip emulate --robot stretch-re1`` in a child process, as ``tests/test_hardware_rig.py``
    runs it): the trial's process has the real pyserial reader, the dynamixel-sdk driver and the
    unmodified stretch_body (its ``push_command`` and status reads are in every tick).

    No terminal: the limb is registered where the bench's limb truly lies (what the operator's
    jog finds) and the SkinGrip calibrated by the simulated participant on a sim rig of the same
    study (the same electrodes: their constants come from the study's seed, the participant and
    the tool)."""

    def __init__(self, work: Path, seed: int = 5):
        from skingrip_cli.calibration.auto import auto_calibrate
        from skingrip_cli.profiles import load_profile, load_robot_profile
        from skingrip_cli.protocol import load_protocol
        from skingrip_cli.resources import protocol_path
        from skingrip_cli.rig.sim import open_sim
        from skingrip_cli.rig.stretch import SIM_TRUE_FRAME
        from skingrip_cli.sim.population import simulated_participant
        from skingrip_cli.sim.setup import build_world
        from skingrip_cli.study import participants as P
        from skingrip_cli.study.devices import set_devices
        from skingrip_cli.study.registrations import save_registration
        from skingrip_cli.study.study import init_study
        from skingrip_cli.usecases.calibration import prepare_calibration, save_result

        root = work / "hardware-study"
        self.study = init_study(root, load_protocol(protocol_path("skingrip-study")), rig="hardware", seed=seed)
        self.pid = "P01"
        sp = simulated_participant(self.pid, 1, seed)
        P.enroll(self.study, self.pid, P.validate_demographics(sp.age_years, sp.sex, sp.weight_kg, sp.height_cm),
                 [P.validate_limb(self.study, limb, *sp.limbs[limb]) for limb in ("arm", "leg")])
        self.bench = subprocess.Popen(
            [*skingrip_command(), "emulate", "--robot", "stretch-re1", "--study", str(root), "--participant", self.pid,
             "--fleet", str(work / "fleet"), "--effector", "skingrip", "--json"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        try:
            doc = self._document()
            os.environ.update(doc["robot"]["env"])  # where stretch_body finds the bench's robot, before it is imported
            ports = doc["effectors"]["skingrip"]
            set_devices(self.study, "skingrip", ports["capacitance"]["port"], ports["motors"]["port"])
            measured = P.limb_measurements(self.study, self.pid)["arm"]
            surface = self._say("status")["surface_z_at_start_m"]
            save_registration(self.study, self.pid, "arm", base_x_m=SIM_TRUE_FRAME.base_x0_m or 0.0,
                              lift_m=SIM_TRUE_FRAME.center_lift_m + surface + load_robot_profile().tool_length_m,
                              arm_m=SIM_TRUE_FRAME.center_arm_m, radius_m=measured.diameters_cm[0] / 200.0,
                              note="benchmark: where the bench's limb lies")
            setup = prepare_calibration(self.study, self.pid, "skingrip", "arm")
            profile = load_profile("skingrip")
            world = build_world(self.study, profile, self.pid, "arm", measured, key=(0, 0, 0))
            rig = open_sim(profile, world)
            try:
                result = auto_calibrate(rig, world, setup.y_m)
            finally:
                rig.close()
            save_result(self.study, self.pid, result, method="auto", limb="arm",
                        note="benchmark: the simulated participant on a sim rig of this study")
            self.slot = self.study.conn.execute(
                "SELECT slot FROM schedule WHERE participant=? AND effector='skingrip' AND limb='arm' ORDER BY slot LIMIT 1",
                (self.pid,)).fetchone()[0]
        except BaseException:
            self.close()
            raise

    def _document(self) -> dict:
        assert self.bench.stdout is not None
        lines = []
        while not lines or lines[-1] != "}\n":
            line = self.bench.stdout.readline()
            if not line:
                raise RuntimeError("the emulated bench ended before printing its ports")
            lines.append(line)
        return json.loads("".join(lines))

    def _say(self, line: str) -> dict:
        assert self.bench.stdin is not None and self.bench.stdout is not None
        self.bench.stdin.write(line + "\n")
        self.bench.stdin.flush()
        return json.loads(self.bench.stdout.readline())

    def close(self) -> None:
        self.study.close()
        self.bench.terminate()
        try:
            self.bench.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.bench.kill()


def profile_at(rate_hz: float):
    """The SkinGrip profile run at ``rate_hz``: the per-tick approach step and gains scaled by
    10 Hz / rate so that the loop moves as fast per second as at the paper's 10 Hz."""
    from skingrip_cli.profiles import load_profile

    profile = load_profile("skingrip")
    if rate_hz == profile.control.rate_hz:
        return profile
    k = profile.control.rate_hz / rate_hz
    c = profile.control
    gains = c.gains.model_copy(update={"K_theta": [[v * k for v in row] for row in c.gains.K_theta],
                                       "K_s": [[v * k for v in row] for row in c.gains.K_s]})
    return profile.model_copy(update={"control": c.model_copy(update={"rate_hz": rate_hz, "step_m": c.step_m * k, "gains": gains})})


def realtime_trial(es: EmulatedStudy, rate_hz: float, seconds: float) -> dict:
    """One real-time trial on the emulated rig, ended after ``seconds`` (or when it completes);
    each tick's traced points (``run_trial``'s trace hook) and how the trial ended."""
    from skingrip_cli.errors import OperatorAbort
    from skingrip_cli.usecases.trial import run_trial

    profile = profile_at(rate_hz)
    dt = 1.0 / rate_hz
    ticks: list[dict] = []
    phases: dict[str, int] = {}

    def trace(event, data):
        now = time.monotonic()
        if event == "tick":
            ticks.append({"start": now})
            return
        tick = ticks[-1]
        tick[event] = now
        if event == "sample" and data is not None:
            tick["arrived"] = data.t

    def observer(snap):
        ticks[-1]["observed"] = time.monotonic()
        phases[snap.phase] = phases.get(snap.phase, 0) + 1
        if snap.t_s >= seconds - dt / 2:
            raise OperatorAbort("benchmark window over")

    # a completed slot run again is a deviation that needs a reason: a round may run several trials
    result = run_trial(es.study, es.pid, es.slot, realtime=True, observer=observer, trace=trace, profile=profile,
                       reason="benchmark round")
    return {"ticks": ticks, "status": result.status, "end": result.reason, "phases": phases}


def realtime_loop(es: EmulatedStudy, rate_hz: float, min_ticks: int) -> tuple[dict, list, list, list]:
    """One round at ``rate_hz``: real-time trials one after the other until ``min_ticks`` ticks
    (a 10 Hz trial is about 320 ticks, so a 600-tick round is two). Returns the round's figures,
    and its per-period jitter, lateness and sense → command lists (ms) for pooling. Lateness is a
    tick's start after its place on its own trial's grid (:func:`lateness_ms`)."""
    dt = 1.0 / rate_hz
    trials = []
    n = 0
    while n < min_ticks:
        trial = realtime_trial(es, rate_hz, (min_ticks - n) * dt)
        trials.append(trial)
        n += len(trial["ticks"])
    jitter, lateness, s2c, arrival, busy = [], [], [], [], []
    errors_ms = []
    phases: dict[str, int] = {}
    stages: dict[str, list[float]] = {}
    for trial in trials:
        ticks = trial["ticks"]
        starts = [t["start"] for t in ticks]
        errors_ms += [(b - a - dt) * 1000.0 for a, b in zip(starts, starts[1:])]
        lateness += lateness_ms(starts, dt)
        busy += [(t["observed"] - t["start"]) * 1000.0 for t in ticks if "observed" in t]
        s2c += [(t["goals"] - t["arrived"]) * 1000.0 for t in ticks if "goals" in t and "arrived" in t]
        arrival += [(t["arrived"] - t["start"]) * 1000.0 for t in ticks if "arrived" in t]
        for name, v in stage_times(ticks).items():
            stages.setdefault(name, []).extend(v)
        for k, v in trial["phases"].items():
            phases[k] = phases.get(k, 0) + v
    jitter = [abs(e) for e in errors_ms]
    out = {
        "rate_hz": rate_hz,
        "trials": [{"ticks": len(t["ticks"]), "status": t["status"], "end": t["end"]} for t in trials],
        "ticks": sum(len(t["ticks"]) for t in trials),
        "phases": phases,
        "jitter_p50_ms": _r(percentile(jitter, 0.5)),
        "jitter_p99_ms": _r(percentile(jitter, 0.99)),
        "jitter_max_ms": _r(max(jitter)),
        "drift_ms": _r(statistics.fmean(errors_ms), 4),
        "lateness_p50_ms": _r(percentile(lateness, 0.5)),
        "lateness_p99_ms": _r(percentile(lateness, 0.99)),
        "lateness_max_ms": _r(max(lateness)),
        "periods_over_1ms": sum(1 for j in jitter if j > 1.0),
        "tick_busy_p50_ms": _r(percentile(busy, 0.5)),
        "tick_busy_p99_ms": _r(percentile(busy, 0.99)),
        "tick_start_to_arrival_p50_ms": _r(percentile(arrival, 0.5)),
        "tick_start_to_arrival_p99_ms": _r(percentile(arrival, 0.99)),
        "sense_to_command_p50_ms": _r(percentile(s2c, 0.5)),
        "sense_to_command_p99_ms": _r(percentile(s2c, 0.99)),
        "sense_to_command_max_ms": _r(max(s2c)),
        "stages": {name: {"ticks": len(v), "p50_ms": _r(percentile(v, 0.5)), "p99_ms": _r(percentile(v, 0.99)),
                          "max_ms": _r(max(v))} for name, v in stages.items() if v},
    }
    return out, jitter, lateness, s2c


def loop_rounds(es, cfg: dict, rates: tuple[float, ...], log) -> dict:
    """The real-time loop's figures on one study's rig: ``cfg["rounds"]`` rounds, each rate in
    turn (the order reversed every other round), each round followed by the bare sleep loop
    for as long; medians over rounds, pooled p99s, and each round's figures."""
    rounds: dict[float, list[dict]] = {r: [] for r in rates}
    pooled: dict[float, list[float]] = {r: [] for r in rates}
    pooled_floor: dict[float, list[float]] = {r: [] for r in rates}
    s2c: list[float] = []
    for i in range(cfg["rounds"]):
        for rate in (rates if i % 2 == 0 else tuple(reversed(rates))):
            res, jit, _late, lat = realtime_loop(es, rate, cfg["t10"] if rate == 10.0 else cfg["t100"])
            res["sleep_floor"], floor, _ = sleep_floor(rate, (res["ticks"] - 1) / rate)  # right after, as long
            rounds[rate].append(res)
            pooled[rate].extend(jit)
            pooled_floor[rate].extend(floor)
            s2c.extend(lat)
            log(f"  {rate:g} Hz round {i + 1}: lateness p99 {res['lateness_p99_ms']} ms (bare sleep loop: "
                f"{res['sleep_floor']['lateness_p99_ms']} ms), jitter p99 {res['jitter_p99_ms']} ms, "
                f"sense->command p99 {res['sense_to_command_p99_ms']} ms ({res['ticks']} ticks)")
    doc: dict = {}
    for rate in rates:
        tag = f"{rate:g}hz"

        def med(key, rate=rate):
            return _r(statistics.median(r[key] for r in rounds[rate]), 4)

        doc[f"loop_jitter_p99_ms_{tag}"] = med("jitter_p99_ms")
        doc[f"loop_drift_ms_{tag}"] = med("drift_ms")
        doc[f"loop_lateness_p99_ms_{tag}"] = med("lateness_p99_ms")
        doc[f"sleep_floor_lateness_p99_ms_{tag}"] = _r(statistics.median(r["sleep_floor"]["lateness_p99_ms"] for r in rounds[rate]))
        doc[f"ticks_{tag}"] = sum(r["ticks"] for r in rounds[rate])
        doc[f"loop_jitter_p99_ms_{tag}_pooled"] = _r(percentile(pooled[rate], 0.99))
        doc[f"sleep_floor_jitter_p99_ms_{tag}"] = _r(statistics.median(r["sleep_floor"]["jitter_p99_ms"] for r in rounds[rate]))
        doc[f"sleep_floor_jitter_p99_ms_{tag}_pooled"] = _r(percentile(pooled_floor[rate], 0.99))
    doc["stages"] = {f"{rate:g}hz": pooled_stages(rounds[rate]) for rate in rates}
    doc["sense_to_command_p99_ms"] = _r(percentile(s2c, 0.99))
    doc["sense_to_command_p50_ms"] = _r(percentile(s2c, 0.5))
    doc["loop"] = {f"{rate:g}hz": rounds[rate] for rate in rates}
    return doc


def pooled_stages(rounds: list[dict]) -> dict:
    """The per-stage table over a rate's rounds: each stage's median p50 and p99 across rounds,
    and its tick count."""
    names = [n for n in rounds[0]["stages"]] if rounds else []
    return {n: {"ticks": sum(r["stages"][n]["ticks"] for r in rounds if n in r["stages"]),
                "p50_ms": _r(statistics.median(r["stages"][n]["p50_ms"] for r in rounds if n in r["stages"])),
                "p99_ms": _r(statistics.median(r["stages"][n]["p99_ms"] for r in rounds if n in r["stages"]))} for n in names}


def stage_times(ticks: list[dict]) -> dict[str, list[float]]:
    """Per stage of :data:`~skingrip_cli.usecases.trial.TICK_STAGES`, each tick's time in it (ms):
    from the previous traced point of the tick (its start for the first) to the stage's end.
    A stage a tick skipped (no motors, the window's last tick) adds nothing."""
    from skingrip_cli.usecases.trial import TICK_STAGES

    out: dict[str, list[float]] = {name: [] for name in TICK_STAGES}
    for t in ticks:
        prev = t["start"]
        for name in TICK_STAGES:
            if name in t:
                out[name].append((t[name] - prev) * 1000.0)
                prev = t[name]
    return out


def lateness_ms(starts: list[float], dt: float) -> list[float]:
    """Each tick's start past its place on the grid ``t0 + k*dt`` (ms), the first tick left out
    (it only starts the loop). The grid is placed on the most punctual tick: for a loop paced to
    deadlines that is its own schedule (no tick starts before its deadline), for a loop the
    board's lines clock (the hardware rig) the lines' own grid. So a tick that waits, or a
    period that slips, shows up either way."""
    if len(starts) < 2:
        return []
    offsets = [s - k * dt for k, s in enumerate(starts)][1:]
    t0 = min(offsets)
    return [(o - t0) * 1000.0 for o in offsets]


def sleep_floor(rate_hz: float, seconds: float) -> dict:
    """The machine's floor: the same deadline pacing as the runner (``start + k*dt``) around no
    work at all, in this process with no other threads running. What the loop cannot beat."""
    dt = 1.0 / rate_hz
    starts = []
    start = time.perf_counter()
    for k in range(1, int(round(seconds * rate_hz)) + 2):
        starts.append(time.perf_counter())
        delay = start + k * dt - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    jitter = [abs(b - a - dt) * 1000.0 for a, b in zip(starts, starts[1:])]
    lateness = lateness_ms(starts, dt)
    return {"jitter_p50_ms": _r(percentile(jitter, 0.5)), "jitter_p99_ms": _r(percentile(jitter, 0.99)),
            "jitter_max_ms": _r(max(jitter)), "lateness_p99_ms": _r(percentile(lateness, 0.99)),
            "periods_over_1ms": sum(1 for j in jitter if j > 1.0), "periods": len(jitter)}, jitter, lateness


# ---------------------------------------------------------------- the CLI's --help


def _timed(cmd) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def skingrip_command() -> list[str]:
    script = Path(sys.executable).parent / "skingrip"
    return [str(script)] if script.exists() else [sys.executable, "-m", "skingrip_cli"]


def cli_help(work: Path, runs: int) -> dict:
    """``skingrip --help`` against a minimal typer app's ``--help`` (``typer.Typer()``, two
    commands): fresh processes, interleaved with the order rotating, one warm-up of each,
    medians. Also against the same app with skingrip's settings (no rich help formatting,
    no completion options): the stricter floor."""
    apps = {}
    for name, settings in (("minimal", ""), ("plain", "rich_markup_mode=None, add_completion=False")):
        path = work / f"typer_app_{name}.py"
        path.write_text(MINIMAL_TYPER_APP.replace("SETTINGS", settings))
        apps[name] = [sys.executable, str(path), "--help"]
    cmds = {"skingrip": skingrip_command() + ["--help"], **apps}
    for cmd in cmds.values():
        _timed(cmd)  # warm the page cache
    times: dict[str, list[float]] = {k: [] for k in cmds}
    names = list(cmds)
    for i in range(runs):
        for k in range(len(names)):  # interleaved, the order rotating each run
            name = names[(i + k) % len(names)]
            times[name].append(_timed(cmds[name]))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"skingrip_help_s": _r(med["skingrip"], 4), "minimal_typer_help_s": _r(med["minimal"], 4),
            "plain_typer_help_s": _r(med["plain"], 4), "cli_help_ratio": _r(med["skingrip"] / med["minimal"]),
            "cli_help_ratio_vs_plain_typer": _r(med["skingrip"] / med["plain"]), "runs": runs,
            "command": " ".join([Path(cmds["skingrip"][0]).name, *cmds["skingrip"][1:]])}


# ---------------------------------------------------------------- export


def demo_study(work: Path, participants: int) -> Path:
    """The demo study (``skingrip demo``'s library function: the paper's protocol on the sim rig,
    ``participants`` of its 12), left before the demo's own export with figures."""
    from skingrip_cli.usecases.demo import run_demo

    out = work / "demo-study"
    demo = run_demo(out=out, participants=participants)
    for event in demo:
        if event.kind == "summary":  # every trial and answer is stored; the export comes next
            break
    demo.close()
    return out


def export(work: Path, participants: int, runs: int) -> dict:
    t = time.perf_counter()
    root = demo_study(work, participants)
    built = time.perf_counter() - t
    attempts, samples = bench_export.study_rows(root)
    res = bench_export.compare(root, runs, work)
    return {"export_ratio": _r(res["export_ratio"]), "export_s": _r(res["export_s"]), "plain_dump_s": _r(res["plain_dump_s"]),
            "export_runs_s": [_r(x) for x in res["export_runs_s"]], "plain_dump_runs_s": [_r(x) for x in res["plain_dump_runs_s"]],
            "demo_participants": participants, "attempts": attempts, "sample_rows": samples, "demo_built_s": _r(built, 1)}


# ---------------------------------------------------------------- all of it


PARTS = ("emulated", "hardware", "sim", "cli", "export")


def run(mode: str, log=lambda msg: None, parts: tuple[str, ...] = PARTS) -> dict:
    """The figures of ``parts`` (default: all) in ``mode``; the goals of the parts not run are left out."""
    cfg = MODES[mode]
    t0 = time.perf_counter()
    doc: dict = {"mode": mode, "machine": machine_info()}
    work = Path(tempfile.mkdtemp(prefix="skingrip-bench-"))
    try:
        if "emulated" in parts:
            log("real-time loop on the emulated rig ...")
            es = EmulatedStudy(work)
            try:
                doc.update(loop_rounds(es, cfg, (10.0, 100.0), log))
            finally:
                es.close()
        if mode == "quick":
            doc["note"] = "quick: one short round per rate (100 / 300 ticks); its p99s are indicative only"
        if "hardware" in parts:
            log("real-time loop on the hardware rig against the emulated bench (stretch_body) ...")
            hs = HardwareStudy(work)
            try:
                doc.update({f"hardware_{k}": v for k, v in loop_rounds(hs, cfg, (10.0,), log).items()})
            finally:
                hs.close()
        if "sim" in parts:
            log("sim realtime factor ...")
            sims = [sim_speed.measure(cfg["sim_participants"]) for _ in range(cfg["sim_repeats"])]
            doc["sim_realtime_factor"] = _r(statistics.median(s["sim_realtime_factor"] for s in sims), 1)
            doc["sim"] = {"participants": cfg["sim_participants"], "repeats": sims}
        if "cli" in parts:
            log("cli --help ...")
            helpdoc = cli_help(work, cfg["help_runs"])
            doc["cli_help_ratio"] = helpdoc["cli_help_ratio"]
            doc["cli_help"] = helpdoc
        if "export" in parts:
            log("export ...")
            exp = export(work, cfg["demo_participants"], cfg["export_runs"])
            doc["export_ratio"] = exp["export_ratio"]
            doc["export"] = exp
    finally:
        shutil.rmtree(work, ignore_errors=True)
    doc["parts"] = list(parts)
    doc["goals_met"] = {k: met(k, doc[k], doc) for k in GOALS if k in doc}
    try:
        doc["machine"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    doc["elapsed_s"] = _r(time.perf_counter() - t0, 1)
    return doc


def floor_goal(key: str, doc: dict) -> float:
    """A lateness goal: max(absolute, factor × the same run's bare sleep loop lateness p99)."""
    absolute, factor = GOALS[key][1]
    return max(absolute, factor * doc[key.replace("loop_lateness", "sleep_floor_lateness")])


def met(key: str, value, doc: dict) -> bool:
    op, goal = GOALS[key]
    if op == "<=floor":
        return value <= floor_goal(key, doc)
    if op == "<=":
        return value <= goal
    if op == ">=":
        return value >= goal
    return abs(value) <= goal


def table(doc: dict) -> str:
    rows = ["| figure | value | goal | met |", "|---|---|---|---|"]
    for key, (op, goal) in GOALS.items():
        if key not in doc:
            continue
        if op == "<=floor":
            want = f"<= max({goal[0]:g}, {goal[1]:g} x sleep floor) = {floor_goal(key, doc):.3g}"
        else:
            want = f"~0 (abs <= {goal:g})" if op == "~0" else f"{op} {goal:g}"
        rows.append(f"| `{key}` | {doc[key]} | {want} | {'yes' if doc['goals_met'][key] else 'no'} |")
    return "\n".join(rows)


def stage_table(doc: dict) -> str:
    """The per-stage profile of a tick, p50 / p99 in ms: the emulated rig at each rate, then the
    hardware rig against the emulated bench (whose ``advance`` is its pacing sleep). '' when the
    run measured neither rig (``--only sim``)."""
    columns = [(f"emulated {r}", st) for r, st in doc.get("stages", {}).items()]
    columns += [(f"hardware {r}", st) for r, st in doc.get("hardware_stages", {}).items()]
    if not columns:
        return ""
    rows = ["| stage | " + " | ".join(f"{name} p50 / p99 ms" for name, _ in columns) + " |", "|---|" + "---|" * len(columns)]
    for stage in columns[0][1]:
        cells = [f"{st[stage]['p50_ms']} / {st[stage]['p99_ms']}" if stage in st else "-" for _, st in columns]
        rows.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one short round of each measurement (< 2 min on 2 cores)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--only", action="append", choices=PARTS, help="measure only this part (repeatable; default: all)")
    args = ap.parse_args(argv)
    name_the_operator()
    mode = "quick" if args.quick else "full"
    log = (lambda msg: None) if args.json else (lambda msg: print(msg, flush=True))
    doc = run(mode, log, tuple(args.only) if args.only else PARTS)
    if args.json:
        print(json.dumps(doc))
    elif args.only:
        print(table(doc))
        if stages := stage_table(doc):
            print(stages)
    else:
        m = doc["machine"]
        print(f"\n{mode} run on {m['cpu']}, {m['cores']} cores, Python {m['python']}, load {m.get('loadavg_start')}: "
              f"{doc['elapsed_s']} s\n")
        print(table(doc))
        print(f"\nbare sleep loop (the machine's floor), p99: {doc['sleep_floor_jitter_p99_ms_10hz']} ms at 10 Hz, "
              f"{doc['sleep_floor_jitter_p99_ms_100hz']} ms at 100 Hz; loop p99 pooled over rounds: "
              f"{doc['loop_jitter_p99_ms_10hz_pooled']} / {doc['loop_jitter_p99_ms_100hz_pooled']} ms")
        print(f"ticks: {doc['ticks_10hz']} at 10 Hz, {doc['ticks_100hz']} at 100 Hz, hardware rig {doc['hardware_ticks_10hz']} "
              "at 10 Hz" + (f" ({doc['note']})" if "note" in doc else ""))
        print(stage_table(doc))
        sim = doc["sim"]["repeats"][0]
        print(f"sim: {sim['trials']} trials, {sim['simulated_s']} simulated s; per CPU second "
              f"{statistics.median(r['sim_cpu_factor'] for r in doc['sim']['repeats'])}")
        print(f"cli --help: skingrip {doc['cli_help']['skingrip_help_s']} s, minimal typer app "
              f"{doc['cli_help']['minimal_typer_help_s']} s, "
              f"without rich help {doc['cli_help']['plain_typer_help_s']} s (ratio {doc['cli_help']['cli_help_ratio_vs_plain_typer']})")
        e = doc["export"]
        print(f"export: {e['attempts']} attempts, {e['sample_rows']} sample rows: {e['export_s']} s vs plain dump {e['plain_dump_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
