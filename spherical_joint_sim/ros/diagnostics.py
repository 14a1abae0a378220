"""/diagnostics contents, the shutdown report and the recording's disk-space check."""
from __future__ import annotations

import shutil
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..interface import topics as T

#: Warn when a recording at its current growth rate fills the disk within this long [s].
DISK_HORIZON = 3600.0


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


def simulation_status(mode: str, sim_time: float, dt: float, rtf: float, pacer, jitter_p99: float,
                      latency_p99: float | None, overruns_before: int, inputs, last, contact_count: int,
                      method_stats: dict) -> tuple[list[str], dict[str, str]]:
    """The problems of the last window (overruns since ``overruns_before``, a stale input, dropped
    inputs) and the key/values of the status: ``pacer`` a ``pacing.RealTimePacer`` (its counters;
    its percentiles are passed, taken outside the node's lock), ``inputs`` an
    ``inputs.InputWatch``, ``last`` the last published block of samples."""
    problems = []
    if pacer.overruns > overruns_before:
        problems.append(f"{pacer.overruns - overruns_before} overruns")
    if inputs.stale:
        problems.append("excitation input stale")
    if inputs.dropped:
        problems.append(f"{inputs.dropped_total} excitation messages dropped")
    if inputs.lost:
        problems.append(f"{inputs.lost} excitation messages lost before the callback")
    realtime = mode == "realtime"
    values = {
        "mode": mode,
        "sim_time_s": f"{sim_time:.9g}",
        "real_time_factor": f"{rtf:.4g}",
        "rate_hz": f"{1.0 / dt:g}",
        "overruns": str(pacer.overruns),
        "lost_periods": str(pacer.lost_periods),
        "period_jitter_p99_ms": f"{jitter_p99 * 1e3:.4g}" if realtime else "n/a",
        "tick_latency_p99_ms": f"{latency_p99 * 1e3:.4g}" if realtime and latency_p99 is not None else "n/a",
        "contact": str(bool(last.penetration[-1] >= 0.0)).lower(),
        "contact_count": str(contact_count),
        "penetration_m": f"{last.penetration[-1]:.6g}",
        "energy_j": f"{last.energy[-1]:.6g}",
        "inputs_received": str(inputs.received),
        "dropped_inputs": str(inputs.dropped_total),
        "lost_inputs": str(inputs.lost),
        "input_sequence_restarts": str(inputs.gaps.restarts),
        "inputs_without_sequence_number": str(inputs.gaps.unknown),
        "input_first_sequence_number": str(inputs.gaps.first) if inputs.gaps.first is not None else "n/a",
        **{f"dropped: {reason}": str(n) for reason, n in inputs.dropped.items()},
        **{f"method.{k}": str(v) for k, v in method_stats.items()},
    }
    return problems, values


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
