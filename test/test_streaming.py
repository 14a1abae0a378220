"""The analysis streamed piece by piece: each accumulator, and the whole fit, equal their one-array
counterparts to rounding, wherever the pieces are cut; and the fit's memory does not grow with the
series' length."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from spherical_joint_sim.analysis import streaming as st


def cuts(n: int, sizes=(997, 1, 4099, 13, 65537, 2, 30011)):
    """Piece boundaries of irregular sizes (not multiples of any decimation factor or lag order)."""
    out, a, k = [], 0, 0
    while a < n:
        b = min(n, a + sizes[k % len(sizes)])
        out.append((a, b))
        a, k = b, k + 1
    return out


def pieces(x, n=None):
    return [x[a:b] for a, b in cuts(len(x) if n is None else n)]


@pytest.mark.parametrize("n", [150_000, 3000, 57])
def test_welch_equals_scipy_and_projects(n):
    rng = np.random.default_rng(3)
    x = signal.lfilter([1.0], [1.0, -1.6, 0.8], rng.standard_normal((n, 3)), axis=0) + 5.0
    w = np.array([0.6, -0.8, 0.0])
    nper = min(n, 4096)
    acc = st.Welch(None if n < 4096 else nper, width=3)
    for p in pieces(x):
        acc.add(p)
    f, p = acc.psd(2000.0, w)
    f0, p0 = signal.welch(x @ w, fs=2000.0, nperseg=nper)
    np.testing.assert_array_equal(f, f0)
    np.testing.assert_allclose(p, p0, rtol=1e-10, atol=1e-13 * p0.max())
    one = st.Welch(nper)
    for q in pieces(x[:, 1]):
        one.add(q)
    np.testing.assert_allclose(one.psd(2000.0)[1], signal.welch(x[:, 1], fs=2000.0, nperseg=nper)[1],
                               rtol=1e-10)


@pytest.mark.parametrize("q", [1, 2, 7, 10, 30, 64])
def test_decimator_equals_scipy_decimate_in_stages(q):
    rng = np.random.default_rng(q)
    n = 300_007
    x = signal.lfilter([1.0], [1.0, -1.9, 0.95], rng.standard_normal(n)) + 3.0
    want = x
    for s in st.decimation_stages(q):
        want = signal.decimate(want, s, ftype="iir", zero_phase=True)
    dec = st.Decimator(q)
    got = np.concatenate([dec.add(p) for p in pieces(x)] + [dec.finish()])
    assert got.size == want.size == st.decimated_length(n, q)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14 * np.abs(want).max())
    one = st.Decimator(q)
    np.testing.assert_array_equal(np.concatenate([one.add(x), one.finish()]), got)  # pieces change nothing


@pytest.mark.parametrize("cap", [1 << 16, 4])
@pytest.mark.parametrize("kind", ["stamps", "jitter", "odd"])
def test_median_of_steps_is_numpys(kind, cap, monkeypatch):
    """Exact: in one pass for the few distinct steps of integer-nanosecond stamps, in refining passes for
    jittery ones (and when the distinct values exceed the cap, forced here by a cap of 4)."""
    monkeypatch.setattr(st.Median, "CAP", cap)
    rng = np.random.default_rng(1)
    n = 200_001 if kind != "odd" else 200_002
    if kind == "stamps":
        t = np.arange(n) * 100_000 / 1e9 + 12.5
    else:
        t = np.cumsum(1e-4 * (1 + 0.3 * rng.random(n)))
    want = np.median(np.diff(t))
    med = st.Median()
    passes = 0
    while True:
        passes += 1
        for s in st.steps(pieces(t)):
            med.add(s)
        if med.end_pass():
            break
    assert med.value == want and passes <= 4
    assert passes == 1 or cap == 4 or kind != "stamps"


def test_column_stats_are_numpys():
    rng = np.random.default_rng(4)
    x = rng.standard_normal((100_000, 3)) @ np.array([[3.0, 1.0, 0.0], [0.0, 1.0, 0.2], [0.0, 0.0, 0.1]])
    x += np.array([0.1, -2.0, 5.0])
    acc = st.ColumnStats(3)
    for p in pieces(x):
        acc.add(p)
    assert acc.n == x.shape[0] and acc.finite
    np.testing.assert_allclose(acc.mean, x.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(acc.std, x.std(axis=0), rtol=1e-12)
    np.testing.assert_array_equal(acc.ptp, np.ptp(x, axis=0))
    vt = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)[2]
    got = np.linalg.svd(acc.centred_r)[2]
    np.testing.assert_allclose(np.abs(got[0]), np.abs(vt[0]), rtol=1e-12)
    acc.add(np.array([[np.nan, 0.0, 0.0]]))
    assert not acc.finite


# ---------------------------------------------------------------------------------------------
# the fit, streamed
# ---------------------------------------------------------------------------------------------
from spherical_joint_sim.analysis.identification import ModalModel, RecordSurvey, Series  # noqa: E402


def two_dof_response(n: int, seed: int, dt: float = 1.0 / 2000.0):
    """Ball displacement of the 2-DOF system of test_identification under a random base motion, with
    5 % measurement noise: (y, u)."""
    from test_identification import A, B
    ad, bd, *_ = signal.cont2discrete((A, B[:, :1], np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    num, den = signal.ss2tf(ad, bd, np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1)))
    rng = np.random.default_rng(seed)
    u = 1e-4 * rng.standard_normal(n)
    y = signal.lfilter(num[0], den, u)
    return y + 0.05 * y.std() * rng.standard_normal(n), u


def in_pieces(y, u, sizes=(997, 1, 4099, 13, 65537, 2, 30011)) -> Series:
    """y, u as a Series cut into pieces of irregular sizes (no multiple of the decimation or a lag)."""
    y2 = y.reshape(len(y), -1)
    u2 = None if u is None else u.reshape(len(u), -1)
    return Series(lambda: ((y2[a:b], None if u2 is None else u2[a:b]) for a, b in cuts(len(y), sizes)),
                  len(y), y2.shape[1], u2 is not None)


def assert_same_fit(a, b, rtol=1e-9, notes=True):
    assert (a.decimation, a.order, a.n_samples, a.n_samples_raw) == (b.decimation, b.order, b.n_samples,
                                                                     b.n_samples_raw)
    assert not notes or a.preprocessing == b.preprocessing
    assert len(a.modes) == len(b.modes) > 0
    for ma, mb in zip(a.modes, b.modes):
        assert (ma.frequency, ma.damping_ratio) == pytest.approx((mb.frequency, mb.damping_ratio), rel=rtol)
    for ca, cb in zip(a.channels, b.channels):
        assert ca.fits.keys() == cb.fits.keys()
        for na, fa in ca.fits.items():
            fb = cb.fits[na]
            got, want = np.r_[fa.ar, fa.b, fa.c], np.r_[fb.ar, fb.b, fb.c]
            np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max())
            assert fa.sigma2 == pytest.approx(fb.sigma2, rel=rtol)
        for sa, sb in ((ca.output_spectrum, cb.output_spectrum), (ca.input_spectrum, cb.input_spectrum)):
            assert (sa is None) == (sb is None)
            if sa is not None:
                np.testing.assert_allclose(sa[1], sb[1], rtol=1e-10, atol=1e-12 * sb[1].max())


@pytest.mark.parametrize("structure", ["armax", "arma"])
def test_fit_streamed_in_pieces_equals_the_fit_of_the_whole_series(structure):
    """Pieces of odd sizes (across decimation factors, lag orders, QR blocks and Welch segments) give
    the fit of the arrays given at once: every order's coefficients, the modes, the spectra."""
    y, u = two_dof_response(80_000, seed=3)
    dt = 1.0 / 2000.0
    whole = ModalModel(y, u if structure == "armax" else None, dt, structure=structure).fit()
    streamed = ModalModel(in_pieces(y, u if structure == "armax" else None), dt=dt, structure=structure).fit()
    assert whole.decimation > 1
    assert_same_fit(streamed, whole)


