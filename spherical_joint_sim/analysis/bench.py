"""Work-precision benchmark: every method over a range of its settings, beside SciPy and Exudyn.

Per run: wall time per simulated second (after a warm-up call, so numba compilation is excluded and
reported apart), steps and rhs evaluations per simulated second, the pointwise error against the
reference over the trusted horizon (``accuracy.reference``), and for full-length runs the deviation of
the long-run statistics (RMS / peak contact force, contacts per second, response spectrum) from the
reference run's. Peers: SciPy ``solve_ivp`` (RK45, DOP853, Radau, LSODA) on ``model.rhs`` with the
gap lambda as a terminal event and a restart at every contact change; Exudyn's
``ObjectContactSphereSphere`` (hollow sphere, linear contact law) on the frictionless planar scene.
Writes ``bench.json``, ``bench.md`` and ``work_precision.png`` into the output directory.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import accuracy
from ..integrators import IntegrationError, SolverOptions
from ..physics import TrussCellModel
from ..core.scene import Scene
from ..simulation import Simulation

SETTINGS = {     # method -> list of solver.* overrides
    "dop853": [{"solver.rtol": r, "solver.atol": r * 1e-3} for r in (1e-6, 1e-7, 1e-8, 5e-9, 2e-9, 1e-9, 1e-10)],
    "dopri5": [{"solver.rtol": r, "solver.atol": r * 1e-3} for r in (1e-5, 1e-6, 1e-7, 1e-8)],
    "rodas4": [{"solver.rtol": r, "solver.atol": r * 1e-3} for r in (1e-4, 1e-6, 1e-8)],
}
SCIPY = {"RK45": (1e-6, 1e-8), "DOP853": (1e-6, 1e-8, 1e-10), "Radau": (1e-6, 1e-8), "LSODA": (1e-6, 1e-8)}
SHOW_HINTS = False
STAT_KEYS = ("rms_force", "peak_force", "contacts_per_second", "psd")


def planar_scene(base: Scene) -> Scene:
    """The peers' scene: frictionless planar, prescribed socket, linear (printed) contact law."""
    return base.with_values({
        "model.dimension": "planar", "model.friction": "none", "model.contact_law": "kelvin_voigt",
        "excitation.direction": [1.0, 0.0, 0.0], "socket.angular_velocity": [0.0, 0.0, 0.0],
        "ball.mass": 0.05, "ball.link_stiffness": 1e4, "joint.contact_stiffness": 5e5,
        "joint.contact_damping": 8.0, "joint.clearance": 2e-4, "excitation.amplitude": 1e-3,
        "excitation.frequency": 900.0, "excitation.source": "harmonic"})


@dataclass
class Row:
    scene: str
    family: str                      # ours | scipy | exudyn
    method: str
    setting: str
    simulated: float                 # [s] of the timed run
    wall_per_second: float           # [s wall / s simulated]
    compile_s: float = float("nan")
    steps_per_second: float = float("nan")
    evals_per_second: float = float("nan")
    error: float = float("nan")      # pointwise / clearance over the reference horizon
    stats: dict = field(default_factory=dict)
    note: str = ""


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- our methods --------------------------------------------------------------------------------
_compiled: dict[str, float] = {}


def warm_up(scene: Scene) -> float:
    """First call per method in this process: numba compile (or cache load) time."""
    name = scene["solver.method"]
    if name not in _compiled:
        t0 = time.perf_counter()
        try:
            Simulation(scene).step(2)
        except IntegrationError:
            pass
        _compiled[name] = time.perf_counter() - t0
    return _compiled[name]


ROUNDS = 5       # extra timing rounds over all our fast settings, round robin; the fastest run counts
ROUND_LIMIT = 0.5  # [s]: runs slower than this are timed once


def run_ours(scene: Scene, duration: float):
    """(samples, wall, method stats) of one run from t = 0; samples start at the first output."""
    from ..core.samples import Samples
    sim = Simulation(scene)
    n = int(round(duration / sim.dt))
    t0 = time.perf_counter()
    samples = Samples.concatenate([sim.current_sample(), sim.step(n)])
    return samples, time.perf_counter() - t0, sim.method.stats()


