"""/diagnostics contents and its window, the shutdown report and the recording's disk-space check."""
from __future__ import annotations

import shutil
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .. import NODE_NAME
from ..core.samples import contact_onsets
from ..interface import topics as T
from ..simulation.supervisor import stiff_parameters

#: Warn when a recording at its current growth rate fills the disk within this long [s].
DISK_HORIZON = 3600.0
#: A fault keeps /diagnostics at ERROR for this long of wall time [s] (a late subscriber sees it).
ERROR_HOLD = 10.0
#: /diagnostics at ERROR (the run cannot keep up) when no period finished for this long [s].
STALL_SECONDS = 1.0


class RunStats:
    """What a run did since its start or reset: samples, contacts, the last block, and when a
    period last finished (``progress``)."""

    def __init__(self):
        self.samples = self.contact_count = 0
        self.in_contact = False
        self.last = None
        self.started = self.progress = time.monotonic()

    def add(self, samples) -> None:
        """A block published."""
        self.contact_count += int(contact_onsets(samples.penetration, self.in_contact).size)
        self.in_contact = bool(samples.penetration[-1] >= 0.0)
        self.samples += len(samples)
        self.last, self.progress = samples, time.monotonic()

    def report(self, path: Path | None, sim_time: float, pacer, size_bytes: int | None) -> str:
        """The log line of a stop or a reset (``shutdown_report``; ``pacer``: the run's schedule)."""
        return shutdown_report(path, self.samples, sim_time, time.monotonic() - self.started,
                               pacer.overruns, pacer.lost_periods, size_bytes)


class DiagnosticsWindow:
    """What a /diagnostics status covers: the wall time, simulated time and overruns since the last
    one, and the faults of the last ``ERROR_HOLD`` s."""

    def __init__(self):
        self._recent: list[tuple[float, str]] = []
        self.restart(0.0, 0)

    def restart(self, sim_time: float, overruns: int) -> None:
        """A new window from now (start, reset)."""
        self._start = (time.monotonic(), sim_time, overruns)

    def fault(self, text: str) -> None:
        self._recent.append((time.monotonic(), text))
        del self._recent[:-20]

    def close(self, sim_time: float, overruns: int, restart: bool = True) -> tuple[float, int]:
        """The window's real-time factor and the overruns before it; the next window starts now
        (unless not ``restart``)."""
        now = time.monotonic()
        start, t_start, overruns_start = self._start
        if restart:
            self._start = (now, sim_time, overruns)
        return ((sim_time - t_start) / (now - start) if now > start else 0.0), overruns_start

    def errors(self, lasting: list[str]) -> list[str]:
        """``lasting`` (the ERROR state, a failed recording) and the faults held, at most five more."""
        now = time.monotonic()
        self._recent = [(w, e) for w, e in self._recent if now - w <= ERROR_HOLD]
        return lasting + [e for _, e in self._recent if e not in lasting][-5:]


