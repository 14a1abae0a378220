#!/usr/bin/env python3
"""What ``spherical-joint-sim analyze`` costs: wall time, CPU time and peak RSS of the whole command.

    python tools/bench_analyze.py RECORDING [--repeat 3] [--checkout DIR ...] [-- ANALYZE OPTIONS]

Each run is a fresh child process ``python -m spherical_joint_sim analyze RECORDING OPTIONS`` (start-up
and imports included, as a user sees it) with the checkout's package first on ``PYTHONPATH`` (default:
this checkout). Its peak RSS is the child's own (``os.wait4``). With several ``--checkout`` the runs are
interleaved A B A B ... (a shared machine's slow spells hit each alike); per checkout it prints every
run, the best (fastest) run, and whether the outputs of all runs were the same bytes (the same modes).
Compare with an older commit: ``git worktree add /some/dir COMMIT`` and pass ``--checkout /some/dir``.

The README's figures were taken on a recording of 1e6 samples (100 s at 10 kHz, ARMA input):

    spherical-joint-sim simulate --params config/truss_cell.yaml --duration 100 \
        --set node.rate=10000 --set excitation.source=arma --out /tmp/long.mcap
    python tools/bench_analyze.py /tmp/long.mcap -- --json
"""
from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def one(checkout: Path, recording: Path, options: list[str]) -> dict:
    """Wall [s], CPU [s], peak RSS [MB], exit code and output digest of one ``analyze`` child."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(checkout)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    with tempfile.TemporaryFile() as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "spherical_joint_sim", "analyze", str(recording),
                                 *options], stdout=out, stderr=subprocess.DEVNULL, env=env, cwd=checkout)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        text = out.read()
    # the output names the recording, the same path for every checkout: equal digests, equal results
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "rss_mb": usage.ru_maxrss / 1024,
            "code": proc.returncode, "digest": hashlib.sha256(text).hexdigest()[:12]}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    options = []
    if "--" in argv:
        k = argv.index("--")
        argv, options = argv[:k], argv[k + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path, help="MCAP recording or simulate CSV to analyse")
    ap.add_argument("--repeat", type=int, default=3, help="runs per checkout (default 3)")
    ap.add_argument("--checkout", type=Path, action="append", default=None,
                    help="checkout whose package runs (repeatable; default: this checkout)")
    args = ap.parse_args(argv)
    recording = args.recording.resolve()
    checkouts = [c.resolve() for c in (args.checkout or [HERE])]
    runs: dict[Path, list[dict]] = {c: [] for c in checkouts}
    for i in range(args.repeat):
        for c in checkouts:
            r = one(c, recording, options)
            runs[c].append(r)
            print(f"run {i + 1} {c.name}: {r['wall']:.2f} s wall, {r['cpu']:.2f} s CPU, "
                  f"{r['rss_mb']:.0f} MB peak RSS, exit {r['code']}, output {r['digest']}", flush=True)
    print(f"analyze {recording.name} {' '.join(options)}".rstrip() + f", best of {args.repeat}:")
    for c, rs in runs.items():
        best = min(rs, key=lambda r: r["wall"])
        same = "same output every run" if len({r["digest"] for r in rs}) == 1 else "OUTPUTS DIFFER"
        print(f"  {c.name}: {best['wall']:.2f} s wall ({min(r['wall'] for r in rs):.2f}-"
              f"{max(r['wall'] for r in rs):.2f}), {best['cpu']:.2f} s CPU, peak RSS "
              f"{min(r['rss_mb'] for r in rs):.0f}-{max(r['rss_mb'] for r in rs):.0f} MB; {same} "
              f"({best['digest']})")
    return 0 if all(r["code"] == 0 for rs in runs.values() for r in rs) else 1


if __name__ == "__main__":
    sys.exit(main())
