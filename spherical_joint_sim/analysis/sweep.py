"""Sweeps: Monte Carlo runs per grid point of varied parameters (the paper's stochastic study, Figs. 6-8).

One name for one feature: this module, the :class:`Sweep` specification and its :class:`SweepResult`,
and the ``spherical-joint-sim sweep`` command.

Each grid point (a set of dotted-name parameter values, the names of ``docs/parameters.md``) is run
``runs`` times, every run with its own seed ``derive_seed(base_seed, point, run)``; a seed drives both
the ARMA excitation and the random friction mu = mu_c + D R(u) (eq. 26) through
:func:`spherical_joint_sim.core.arma.rng_streams`. Per run we keep the peak and RMS contact force |F|
(contact + friction on the ball, over all output samples), the number of contacts (onsets: penetration
crossing to >= 0), the contact fraction, and the first two identified modes (eq. 27-29). Per point: mean,
standard deviation and the 95 % interval of the mean over the runs: every metric is non-negative, so it
is the bootstrap percentile interval (never below zero; :func:`summarize`).

Runs are independent tasks ``(parameters, seed, duration)`` executed by local worker processes
(``ProcessPoolExecutor``, spawn) or on a Dask distributed cluster (the ``cluster`` extra); a run's
result depends only on its task, so every executor gives the same numbers bit for bit.
"""
from __future__ import annotations

import importlib
import itertools
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..core.progress import ProgressBar
from ..core.samples import contact_force, contact_onsets

__all__ = ["Axis", "parse_vary", "derive_seed", "MAX_AXIS_VALUES", "MAX_RUNS", "Task", "make_tasks", "run_metrics", "run_task",
           "Sweep", "SweepResult", "METRICS"]

# the identified modes: NaN in a run without that mode, so a point also counts the runs with it (``_n``)
MODE_METRICS = ("frequency_1", "damping_1", "frequency_2", "frequency_3", "frequency_4")
METRICS = ("peak_force", "rms_force", "contacts", "contact_fraction") + MODE_METRICS


# ---------------------------------------------------------------------------------------------
# grid
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Axis:
    """One varied parameter and its values."""

    name: str
    values: tuple[float, ...]
    log: bool = False


#: Values one ``--vary`` axis may take (a bound: a typo of n must not allocate gigabytes).
MAX_AXIS_VALUES = 10_000
#: Runs one sweep may hold (grid points x runs per point).
MAX_RUNS = 1_000_000


def parse_vary(text: str, log: bool = False) -> Axis:
    """``NAME=a:b:n`` (n values from a to b, geometric with ``log``) or ``NAME=v1,v2,...``; the name
    must be a numeric parameter of the table, an integer one takes integers only, and
    ``excitation.seed`` is not an axis (each run's seed is derived: ``derive_seed``)."""
    from ..core.parameters import PARAMETERS
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not name or not spec:
        raise ValueError(f"--vary {text!r}: expected NAME=a:b:n or NAME=v1,v2,...")
    kind = getattr(PARAMETERS.get(name), "kind", None)
    if name == "excitation.seed":
        raise ValueError(f"--vary {text!r}: excitation.seed is not an axis: each run's seed is derived "
                         "from --seed (SeedSequence(seed, spawn_key=(point, run))); give --seed instead")
    if name in PARAMETERS and kind not in ("float", "int"):
        raise ValueError(f"--vary {text!r}: {name} is a {kind} parameter; only numbers are swept")
    try:
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1:
                raise ValueError
            if n > MAX_AXIS_VALUES or not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError(f"--vary {text!r}: expected finite bounds and n from 1 to "
                                 f"{MAX_AXIS_VALUES}")
            if log:
                if a <= 0 or b <= 0:
                    raise ValueError(f"--vary {text!r}: --log needs positive bounds")
                values = np.geomspace(a, b, n)
            else:
                values = np.linspace(a, b, n)
        else:
            values = np.array([float(v) for v in spec.split(",", MAX_AXIS_VALUES)])
            if len(values) > MAX_AXIS_VALUES or not np.all(np.isfinite(values)):
                raise ValueError(f"--vary {text!r}: expected at most {MAX_AXIS_VALUES} finite values")
    except ValueError as exc:
        if str(exc).startswith("--vary"):
            raise
        raise ValueError(f"--vary {text!r}: expected NAME=a:b:n (n an integer >= 1) or NAME=v1,v2,...") from None
    if kind == "int":
        odd = [v for v in values if not float(v).is_integer()]
        if odd:
            raise ValueError(f"--vary {text!r}: {name} takes integers; {odd[0]:g} is not one")
        return Axis(name, tuple(int(v) for v in values), log)
    return Axis(name, tuple(float(v) for v in values), log)


