"""The CSV of ``simulate``: every value reads back to the same float64, through the real writer."""
from __future__ import annotations

import numpy as np
import pytest

from spherical_joint_sim.analysis.runs import read_csv
from spherical_joint_sim.cli.simulate import CsvWriter
from spherical_joint_sim.core import csvfile, jit
from spherical_joint_sim.core.csvfile import format_rows
from spherical_joint_sim.core.samples import CSV_HEADER, Samples

COLUMNS = len(CSV_HEADER.split(","))


def as_samples(rows: np.ndarray) -> Samples:
    """A Samples block whose ``csv_rows()`` are ``rows`` (N, 13); the other fields zeros."""
    n = rows.shape[0]
    z3, z4, z1 = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros(n)
    return Samples(t=rows[:, 0].copy(), ball_position=rows[:, 1:4].copy(), ball_orientation=z4,
                   ball_velocity=z3, ball_angular_velocity=z3, socket_position=rows[:, 4:7].copy(),
                   socket_orientation=z4, force=rows[:, 7:10].copy(), torque=rows[:, 10:13].copy(),
                   excitation=z3, penetration=z1, energy=z1)


def write(path, blocks) -> bytes:
    w = CsvWriter(path)
    for rows in blocks:
        w.write(as_samples(rows))
    w.close()
    return path.read_bytes()


def edge_values() -> np.ndarray:
    """Subnormals, the normal range's ends, powers of ten and two and their neighbours, integers up to
    2**53, the fixed/scientific switch of the layout, Grisu2's known non-shortest cases (1e23), signs."""
    pow10 = np.array([float(f"1e{k}") for k in range(-323, 309)])
    pow2 = np.ldexp(1.0, np.arange(-1074, 1024))
    tiny = np.arange(1, 2000, dtype=np.uint64).view(np.float64)          # the smallest subnormals
    v = np.concatenate([
        [0.0, 5e-324, 2.2250738585072009e-308, 2.2250738585072014e-308, 1.7976931348623157e308,
         np.finfo(float).eps, 0.1, 0.2, 0.3, 1 / 3, 2 / 3, 1e23, 9.5e-5, 1e-4, 1e16, 2.0 ** 53, 2.0 ** 53 - 1,
         123.456, 1.5, 12.5, 5e-5, 0.001, 1e-3 / 3],
        pow10, np.nextafter(pow10, 0.0), np.nextafter(pow10, np.inf)[:-1],
        pow2, np.nextafter(pow2, 0.0), np.nextafter(pow2, np.inf)[:-1],
        tiny, np.nextafter(2.2250738585072014e-308, 0.0) - tiny * 0,         # the largest subnormal
        np.arange(0, 100_001, dtype=float), 2.0 ** 53 - np.arange(1000, dtype=float),
        (np.uint64(0x7FEFFFFFFFFFFFFF) - np.arange(1000, dtype=np.uint64)).view(np.float64),
    ])
    v = np.concatenate([v, -v])
    return v[np.isfinite(v)]


def random_values(n: int, seed: int) -> np.ndarray:
    """Random bit patterns (every exponent equally likely) and normal values of random scale."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2 ** 64, size=n, dtype=np.uint64).view(np.float64)
    scaled = rng.standard_normal(n // 2) * 10.0 ** rng.integers(-20, 20, n // 2)
    subnormal = rng.integers(1, 2 ** 52, size=n // 20, dtype=np.uint64).view(np.float64)
    v = np.concatenate([bits, scaled, subnormal])
    return v[np.isfinite(v)]


def rows_of(values: np.ndarray) -> np.ndarray:
    pad = (-values.size) % COLUMNS
    return np.concatenate([values, np.zeros(pad)]).reshape(-1, COLUMNS)


def read_back_float(text: bytes) -> np.ndarray:
    lines = text.decode("ascii").splitlines()
    return np.array([[float(s) for s in line.split(",")] for line in lines[1:]])


def same_bits(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.mark.parametrize("kind", ["edge", "random"])
def test_every_value_reads_back_exactly(tmp_path, kind):
    """float(s), numpy's loadtxt and the analysis reader give back each float64 bit for bit (-0.0 too)."""
    values = edge_values() if kind == "edge" else random_values(1_000_000, seed=12)
    rows = rows_of(values)
    text = write(tmp_path / "run.csv", [rows])
    assert same_bits(read_back_float(text), rows)
    assert same_bits(np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1, ndmin=2), rows)
    run = read_csv(tmp_path / "run.csv")
    assert same_bits(run.t, rows[:, 0]) and same_bits(run.ball_position, rows[:, 1:4])
    assert same_bits(run.socket_position, rows[:, 4:7]) and same_bits(run.force, rows[:, 7:10])