def retime(runs: list[tuple[Row, Scene]], rounds: int = ROUNDS) -> None:
    """Time every fast run ``rounds`` more times, one round over all of them after another, and keep
    each one's fastest wall time: the results are bit-identical, and a slow spell of a shared machine
    then spreads over all settings instead of hitting a few (seen: +25 % on three rows of one run)."""
    fast = [(r, sc) for r, sc in runs if r.wall_per_second * r.simulated < ROUND_LIMIT]
    for _ in range(rounds):
        for row, sc in fast:
            _, wall, _ = run_ours(sc, row.simulated)
            row.wall_per_second = min(row.wall_per_second, wall / row.simulated)


def setting_label(rtol: float, atol: float) -> str:
    """A row's setting: rtol, and atol where it is not the table's rtol * 1e-3."""
    label = f"rtol={rtol:g}"
    return label if math.isclose(atol, rtol * 1e-3, rel_tol=1e-9) else f"{label}, atol={atol:g}"


def default_setting(scene: Scene) -> tuple[str, str]:
    """(method, setting label) of the scene's own solver settings: the row the targets refer to."""
    method = scene["solver.method"]
    if method == "paper_euler":
        return method, f"h={scene['solver.time_step']:.3g}"
    return method, setting_label(scene["solver.rtol"], scene["solver.atol"])