def test_streamed_armax_is_the_whole_array_method():
    """The streamed ARMAX fit is the method written on whole arrays: mean removed, scipy's decimate
    (stages), a long ARX by lstsq whose residuals are the innovations e, then lstsq at every order on
    the lags of y, u and e over the same rows."""
    from test_identification import lagged_regressors as lagged
    y, u = two_dof_response(80_000, seed=5)
    dt = 1.0 / 2000.0
    res = ModalModel(in_pieces(y, u), dt=dt).fit()
    c = res.channels[0]
    y, u = y - y.mean(), u - u.mean()
    for s in st.decimation_stages(res.decimation):
        y = signal.decimate(y, s, ftype="iir", zero_phase=True)
        u = signal.decimate(u, s, ftype="iir", zero_phase=True)
    top = max(c.fits)
    long = min(max(2 * 16, 20), max(y.size // 15, 4))
    X, target = lagged(y, u, None, long, long + 1, 0, long)
    theta, *_ = np.linalg.lstsq(X, target, rcond=None)
    e = np.zeros_like(y)
    e[long:] = target - X @ theta
    for na, fit in c.fits.items():
        X, target = lagged(y, u, e, na, na, na - 1, long + top)
        theta, *_ = np.linalg.lstsq(X, target, rcond=None)
        resid = target - X @ theta
        np.testing.assert_allclose(np.r_[fit.ar, fit.b, fit.c], theta, rtol=1e-8, atol=1e-8 * np.abs(theta).max())
        assert fit.sigma2 == pytest.approx(resid @ resid / resid.size, rel=1e-9)
    np.testing.assert_allclose(c.spectrum()[1], signal.welch(y, fs=1 / res.dt, nperseg=min(4096, y.size // 8))[1],
                               rtol=1e-9)


@pytest.mark.parametrize("axis", ["principal", "all"])
def test_three_d_record_in_pieces_equals_one_piece(axis):
    """A record (t, ball_position, excitation) handed over in pieces, with a head of samples before
    the excitation starts (trimmed), is fitted as the same record in one piece."""
    from types import SimpleNamespace
    y, u = two_dof_response(60_000, seed=9)
    rng = np.random.default_rng(1)
    direction = np.array([0.6, 0.8, 0.0])
    ball = 0.01 + np.outer(y, direction) + 1e-3 * y.std() * rng.standard_normal((y.size, 3))
    exc = np.outer(u, direction)
    exc[:1234] = np.nan                                     # the input starts later
    t = 5.0 + np.arange(y.size) * (1.0 / 2000.0)
    whole = SimpleNamespace(t=t, ball_position=ball, excitation=exc)
    parts = [SimpleNamespace(t=t[a:b], ball_position=ball[a:b], excitation=exc[a:b]) for a, b in cuts(t.size)]
    one = RecordSurvey(whole).identify(axis=axis)
    many = RecordSurvey(parts).identify(axis=axis)
    assert any("trimmed to the 58766 samples" in p for p in one.preprocessing)
    assert_same_fit(many, one)


def test_jittery_stamps_resampled_in_pieces_as_in_one():
    """Stamps that jitter by more than 1 % are resampled onto the median step's grid, a piece at a time
    as np.interp does on the whole record."""
    from types import SimpleNamespace
    y, u = two_dof_response(40_000, seed=2)
    rng = np.random.default_rng(4)
    t = np.cumsum(np.full(y.size, 1.0 / 2000.0) * (1 + 0.05 * (rng.random(y.size) - 0.5)))
    ball, exc = np.column_stack([y, 0.5 * y, 0 * y]), np.column_stack([u, 0.5 * u, 0 * u])
    parts = [SimpleNamespace(t=t[a:b], ball_position=ball[a:b], excitation=exc[a:b]) for a, b in cuts(t.size)]
    survey = RecordSurvey(parts)
    many = survey.identify(axis="x")
    dt = float(np.median(np.diff(t)))
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)
    want = ModalModel(np.interp(grid, t, y), np.interp(grid, t, u), dt).fit()
    assert many.preprocessing[0].startswith(f"resampled linearly to a uniform {dt:.6g} s grid")
    assert many.dt == pytest.approx(want.dt, rel=1e-15)
    for ma, mb in zip(many.modes, want.modes):
        assert (ma.frequency, ma.damping_ratio) == pytest.approx((mb.frequency, mb.damping_ratio), rel=1e-9)


@pytest.mark.slow
def test_fit_memory_is_flat_in_the_series_length():
    """A series generated piece by piece, never whole: the fit's peak traced memory at 400 000 samples
    (fitted on all of them) is that at 100 000, not four times it."""
    import tracemalloc
    from test_identification import A, B
    dt = 1.0 / 200.0
    ad, bd, *_ = signal.cont2discrete((A, B[:, :1], np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    num, den = signal.ss2tf(ad, bd, np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1)))

    def generated(n, piece=20_000):
        def pieces():
            zi = np.zeros(len(den) - 1)
            for k, a in enumerate(range(0, n, piece)):
                rng = np.random.default_rng([11, k])
                u = 1e-4 * rng.standard_normal(min(piece, n - a))
                y, zi = signal.lfilter(num[0], den, u, zi=zi)
                yield (y + 1e-8 * rng.standard_normal(u.size))[:, None], u[:, None]
        return Series(pieces, n, 1, True)

    peaks = {}
    for n in (100_000, 400_000):
        tracemalloc.start()
        res = ModalModel(generated(n), dt=dt, decimate=1).fit()
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert res.n_samples == n and len(res.modes) == 2
    assert peaks[400_000] < 1.1 * peaks[100_000] + 1e6, peaks
    assert peaks[400_000] < 15e6, peaks                   # 400 000 samples of y and u: 6.4 MB


@pytest.mark.parametrize("missing, rows, used", [
    ((), slice(None), True),                                  # every row has an excitation value
    ((slice(0, 700),), slice(700, None), True),               # the input starts late: trimmed
    ((slice(-900, None),), slice(None, -900), True),          # ... or stops early
    ((slice(0, 700), slice(9000, 9010)), slice(None), False), # gaps: output only, no rows trimmed
])
def test_record_in_pieces_is_the_fit_of_its_rows(missing, rows, used):
    """Whether the first read's statistics hold for the rows fitted (they do not when the input is
    trimmed at its end or dropped for gaps after a late start), the record in pieces is fitted as the
    arrays of the rows it keeps."""
    from types import SimpleNamespace
    y, u = two_dof_response(30_000, seed=6)
    t = np.arange(y.size) / 2000.0
    exc = u.copy()[:, None]
    for m in missing:
        exc[m] = np.nan
    parts = [SimpleNamespace(t=t[a:b], ball_position=y[a:b, None], excitation=exc[a:b]) for a, b in cuts(t.size)]
    got = RecordSurvey(parts).identify()
    want = ModalModel(y[rows], u[rows] if used else None, 1.0 / 2000.0).fit()
    assert got.model.structure == ("armax" if used else "arma")
    notes = [p for p in got.preprocessing if not p.startswith(("trimmed", "excitation series has gaps",
                                                                "output only"))]
    assert notes == want.preprocessing
    assert_same_fit(got, want, notes=False)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """40 000 samples at 2 kHz of the 2-DOF response along (0.6, 0.8, 0), recorded as simulate writes."""
    from dataclasses import replace
    from spherical_joint_sim.recording import McapRecorder
    from spherical_joint_sim.recording.synthetic import synthetic_samples
    y, u = two_dof_response(40_000, seed=8)
    rng = np.random.default_rng(8)
    direction = np.array([0.6, 0.8, 0.0])
    path = tmp_path_factory.mktemp("streamed") / "run.mcap"
    with McapRecorder(path, {"joint": {"clearance": 1e-5}}) as rec:
        for a in range(0, y.size, 5000):
            b = a + 5000
            ball = 0.01 + np.outer(y[a:b], direction) + 1e-3 * y.std() * rng.standard_normal((b - a, 3))
            rec.write(replace(synthetic_samples(b - a, start=a, dt=1.0 / 2000.0), ball_position=ball,
                              socket_position=np.outer(u[a:b], direction), excitation=np.outer(u[a:b], direction)))
    return path


def assert_same_doc(a, b, rtol=1e-9):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same_doc(a[k], b[k], rtol)
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same_doc(x, y, rtol)
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=rtol)
    else:
        assert a == b


@pytest.mark.parametrize("options", [["--json"], ["--json", "--start", "1.2345", "--decimate", "1"]])
def test_analyze_reads_a_recording_in_pieces_as_in_one(recording, monkeypatch, capsys, options):
    """``analyze`` reads a recording piece by piece, once for the survey and again for each pass: in
    pieces of 1733 samples it prints what it prints reading the recording in one piece."""
    from spherical_joint_sim.recording import read_run
    reads = []
    monkeypatch.setattr("spherical_joint_sim.recording.read_run",
                        lambda *args, **kw: reads.append(kw.get("start")) or read_run(*args, **kw))
    whole, pieces = analyze_whole_and_in_pieces(recording, options, monkeypatch, capsys,
                                                lambda: reads.clear())
    assert len(reads) > 3 * 20                                  # three reads of 20 pieces and more
    assert whole["modes"] and not whole["why_no_modes"]
    assert_same_doc(pieces, whole)


def analyze_whole_and_in_pieces(path, options, monkeypatch, capsys, before_each):
    """``analyze``'s JSON with PIECE_SAMPLES 1e9 and 1733 (``before_each()`` runs before each)."""
    import json
    from spherical_joint_sim.analysis import runs
    from spherical_joint_sim.cli import main
    docs = []
    for piece in (10 ** 9, 1733):
        monkeypatch.setattr(runs, "PIECE_SAMPLES", piece)
        before_each()
        assert main(["analyze", str(path), *options]) == 0
        docs.append(json.loads(capsys.readouterr().out))
    return docs


@pytest.fixture(scope="module")
def csv_run(tmp_path_factory):
    """40 000 rows of the 2-DOF response along (0.6, 0.8, 0) as ``simulate`` writes a CSV (the socket
    position is the input: a CSV has no excitation column)."""
    from spherical_joint_sim.cli.simulate import CsvWriter
    from spherical_joint_sim.recording.synthetic import synthetic_samples
    from dataclasses import replace
    y, u = two_dof_response(40_000, seed=9)
    direction = np.array([0.6, 0.8, 0.0])
    path = tmp_path_factory.mktemp("csv") / "run.csv"
    writer = CsvWriter(path)
    for a in range(0, y.size, 5000):
        b = a + 5000
        writer.write(replace(synthetic_samples(b - a, start=a, dt=1.0 / 2000.0),
                             ball_position=0.01 + np.outer(y[a:b], direction),
                             socket_position=np.outer(u[a:b], direction)))
    writer.close()
    return path


@pytest.mark.parametrize("options", [["--json"], ["--json", "--start", "1.2345", "--end", "17.5"]])
def test_analyze_reads_a_csv_in_blocks_as_in_one(csv_run, monkeypatch, capsys, options):
    """A CSV is read in blocks of PIECE_SAMPLES rows, once per pass: in blocks of 1733 rows analyze
    prints what it prints reading the file whole."""
    from spherical_joint_sim.analysis import runs
    blocks = []
    real = runs.csv_blocks
    monkeypatch.setattr(runs, "csv_blocks", lambda path, rows, **kw: blocks.append(rows) or real(path, rows, **kw))
    whole, pieces = analyze_whole_and_in_pieces(csv_run, options, monkeypatch, capsys, lambda: blocks.clear())
    assert blocks and set(blocks) == {1733}
    assert whole["modes"] and not whole["why_no_modes"]
    assert_same_doc(pieces, whole)


def test_csv_blocks_are_the_whole_csv(csv_run):
    from spherical_joint_sim.analysis.runs import csv_blocks, read_csv
    whole = read_csv(csv_run)
    parts = list(csv_blocks(csv_run, 1733, force=True))
    assert len(parts) == -(-40_000 // 1733) and whole.t.size == 40_000
    for name in ("t", "ball_position", "socket_position", "force"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name))


@pytest.fixture(scope="module")
def late_channel_recording(tmp_path_factory):
    """30 000 samples at 1 kHz written by mcap's own Writer without repeating the channels in the
    summary (``repeat_channels=False``: a channel record is only in the chunk that first uses it),
    the excitation channel registered at sample 12 000: a window read of a later piece met messages
    of channels it had never seen, and the pieces did not fit together."""
    from dataclasses import replace
    from mcap.writer import Writer
    from spherical_joint_sim.interface import topics as T
    from spherical_joint_sim.interface.msgdefs import DEFINITIONS
    from spherical_joint_sim.recording.cdr import RECORD_HEADER, cdr_payloads, message_records
    from spherical_joint_sim.recording.synthetic import synthetic_samples
    path = tmp_path_factory.mktemp("late") / "run.mcap"
    y, u = two_dof_response(30_000, seed=3)
    direction = np.array([0.6, 0.8, 0.0])
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=64 * 1024, repeat_channels=False)
        w.start("ros2", "test")
        schemas = {ty: w.register_schema(ty, "ros2msg", DEFINITIONS[ty].encode())
                   for ty in (T.WRENCH_STAMPED, T.POSE_STAMPED, T.VECTOR3_STAMPED)}
        channels = {base: w.register_channel("/" + base, "cdr", schemas[T.TOPICS[base].type])
                    for base in T.SAMPLE_TOPICS}
        for a in range(0, 30_000, 3000):
            s = replace(synthetic_samples(3000, start=a), ball_position=0.01 + np.outer(y[a:a + 3000], direction),
                        socket_position=np.outer(u[a:a + 3000], direction))
            payloads = cdr_payloads(s)
            stamps = T.stamp_ns(s.t)
            if a == 12_000:
                channels[T.EXCITATION] = w.register_channel("/excitation", "cdr", schemas[T.VECTOR3_STAMPED])
            excitation = (message_records(0, "world", stamps, stamps, s.socket_position)[:, RECORD_HEADER:]
                          if T.EXCITATION in channels else None)
            for i, stamp in enumerate(stamps.tolist()):
                for base in T.SAMPLE_TOPICS:
                    w.add_message(channels[base], stamp, payloads[base][i].tobytes(), stamp)
                if excitation is not None:
                    w.add_message(channels[T.EXCITATION], stamp, excitation[i].tobytes(), stamp)
        w.finish()
    return path


def test_pieces_of_a_file_whose_channels_come_late_fit_together(late_channel_recording, monkeypatch, capsys,
                                                                default_params_file):
    """RunPieces over such a file: every piece knows every channel (the reader takes the channels the
    summary lacks from the chunks that hold them, so the summary's counts now cut the file into
    pieces; before, it knew none and read the file in one piece), the pieces put together are the one
    read of the window, and analyze and patterns read it."""
    from spherical_joint_sim.analysis import runs
    from spherical_joint_sim.cli import main
    from spherical_joint_sim.recording import read_run
    whole = read_run(late_channel_recording)
    assert np.isnan(whole.excitation[:12_000]).all() and not np.isnan(whole.excitation[12_000:]).any()
    monkeypatch.setattr(runs, "PIECE_SAMPLES", 4000)
    pieces = list(runs.RunPieces(late_channel_recording))
    assert len(pieces) >= 7
    for name in ("t", "ball_position", "socket_position", "excitation"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in pieces]), getattr(whole, name))
    assert main(["analyze", str(late_channel_recording), "--json"]) == 0
    assert main(["patterns", str(late_channel_recording), "--json", "--params", str(default_params_file)]) == 0