@pytest.mark.slow
def test_round_trip_on_twenty_million_random_values():
    for seed in range(10):
        values = random_values(1_800_000, seed=100 + seed)
        strings = format_rows(rows_of(values)).replace(b"\n", b",").split(b",")[:-1]
        back = np.array(strings, dtype=np.bytes_).astype(float)          # numpy's own parser
        assert same_bits(back, rows_of(values).ravel())
        assert same_bits([float(s) for s in strings[::97]], rows_of(values).ravel()[::97])


def test_non_finite_values_are_written_as_python_reads_them(tmp_path):
    rows = np.array([[np.inf, -np.inf, np.nan, -0.0, 0.0] + [1.0] * (COLUMNS - 5)])
    text = write(tmp_path / "run.csv", [rows])
    assert text.splitlines()[1].split(b",")[:5] == [b"inf", b"-inf", b"nan", b"-0.0", b"0.0"]
    back = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1, ndmin=2)
    assert np.isposinf(back[0, 0]) and np.isneginf(back[0, 1]) and np.isnan(back[0, 2])
    assert np.signbit(back[0, 3]) and not np.signbit(back[0, 4])


def test_several_blocks_give_the_file_of_one(tmp_path):
    rows = rows_of(random_values(20_000, seed=3))
    whole = write(tmp_path / "one.csv", [rows])
    cuts = [0, 1, 2, 17, 500, 501, len(rows) - 1, len(rows)]
    parts = write(tmp_path / "parts.csv", [rows[a:b] for a, b in zip(cuts, cuts[1:])])   # one empty
    assert parts == whole


def test_header_and_line_layout(tmp_path):
    rows = np.array([[0.0, 1e-3, -2.5e-5, 0.1, 12.5, 1e16, 1e15, 1e-4, 9.99e-5, 3.0, -59.79840821234568,
                      1e23, 5e-324]])
    text = write(tmp_path / "run.csv", [rows])
    assert text.startswith((CSV_HEADER + "\n").encode())
    assert text.count(b"\n") == 2 and b"\r" not in text
    assert text.splitlines()[1] == (b"0.0,0.001,-2.5e-05,0.1,12.5,1e+16,1000000000000000.0,0.0001,"
                                    b"9.99e-05,3.0,-59.79840821234568,9.999999999999999e+22,5e-324")
    assert write(tmp_path / "empty.csv", []) == (CSV_HEADER + "\n").encode()


def test_layout_is_repr_where_the_digits_are_the_shortest():
    """Grisu2 finds the shortest digits for ~99.8 % of doubles (then the string is repr's) and never more
    than 17 significant digits."""
    values = random_values(200_000, seed=7)
    strings = format_rows(values.reshape(-1, 1)).decode().splitlines()
    reprs = [repr(float(v)) for v in values]
    assert np.mean([s == r for s, r in zip(strings, reprs)]) > 0.995
    mantissas = [s.lstrip("-").split("e")[0].replace(".", "").lstrip("0") for s in strings]
    assert max(len(m.rstrip("0")) for m in mantissas) <= 17
    short = np.round(np.linspace(-1e-3, 1e-3, 40001), 9)       # short decimals: 0.1 % get 16-17 digits
    strings = format_rows(short.reshape(-1, 1)).decode().splitlines()
    assert np.mean([s == repr(float(v)) for s, v in zip(strings, short)]) > 0.995
    times = np.arange(100_001) * 1e-4                          # the time column of a 10 kHz run
    assert format_rows(times.reshape(-1, 1)).decode().splitlines() == [repr(float(v)) for v in times]