def cold_compile_seconds() -> dict:
    """Compile time of every method from an empty numba cache, in a child process."""
    import os
    import subprocess
    import tempfile
    code = ("import time, json; from spherical_joint_sim.core.scene import Scene; "
            "from spherical_joint_sim.simulation import Simulation; "
            "from spherical_joint_sim.core.scene import default_params_file; out = {}\n"
            "base = Scene.from_yaml(default_params_file())\n"
            "from spherical_joint_sim.integrators import METHODS\n"
            "for m in METHODS:\n"
            "    t = time.perf_counter(); Simulation(base.with_values({'solver.method': m})).step(2)\n"
            "    out[m] = time.perf_counter() - t\n"
            "print(json.dumps(out))")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache,
                   PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[2])] +
                                              [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        return {"error": proc.stderr[-300:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---- SciPy --------------------------------------------------------------------------------------
def run_scipy(scene: Scene, method: str, rtol: float, duration: float):
    """solve_ivp on model.rhs with lambda = 0 as a terminal event, restarted after each switch."""
    from scipy.integrate import solve_ivp
    sim = Simulation(scene)            # the model and its run data (the source wrote the excitation)
    model, data = sim.model, sim.data
    dt = scene.sample_interval
    ts = np.arange(1, int(round(duration / dt)) + 1) * dt
    y = model.initial_state()
    t = 0.0
    out = np.empty((ts.size, y.size))
    done = 0
    nfev = 0

    def gap(t_, y_, data_):
        return model.gap(t_, y_, data_)
    gap.terminal = True
    direction = -1.0 if model.gap(t, y, data) >= 0.0 else 1.0
    t0 = time.perf_counter()
    while done < ts.size:
        gap.direction = direction                   # only the next crossing (not the one just found)
        sol = solve_ivp(model.rhs, (t, ts[-1]), y, method=method, rtol=rtol, atol=rtol * 1e-3,
                        t_eval=ts[done:], events=gap, args=(data,))
        nfev += sol.nfev
        k = len(sol.t)
        if k:
            out[done:done + k] = np.asarray(sol.y).T
        done += k
        if sol.status == 1:
            t, y = float(sol.t_events[0][-1]), sol.y_events[0][-1].copy()
            direction = -direction
        elif sol.status != 0:
            raise IntegrationError(f"solve_ivp {method}: {sol.message}")
    return ts, out, time.perf_counter() - t0, nfev


# ---- Exudyn -------------------------------------------------------------------------------------
def exudyn_available() -> bool:
    try:
        import exudyn  # noqa: F401
    except ImportError:
        return False
    return True


def run_exudyn(scene: Scene, h: float, duration: float, iteration_tolerance: float | None = None):
    """The planar frictionless scene in Exudyn: ball (rigid 2D) on a Cartesian spring to ground,
    socket = a very heavy rigid body forced to follow A sin(w t) (explicit solvers ignore a moving
    CoordinateConstraint), ObjectContactSphereSphere with the socket as hollow sphere, RK44."""
    import exudyn as exu
    from exudyn import itemInterface as ii
    m, ks, cs = scene["ball.mass"], scene["ball.link_stiffness"], scene["ball.link_damping"]
    r2, delta = scene["joint.ball_radius"], scene["joint.clearance"]
    a, w = scene["excitation.amplitude"], scene["excitation.frequency"]
    heavy = 1e8
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    ground = mbs.AddObject(ii.ObjectGround())
    nb = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[0, 0, 0]))
    mbs.AddObject(ii.ObjectRigidBody2D(physicsMass=m, physicsInertia=scene["ball.inertia"], nodeNumber=nb))
    ns = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[0, 0, 0], initialVelocities=[a * w, 0, 0]))
    mbs.AddObject(ii.ObjectRigidBody2D(physicsMass=heavy, physicsInertia=heavy, nodeNumber=ns))
    mg = mbs.AddMarker(ii.MarkerBodyPosition(bodyNumber=ground, localPosition=[0, 0, 0]))
    mbp = mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=nb))
    mbr = mbs.AddMarker(ii.MarkerNodeRigid(nodeNumber=nb))
    msr = mbs.AddMarker(ii.MarkerNodeRigid(nodeNumber=ns))
    msp = mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=ns))
    mbs.AddObject(ii.ObjectConnectorCartesianSpringDamper(markerNumbers=[mg, mbp], stiffness=[ks, ks, 0],
                                                          damping=[cs, cs, 0]))
    mbs.AddLoad(ii.LoadForceVector(markerNumber=msp, loadVector=[0, 0, 0],
                                   loadVectorUserFunction=lambda mbs_, t, lv: [-heavy * a * w * w * np.sin(w * t), 0, 0]))
    nd = mbs.AddNode(ii.NodeGenericData(initialCoordinates=[0.1, 0, 0, 0], numberOfDataCoordinates=4))
    mbs.AddObject(ii.ObjectContactSphereSphere(markerNumbers=[mbr, msr], nodeNumber=nd,
                                               spheresRadii=[r2, r2 + delta], isHollowSphere1=True,
                                               contactStiffness=scene["joint.contact_stiffness"],
                                               contactDamping=scene["joint.contact_damping"], impactModel=0))
    sensor = mbs.AddSensor(ii.SensorNode(nodeNumber=nb, storeInternal=True, writeToFile=False,
                                         outputVariableType=exu.OutputVariableType.Position))
    mbs.Assemble()
    ss = exu.SimulationSettings()
    ss.timeIntegration.endTime = duration
    ss.timeIntegration.numberOfSteps = int(round(duration / h))
    ss.timeIntegration.verboseMode = 0
    ss.timeIntegration.automaticStepSize = False       # fixed h, so the samples fall on steps
    ss.timeIntegration.adaptiveStep = False
    ss.solutionSettings.writeSolutionToFile = False
    ss.solutionSettings.sensorsWritePeriod = scene.sample_interval
    # the step-size recommendation of the contact shortens steps off the output grid (and aborts
    # with adaptiveStep off): keep h fixed so the samples fall on steps
    ss.timeIntegration.discontinuous.useRecommendedStepSize = False
    if iteration_tolerance is not None:
        ss.timeIntegration.discontinuous.iterationTolerance = iteration_tolerance
    t0 = time.perf_counter()
    mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.RK44, showHints=SHOW_HINTS)
    wall = time.perf_counter() - t0
    data = mbs.GetSensorStoredData(sensor)
    return data[:, 0], data[:, 1:4], wall


