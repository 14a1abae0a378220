"""The default scene's permanent-contact phase: cost per simulated second, and where the steps go.

Runs the scene (``config/truss_cell.yaml`` unless ``--params``) to ``--start`` seconds with the default
method, keeps that state, then from it:

* for each ``--method`` (and ``--set`` overrides): CPU ms per simulated second, steps, rejected
  steps and events per simulated second over ``--seconds``, the fastest of ``--repeat`` runs;
* with ``--passages``: over the first 0.2 s, the tangential slip |v_t| every 10 us and the steps and
  rejections of each 1 ms interval, split by whether the slip came within ``--near`` of zero in it;
* with ``--relaxation``: kappa mu |F_c| every 1 ms over 0.2 s, the regularised law's relaxation rate
  times v_reg (``truss_cell.friction_relaxation_rate``; 0 for a scene with a stick state).

    python tools/profile_contact_phase.py --start 60 --method dop853 rodas4 --passages
    python tools/profile_contact_phase.py --start 60 --set joint.friction_regularization=1e-2
    python tools/profile_contact_phase.py --start 30 --seconds 0.01 --repeat 1 --relaxation

(docs/integration.md, "Long horizons", quotes its figures.)
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from spherical_joint_sim.cli.simulate import parse_overrides
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.physics import friction
from spherical_joint_sim.physics import truss_cell as tc
from spherical_joint_sim.simulation import Simulation


def state_at(scene: Scene, start: float) -> tuple[int, np.ndarray]:
    sim = Simulation(scene)
    sim.step(int(round(start / sim.dt)))
    return sim.k, sim.y.copy()


def from_state(scene: Scene, k: int, y: np.ndarray, method: str) -> Simulation:
    sim = Simulation(scene.with_values({"solver.method": method}))
    sim.step(1)                                  # compiled, and the source's segment written
    sim.k, sim.y = k, y.copy()
    return sim


def slip_speed(sim: Simulation, t: float, y: np.ndarray) -> float:
    """|v_t| of the ball's contact point against the socket's (``friction.slip_velocity``)."""
    p, lay, data = sim.model.p, sim.model.L[0], sim.data[0]
    tc.set_phase_reference(t, data)
    j = tc.relative_motion(t, y, p, lay, data)
    U = float(np.sqrt(j.dx ** 2 + j.dy ** 2 + j.dz ** 2))
    w2 = sim.model.ball_angular_velocity(y[None, :])[0]
    v = friction.slip_velocity(p[tc.P_R2], U, j.dx / U, j.dy / U, j.dz / U, j.dvx, j.dvy, j.dvz,
                               w2[0], w2[1], w2[2], p[tc.P_W1], p[tc.P_W1 + 1], p[tc.P_W1 + 2])
    return float(np.linalg.norm(v))


def cost(scene, k, y, method, seconds, repeat) -> str:
    best = None
    for _ in range(repeat):
        sim = from_state(scene, k, y, method)
        c = sim.method.counters.copy()
        t0 = time.process_time()
        sim.step(int(round(seconds / sim.dt)))
        cpu = time.process_time() - t0
        d = sim.method.counters - c
        if best is None or cpu < best[0]:
            best = (cpu, d)
    cpu, d = best
    return (f"{method}: {cpu / seconds * 1e3:.2f} ms CPU per simulated second, steps {d[0] / seconds:.0f}, "
            f"rejected {d[2] / seconds:.0f}, events {d[3] / seconds:.0f} per simulated second")


def passages(scene, k, y, near: float) -> str:
    sim = from_state(scene, k, y, scene["solver.method"])
    t = sim.t
    fine = from_state(scene, k, y, scene["solver.method"])   # the same motion every 10 us, for |v_t|
    ft, fy = fine.t, fine.y
    rows = []
    for _ in range(200):
        c = sim.method.counters.copy()
        sim.step(1)
        d = sim.method.counters - c
        speeds = []
        for _ in range(100):
            fine.method.advance(ft, fy, ft + 1e-5, fine.data)
            ft += 1e-5
            speeds.append(slip_speed(fine, ft, fy))
        rows.append((min(speeds), d[0], d[2]))
    a = np.array(rows)
    close = a[:, 0] < near
    every = np.array([r[0] for r in rows])
    return (f"0.2 s from t = {t:g} s: {close.sum()} of 200 intervals with |v_t| < {near:g} m/s; "
            f"steps / rejected per 1 ms interval: {a[close, 1].mean():.1f} / {a[close, 2].mean():.1f} with, "
            f"{a[~close, 1].mean():.1f} / {a[~close, 2].mean():.1f} without; "
            f"interval minima of |v_t| (10, 50, 90 %): {np.percentile(every, [10, 50, 90])}")


def relaxation(scene, k, y) -> str:
    """kappa mu |F_c| [m/s^2] (``truss_cell.friction_relaxation_rate`` times v_reg), every 1 ms
    over 0.2 s."""
    sim = from_state(scene, k, y, scene["solver.method"])
    rates = []
    for _ in range(200):
        sim.step(1)
        rate = tc.friction_relaxation_rate(sim.t, sim.y, sim.model.p, sim.model.L[0], sim.data[0])
        rates.append(rate * scene["joint.friction_regularization"])
    p10, p50, p90 = np.percentile(rates, [10, 50, 90])
    return (f"0.2 s from t = {k * sim.dt:g} s: kappa mu |F_c| = {p50:.3g} m/s^2 (median; 10-90 %: "
            f"{p10:.3g}-{p90:.3g}), so the slip relaxes at {p50 / scene['joint.friction_regularization']:.3g} 1/s at this v_reg")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None, help="parameters file (default: the default scene)")
    ap.add_argument("--start", type=float, default=60.0, help="simulated seconds before measuring")
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated seconds measured")
    ap.add_argument("--method", nargs="+", default=["dop853"])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--passages", action="store_true")
    ap.add_argument("--near", type=float, default=2e-3, help="[m/s] a passage: |v_t| below this")
    ap.add_argument("--relaxation", action="store_true",
                    help="kappa mu |F_c| over 0.2 s (1 ms samples): the regularised law's relaxation "
                         "rate times v_reg")
    args = ap.parse_args()
    scene = Scene.from_yaml(args.params) if args.params else Scene.default()
    if args.set:
        scene = scene.with_values(parse_overrides(args.set))
    k, y = state_at(scene, args.start)
    for method in args.method:
        print(cost(scene, k, y, method, args.seconds, args.repeat))
    if args.passages:
        print(passages(scene, k, y, args.near))
    if args.relaxation:
        print(relaxation(scene, k, y))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