def test_cached_power_table():
    """10**k = f * 2**e with f the 64-bit significand rounded to nearest (nlohmann/json's first and last
    entries)."""
    assert (int(csvfile.POW_F[0]), int(csvfile.POW_E[0]), int(csvfile.POW_K[0])) == (0xAB70FE17C79AC6CA, -1060, -300)
    assert (int(csvfile.POW_F[-1]), int(csvfile.POW_E[-1]), int(csvfile.POW_K[-1])) == (0x9E19DB92B4E31BA9, 1013, 324)
    from fractions import Fraction
    assert csvfile.POW_K.tolist() == list(range(-300, 325, 8))
    for f, e, k in zip(csvfile.POW_F.tolist(), csvfile.POW_E.tolist(), csvfile.POW_K.tolist()):
        assert 2 ** 63 <= f < 2 ** 64
        assert abs(f - Fraction(10) ** k / Fraction(2) ** e) <= Fraction(1, 2)


@pytest.mark.skipif(not jit.JIT_ENABLED, reason="no compiled kernels without the JIT")
def test_kernel_cache_notices_an_edit_of_this_module():
    """The package's cache key covers csvfile.py (every module that uses njit), and its kernels are
    filed by the package's content-keyed locator: an edit recompiles instead of loading old code."""
    format_rows(np.ones((1, 1)))
    from pathlib import Path
    assert Path(csvfile.__file__).resolve() in jit.kernel_sources()
    locator = csvfile._format_rows._cache._impl._locator
    assert isinstance(locator, jit.ContentCacheLocator)
    assert locator.get_source_stamp() == jit.cache_key()


def test_plain_python_gives_the_same_bytes(tmp_path, python, subprocess_env):
    """SPHERICAL_JOINT_SIM_NO_JIT=1 runs the same kernel as Python (numpy scalars): the same text."""
    import subprocess
    values = np.concatenate([random_values(3000, seed=5), edge_values()[::97]])
    np.save(tmp_path / "v.npy", values)
    code = ("import sys, numpy as np; from spherical_joint_sim.core import csvfile, jit; assert not jit.JIT_ENABLED; "
            "sys.stdout.buffer.write(csvfile.format_rows(np.load(sys.argv[1]).reshape(-1, 1)))")
    env = dict(subprocess_env, SPHERICAL_JOINT_SIM_NO_JIT="1")
    res = subprocess.run([python, "-W", "error", "-c", code, str(tmp_path / "v.npy")], env=env,
                         capture_output=True, timeout=300)
    assert res.returncode == 0, res.stderr.decode()
    assert res.stdout == format_rows(values.reshape(-1, 1))


def test_a_csv_cut_mid_row_is_read_to_its_last_complete_row(tmp_path, default_params_file, capsys):
    """A full disk cuts a CSV in the middle of a row: the reader keeps every complete row and says
    where it was cut (analyze and patterns refused the file whole: 'invalid column index 6 at row
    1434'); a bad row elsewhere is named by its line."""
    from spherical_joint_sim.analysis.runs import CsvError, RunPieces, csv_blocks
    from spherical_joint_sim.cli import main
    rows = np.random.default_rng(5).normal(size=(1500, COLUMNS)) * 1e-3
    rows[:, 0] = np.arange(len(rows)) * 1e-3
    text = write(tmp_path / "run.csv", [rows])
    cut = tmp_path / "cut.csv"
    cut.write_bytes(text[:text.index(b"\n", len(text) // 2) + 40])     # 39 bytes into a row
    run = read_csv(cut)
    n = len(run.t)
    assert n == cut.read_bytes().count(b"\n") - 1 and 100 < n < 1400       # complete rows, no header
    assert run.truncated and same_bits(run.ball_position, rows[:n, 1:4])
    assert any(f"read up to line {n + 1}, its last complete row" in note for note in run.notes)
    blocks = list(csv_blocks(cut, 100))
    assert sum(len(b.t) for b in blocks) == n and blocks[-1].truncated and not blocks[0].truncated
    pieces = RunPieces(cut, socket_as_input=True)
    assert sum(len(p.t) for p in pieces) == n and pieces.truncated
    assert any("CSV cut off" in note for note in pieces.notes)
    assert main(["patterns", str(cut), "--params", str(default_params_file), "--json"]) == 0
    assert "CSV cut off" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    lines = text.splitlines(keepends=True)
    lines[7] = b"0.1,2,3\n"
    bad.write_bytes(b"".join(lines))
    with pytest.raises(CsvError, match=r"line 8 does not parse"):
        read_csv(bad)