# ---- the benchmark -------------------------------------------------------------------------------
def _stats_deviation(samples, ref_stats, direction, skip) -> dict:
    return accuracy.compare_statistics(accuracy.statistics(samples, direction, skip=skip), ref_stats)


def bench_scene(name: str, scene: Scene, duration: float, peer_duration: float, horizon: float,
                quick: bool = False) -> tuple[list[Row], dict]:
    scale = accuracy.length_scale(scene)
    direction = scene["excitation.direction"]
    skip = min(0.05, 0.1 * duration)
    log(f"[{name}] reference: two tolerances {accuracy.REFERENCE_TOLERANCES} over {duration} s")
    ref = accuracy.reference(scene, duration, max_horizon=horizon)
    ref_long = ref.samples
    ref_stats = accuracy.statistics(ref_long, direction, skip=skip)
    info = {"horizon": ref.horizon, "agreement": ref.agreement, "scale": scale,
            "statistics": {k: v for k, v in ref_stats.items() if k != "psd"}}
    log(f"[{name}] reference horizon {ref.horizon * 1e3:.0f} ms (tolerances agree to {ref.agreement:.1e})")
    rows: list[Row] = []
    settings = {k: list(v[1::2] if quick else v) for k, v in SETTINGS.items()}
    own_method, own_label = default_setting(scene)            # the scene's own setting is always measured
    if own_method in settings and own_label not in [setting_label(v["solver.rtol"], v["solver.atol"])
                                                    for v in settings[own_method]]:
        settings[own_method].append({"solver.rtol": scene["solver.rtol"], "solver.atol": scene["solver.atol"]})
    timed = []
    for method, variants in settings.items():
        for extra in variants:
            sc = scene.with_values({"solver.method": method, **extra})
            comp = warm_up(sc)
            label = setting_label(extra["solver.rtol"], extra["solver.atol"])
            try:
                samples, wall, st = run_ours(sc, duration)
            except IntegrationError as exc:
                rows.append(Row(name, "ours", method, label, duration, float("nan"), comp, note=str(exc)[:120]))
                continue
            rows.append(Row(name, "ours", method, label, duration, wall / duration, comp,
                            st["steps"] / duration, st["rhs_evals"] / duration, ref.error(samples),
                            _stats_deviation(samples, ref_stats, direction, skip)))
            timed.append((rows[-1], sc))
            log(f"[{name}] {method:11s} {label:12s} {1e3 * wall / duration:9.2f} ms/s  error {rows[-1].error:.2e}")
    retime(timed)
    for row, _ in timed:
        log(f"[{name}] {row.method:11s} {row.setting:12s} fastest of {ROUNDS + 1}: {1e3 * row.wall_per_second:9.2f} ms/s")
    rows += _bench_euler(name, scene, ref, quick)
    rows += _bench_scipy(name, scene, ref, peer_duration, quick)
    if name == "planar":
        rows += _bench_exudyn(name, scene, ref, peer_duration)
    return rows, info


def _bench_euler(name, scene, ref, quick) -> list[Row]:
    """paper_euler over the horizon: at its largest stable step, then 10x smaller steps until the
    error is below 1e-3 (or the step 1e-4 of the stable one); the step for 1e-3 is interpolated. A run
    shorter than ``ROUND_LIMIT`` is timed as the fastest of ``ROUNDS`` + 1: timed once, the 50 ms
    horizon at the largest step (~2550 steps, 0.5 ms) read 94.4 ms per simulated second once and
    9.4 ms the next two times, a pause of the shared machine in the first run (so that the planar
    h = 1.96e-5 showed slower than 1.96e-6 in ``bench --quick``)."""
    from ..integrators.paper_euler import PaperEuler
    probe = PaperEuler(TrussCellModel(scene), SolverOptions.from_scene(scene))
    h = probe.largest_stable_step
    rows, pts = [], []
    for k in range(3 if quick else 5):
        sc = scene.with_values({"solver.method": "paper_euler", "solver.time_step": h})
        comp = warm_up(sc)
        samples, wall, st = run_ours(sc, ref.horizon)
        if wall < ROUND_LIMIT:          # a few ms: one pause of a shared machine would be most of it
            wall = min([wall] + [run_ours(sc, ref.horizon)[1] for _ in range(ROUNDS)])
        err = ref.error(samples)
        pts.append((h, err))
        rows.append(Row(name, "ours", "paper_euler", f"h={h:.3g}" + (" (largest stable)" if k == 0 else ""),
                        ref.horizon, wall / ref.horizon, comp, st["steps"] / ref.horizon,
                        st["rhs_evals"] / ref.horizon, err))
        log(f"[{name}] paper_euler h={h:.3g} {1e3 * wall / ref.horizon:9.2f} ms/s  error {err:.2e}")
        if err <= 1e-3:
            break
        h /= 10.0
    rows.append(Row(name, "ours", "paper_euler", euler_step_for(pts, 1e-3), ref.horizon, float("nan"),
                    note="interpolated"))
    return rows


