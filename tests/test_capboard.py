"""Capacitance board: the line format, the parser, and the pyserial reader against the emulator."""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skingrip_cli.emulators.capboard import CapBoardEmulator
from skingrip_cli.errors import FaultError, SensorDisconnected, SensorNoData, SensorOpenError
from skingrip_cli.interfaces import CapSample
from skingrip_cli.profiles import load_profile
from skingrip_cli.rig.capboard import (
    BoardIdentity,
    CapBoardReader,
    CapLine,
    InfoLine,
    LineError,
    board_identity,
    checksum,
    format_line,
    parse_line,
)
from waiting import wait_until


def constant(n, value=300.0):
    return lambda: [value + i for i in range(n)]


# ---------------------------------------------------------------- the format


def test_format_line_matches_the_documented_example():
    line = format_line(42, 4200, [512, 498, 530, 0, 0, 0, -2, 77])
    body = b"SG,42,4200,512,498,530,0,0,0,-2,77"
    assert line == b"$" + body + b"*%02X\r\n" % checksum(body)
    assert line.startswith(b"$SG,42,4200,") and line.endswith(b"\r\n")


def test_parse_valid_line_with_timeout_reading():
    parsed = parse_line(format_line(7, 1234, [10, 20, -2, 40, 50, 60, 70, 80]), n_electrodes=8)
    assert isinstance(parsed, CapLine)
    assert parsed.seq == 7 and parsed.board_ms == 1234
    assert parsed.values[:2] == (10.0, 20.0)
    assert math.isnan(parsed.values[2])
    assert parsed.codes == (3,)


def test_parse_accepts_lowercase_checksum_and_bare_newline():
    line = format_line(1, 2, [5, 6, 7, 8, 9, 10])
    star = line.rfind(b"*")
    lower = line[: star + 1] + line[star + 1: star + 3].lower() + b"\n"
    assert parse_line(lower, n_electrodes=6).values == (5.0, 6.0, 7.0, 8.0, 9.0, 10.0)


@pytest.mark.parametrize(
    "raw, reason",
    [
        (b"SG,1,2,3,4,5,6,7,8,9,10*00\r\n", "does not start"),
        (b"$SG,1,2,3,4,5,6,7,8,9,10\r\n", "no checksum"),
        (b"$SG,1,2,3,4,5,6,7,8,9,10*G1\r\n", "two hex"),
        (b"", "empty"),
        (b"\xff\xfe\x00garbage\r\n", "does not start"),
        (b"$SG," + b"1," * 200 + b"1*00\r\n", "too long"),
    ],
)
def test_parse_rejects_malformed_lines(raw, reason):
    with pytest.raises(LineError, match=reason):
        parse_line(raw, n_electrodes=8)


def test_parse_rejects_bad_checksum_and_wrong_count():
    good = format_line(3, 4, [1] * 8)
    star = good.rfind(b"*")
    bad = good[: star + 1] + b"%02X\r\n" % (int(good[star + 1: star + 3], 16) ^ 1)
    with pytest.raises(LineError, match="checksum mismatch"):
        parse_line(bad, n_electrodes=8)
    with pytest.raises(LineError, match="7 readings, expected 8"):
        parse_line(format_line(3, 4, [1] * 7), n_electrodes=8)
    with pytest.raises(LineError, match="above the board's maximum"):
        parse_line(format_line(3, 4, [70000] + [1] * 7), n_electrodes=8, counts_max=65535)


def test_parse_info_line():
    parsed = parse_line(b"# skingrip-v1 board=arduino-nano electrodes=8 rate_hz=10\r\n")
    assert parsed == InfoLine("skingrip-v1 board=arduino-nano electrodes=8 rate_hz=10")