def test_pieces_that_do_not_fit_are_made_to_fit(recording, monkeypatch):
    """RunPieces' own fallback: a piece that lacks a series the first one has (no message of it in
    that window) comes with NaN there, as one read of the window has it, and a piece whose samples
    are not in time order is put in order; before, both stopped analyze (_Uneven: 'a series in some
    pieces of the read only', 'log times out of order across the pieces')."""
    from spherical_joint_sim.analysis import runs
    from spherical_joint_sim.recording import read_run
    whole = read_run(recording)
    real = runs._read_whole
    seen = []

    def uneven(path, start, end, names):
        got = real(path, start, end, names)
        seen.append(start)
        if len(seen) == 2:                             # the second piece: no excitation, order swapped
            got.series["excitation"] = None
            got.series = {k: None if v is None else v[::-1].copy() for k, v in got.series.items()}
        return got

    monkeypatch.setattr(runs, "PIECE_SAMPLES", 6000)
    monkeypatch.setattr(runs, "_read_whole", uneven)
    pieces = list(runs.RunPieces(recording))
    assert len(pieces) >= 3
    t = np.concatenate([p.t for p in pieces])
    np.testing.assert_array_equal(t, whole.t / 1.0)
    np.testing.assert_array_equal(np.concatenate([p.ball_position for p in pieces]), whole.ball_position)
    excitation = np.concatenate([p.excitation for p in pieces])
    second = slice(len(pieces[0].t), len(pieces[0].t) + len(pieces[1].t))
    assert np.isnan(excitation[second]).all()
    rest = np.ones(len(t), dtype=bool)
    rest[second] = False
    np.testing.assert_array_equal(excitation[rest], whole.excitation[rest])
