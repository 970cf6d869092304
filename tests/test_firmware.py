"""The SkinGrip board's firmware, as a lab flashes it: built for the Nano's ATmega328P with
Debian's AVR toolchain, then run in simavr (firmware/sim/nano_sim.c) with each electrode an RC
node on its receive pin, and read with the tool's own parser (skingrip_cli/rig/capboard.py).

These tests need gcc-avr, avr-libc, arduino-core-avr and libsimavr-dev (.ci/run installs them
and sets SKINGRIP_REQUIRE_FIRMWARE=1: there, a missing tool fails the test, never skips it)."""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess

import pytest

from firmware_support import BUILD_AND_SIMULATE, needs
from skingrip_cli import firmware
from skingrip_cli.rig.board_sweep import sweep
from skingrip_cli.rig.capboard import CapLine, InfoLine, parse_line


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    needs(*BUILD_AND_SIMULATE)
    out = tmp_path_factory.mktemp("firmware")
    return firmware.build(out), firmware.build_simulator(out)


def _steps_by_the_period(lines: list[CapLine]) -> None:
    """``ms`` steps by 100: each step 100 +/- 1 (Arduino's millis() skips a value every 42 ms or
    so: its timer ticks every 1.024 ms), never drifting (the schedule is fixed, not relative)."""
    steps = {b.board_ms - a.board_ms for a, b in zip(lines, lines[1:])}
    assert steps <= {99, 100, 101}, steps
    assert abs(lines[-1].board_ms - lines[0].board_ms - 100 * (len(lines) - 1)) <= 1


def _lines(run: firmware.Simulated) -> tuple[InfoLine, list[CapLine], list[bytes]]:
    raw = run.output.splitlines(keepends=True)
    parsed = [parse_line(r, n_electrodes=8, counts_max=65535) for r in raw]
    assert isinstance(parsed[0], InfoLine), raw[0]
    assert all(isinstance(p, CapLine) for p in parsed[1:])
    return parsed[0], parsed[1:], raw