def test_capsense_tsv_with_and_without_elapsed_ms():
    with_ms = parse_line(b"12\t300\t-2\t310\r\n", n_electrodes=3, line_format="capsense-tsv")
    assert with_ms.elapsed_ms == 12.0 and with_ms.values[0] == 300.0 and math.isnan(with_ms.values[1])
    assert with_ms.codes == (2,) and with_ms.seq is None
    plain = parse_line(b"300\t305\t310\n", n_electrodes=3, line_format="capsense-tsv")
    assert plain.values == (300.0, 305.0, 310.0) and plain.elapsed_ms is None
    with pytest.raises(LineError):
        parse_line(b"300\t305\n", n_electrodes=3, line_format="capsense-tsv")
    with pytest.raises(LineError):
        parse_line(b"12\tabc\t305\t310\n", n_electrodes=3, line_format="capsense-tsv")


@settings(max_examples=200, deadline=None)
@given(
    seq=st.integers(0, 2**32 - 1),
    ms=st.integers(0, 2**32 - 1),
    values=st.lists(st.one_of(st.integers(0, 65535), st.just(-2)), min_size=1, max_size=16),
)
def test_format_parse_round_trip(seq, ms, values):
    parsed = parse_line(format_line(seq, ms, values), n_electrodes=len(values))
    assert parsed.seq == seq and parsed.board_ms == ms
    for v, got in zip(values, parsed.values, strict=True):
        assert (math.isnan(got) if v < 0 else got == v)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=80))
def test_parser_never_crashes_on_noise(raw):
    try:
        parse_line(raw, n_electrodes=8)
    except LineError:
        pass


# ---------------------------------------------------------------- the reader over pyserial


def test_reader_reads_newest_unread_sample():
    with CapBoardEmulator(constant(8), n_electrodes=8, rate_hz=50) as emu:
        with CapBoardReader(emu.path, 8, first_line_timeout_s=5) as reader:
            assert wait_until(lambda: reader.samples >= 5)
            before = time.monotonic()
            s = reader.read()
            assert isinstance(s, CapSample)
            assert s.raw == tuple(300.0 + i for i in range(8))
            assert s.t <= before  # host arrival time, monotonic clock
            assert s.seq >= 4  # the newest, not the first: older unread samples are skipped
            assert wait_until(lambda: reader.samples >= 10)
            s2 = reader.read()
            assert s2 is not None and s2.seq > s.seq and s2.t > s.t
            emu.set_stale(True)  # the board goes quiet: once drained, read() says None
            time.sleep(0.1)
            reader.read()
            assert reader.read() is None


def test_reader_skips_garbage_and_turns_minus_two_into_nan():
    with CapBoardEmulator(constant(8), n_electrodes=8, rate_hz=50) as emu:
        with CapBoardReader(emu.path, 8) as reader:
            emu.send_garbage(4)  # noise, partial, bad checksum, wrong field count
            emu.timeout_reading(3, n=1000)
            assert wait_until(lambda: reader.garbage_lines >= 4 and reader.invalid_readings >= 3)
            assert wait_until(lambda: (s := reader.read()) is not None and math.isnan(s.raw[2]))
            s = None
            while s is None:
                s = reader.read()
            assert math.isnan(s.raw[2]) and s.raw[0] == 300.0
            assert reader.connected


def test_reader_measures_the_rate():
    with CapBoardEmulator(constant(6), n_electrodes=6, rate_hz=20) as emu:
        with CapBoardReader(emu.path, 6) as reader:
            assert wait_until(lambda: reader.samples >= 12)
            assert 10 <= reader.rate_hz <= 40


def test_reader_reports_disconnect_as_typed_error():
    with CapBoardEmulator(constant(8), n_electrodes=8, rate_hz=50) as emu:
        reader = CapBoardReader(emu.path, 8)
        assert wait_until(lambda: reader.samples >= 2)
        emu.unplug()
        assert wait_until(lambda: not reader.connected)
        with pytest.raises(SensorDisconnected) as info:
            reader.read()
        assert isinstance(info.value, FaultError) and info.value.exit_code == 1
        reader.close()