def derive_seed(base_seed: int, point: int, run: int) -> int:
    """Seed of run ``run`` at grid point ``point``: SeedSequence(base_seed, spawn_key=(point, run)).

    Deterministic, distinct for distinct (point, run), independent of the executor and of the
    grid's other points. A 63-bit integer, so it fits ``excitation.seed``.
    """
    for label, v in (("seed", base_seed), ("point", point), ("run", run)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"derive_seed: {label} must be a non-negative integer, got {v!r}")
    ss = np.random.SeedSequence(int(base_seed), spawn_key=(int(point), int(run)))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class Task:
    """One run: flat dotted-name parameter values (grid values and seed applied) and a duration."""

    point: int
    run: int
    seed: int
    values: Mapping[str, Any]
    parameters: Mapping[str, Any]
    duration: float


def make_tasks(parameters: Mapping[str, Any], axes: Sequence[Axis], runs: int, duration: float,
               base_seed: int, fixed: Mapping[str, Any] | None = None) -> list[Task]:
    """Grid points (cartesian product, last axis fastest) x runs, each with its derived seed."""
    if runs < 1:
        raise ValueError(f"--runs must be >= 1, got {runs}")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"--duration must be a finite time > 0 [s], got {duration}")
    points = math.prod(len(a.values) for a in axes)
    if points * runs > MAX_RUNS:
        raise ValueError(f"the sweep would be {points} grid points x {runs} runs = {points * runs} runs; "
                         f"at most {MAX_RUNS}")
    if isinstance(base_seed, bool) or not isinstance(base_seed, (int, np.integer)) or not 0 <= base_seed < 2**63:
        raise ValueError(f"--seed {base_seed!r}: expected an integer from 0 to {2**63 - 1}")
    tasks = []
    grid = list(itertools.product(*[a.values for a in axes])) if axes else [()]
    for p, combo in enumerate(grid):
        values = {a.name: v for a, v in zip(axes, combo)}
        for r in range(runs):
            seed = derive_seed(base_seed, p, r)
            params = {**parameters, **(fixed or {}), **values, "excitation.seed": seed}
            tasks.append(Task(p, r, seed, values, params, float(duration)))
    return tasks


# ---------------------------------------------------------------------------------------------
# one run
# ---------------------------------------------------------------------------------------------
def simulate_parameters(parameters: Mapping[str, Any], duration: float):
    """The default run function: ``simulation.simulate(Scene.from_parameters(parameters), duration)``."""
    from ..core.scene import Scene
    from ..simulation import simulate
    return simulate(Scene.from_parameters(dict(parameters)), duration)


def contact_count(penetration: np.ndarray) -> int:
    """Contact onsets: samples where penetration becomes >= 0 (a run starting in contact counts one)."""
    return int(contact_onsets(penetration).size)


def run_metrics(samples, identify: Mapping[str, Any] | None = None) -> dict[str, float]:
    """Per-run numbers of a Samples record (NaN where a mode was not identified)."""
    f = contact_force(samples)
    out = {"peak_force": float(f.max()) if f.size else math.nan,
           "rms_force": float(np.sqrt(np.mean(f ** 2))) if f.size else math.nan,
           "contacts": float(contact_count(samples.penetration)),
           "contact_fraction": float(np.mean(np.asarray(samples.penetration) >= 0.0)),
           **dict.fromkeys(MODE_METRICS, math.nan)}
    if identify is not None:
        from .identification import identify_record
        try:
            modes = identify_record(samples, **dict(identify)).modes
        except ValueError:
            modes = []
        if modes:
            out["frequency_1"], out["damping_1"] = modes[0].frequency, modes[0].damping_ratio
        for k in range(1, min(len(modes), 4)):          # the higher modes, ascending
            out[f"frequency_{k + 1}"] = modes[k].frequency
    return out


def resolve(function: Callable | str | None) -> Callable:
    """A run function from a callable or ``'module:attribute'`` (importable in every worker)."""
    if function is None:
        return simulate_parameters
    if callable(function):
        return function
    module, _, attr = str(function).partition(":")
    if not attr:
        raise ValueError(f"run function {function!r}: expected 'module:attribute'")
    return getattr(importlib.import_module(module), attr)


