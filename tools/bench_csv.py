"""CPU cost of simulate's CSV writer per row and per simulated second at 10 kHz, against "%.17g".

Simulates the default scene at node.rate 10 kHz once, then writes its rows with both formatters in
turn (interleaved rounds, the fastest of each kept; file open/close included), into a temporary
directory. Usage: ``python tools/bench_csv.py [--seconds 10] [--rounds 5]``.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from spherical_joint_sim.cli.simulate import CsvWriter
from spherical_joint_sim.core.samples import CSV_HEADER
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation.runner import Simulation


def write_printf(path: Path, blocks) -> None:
    """The former writer: "%.17g" per value, a block per write."""
    row = ",".join(["%.17g"] * len(CSV_HEADER.split(","))) + "\n"
    with open(path, "w") as f:
        f.write(CSV_HEADER + "\n")
        for b in blocks:
            f.write("".join(row % tuple(r) for r in b.csv_rows().tolist()))


def write_kernel(path: Path, blocks) -> None:
    w = CsvWriter(path)
    try:
        for b in blocks:
            w.write(b)
    finally:
        w.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds at 10 kHz")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    sim = Simulation(Scene.default().with_values({"node.rate": 10000.0}))
    blocks = list(sim.run(args.seconds))
    rows = sum(len(b.t) for b in blocks)
    best = {"%.17g": float("inf"), "compiled (core/csvfile.py)": float("inf")}
    with tempfile.TemporaryDirectory() as d:
        write_kernel(Path(d) / "warm.csv", blocks[:1])            # load or compile the kernel first
        for _ in range(args.rounds):
            for name, fn in (("%.17g", write_printf), ("compiled (core/csvfile.py)", write_kernel)):
                t0 = time.process_time()
                fn(Path(d) / "out.csv", blocks)
                best[name] = min(best[name], time.process_time() - t0)
    print(f"{rows} rows ({args.seconds:g} s at 10 kHz), fastest of {args.rounds} interleaved rounds, CPU time:")
    for name, t in best.items():
        print(f"  {name:28s} {t / rows * 1e6:6.2f} us per row  {t / args.seconds * 1e3:7.1f} ms per simulated second")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