def euler_step_for(points, target) -> str:
    """The step giving ``target`` error, log-log interpolated between the bracketing runs."""
    for (h1, e1), (h2, e2) in zip(points, points[1:]):
        if e1 > target >= e2 > 0:
            h = h2 * (target / e2) ** (np.log(h1 / h2) / np.log(e1 / e2))
            return f"h~{h:.2g} for error 1e-3 (interpolated)"
    h, e = points[-1]
    return f"error 1e-3 needs h < {h:.2g} (error {e:.1e} there)"


def _bench_scipy(name, scene, ref, duration, quick) -> list[Row]:
    rows = []
    duration = max(duration, ref.horizon)
    for method, tols in SCIPY.items():
        for rtol in (tols[:1] if quick else tols):
            try:
                ts, Y, wall, nfev = run_scipy(scene, method, rtol, duration)
            except Exception as exc:           # a peer's failure is a result, not a crash
                rows.append(Row(name, "scipy", method, f"rtol={rtol:g}", duration, float("nan"), note=str(exc)[:120]))
                continue
            err = _peer_error(ts, Y[:, :scene_nd(scene)], ref)
            rows.append(Row(name, "scipy", method, f"rtol={rtol:g}", duration, wall / duration,
                            evals_per_second=nfev / duration, error=err))
            log(f"[{name}] scipy {method:6s} rtol={rtol:g} {1e3 * wall / duration:9.1f} ms/s  error {err:.2e}")
    return rows


def _bench_exudyn(name, scene, ref, duration) -> list[Row]:
    if not exudyn_available():
        log("[planar] exudyn is not installed: skipped (pip install exudyn, or the 'bench' extra)")
        return [Row(name, "exudyn", "RK44", "-", 0.0, float("nan"), note="exudyn not installed")]
    rows = []
    duration = max(duration, ref.horizon)
    for h, tol, label in [(1e-5, None, "h=1e-05 iterTol=1 N (default)"), (1e-5, 1e-4, "h=1e-05 iterTol=1e-4 N"),
                          (2e-6, 1e-4, "h=2e-06 iterTol=1e-4 N"), (1e-6, 1e-4, "h=1e-06 iterTol=1e-4 N")]:
        try:
            ts, P, wall = run_exudyn(scene, h, duration, tol)
        except Exception as exc:
            rows.append(Row(name, "exudyn", "RK44", label, duration, float("nan"), note=str(exc)[:120]))
            continue
        err = _peer_error(ts, P[:, :2], ref)
        rows.append(Row(name, "exudyn", "RK44", label, duration, wall / duration,
                        steps_per_second=1.0 / h, error=err))
        log(f"[{name}] exudyn RK44 {label} {1e3 * wall / duration:9.1f} ms/s  error {err:.2e}")
    return rows


def scene_nd(scene: Scene) -> int:
    return 2 if scene.planar else 3