def run_task(task: Task, function: Callable | str | None = None,
             identify: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Execute one task (top-level and picklable: the unit of work of every executor)."""
    from ..integrators import IntegrationError
    t0 = time.perf_counter()
    try:
        samples = resolve(function)(task.parameters, task.duration)
    except IntegrationError as exc:     # a run that diverges or cannot be integrated: counted, not fatal
        metrics, failed = {m: math.nan for m in METRICS}, " ".join(str(exc).split())[:300]
    else:
        metrics, failed = run_metrics(samples, identify), ""
    return {"point": task.point, "run": task.run, "seed": task.seed, **task.values, **metrics,
            "failed": failed, "wall_time": time.perf_counter() - t0}


def _run_chunk(tasks: list[Task], function, identify) -> list[dict[str, Any]]:
    return [run_task(t, function, identify) for t in tasks]


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


class _single_threaded_children:
    """One BLAS/OpenMP thread in spawned workers (N processes on N cores must not oversubscribe)."""

    def __enter__(self):
        self._saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
        for k in THREAD_VARIABLES:
            os.environ.setdefault(k, "1")
        return self

    def __exit__(self, *exc):
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        return False


def _chunks(tasks: list[Task], size: int) -> list[list[Task]]:
    return [tasks[i:i + size] for i in range(0, len(tasks), size)]


CLUSTER_HINT = "pip install 'spherical_joint_sim[cluster]'"


def dask_client():
    """``(distributed.Client, distributed.as_completed)``, or an ImportError naming the extra."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ImportError(f"--scheduler needs Dask distributed, which is not installed: {CLUSTER_HINT}") from None
    return Client, as_completed


def execute(tasks: list[Task], function=None, identify=None, *, workers: int | None = None,
            scheduler: str | None = None, progress: bool = False, chunk: int = 1) -> list[dict]:
    """Run every task; results in task order whatever the executor.

    ``scheduler``: address of a Dask distributed scheduler (``distributed.Client(address)``);
    otherwise ``workers`` local processes (spawned; 1 = in this process).
    """
    bar = ProgressBar("sweep", "runs", enabled=progress, digits=0)
    done = 0

    def finished(n: int) -> None:
        nonlocal done
        done += n
        bar(done, len(tasks))
    chunks = _chunks(tasks, max(1, int(chunk)))
    results: list[list[dict] | None] = [None] * len(chunks)
    if scheduler:
        Client, as_completed = dask_client()
        with Client(scheduler) as client:
            futures = [client.submit(_run_chunk, c, function, identify, pure=False) for c in chunks]
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                results[index[fut.key]] = fut.result()
                finished(len(chunks[index[fut.key]]))
    elif (workers or os.cpu_count() or 1) <= 1:
        for i, c in enumerate(chunks):
            results[i] = _run_chunk(c, function, identify)
            finished(len(c))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed
        ctx = multiprocessing.get_context("spawn")
        with _single_threaded_children(), \
                ProcessPoolExecutor(max_workers=workers or os.cpu_count(), mp_context=ctx) as pool:
            futures = {pool.submit(_run_chunk, c, function, identify): i for i, c in enumerate(chunks)}
            for fut in cf_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                finished(len(chunks[i]))
    return [r for part in results for r in part]


# ---------------------------------------------------------------------------------------------
# aggregation
# ---------------------------------------------------------------------------------------------
def summarize(values: Iterable[float], nonnegative: bool = False) -> dict[str, float]:
    """mean, std (ddof 1), 95 % interval of the mean, count of finite values.

    The interval is Student t, or with ``nonnegative`` the bootstrap percentile interval that cannot
    extend below zero (:func:`spherical_joint_sim.analysis.accuracy.mean_interval`)."""
    from .accuracy import mean_interval
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    n = v.size
    if n == 0:
        return {"mean": math.nan, "std": math.nan, "ci_low": math.nan, "ci_high": math.nan, "n": 0}
    lo, hi = mean_interval(v, 0.95, nonnegative)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if n > 1 else math.nan,
            "ci_low": lo, "ci_high": hi, "n": n}


@dataclass
class SweepResult:
    """Per-run rows and per-point statistics of a sweep."""

    axes: list[Axis]
    runs: list[dict[str, Any]]
    points: list[dict[str, Any]]
    elapsed: float
    config: dict = field(default_factory=dict)

    def point_columns(self) -> list[str]:
        cols = ["point"] + [a.name for a in self.axes] + ["runs", "failed_runs"]
        for m in METRICS:
            cols += [f"{m}_{s}" for s in ("mean", "std", "ci_low", "ci_high")]
            if m in MODE_METRICS:
                cols.append(f"{m}_n")
        return cols

    def run_columns(self) -> list[str]:
        return ["point", "run", "seed"] + [a.name for a in self.axes] + list(METRICS) + ["failed", "wall_time"]