def test_reader_times_out_when_the_board_says_nothing():
    emu = CapBoardEmulator(constant(8), n_electrodes=8, rate_hz=50, banner=False)
    emu.set_stale(True)
    with emu:
        with pytest.raises(SensorNoData, match="nothing arrived"):
            CapBoardReader(emu.path, 8, first_line_timeout_s=0.3)


def test_reader_wrong_electrode_count_is_no_data_with_a_hint():
    with CapBoardEmulator(constant(6), n_electrodes=6, rate_hz=50) as emu:
        with pytest.raises(SensorNoData, match="no valid skingrip-v1 line with 8 readings"):
            CapBoardReader(emu.path, 8, first_line_timeout_s=0.4)


def test_unpaced_emulator_prints_only_when_asked():
    values = iter(range(1000))
    with CapBoardEmulator(lambda: [float(next(values))] * 8, n_electrodes=8, paced=False) as emu:
        emu.emit()  # before the reader opens: flushed away at open, as after a board reset
        with CapBoardReader(emu.path, 8, first_line_timeout_s=None) as reader:
            assert reader.read() is None
            emu.emit()
            assert wait_until(lambda: reader.samples >= 1)
            time.sleep(0.2)
            n = reader.samples
            assert n <= 2 and emu.lines_sent == 2  # nothing on a timer
            for _ in range(3):
                emu.emit()
            assert wait_until(lambda: reader.samples == n + 3)
            assert reader.read().raw[0] == 4.0


def test_emulator_keeps_a_failing_source_and_goes_quiet():
    def broken():
        raise RuntimeError("sim crashed")

    with CapBoardEmulator(broken, n_electrodes=8, rate_hz=50, banner=False) as emu:
        with pytest.raises(SensorNoData):
            CapBoardReader(emu.path, 8, first_line_timeout_s=0.3)
        assert isinstance(emu.error, RuntimeError) and emu.lines_sent == 0


def test_reader_open_error_on_missing_port(tmp_path):
    with pytest.raises(SensorOpenError, match="cannot open"):
        CapBoardReader(str(tmp_path / "ttyUSB9"), 8)


def test_reader_counts_board_reset():
    with CapBoardEmulator(constant(8), n_electrodes=8, rate_hz=50) as emu:
        with CapBoardReader(emu.path, 8) as reader:
            assert wait_until(lambda: reader.samples >= 3)
            emu.reset_board()
            assert wait_until(lambda: reader.board_resets == 1 and reader.info_lines >= 1)
            assert "skingrip-v1" in reader.last_info


def test_reader_capsense_tsv_from_profile_settings():
    profile = load_profile("baseline")
    emu = CapBoardEmulator(constant(6), n_electrodes=6, rate_hz=50, line_format="capsense-tsv")
    with emu:
        reader = CapBoardReader(emu.path, profile.n_electrodes, line_format="capsense-tsv")
        try:
            seqs = []
            deadline = time.monotonic() + 5
            while len(seqs) < 3 and time.monotonic() < deadline:
                s = reader.read()
                if s is not None:
                    assert s.raw == tuple(300.0 + i for i in range(6))
                    seqs.append(s.seq)
                time.sleep(0.01)
            assert len(seqs) == 3 and seqs == sorted(set(seqs))  # host-numbered, increasing
        finally:
            reader.close()


def test_reader_from_profile_uses_profile_port_override():
    profile = load_profile("skingrip")
    with CapBoardEmulator.from_profile(profile, constant(8)) as emu:
        with CapBoardReader.from_profile(profile, port=emu.path) as reader:
            assert reader.n_electrodes == 8 and reader.baud == profile.capacitance.baud
            assert wait_until(lambda: reader.read() is not None)


# ---------------------------------------------------------------- the firmware prints what the parser reads