def diagnostic_array(name: str, hardware_id: str, problems: list[str], values: dict[str, str],
                     stamp_ns: int, errors: list[str] = ()) -> DiagnosticArray:
    """One DiagnosticStatus: ERROR with the errors (then the problems) joined, else WARN with the
    problems joined, else OK 'running'."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id)
    status.level = (DiagnosticStatus.ERROR if errors else
                    DiagnosticStatus.WARN if problems else DiagnosticStatus.OK)
    status.message = "; ".join([*errors, *problems]) or "running"
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp.sec, msg.header.stamp.nanosec = T.stamp_fields(stamp_ns)
    return msg


def node_status(node, restart: bool = True) -> tuple:
    """``diagnostic_array``'s arguments for a ``ros.node`` node, read from its parts while its
    stepping thread goes on: the problems of the window ending now (WARN: overruns, a stale,
    dropped or lost input), the lasting errors (ERROR: the ERROR state, a run that cannot keep up,
    a failed recording) and the faults held, and the key/values (docs/node.md, "Diagnostics")."""
    sim, pacer, inputs, run, supervisor = node.sim, node.driver.pacer, node.inputs, node.run, node.supervisor
    rtf, overruns_before = node.window.close(sim.t, pacer.overruns, restart)
    problems = []
    if pacer.overruns > overruns_before:
        problems.append(f"{pacer.overruns - overruns_before} overruns")
    if inputs.stale:
        problems.append("excitation input stale")
    if inputs.dropped:
        problems.append(f"{inputs.dropped_total} excitation messages dropped")
    if inputs.lost:
        problems.append(f"{inputs.lost} excitation messages lost before the callback")
    stalled = time.monotonic() - run.progress
    degraded = node.driver.busy and stalled > STALL_SECONDS
    lasting = [e for e in (supervisor.error and f"ERROR state: {supervisor.error}", node.session.error) if e]
    if degraded:
        lasting.append(f"the run cannot keep up: no period finished for {stalled:.3g} s of wall time (at t = "
                       f"{sim.t:.6g} s, method {sim.method.name}); fastest time scales: "
                       f"{stiff_parameters(sim.scene)}")
    realtime, latency = node.mode == "realtime", pacer.latency_p99()
    last = run.last
    values = {
        "mode": node.mode,
        "state": "error" if supervisor.error else "degraded" if degraded else "running",
        "sim_time_s": f"{sim.t:.9g}",
        "real_time_factor": f"{rtf:.4g}",
        "rate_hz": f"{1.0 / sim.dt:g}",
        "overruns": str(pacer.overruns),
        "lost_periods": str(pacer.lost_periods),
        "period_jitter_p99_ms": f"{pacer.jitter_p99() * 1e3:.4g}" if realtime else "n/a",
        "tick_latency_p99_ms": f"{latency * 1e3:.4g}" if realtime and latency is not None else "n/a",
        "pacing": ("n/a" if not realtime else "realtime_policy" if node.driver.thread.realtime_policy
                   else "default_policy"),
        "contact": str(bool(last.penetration[-1] >= 0.0)).lower(),
        "contact_count": str(run.contact_count),
        "penetration_m": f"{last.penetration[-1]:.6g}",
        "energy_j": f"{last.energy[-1]:.6g}",
        "recording": node.session.state,
        "input_limit_m": f"{node.input_limit:.6g}",
        "inputs_received": str(inputs.received),
        "dropped_inputs": str(inputs.dropped_total),
        "lost_inputs": str(inputs.lost),
        "input_sequence_restarts": str(inputs.gaps.restarts),
        "inputs_without_sequence_number": str(inputs.gaps.unknown),
        "input_first_sequence_number": str(inputs.gaps.first) if inputs.gaps.first is not None else "n/a",
        **{f"dropped: {reason}": str(n) for reason, n in inputs.dropped.items()},
        **{f"method.{k}": str(v) for k, v in sim.method.stats().items()},
        **{k: str(v) for k, v in supervisor.faults.items()},
    }
    return (f"{node.get_name()}: simulation", NODE_NAME, problems, values, int(T.stamp_ns(sim.t)),
            node.window.errors(lasting))


def seconds_to_full(path: Path, bytes_per_second: float) -> float | None:
    """How long until the disk holding ``path`` is full at ``bytes_per_second`` (None: not growing
    or the disk cannot be asked)."""
    if bytes_per_second <= 0:
        return None
    try:
        free = shutil.disk_usage(path.parent if not path.is_dir() else path).free
    except OSError:
        return None
    return free / bytes_per_second


def disk_warning(path: Path, bytes_per_second: float, horizon: float = DISK_HORIZON) -> str | None:
    """A warning when the recording would fill its disk within ``horizon`` s, else None."""
    left = seconds_to_full(path, bytes_per_second)
    if left is None or left >= horizon:
        return None
    return (f"recording {path} grows {bytes_per_second / 1e6:.3g} MB/s: the disk is full in "
            f"{left / 60:.3g} min at this rate")


def shutdown_report(path: Path | None, samples: int, sim_time: float, wall_time: float,
                    overruns: int, lost_periods: int, size_bytes: int | None) -> str:
    """The node's last log line: what ran and where the recording is."""
    text = (f"stopped after {samples} samples, {sim_time:.6g} s simulated in {wall_time:.3g} s, "
            f"{overruns} overruns, {lost_periods} lost periods")
    if path is None:
        return text + ", not recording"
    size = f", {size_bytes / 1e6:.3g} MB" if size_bytes is not None else ""
    return text + f"; recording {path}{size}"
