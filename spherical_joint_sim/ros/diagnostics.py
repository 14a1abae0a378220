"""/diagnostics contents, the shutdown report and the recording's disk-space check."""
from __future__ import annotations

import shutil
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..interface import topics as T

#: Warn when a recording at its current growth rate fills the disk within this long [s].
DISK_HORIZON = 3600.0


def diagnostic_array(name: str, hardware_id: str, problems: list[str], values: dict[str, str],
                     stamp_ns: int) -> DiagnosticArray:
    """One DiagnosticStatus: WARN with the problems joined, else OK 'running'."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id)
    status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
    status.message = "; ".join(problems) or "running"
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp.sec, msg.header.stamp.nanosec = T.stamp_fields(stamp_ns)
    return msg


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