ARDUINO_STUB = r"""
#include <cstdio>
#include <cstdint>
#include <cstring>
#include <string>
typedef uint8_t byte;
static unsigned long fake_ms = 0;
unsigned long millis() { return fake_ms++; }
#define F(s) (s)
struct FakeSerial {
  std::string out, in;
  void begin(long) {}
  void print(const char *s) { out += s; }
  int available() const { return (int)in.size(); }
  int read() { int c = (unsigned char)in[0]; in.erase(0, 1); return c; }
  explicit operator bool() const { return true; }
  bool operator!() const { return false; }
} Serial;
int touchRead(uint8_t pin) { return 1000 + pin; }
"""

MAIN = r"""
int main() {
  setup();
  for (int i = 0; i < 5; i++) {
    if (i == 2) Serial.in = "x?";  // the host's identity query (and a byte it ignores)
    loop();
  }
  fputs(Serial.out.c_str(), stdout);
  return 0;
}
"""


def test_teensy_firmware_prints_lines_the_parser_accepts(tmp_path):
    """The Teensy LC's sketch, compiled on the host against stub headers (no Debian toolchain
    builds its core). The Nano's is built for the AVR and run in simavr: tests/test_firmware.py."""
    import pathlib
    import shutil
    import subprocess

    if shutil.which("g++") is None:
        pytest.skip("no C++ compiler")
    n = 6
    src = pathlib.Path(__file__).resolve().parents[1] / "firmware" / "baseline_teensylc" / "baseline_teensylc.ino"
    (tmp_path / "Arduino.h").write_text(ARDUINO_STUB)
    (tmp_path / "main.cpp").write_text(f'#include "Arduino.h"\n#include "{src}"\n' + MAIN)
    exe = tmp_path / "fw"
    subprocess.run(["g++", "-std=c++17", "-I", str(tmp_path), "-o", str(exe), str(tmp_path / "main.cpp")],
                   check=True, capture_output=True, timeout=60)
    out = subprocess.run([str(exe)], check=True, capture_output=True, timeout=10).stdout
    lines = out.splitlines(keepends=True)
    banner = b"# skingrip-v1 board=teensy-lc electrodes=6 rate_hz=10 firmware=skingrip-teensylc version=1.2.0\r\n"
    assert lines[0] == banner
    assert lines[3] == banner and lines.count(banner) == 2  # '?' answered between two lines, once
    assert board_identity(banner.decode().strip("# \r\n")) == BoardIdentity("teensy-lc", 6, 10.0, "skingrip-teensylc", "1.2.0")
    parsed = [parse_line(raw, n_electrodes=n, counts_max=65535) for raw in lines[1:] if raw != banner]
    assert [p.seq for p in parsed] == [0, 1, 2, 3, 4]
    assert all(isinstance(p, CapLine) for p in parsed)
    assert parsed[0].values == (1015.0, 1016.0, 1017.0, 1018.0, 1019.0, 1022.0)


def _reader_threads(port: str) -> list:
    import threading

    return [t for t in threading.enumerate() if t.name == f"capboard {port}"]


def test_read_in_caller_reads_the_port_in_the_callers_thread_then_gives_it_back():
    with CapBoardEmulator(constant(8), n_electrodes=8, rate_hz=50) as emu:
        with CapBoardReader(emu.path, 8, first_line_timeout_s=5) as reader:
            assert _reader_threads(emu.path)  # a background thread reads
            with reader.read_in_caller() as caller:
                assert caller is True
                assert _reader_threads(emu.path) == []  # it rests: only the caller reads the port
                reader.read()
                got = []
                for _ in range(5):
                    assert reader.wait_new(1.0)
                    s = reader.read()
                    assert s is not None and s.raw == tuple(300.0 + i for i in range(8))
                    assert 0.0 <= time.monotonic() - s.t < 0.05  # stamped as it arrived, while the caller waited
                    got.append(s.seq)
                assert got == sorted(got) and len(set(got)) == 5
                n = reader.samples
                time.sleep(0.1)  # nobody reads: the lines wait in the port, not in the reader
                assert reader.samples == n
                assert reader.read() is not None and reader.samples >= n + 3  # read() takes what waits
                emu.set_stale(True)
                time.sleep(0.05)
                reader.read()
                t0 = time.monotonic()
                assert reader.wait_new(0.2) is False  # a silent board: the wait ends at its timeout
                assert 0.19 <= time.monotonic() - t0 < 0.3
                emu.set_stale(False)
            assert len(_reader_threads(emu.path)) == 1  # the background thread reads again
            n = reader.samples
            assert wait_until(lambda: reader.samples >= n + 3)
        assert _reader_threads(emu.path) == []


