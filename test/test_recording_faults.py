"""Fault injection: flipped bits and zeroed ranges in every record kind of a recording.

The reader trusts no index or summary record it can check (``recording.framing``): damage to one of
them costs no sample, damage to a chunk costs that chunk, and whatever is lost is reported (``lost``,
``repairs``), never left as NaN in silence. Records are found by walking the intact file with
``struct`` (not the reader under test); every read is compared sample for sample with the intact
read at the same stamps."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from mcap.opcode import Opcode

from spherical_joint_sim import recording as R
from spherical_joint_sim.recording.synthetic import synthetic_samples

N = 1501
PARAMETERS = {"joint.clearance": 1e-3, "excitation.source": "harmonic"}
#: Kinds whose damage must cost nothing (copies or hints of what the chunks hold).
INDEX_KINDS = ("MESSAGE_INDEX", "CHUNK_INDEX", "STATISTICS", "METADATA_INDEX", "SUMMARY_OFFSET",
               "FOOTER", "DATA_END", "SUMMARY_SCHEMA", "SUMMARY_CHANNEL")
#: Data records of a complete file: the summary holds their copies (metadata: its index), so
#: damage to them costs nothing either (the parameters record may be lost: then said so).
DATA_KINDS = ("HEADER", "METADATA", "SCHEMA", "CHANNEL")
FAULTS = {  # name -> (offset into the record, what): flip bit b at that byte, or zero n bytes there
    "opcode bit 0": (0, ("flip", 0)), "opcode bit 7": (0, ("flip", 7)),
    "length low bit": (1, ("flip", 2)), "length high bit": (6, ("flip", 5)),
    "first body byte": (9, ("flip", 4)), "body middle": ("middle", ("flip", 3)),
    "last byte": ("last", ("flip", 1)), "zero 4 KiB": (0, ("zero", 4096)),
    "zero body": (9, ("zero", None)),
}
_NAMES = {v: k for k, v in vars(Opcode).items() if isinstance(v, int)}


def _records(data: bytes) -> list[tuple[str, int, int]]:
    """(kind, offset, body length) of each record, walked by struct; summary copies of schemas
    and channels named SUMMARY_*."""
    out, pos, in_summary = [], 8, False
    while pos < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        kind = _NAMES[opcode]
        if kind == "DATA_END":
            in_summary = True
        elif in_summary and kind in ("SCHEMA", "CHANNEL"):
            kind = "SUMMARY_" + kind
        out.append((kind, pos, length))
        pos += 9 + length
    return out


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """An intact recording (small first chunks, then 0.5 s ones: 7 chunks), the same file cut off
    before its data end (as a crash leaves it), their intact reads and their records."""
    path = tmp_path_factory.mktemp("faults") / "run.mcap"
    with R.McapRecorder(path, PARAMETERS) as rec:
        rec.write(synthetic_samples(N))
    data = path.read_bytes()
    records = _records(data)
    data_end = next(pos for kind, pos, _ in records if kind == "DATA_END")
    cut = data[:data_end]
    variants = {"complete": (data, records), "cut": (cut, [r for r in records if r[1] < data_end])}
    return path, variants, R.read_run(path)


def _damaged(data: bytes, pos: int, length: int, fault: str) -> bytes:
    at, (what, arg) = FAULTS[fault]
    at = {"middle": 9 + length // 2, "last": 8 + length}.get(at, at)
    b = bytearray(data)
    if what == "flip":
        b[pos + at] ^= 1 << arg
    else:
        n = length if arg is None else arg
        b[pos + at:pos + at + n] = bytes(len(b[pos + at:pos + at + n]))
    return bytes(b)


def _check(run: R.RecordedRun, intact: R.RecordedRun) -> np.ndarray:
    """Every sample read equals the intact read at its stamp, nothing is NaN unless counted in
    ``missing``; the stamps of the intact read that are gone."""
    assert not run.missing and not run.unmatched
    at = np.searchsorted(intact.stamp, run.stamp)
    assert np.array_equal(intact.stamp[np.minimum(at, len(intact) - 1)], run.stamp)
    for name in ("ball_position", "ball_orientation", "socket_position", "excitation", "force", "torque"):
        np.testing.assert_array_equal(getattr(run, name), getattr(intact, name)[at], err_msg=name)
    return np.setdiff1d(intact.stamp, run.stamp)


def _reported(gone: np.ndarray, run: R.RecordedRun) -> bool:
    """Does a reported lost chunk cover every missing stamp (a bound of -1: unknown)?"""
    return all(any((c.start_time < 0 or c.start_time <= g) and (c.end_time < 0 or g <= c.end_time)
                   for c in run.lost) for g in gone.tolist())


def _cases(kinds, variant, but=()):
    return [(variant, kind, fault) for kind in kinds for fault in FAULTS if fault not in but]


@pytest.mark.parametrize("variant, kind, fault", _cases(INDEX_KINDS, "complete") + _cases(
    ("MESSAGE_INDEX",), "cut"), ids=lambda v: str(v))
def test_damaged_index_costs_no_sample(files, tmp_path, variant, kind, fault):
    """One index or summary record damaged (each of the first, a middle and the last of its kind):
    every sample is still read, exactly; a zeroed 4 KiB that runs on into the next chunk may cost
    that one chunk, and says so."""
    path, variants, intact = files
    data, records = variants[variant]
    chosen = [r for r in records if r[0] == kind]
    assert chosen, kind
    for _, pos, length in {id(r): r for r in (chosen[0], chosen[len(chosen) // 2], chosen[-1])}.values():
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(_damaged(data, pos, length, fault))
        run = R.read_run(bad)
        gone = _check(run, intact)
        spill = fault == "zero 4 KiB" and length + 9 < 4096
        assert len(run.lost) <= (1 if spill else 0), (pos, run.lost, run.repairs)
        assert _reported(gone, run), (pos, len(gone), run.lost)
        assert sum(1 for _ in R.iter_messages(bad)) == 4 * len(run), pos        # replay's path too


@pytest.mark.parametrize("variant, kind, fault", _cases(("CHUNK",), "complete") + _cases(("CHUNK",), "cut")
                         + _cases(DATA_KINDS, "complete")
                         # (in a cut file 4 KiB from the header zero the channel records: their topics)
                         + _cases(("HEADER", "METADATA"), "cut", but=("zero 4 KiB",)),
                         ids=lambda v: str(v))
def test_damaged_chunk_costs_at_most_that_chunk(files, tmp_path, variant, kind, fault):
    """A chunk damaged costs at most that chunk (its samples reported lost); a header or metadata
    record damaged costs no sample (a lost parameters record is said in ``repairs``)."""
    path, variants, intact = files
    data, records = variants[variant]
    chosen = [r for r in records if r[0] == kind]
    for _, pos, length in {id(r): r for r in (chosen[0], chosen[len(chosen) // 2], chosen[-1])}.values():
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(_damaged(data, pos, length, fault))
        run = R.read_run(bad)
        gone = _check(run, intact)
        assert len(run.lost) <= 1, (pos, run.lost)
        assert _reported(gone, run), (pos, len(gone), run.lost, run.repairs)
        if kind != "CHUNK":
            assert len(gone) == 0 or (fault == "zero 4 KiB" and len(run.lost) == 1), (pos, run.repairs)
            assert run.parameters == PARAMETERS or (run.parameters is None and any(
                "parameters are unknown" in r for r in run.repairs)), (pos, run.repairs)


@pytest.mark.slow
def test_one_flipped_bit_in_a_message_index_of_the_issue(tmp_path, capsys):
    """The issue's reproducer: 10 001 samples, one bit of a message index record flipped. The
    reader raised struct.error (0 samples), patterns exited 1; now read_run, patterns and analyze
    read all 10 001 samples, and zeroing 4 KiB over a message index leaves no NaN."""
    from spherical_joint_sim.cli import main
    path = tmp_path / "run.mcap"
    with R.McapRecorder(path, {"joint.clearance": 1e-3, "ball.mass": 0.05}) as rec:
        rec.write(synthetic_samples(10_001))
    intact = R.read_run(path)
    data = path.read_bytes()
    indexes = [(pos, length) for kind, pos, length in _records(data) if kind == "MESSAGE_INDEX"]
    flips = 0
    for pos, length in indexes[::3]:
        for at in (9, 9 + 6 + 8 * (length // 16), 8 + length):   # channel, an offset, last byte
            bad = tmp_path / "bad.mcap"
            b = bytearray(data)
            b[pos + at] ^= 0x40
            bad.write_bytes(bytes(b))
            run = R.read_run(bad)
            assert len(run) == 10_001 and not run.lost and not _check(run, intact).size
            flips += 1
    assert flips >= 30
    pos, length = indexes[len(indexes) // 2]
    b = bytearray(data)
    b[pos:pos + 4096] = bytes(4096)
    bad.write_bytes(bytes(b))
    run = R.read_run(bad)
    assert not np.isnan(run.force).any() and not run.missing
    assert len(run) + sum(c.messages or 0 for c in run.lost) // 4 == 10_001 or _reported(
        _check(run, intact), run)
    b = bytearray(data)
    b[indexes[5][0] + 9 + 6 + 40] ^= 0x01
    bad.write_bytes(bytes(b))
    assert main(["patterns", str(bad), "--json"]) == 0
    assert '"samples": 10001' in capsys.readouterr().out