def _peer_error(ts, P, ref: accuracy.Reference) -> float:
    """Pointwise error of a peer's ball positions (sampled at the output times) over the horizon."""
    nd = P.shape[1]
    rt = ref.samples.t
    keep = (rt <= ref.horizon * (1 + 1e-12)) & (rt > 0.0)          # t = 0 is the common initial state
    idx = np.searchsorted(ts, rt[keep] - 1e-9)
    ok = (idx < ts.size) & (np.abs(ts[np.minimum(idx, ts.size - 1)] - rt[keep]) < 1e-9)
    if not ok.all():
        return float("nan")
    d = P[idx] - ref.samples.ball_position[keep][:, :nd]
    return float(np.max(np.linalg.norm(d, axis=1)) / ref.scale)


# ---- reporting ----------------------------------------------------------------------------------
def speedups(rows: list[Row], default: str) -> dict:
    """Default method (the ``default`` setting) against the fastest peer run at no worse error."""
    out = {}
    for scene in sorted({r.scene for r in rows}):
        ours = [r for r in rows if r.scene == scene and r.family == "ours" and r.method == default[0]
                and r.setting == default[1]]
        if not ours or not np.isfinite(ours[0].wall_per_second):
            continue
        me = ours[0]
        for fam in ("scipy", "exudyn"):
            peers = [r for r in rows if r.scene == scene and r.family == fam and np.isfinite(r.wall_per_second)
                     and np.isfinite(r.error)]
            at_least = [r for r in peers if r.error <= max(me.error, 1e-14)]
            if at_least:
                best = min(at_least, key=lambda r: r.wall_per_second)
                out[f"{scene}/{fam}"] = {"peer": f"{best.method} {best.setting}", "peer_error": best.error,
                                         "speedup": best.wall_per_second / me.wall_per_second}
            elif peers:
                best = min(peers, key=lambda r: r.error)
                out[f"{scene}/{fam}"] = {"peer": f"{best.method} {best.setting}", "peer_error": best.error,
                                         "speedup": best.wall_per_second / me.wall_per_second,
                                         "note": "no peer run reached the default's error; vs its most accurate"}
    return out


def markdown(rows: list[Row], info: dict, speed: dict, command: str, compile_cold: dict | None = None) -> str:
    lines = [f"Benchmark (`{command}`); wall time per simulated second after warm-up, one core; our runs "
             f"shorter than {ROUND_LIMIT:g} s: the fastest of {ROUNDS + 1} (round robin over the settings; "
             "paper_euler's one after the other); longer runs and the peers' runs: once. "
             "'compile s' is the first call in the benchmark process (numba cache load when cached).", ""]
    if compile_cold:
        lines.append("* numba compile from an empty cache (child process; each method's first call in turn, "
                     "so dopri5 and rodas4 reuse the kernels dop853 compiled): "
                     + ", ".join(f"{k} {v:.1f} s" if isinstance(v, float) else f"{k}: {v}"
                                 for k, v in compile_cold.items()))
    for scene, inf in info.items():
        lines.append(f"* **{scene}**: reference horizon {inf['horizon'] * 1e3:.0f} ms (two tolerances agree to "
                     f"{inf['agreement']:.1e} of the clearance {inf['scale']:.3g} m)")
    lines += ["", "| scene | method | setting | wall ms / sim s | x real time | compile s | steps / s | "
              "rhs evals / s | error / clearance | stats max dev |", "|" + "---|" * 10]
    for r in rows:
        dev = max((r.stats[k] for k in STAT_KEYS if k in r.stats), default=float("nan"))
        lines.append(f"| {r.scene} | {r.family}:{r.method} | {r.setting} | {_f(1e3 * r.wall_per_second)} | "
                     f"{_f(1.0 / r.wall_per_second if r.wall_per_second > 0 else float('nan'))} | "
                     f"{_f(r.compile_s)} | {_f(r.steps_per_second)} | {_f(r.evals_per_second)} | "
                     f"{_e(r.error)} | {_e(dev)} |" + (f" {r.note}" if r.note and r.note != "interpolated" else ""))
    lines += ["", "Speed-ups of the default at equal (or better) peer error:", ""]
    for k, v in speed.items():
        lines.append(f"* {k}: x{v['speedup']:.0f} against {v['peer']} (peer error {v['peer_error']:.1e})"
                     + (f" — {v['note']}" if "note" in v else ""))
    return "\n".join(lines) + "\n"


