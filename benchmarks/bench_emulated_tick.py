"""Time one control tick on the emulated devices.

A tick = read the newest capacitance sample (pyserial reader), a trivial compute (mean of the
finger electrodes -> a goal offset), one sync write of both goals and one sync read of both
motors (dynamixel-sdk). The emulators run in this process (threads, as in the emulated rig) or,
with ``--subprocess``, in a ``skingrip emulate`` child process.

    python benchmarks/bench_emulated_tick.py [--ticks 500] [--subprocess | --wire-time] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time


def percentile(values, q):
    s = sorted(values)
    k = (len(s) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--subprocess", action="store_true", help="run the emulators in `skingrip emulate`")
    ap.add_argument("--wire-time", action="store_true",
                    help="the motor emulator delays answers by the bytes' time on a real bus at the baud rate")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from skingrip_cli.profiles import load_profile
    from skingrip_cli.rig.capboard import CapBoardReader
    from skingrip_cli.rig.dynamixel import DynamixelTendonMotors

    profile = load_profile("skingrip")
    child = cap_emu = bus_emu = None
    if args.subprocess:
        child = subprocess.Popen([sys.executable, "-m", "skingrip_cli", "emulate", "--json"], stdout=subprocess.PIPE,
                                 text=True)
        lines = []
        while not lines or lines[-1].rstrip() != "}":
            lines.append(child.stdout.readline())
        doc = json.loads("".join(lines))
        cap_port, mot_port = doc["capacitance"]["port"], doc["motors"]["port"]
    else:
        from skingrip_cli.emulators.capboard import CapBoardEmulator, slow_counts
        from skingrip_cli.emulators.dynamixel import DynamixelBusEmulator

        cap_emu = CapBoardEmulator.from_profile(profile, slow_counts(8)).start()
        bus_emu = DynamixelBusEmulator.from_profile(profile.motors, wire_time=args.wire_time).start()
        cap_port, mot_port = cap_emu.path, bus_emu.path

    reader = CapBoardReader.from_profile(profile, port=cap_port)
    motors = DynamixelTendonMotors.from_profile(profile.motors, port=mot_port)
    open_pos = profile.motors.open_position
    last = None
    times = []
    try:
        for i in range(args.warmup + args.ticks):
            t0 = time.perf_counter()
            s = reader.read()
            if s is not None:
                last = s
            level = statistics.fmean(last.raw[:6]) if last is not None else 0.0
            offset = int(level) % 64
            motors.write_goals(open_pos + offset, open_pos - offset)
            motors.read_state()
            dt = time.perf_counter() - t0
            if i >= args.warmup:
                times.append(dt)
        retries = motors.counters.retries
    finally:
        motors.close()
        reader.close()
        for emu in (cap_emu, bus_emu):
            if emu is not None:
                emu.stop()
        if child is not None:
            child.terminate()
            child.wait(timeout=10)

    ms = [t * 1000 for t in times]
    result = {
        "ticks": len(ms),
        "emulators": "subprocess" if args.subprocess else "in-process",
        "wire_time": bool(args.wire_time and not args.subprocess),
        "median_ms": round(statistics.median(ms), 3),
        "p99_ms": round(percentile(ms, 0.99), 3),
        "max_ms": round(max(ms), 3),
        "mean_ms": round(statistics.fmean(ms), 3),
        "comm_retries": retries,
        "baud": profile.motors.baud,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        wire = " with wire time" if result["wire_time"] else ""
        print(f"{result['ticks']} ticks, emulators {result['emulators']}{wire}, {result['baud']} baud: "
              f"median {result['median_ms']} ms, p99 {result['p99_ms']} ms, max {result['max_ms']} ms, "
              f"mean {result['mean_ms']} ms, {retries} comm retries")
    return 0


if __name__ == "__main__":
    sys.exit(main())
