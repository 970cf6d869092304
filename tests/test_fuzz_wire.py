"""Fuzzing the readers of outside input on the wire and at the questionnaire: the capacitance
line parser, the Dynamixel Protocol 2.0 packet decoder and control table of the emulator, and
the questionnaire's answer parsers. Nothing but the typed errors may escape."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skingrip_cli.emulators.dynamixel import Decoder, DynamixelBusEmulator, encode
from skingrip_cli.errors import SkingripError
from skingrip_cli.protocol import load_protocol
from skingrip_cli.resources import protocol_path
from skingrip_cli.rig.capboard import CapLine, InfoLine, LineError, format_line, parse_line
from skingrip_cli.study import questionnaire as Q
from skingrip_cli.study.study import init_study

pytestmark = pytest.mark.fuzz  # the examples per test: HYPOTHESIS_PROFILE (tests/conftest.py)
FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------- capacitance lines

counts = st.lists(st.integers(min_value=-2, max_value=70000), min_size=1, max_size=10)


def _mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for pos, byte in edits:
        if b:
            b[pos % len(b)] = byte
    return bytes(b)


@FUZZ
@given(raw=st.one_of(st.binary(max_size=300),
                     st.builds(lambda v, e: _mutate(format_line(7, 1234, v), e), counts,
                               st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4)),
                     st.text(max_size=200).map(lambda t: t.encode("utf-8", "surrogatepass"))),
       n=st.one_of(st.none(), st.integers(1, 10)),
       fmt=st.sampled_from(["skingrip-v1", "capsense-tsv"]))
def test_capacitance_line_parser_only_raises_line_error(raw, n, fmt):
    try:
        out = parse_line(raw, n_electrodes=n, line_format=fmt, counts_max=65535)
    except LineError:
        return
    assert isinstance(out, (CapLine, InfoLine))
    if isinstance(out, CapLine):
        assert n is None or len(out.values) == n
        assert all(math.isnan(v) or v >= 0 for v in out.values)


@FUZZ
@given(values=st.lists(st.integers(min_value=0, max_value=65535), min_size=1, max_size=10),
       seq=st.integers(0, 2**32 - 1), ms=st.integers(0, 2**32 - 1))
def test_a_valid_line_round_trips(values, seq, ms):
    out = parse_line(format_line(seq, ms, values), n_electrodes=len(values))
    assert isinstance(out, CapLine) and list(out.values) == values and out.seq == seq


# ---------------------------------------------------------------- Dynamixel packets

_BUS = DynamixelBusEmulator((1, 2))  # never started: only its packet handling is exercised


@FUZZ
@given(chunks=st.lists(st.one_of(
    st.binary(max_size=64),
    st.builds(lambda i, ins, p, c: encode(i, ins, p, corrupt=c), st.integers(0, 253), st.integers(0, 255),
              st.binary(max_size=40), st.booleans()),
), max_size=6))
def test_dynamixel_decoder_and_control_table_never_raise(chunks):
    decoder = Decoder()
    for chunk in chunks:
        for packet in decoder.feed(chunk):
            answer = _BUS.handle(packet)  # the emulated motors answer or stay silent, never crash
            assert isinstance(answer, bytes)
            for reply in Decoder().feed(answer):
                assert reply.crc_ok


@FUZZ
@given(params=st.binary(max_size=60))
def test_stuffed_packets_decode_to_what_was_sent(params):
    packets = Decoder().feed(encode(1, 0x03, params))
    assert len(packets) == 1 and packets[0].crc_ok and packets[0].params == params


# ---------------------------------------------------------------- questionnaire answers

_tmp = tempfile.mkdtemp()
with init_study(Path(_tmp) / "s", load_protocol(protocol_path("pilot")), seed=1) as _study:
    LIKERT = Q.likert_spec(_study)
    PREF = Q.preference_spec(_study)

answer = st.one_of(st.text(max_size=30), st.integers(-10**6, 10**6), st.floats(allow_nan=True), st.none(), st.booleans())


@FUZZ
@given(text=st.one_of(st.text(max_size=60), st.lists(answer, max_size=6)), one=answer)
def test_likert_answer_parsers_only_refuse_with_usage_errors(text, one):
    try:
        values = Q.parse_answers(LIKERT, text)
        assert len(values) == len(LIKERT.items)
        assert all(v is None or 1 <= v <= LIKERT.points for v in values)
    except SkingripError:
        pass
    try:
        v = Q.validate_response(LIKERT, one)
        assert 1 <= v <= LIKERT.points
    except SkingripError:
        pass


@FUZZ
@given(preferred=answer, reasons=st.one_of(st.text(max_size=60), st.lists(answer, max_size=10)),
       free=st.one_of(st.text(max_size=600), st.none()))
def test_preference_parsers_only_refuse_with_usage_errors(preferred, reasons, free):
    for fn, arg in ((Q.parse_preferred, preferred), (Q.parse_reasons, reasons), (Q.check_free_text, free)):
        try:
            fn(PREF, arg)
        except SkingripError:
            pass