def _f(x) -> str:
    return "-" if not np.isfinite(x) else (f"{x:.3g}" if abs(x) < 1e4 else f"{x:.3e}")


def _e(x) -> str:
    return "-" if not np.isfinite(x) else f"{x:.1e}"


def plot(rows: list[Row], path: Path, default: tuple[str, str] | None = None) -> None:
    """Error against wall time per scene, log-log (``work_precision_figure``), as a PNG."""
    from .plots import pyplot
    fig = work_precision_figure(rows, default)
    fig.savefig(path, dpi=120)
    pyplot().close(fig)


def work_precision_figure(rows: list[Row], default: tuple[str, str] | None = None):
    """Error against wall time per scene, log-log; the real-time and 100x-real-time lines (named at the
    top of the axes) and the ``default`` (method, setting) ringed; the legend below the axes, where it
    covers neither a curve nor a line's name."""
    from matplotlib.transforms import blended_transform_factory
    from .plots import pyplot
    plt = pyplot()
    scenes = sorted({r.scene for r in rows})
    fig, axes = plt.subplots(1, len(scenes), figsize=(6.5 * len(scenes), 6.2), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        groups: dict[str, list[Row]] = {}
        for r in rows:
            if r.scene == scene and np.isfinite(r.wall_per_second) and np.isfinite(r.error) and r.error > 0:
                groups.setdefault(f"{r.family}:{r.method}", []).append(r)
        for label, rs in groups.items():
            rs = sorted(rs, key=lambda r: r.wall_per_second)
            ax.loglog([r.wall_per_second for r in rs], [r.error for r in rs], "o-" if label.startswith("ours")
                      else "s--", label=label)
        if default is not None:
            for r in rows:
                if r.scene == scene and (r.method, r.setting) == tuple(default) and r.family == "ours" \
                        and np.isfinite(r.wall_per_second) and r.error > 0:
                    ax.loglog([r.wall_per_second], [r.error], "o", ms=14, mfc="none", mec="black",
                              label=f"default ({r.method} {r.setting})")
        top = blended_transform_factory(ax.transData, ax.transAxes)
        for x, text in ((1.0, " real time"), (0.01, " 100x real time")):
            ax.axvline(x, color="grey", lw=0.8, ls="-" if x == 1.0 else ":")
            ax.text(x, 0.99, text, color="grey", va="top", transform=top)
        ax.set_xlabel("wall time per simulated second [s]")
        ax.set_ylabel("max |r - r_ref| / clearance (short horizon)")
        ax.set_title(scene)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, frameon=False)
    fig.tight_layout()
    return fig


def rewrite(out: Path, default=None) -> dict:
    """Recompute the speed-ups and the markdown/plot of an existing bench.json (no re-run)."""
    result = json.loads((out / "bench.json").read_text())
    default = default or tuple(result["default"])
    rows = [Row(**r) for r in result["rows"]]
    result["speedups"] = speedups(rows, default)
    result["default"] = list(default)
    (out / "bench.json").write_text(json.dumps(result, indent=1, default=float))
    (out / "bench.md").write_text(markdown(rows, result["scenes"], result["speedups"], result["command"],
                                           result.get("compile_cold_s")))
    plot(rows, out / "work_precision.png", default)
    return result