def test_the_firmware_builds_for_the_nano_within_its_flash_and_ram(built, tmp_path, cli):
    b, _ = built
    assert b.elf.is_file() and b.hex.is_file()
    assert b.hex.read_text().splitlines()[-1] == ":00000001FF"  # an Intel HEX file, as avrdude takes it
    assert 0 < b.flash_bytes <= firmware.NANO.flash_max and 0 < b.ram_bytes <= firmware.NANO.ram_max
    # avr-size agrees with what the build reported (flash = .text + .data)
    sizes = dict(ln.split()[:2] for ln in subprocess.run(["avr-size", "-A", str(b.elf)], capture_output=True, text=True,
                                                         check=True).stdout.splitlines()[2:] if ln.strip() and ln.split()[1].isdigit())
    assert int(sizes[".text"]) + int(sizes[".data"]) == b.flash_bytes
    assert int(sizes[".data"]) + int(sizes[".bss"]) == b.ram_bytes
    # past the limit, the build fails and says why
    r = subprocess.run(["make", "-C", str(firmware.source_dir()), f"BUILD={b.elf.parent}", "FLASH_MAX=1000", "size"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "too large for the Arduino Nano" in r.stderr
    # the command line's build says the same, as JSON too
    r = cli("firmware", "build", "--out", str(tmp_path / "cli"), "--json")
    assert r.code == 0, r.output
    doc = json.loads(r.out)
    assert (doc["flash_bytes"], doc["flash_max"], doc["ram_bytes"], doc["ram_max"]) == (b.flash_bytes, 30720, b.ram_bytes, 2048)
    assert doc["hex"] == str(tmp_path / "cli" / "skingrip_nano.hex") and os.path.isfile(doc["hex"])


def test_the_simulated_board_speaks_the_format_at_10_hz(built):
    b, sim = built
    run = firmware.simulate(sim, b.elf, seconds=4.99, pf=30)
    info, lines, raw = _lines(run)
    assert "skingrip-v1 board=arduino-nano electrodes=8 rate_hz=10 firmware=skingrip-nano version=" in info.text
    assert all(r.endswith(b"\r\n") for r in raw)  # CRLF on every line, the banner too
    assert [s.seq for s in lines] == list(range(len(lines))) and len(lines) == 50
    _steps_by_the_period(lines)
    data_times = run.line_times_s[1:]  # simulated time of each line's end
    rate = (len(data_times) - 1) / (data_times[-1] - data_times[0])
    assert abs(rate - 10.0) <= 0.2
    assert all(not s.codes for s in lines)  # no timeouts at 30 pF


def test_counts_rise_with_capacitance_in_proportion(built):
    b, sim = built
    pf = [10, 15, 20, 40, 60, 80, 100, 120]
    _, lines, _ = _lines(firmware.simulate(sim, b.elf, seconds=1.05, pf=pf))
    med = [statistics.median(s.values[i] for s in lines[1:]) for i in range(8)]
    assert all(x < y for x, y in zip(med, med[1:])), med
    per_pf = [m / c for m, c in zip(med, pf)]  # the charge time is R*C*(ln of the thresholds): counts per pF steady
    assert max(per_pf) / min(per_pf) < 1.1, per_pf


def test_a_timeout_is_reported_as_the_library_does_and_read_as_a_missing_reading(built):
    b, sim = built
    run = firmware.simulate(sim, b.elf, seconds=1.05, pf=[30] * 7 + [400])
    _, lines, _ = _lines(run)
    assert all(b"-2*" in r for r in run.output.splitlines()[1:])  # electrode 8 prints -2 ...
    for s in lines:
        assert s.codes == (8,) and math.isnan(s.values[7])  # ... which the parser reads as missing
        assert all(not math.isnan(v) for v in s.values[:7])
    _steps_by_the_period(lines)  # and the period holds


def test_every_electrode_at_the_top_of_the_studys_range_still_reads_at_10_hz(built):
    """The study's range (firmware/README.md): open air to tight contact, 10-150 pF with 5 MOhm.
    With all eight at 150 pF, no reading times out and the lines still come at 10 Hz."""
    b, sim = built
    run = firmware.simulate(sim, b.elf, seconds=3.05, pf=150)
    _, lines, _ = _lines(run)
    assert len(lines) >= 29 and all(not s.codes for s in lines)
    _steps_by_the_period(lines)
    t = run.line_times_s[1:]
    assert abs((len(t) - 1) / (t[-1] - t[0]) - 10.0) <= 0.2


def test_a_larger_resistor_gives_larger_counts(built):
    b, sim = built
    _, small, _ = _lines(firmware.simulate(sim, b.elf, seconds=0.55, pf=20, r_ohm=1e6))
    _, large, _ = _lines(firmware.simulate(sim, b.elf, seconds=0.55, pf=20, r_ohm=5e6))
    ratio = statistics.median(s.values[0] for s in large[1:]) / statistics.median(s.values[0] for s in small[1:])
    assert 4.5 < ratio < 5.5


# ---------------------------------------------------------------- flashing


def test_flash_dry_run_prints_the_cores_avrdude_command_for_each_bootloader(cli, tmp_path):
    hex_path = tmp_path / "fw.hex"
    r = cli("firmware", "flash", "--port", "/dev/ttyUSB0", "--hex", str(hex_path), "--dry-run")
    assert r.code == 0, r.output
    new, old = r.out.strip().splitlines()
    assert new == f"avrdude -p atmega328p -c arduino -P /dev/ttyUSB0 -b 115200 -x attempts=3 -D -U flash:w:{hex_path}:i"
    assert old == new.replace("-b 115200", "-b 57600")  # the old bootloader's speed (boards.txt: atmega328old)
    r = cli("firmware", "flash", "--port", "/dev/ttyUSB0", "--hex", str(hex_path), "--dry-run", "--bootloader", "old")
    assert r.out.strip().splitlines() == [old]


def test_flash_to_a_port_that_is_not_there_or_a_bad_option_is_one_line_exit_2(cli, tmp_path):
    r = cli("firmware", "flash", "--port", str(tmp_path / "ttyUSB9"))
    assert r.code == 2 and r.err.strip().count("\n") == 0 and "no such port" in r.err
    r = cli("firmware", "flash", "--port", "/dev/ttyUSB0", "--bootloader", "newest", "--dry-run")
    assert r.code == 2 and "give one of auto, new, old" in r.err
    r = cli("firmware", "flash", "--port", "/dev/ttyUSB0", "--board", "teensy-lc", "--dry-run")
    assert r.code == 2 and "Teensy LC" in r.err


def test_flash_to_a_port_where_nothing_answers_is_one_line_exit_1(cli, tmp_path):
    needs(firmware.FLASH_TOOLS)
    from skingrip_cli.emulators.pty import PseudoTerminal

    hex_path = tmp_path / "fw.hex"
    hex_path.write_text(":00000001FF\n")
    silent = PseudoTerminal()  # a port that is there, and a board that never answers
    try:
        r = cli("firmware", "flash", "--port", silent.path, "--hex", str(hex_path), "--attempts", "1")
    finally:
        silent.close()
        silent.release()
    assert r.code == 1, r.output
    assert r.err.count("\n") == 1 and "did not take the firmware" in r.err
    assert "new bootloader (115200 baud): programmer is not responding" in r.err
    assert "old bootloader (57600 baud): programmer is not responding" in r.err


def _binary(hex_path, tmp_path) -> bytes:
    out = tmp_path / "fw.bin"
    subprocess.run(["avr-objcopy", "-I", "ihex", "-O", "binary", str(hex_path), str(out)], check=True)
    return out.read_bytes()


def test_avrdude_flashes_the_built_firmware_into_an_optiboot_nano(built, cli, tmp_path):
    """avrdude itself, unmodified, writes and verifies the HEX through the Nano's bootloader
    (Optiboot's STK500v1, emulated from its source): what lands in the flash is the HEX's bytes."""
    needs(firmware.FLASH_TOOLS)
    from skingrip_cli.emulators.bootloader import OptibootEmulator

    b, _ = built
    with OptibootEmulator(115200).start() as nano:
        r = cli("firmware", "flash", "--port", nano.path, "--hex", str(b.hex))
        assert r.code == 0, r.output
        assert r.out.strip() == f"{nano.path}: flashed {b.hex} (new bootloader, 115200 baud)"
        image = _binary(b.hex, tmp_path)
        assert len(image) == b.flash_bytes and bytes(nano.flash[:len(image)]) == image
        assert nano.pages_written == -(-len(image) // 128) and nano.sessions_ended == 1  # 128-byte pages, then 'Q'
        assert set(nano.flash[len(image):]) == {0xFF}  # -D: nothing else erased or written


def test_an_old_bootloader_nano_is_flashed_at_57600_after_the_new_rate_fails(built, cli, tmp_path):
    needs(firmware.FLASH_TOOLS)
    from skingrip_cli.emulators.bootloader import OptibootEmulator

    b, _ = built
    with OptibootEmulator(57600).start() as nano:
        r = cli("firmware", "flash", "--port", nano.path, "--hex", str(b.hex), "--attempts", "1")
        assert r.code == 0, r.output
        assert r.out.strip() == f"{nano.path}: flashed {b.hex} (old bootloader, 57600 baud)"
        image = _binary(b.hex, tmp_path)
        assert bytes(nano.flash[:len(image)]) == image


def test_a_missing_toolchain_names_the_debian_packages(monkeypatch, tmp_path):
    monkeypatch.setattr(firmware.shutil, "which", lambda tool: None)
    with pytest.raises(firmware.FirmwareError) as e:
        firmware.build(tmp_path)
    assert "avr-gcc (package gcc-avr)" in str(e.value) and "apt-get install" in str(e.value)
    assert e.value.exit_code == 2


def test_the_sweep_reads_the_studys_range_without_timeouts_and_within_the_period(built, cli):
    b, sim = built
    rows = sweep(sim, b.elf, [15, 105, 250, 300], seconds=1.05)
    in_range, past = rows[:3], rows[3]
    assert [r.timeouts for r in in_range] == [0, 0, 0] and all(r.readings >= 72 for r in rows)
    assert in_range[0].counts < in_range[1].counts < in_range[2].counts
    assert all(r.busy_ms < 50 for r in rows)  # eight readings and the line sent, in half the period at most
    assert all(abs(r.rate_hz - 10) <= 0.2 for r in rows)
    assert past.timeouts == past.readings and math.isnan(past.counts)  # past the timeout: every reading -2
    r = cli("firmware", "sweep", "--pf", "20,40")
    assert r.code == 0, r.output
    table = r.out.strip().splitlines()
    assert table[0].startswith("| C (pF), all 8, R = 5 MOhm") and len(table) == 4
    assert table[2].startswith("| 20 | ") and "| 0 of 160 |" in table[2]
    assert cli("firmware", "sweep", "--pf", "20,x").code == 2


def test_emulate_serves_the_board_from_the_simulated_firmware(built, tmp_path):
    """``skingrip emulate --capacitance-board firmware``: the firmware itself on the pty, read by
    the tool's reader; the baseline's Teensy LC has no simulator: one line, exit 2."""
    import signal
    import sys
    import time

    from skingrip_cli.rig.capboard import CapBoardReader

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}  # built afresh, as on a new machine
    proc = subprocess.Popen([sys.executable, "-m", "skingrip_cli", "emulate", "--capacitance-board", "firmware", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        lines = []
        while not lines or lines[-1] != "}\n":
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            lines.append(line)
        doc = json.loads("".join(lines))
        assert doc["capacitance"]["source"] == "firmware" and doc["capacitance"]["board"] == "arduino-nano"
        got = []
        with CapBoardReader(doc["capacitance"]["port"], 8, counts_max=65535) as reader:
            deadline = time.monotonic() + 10
            while len(got) < 5 and time.monotonic() < deadline:
                s = reader.read()
                if s is not None and (not got or s.seq != got[-1].seq):
                    got.append(s)
                time.sleep(0.02)
        assert len(got) == 5, got
        # the built-in source drifts around 300 counts (21 pF): the firmware reads it at ~14.6 counts per pF
        assert all(150 < v < 500 for s in got for v in s.raw), [s.raw for s in got]
        assert (tmp_path / "cache" / "skingrip" / "firmware" / "skingrip_nano.elf").is_file()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    r = subprocess.run([sys.executable, "-m", "skingrip_cli", "emulate", "--effector", "baseline", "--capacitance-board", "firmware"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Teensy" not in r.stderr and "teensy-lc" in r.stderr, r.stderr


def test_the_firmware_says_what_it_is_when_asked(built):
    """The identity query: '?' on the simulated Nano's UART (through the emulated board's pty, as
    the tool sends it) has the banner printed again, between two lines; the tool's table of what
    each board runs (capboard.FIRMWARE) is what the sketches' own #defines say."""
    import re
    import time

    from skingrip_cli.emulators.firmware_board import FirmwareBoard
    from skingrip_cli.rig.capboard import FIRMWARE, BoardIdentity, CapBoardReader, identity_problem

    b, sim = built
    with FirmwareBoard(lambda: [20.0] * 8, simulator=sim, elf=b.elf) as board:
        with CapBoardReader(board.path, 8) as reader:
            answers = []
            for _ in range(3):
                seen = reader.samples
                answers.append(reader.identify(timeout_s=2.0))
                time.sleep(0.25)
                assert reader.samples > seen  # the readings go on around each answer
            assert reader.garbage_lines == 0 and reader.lines_lost == 0
    assert answers == [BoardIdentity("arduino-nano", 8, 10.0, *FIRMWARE["arduino-nano"])] * 3
    assert identity_problem(answers[0], board="arduino-nano", n_electrodes=8, effector="skingrip") is None
    for board, sketch in (("arduino-nano", "skingrip_nano/skingrip_nano.ino"),
                          ("teensy-lc", "baseline_teensylc/baseline_teensylc.ino")):
        text = (firmware.source_dir() / sketch).read_text()
        defines = dict(re.findall(r'#define FIRMWARE_(NAME|VERSION) "([^"]+)"', text))
        assert (defines["NAME"], defines["VERSION"]) == FIRMWARE[board]
