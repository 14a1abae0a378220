"""The node's recording session: ``node.record`` as one MCAP file per run (``run.mcap``, then
``run-1.mcap``, ... after each reset), what it writes, and its failures (no rclpy but
``serialize_message`` for the markers).

A write error (disk full) closes the file with what it holds (``recording.McapRecorder`` keeps it
readable), is reported once through ``on_fault`` and leaves the run going without a recording.
"""
from __future__ import annotations

import time
from pathlib import Path

from rclpy.serialization import serialize_message

from ..core.parameters import ParameterError
from ..interface import topics as T
from .diagnostics import disk_warning


def recording_path(path: Path, run: int) -> Path:
    """``run.mcap`` for the first run, ``run-1.mcap``, ``run-2.mcap``... after each reset."""
    return path if run == 0 else path.with_name(f"{path.stem}-{run}{path.suffix}")


def check_record_path(path: str) -> None:
    """``node.record``: '' (off) or a path ending in .mcap (the node writes MCAP only)."""
    if path and Path(path).suffix.lower() != ".mcap":
        raise ParameterError(f"node.record = {path!r}: the node records MCAP; give a path ending in .mcap "
                             "(or '' for no recording)")


class RecordingSession:
    """Opens, writes and closes the recording of each run. ``topics``: the recorded basenames and
    their resolved names; ``excitation_from_samples``: the excitation from the samples (False: as
    received, ``write_excitation``)."""

    def __init__(self, path: str, topics: dict[str, str], frames: dict[str, str],
                 excitation_from_samples: bool, on_fault):
        check_record_path(path)
        self.path = Path(path) if path else None
        self._topics, self._frames = topics, frames
        self._excitation_from_samples = excitation_from_samples
        self._on_fault = on_fault
        self.recorder = None
        self.error: str | None = None
        self.run_index = 0
        self._opened = time.monotonic()
        self._disk_warned = False

    # -- files --
    def open(self, parameters: dict) -> None:
        """The file of the current run; at start a failure is a ParameterError (exit 2), after a
        reset the run goes on without recording."""
        self.error, self._disk_warned, self._opened = None, False, time.monotonic()
        if self.path is None:
            return
        from ..recording import McapRecorder
        path = recording_path(self.path, self.run_index)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.recorder = McapRecorder(path, parameters, topics=self._topics, frames=self._frames,
                                         excitation_from_samples=self._excitation_from_samples)
        except OSError as exc:
            if self.run_index == 0:
                raise ParameterError(f"node.record = {str(path)!r}: cannot write the recording: {exc}") from None
            self.recorder = None
            self._fail(f"cannot write the recording {path}: {exc}")

    def next_run(self, parameters: dict) -> None:
        """After a reset: this run's file closed, the next one (``run-N.mcap``) opened."""
        self.close()
        if self.path is not None:
            self.run_index += 1
        self.open(parameters)

    def close(self) -> None:
        """Close the current file (idempotent); a write error at close is reported, not raised.
        ``recorder`` stays (closed) so that the report can name it."""
        if self.recorder is not None and not self.recorder.closed:
            try:
                self.recorder.close()
            except (OSError, ValueError) as exc:
                self._fail(f"closing the recording {self.recorder.path}: {exc}")

    @property
    def recording(self) -> bool:
        return self.recorder is not None and not self.recorder.closed

    @property
    def state(self) -> str:
        return "failed" if self.error else "on" if self.recording else "off"

    def size(self) -> int | None:
        try:
            return self.recorder.path.stat().st_size if self.recorder is not None else None
        except OSError:
            return None

    # -- writing (the stepping thread) --
    def write(self, samples) -> None:
        if self.recording:
            self._write(self.recorder.write, samples)

    def write_markers(self, stamp_ns: int, msg) -> None:
        if self.recording:
            self._write(self.recorder.write_message, T.MARKERS, stamp_ns, serialize_message(msg))

    def write_excitation(self, log_time_ns: int, u, stamp_ns: int, frame_id: str) -> None:
        if self.recording:
            self._write(self.recorder.write_excitation, log_time_ns, u, stamp_ns=stamp_ns, frame_id=frame_id)

    def write_parameter_change(self, log_time_ns: int, changes: dict) -> None:
        """An accepted run-time change, with its time (where the recorder can hold one)."""
        if self.recording and hasattr(self.recorder, "write_parameter_change"):
            self._write(self.recorder.write_parameter_change, log_time_ns, changes)

    def _write(self, write, *args, **kwargs) -> None:
        try:
            write(*args, **kwargs)
        except OSError as exc:
            recorder, self.recorder = self.recorder, None
            try:
                recorder.close()
            except (OSError, ValueError):
                pass
            self._fail(f"recording stopped: {exc}; publishing goes on without recording")

    def _fail(self, text: str) -> None:
        self.error = text
        self._on_fault(text)

    def check_disk(self, warn) -> None:
        """Once per file, ``warn(text)`` when its growth rate would fill the disk within an hour."""
        elapsed, size = time.monotonic() - self._opened, self.size()
        if self._disk_warned or not self.recording or size is None or elapsed < 2.0:
            return
        warning = disk_warning(self.recorder.path, size / elapsed)
        if warning is not None:
            self._disk_warned = True
            warn(warning)