def run(scenes: dict[str, Scene], out: Path, duration: float = 1.0, peer_duration: float = 0.2,
        horizon: float = 0.05, quick: bool = False, command: str = "spherical-joint-sim bench",
        default=None, compile_probe: bool = True) -> dict:
    """``default``: (method, setting) of the targets' row; the reference scene's own settings."""
    out.mkdir(parents=True, exist_ok=True)
    default = default or default_setting(next(iter(scenes.values())))
    rows, info = [], {}
    compile_cold = {}
    if compile_probe:
        log("compile time from an empty numba cache (child process) ...")
        compile_cold = cold_compile_seconds()
        log(f"compile: {compile_cold}")
    for name, scene in scenes.items():
        r, inf = bench_scene(name, scene, duration, peer_duration, horizon, quick)
        rows += r
        info[name] = inf
    speed = speedups(rows, default)
    result = {"command": command, "duration": duration, "peer_duration": peer_duration, "scenes": info,
              "compile_cold_s": compile_cold,
              "rows": [asdict(r) for r in rows], "speedups": speed, "default": list(default)}
    (out / "bench.json").write_text(json.dumps(result, indent=1, default=float))
    (out / "bench.md").write_text(markdown(rows, info, speed, command, compile_cold))
    plot(rows, out / "work_precision.png", default)
    return result


# ---- long horizons: cost in windows of one long run ----------------------------------------------
def parse_windows(text: str) -> list[tuple[float, float]]:
    """'0:10,25:35,290:300' -> [(0, 10), (25, 35), (290, 300)] [s of simulated time]."""
    out = []
    for part in text.split(","):
        a, sep, b = part.partition(":")
        try:
            lo, hi = float(a), float(b)
        except ValueError:
            raise ValueError(f"--windows {text!r}: expected START:END[,START:END...] in seconds") from None
        if not (sep and 0.0 <= lo < hi and math.isfinite(hi)):
            raise ValueError(f"--windows {text!r}: each window needs 0 <= START < END")
        out.append((lo, hi))
    if any(b[0] < a[1] for a, b in zip(out, out[1:])):
        raise ValueError(f"--windows {text!r}: windows must be in order and not overlap")
    return out


def horizon_windows(scene: Scene, windows: list[tuple[float, float]], block: float = 1.0) -> list[dict]:
    """One run of ``scene`` from t = 0 to the last window's end, in blocks of ``block`` s; per window:
    CPU time per simulated second (process time, so a shared machine's waits do not count), steps,
    rejected steps and events per simulated second. Regime changes of long runs (the default scene's
    permanent contact after ~25 s) show as windows that cost more than the first."""
    sim = Simulation(scene)
    warm_up(scene)
    n_block = max(1, int(round(block / sim.dt)))

    def advance(to: float) -> float:
        """Step to simulated time ``to`` in blocks of at most ``block`` s; the CPU time of the steps."""
        cpu = 0.0
        while sim.t < to - 1e-12:
            n = max(1, min(n_block, int(round((to - sim.t) / sim.dt))))
            t0 = time.process_time()
            sim.step(n)
            cpu += time.process_time() - t0
        return cpu

    def counts() -> tuple[float, int, int, int]:
        st = sim.method.stats()
        return sim.t, st["steps"], st["rejected_steps"], st.get("events", 0)

    rows = []
    for lo, hi in windows:
        advance(lo)
        before = counts()
        cpu = advance(hi)
        span, steps, rejected, events = (b - a for a, b in zip(before, counts()))
        rows.append({"window": f"{lo:g}-{hi:g} s", "start": lo, "end": hi,
                     "cpu_ms_per_s": 1e3 * cpu / span, "steps_per_s": steps / span,
                     "rejected_per_s": rejected / span, "events_per_s": events / span})
    first = rows[0]["cpu_ms_per_s"]
    for r in rows:
        r["ratio_to_first"] = r["cpu_ms_per_s"] / first
    return rows


def windows_markdown(rows: list[dict], scene: Scene, command: str) -> str:
    lines = [f"Long horizon, {scene['solver.method']} ({default_setting(scene)[1]}), one run, `{command}`:", "",
             "| window | CPU ms / sim s | x first window | steps / s | rejected / s | events / s |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['window']} | {r['cpu_ms_per_s']:.2f} | {r['ratio_to_first']:.2f} | "
                     f"{r['steps_per_s']:.0f} | {r['rejected_per_s']:.0f} | {r['events_per_s']:.0f} |")
    return "\n".join(lines) + "\n"