def aggregate(axes: list[Axis], rows: list[dict]) -> list[dict]:
    by_point: dict[int, list[dict]] = {}
    for r in rows:
        by_point.setdefault(r["point"], []).append(r)
    points = []
    for p in sorted(by_point):
        mine = by_point[p]
        point = {"point": p, **{a.name: mine[0][a.name] for a in axes}, "runs": len(mine),
                 "failed_runs": sum(1 for r in mine if r.get("failed"))}   # their metrics are left out
        for m in METRICS:
            s = summarize((r[m] for r in mine), nonnegative=True)     # every metric is >= 0
            point.update({f"{m}_{k}": s[k] for k in ("mean", "std", "ci_low", "ci_high")})
            if m in MODE_METRICS:
                point[f"{m}_n"] = s["n"]
        points.append(point)
    return points


class Sweep:
    """A sweep specification (statsmodels style: everything in the constructor, ``run()`` executes).

    parameters : flat dotted-name (or nested) base parameters, e.g. ``Scene.from_yaml(f).to_parameters()``.
    axes : varied parameters; runs : Monte Carlo runs per point; duration : simulated time per run [s].
    fixed : values set on every run (default ``{'excitation.source': 'arma'}``).
    identify : options for :func:`identification.identify_record` per run, or None to skip modes.
    function : run function ``f(parameters, duration) -> Samples`` (default: the simulation).
    """

    def __init__(self, parameters: Mapping[str, Any], axes: Sequence[Axis], runs: int = 10,
                 duration: float = 0.5, base_seed: int | None = None,
                 fixed: Mapping[str, Any] | None = None, identify: Mapping[str, Any] | None = None,
                 function: Callable | str | None = None):
        from ..core.parameters import flatten
        self.parameters = flatten(dict(parameters))
        self.axes = list(axes)
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise ValueError(f"--vary names repeat: {names}")
        self.fixed = {"excitation.source": "arma"} if fixed is None else dict(fixed)
        self.base_seed = int(self.parameters.get("excitation.seed", 1) if base_seed is None else base_seed)
        self.tasks = make_tasks(self.parameters, self.axes, runs, duration, self.base_seed, self.fixed)
        self.runs, self.duration = int(runs), float(duration)
        self.identify = None if identify is None else dict(identify)
        self.function = function

    def references(self) -> dict[str, float]:
        """Linear reference frequencies [rad/s] of the cell (Fig. 8) for parameters not varied."""
        p = {**self.parameters, **self.fixed}
        varied = {a.name for a in self.axes}
        need = {"ball.link_stiffness", "ball.mass"}
        if need & varied or not need <= set(p):
            return {}
        ks, m = float(p["ball.link_stiffness"]), float(p["ball.mass"])
        out = {"sqrt(Ks/m)": math.sqrt(ks / m)}
        dyn = {"socket.mass", "socket.link_stiffness"}
        if p.get("socket.mode") == "dynamic" and dyn <= set(p) and not dyn & varied:
            m1, k1 = float(p["socket.mass"]), float(p["socket.link_stiffness"])
            out["sqrt(Ks/(m+m1))"] = math.sqrt(ks / (m + m1))
            out["sqrt((Ks+K1)/(m+m1))"] = math.sqrt((ks + k1) / (m + m1))
        return out

    def validate(self) -> None:
        """Build the scene of every grid point once (parameter errors before any worker starts)."""
        from ..core.scene import Scene
        seen = set()
        for t in self.tasks:
            if t.point not in seen:
                seen.add(t.point)
                Scene.from_parameters(dict(t.parameters))

    def run(self, *, workers: int | None = None, scheduler: str | None = None,
            progress: bool = False, chunk: int = 1) -> SweepResult:
        t0 = time.perf_counter()
        rows = execute(self.tasks, self.function, self.identify, workers=workers, scheduler=scheduler,
                       progress=progress, chunk=chunk)
        config = {"axes": [{"name": a.name, "values": list(a.values), "log": a.log} for a in self.axes],
                  "references": self.references(),
                  "runs": self.runs, "duration": self.duration, "base_seed": self.base_seed,
                  "fixed": self.fixed, "identify": self.identify,
                  "executor": f"dask {scheduler}" if scheduler else f"local processes ({workers or os.cpu_count()})"}
        return SweepResult(self.axes, rows, aggregate(self.axes, rows), time.perf_counter() - t0, config)


# ---------------------------------------------------------------------------------------------
# output files
# ---------------------------------------------------------------------------------------------
def _write_csv(path, columns: list[str], rows: list[dict]) -> None:
    import csv
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([repr(float(r[c])) if isinstance(r[c], (float, np.floating)) else r[c]
                        for c in columns])