def test_read_in_caller_keeps_a_line_split_across_reads_and_reports_a_disconnect():
    import os
    import pty

    master, slave = pty.openpty()
    port = os.ttyname(slave)
    try:
        with CapBoardReader(port, 8, first_line_timeout_s=None) as reader:
            with reader.read_in_caller():
                line = format_line(7, 70, [500 + i for i in range(8)])
                os.write(master, line[:9])  # half a line now, the rest later
                assert reader.wait_new(0.1) is False
                os.write(master, line[9:] + format_line(8, 80, [600] * 8)[:5])
                assert reader.wait_new(1.0)
                s = reader.read()
                assert s is not None and s.seq == 7 and s.raw == tuple(500.0 + i for i in range(8))
                assert reader.garbage_lines == 0
                os.close(master)  # the board's end goes away
                master = -1
                os.close(slave)
                slave = -1
                assert reader.wait_new(1.0)  # the error ends the wait
                with pytest.raises(SensorDisconnected):
                    reader.read()
            assert _reader_threads(port) == []  # no thread started again on a failed port
    finally:
        for fd in (master, slave):
            if fd >= 0:
                os.close(fd)


def test_identity_problem_names_each_mismatch_in_its_own_sentence():
    from skingrip_cli.rig.capboard import FIRMWARE, identity_problem

    def said(board, electrodes, firmware, version, *, want="arduino-nano", n=8, heard="readings"):
        who = None if board is None else BoardIdentity(board, electrodes, 10.0, firmware, version)
        return identity_problem(who, board=want, n_electrodes=n, effector="skingrip" if n == 8 else "baseline", heard=heard)

    name, version = FIRMWARE["arduino-nano"]
    assert said("arduino-nano", 8, name, version) is None
    major, minor, patch = (int(p) for p in version.split("."))
    assert said("arduino-nano", 8, name, f"{major}.{minor}.{patch + 1}") is None  # a newer patch is fine
    assert "newer than this tool knows" in said("arduino-nano", 8, name, f"{major + 1}.0.0")
    assert "older than the" in said("arduino-nano", 8, name, f"{major}.{minor - 1}.9" if minor else f"{major - 1}.9.9")
    assert "names no firmware or version" in said("arduino-nano", 8, None, None)
    assert "runs capsense-demo 1.0, not skingrip-nano" in said("arduino-nano", 8, "capsense-demo", "1.0")
    assert "reads 6 electrodes, the skingrip tool's profile has 8" in said("arduino-nano", 6, name, version)
    assert said("arduino-nano", 8, name, version, want="teensy-lc", n=6).startswith("this is an arduino-nano board")
    teensy_old = said("teensy-lc", 6, "skingrip-teensylc", "1.0.0", want="teensy-lc", n=6)
    assert "Teensyduino or PlatformIO" in teensy_old and "skingrip firmware flash" not in teensy_old
    assert "skingrip firmware flash --board arduino-nano" in said(None, None, None, None)
    assert said(None, None, None, None, heard="nothing").startswith("nothing arrived")
    assert said(None, None, None, None, heard="garbage").startswith("bytes arrive but neither")
    assert board_identity("skingrip-v1 board=teensy-lc electrodes=6 rate_hz=10") == BoardIdentity("teensy-lc", 6, 10.0, None, None)
    assert board_identity("calibrating, please wait") is None