PLOTTED = (("peak_force", "peak contact force [N]"), ("rms_force", "RMS contact force [N]"),
           ("contacts", "contacts per run"), ("frequency_1", "first identified mode [rad/s]"))


def unit_of(name: str) -> str:
    """The parameter table's unit of a dotted name ('' for none or an unknown name)."""
    from ..core.parameters import PARAMETERS
    spec = PARAMETERS.get(name)
    return getattr(spec, "unit", "") if spec is not None else ""


def axis_label(name: str) -> str:
    """``name [unit]`` from the parameter table (no unit: the name alone)."""
    unit = unit_of(name)
    return f"{name} [{unit}]" if unit else name


def plotted_metrics(result: SweepResult) -> list[tuple[str, str]]:
    """The panels that have numbers: a metric with no finite mean at any point (e.g. the mode with
    ``--no-modes``) gets no panel."""
    return [(m, label) for m, label in PLOTTED
            if any(np.isfinite(p.get(f"{m}_mean", math.nan)) for p in result.points)]


def plot_sweep(result: SweepResult, path) -> None:
    """Mean and 95 % bootstrap percentile interval of each metric against the first varied parameter
    (a line per combination of the others); one panel per metric that has numbers."""
    from matplotlib.ticker import MaxNLocator
    from .plots import pyplot
    plt = pyplot()
    if not result.axes:
        return
    x_axis, others = result.axes[0], result.axes[1:]
    panels = plotted_metrics(result)
    if not panels:
        return
    ncols = len(panels) if len(panels) <= 3 else 2         # 1-3 panels in a row, 4 in a square
    nrows = -(-len(panels) // ncols)
    fig, axs = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.6 * nrows + 0.6), sharex=True,
                            squeeze=False)
    groups: dict[tuple, list[dict]] = {}
    for p in result.points:
        groups.setdefault(tuple(p[a.name] for a in others), []).append(p)
    flat = list(axs.flat)
    for ax, (metric, label) in zip(flat, panels):
        for key, pts in groups.items():
            x = np.array([p[x_axis.name] for p in pts])
            m = np.array([p[f"{metric}_mean"] for p in pts])
            lo = np.array([p[f"{metric}_ci_low"] for p in pts])
            hi = np.array([p[f"{metric}_ci_high"] for p in pts])
            name = ", ".join(f"{a.name} = {v:.3g} {unit_of(a.name)}".rstrip()
                             for a, v in zip(others, key)) or "mean"
            line, = ax.plot(x, m, "o-", ms=3, label=name)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        if metric == "frequency_1":
            refs = result.config.get("references", {})
            for i, (name, value) in enumerate(refs.items()):      # named in the legend: close lines
                ax.axhline(value, color=f"0.{2 + 2 * i}", ls=(0, (2, 1 + i)), lw=0.9,   # cannot collide
                           label=f"{name} = {value:.0f} rad/s")
            if refs:
                ax.legend(fontsize=7, loc="best")
        ax.set_ylabel(label)
        if metric != "frequency_1":              # forces and counts from zero; frequencies autoscaled
            ax.set_ylim(bottom=0.0)
        else:
            ax.margins(y=0.15)
        if x_axis.log:
            ax.set_xscale("log")
        else:
            ax.xaxis.set_major_locator(MaxNLocator(6))
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.grid(True, alpha=0.3)
    for ax in flat[len(panels):]:
        ax.remove()
    for ax in axs[-1]:
        ax.set_xlabel(axis_label(x_axis.name))
    if len(groups) > 1:
        flat[0].legend(fontsize=7)
    fig.suptitle(f"{result.config.get('runs')} runs x {result.config.get('duration')} s per point: mean and "
                 f"95 % bootstrap percentile interval of the mean", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(result: SweepResult, out_dir) -> dict[str, str]:
    """``points.csv``, ``runs.csv``, ``sweep.json`` and ``sweep.png`` in out_dir; returns the paths."""
    import json
    from pathlib import Path
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"points": out / "points.csv", "runs": out / "runs.csv", "json": out / "sweep.json",
             "plot": out / "sweep.png"}
    _write_csv(paths["points"], result.point_columns(), result.points)
    _write_csv(paths["runs"], result.run_columns(), result.runs)

    def clean(v):
        return None if isinstance(v, float) and not math.isfinite(v) else v
    doc = {"config": result.config, "elapsed_s": result.elapsed,
           "points": [{k: clean(v) for k, v in p.items()} for p in result.points]}
    paths["json"].write_text(json.dumps(doc, indent=1, default=float))
    plot_sweep(result, paths["plot"])
    return {k: str(v) for k, v in paths.items()}
