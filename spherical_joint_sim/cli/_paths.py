"""Output paths of the command line checked before any work: a plot's image type, and an output that
would overwrite one of the inputs."""
from __future__ import annotations

import os
from pathlib import Path

from ..core.parameters import ParameterError


def plot_path(option: str, text: str | None) -> str | None:
    """``text`` if matplotlib can write an image of its type (by its suffix), else ParameterError
    naming ``option`` (matplotlib is imported only when a plot is asked for)."""
    if text is None:
        return None
    from matplotlib.backend_bases import FigureCanvasBase
    types = FigureCanvasBase.get_supported_filetypes()
    suffix = Path(text).suffix.lower().lstrip(".")
    if suffix not in types:
        shown = ", ".join("." + t for t in ("png", "pdf", "svg") if t in types)
        raise ParameterError(f"{option} {text!r}: "
                             f"{'unknown image type .' + suffix if suffix else 'no image type (suffix)'}"
                             f" (use {shown}, ...)")
    return text


def distinct_outputs(outputs: dict[str, str | None], inputs: dict[str, str | None]) -> None:
    """ParameterError when an output names the same file as an input or as another output."""
    seen: list[tuple[str, str]] = [(k, v) for k, v in inputs.items() if v]
    for option, path in outputs.items():
        if not path:
            continue
        for other, earlier in seen:
            if _same(path, earlier):
                raise ParameterError(f"{option} {path!r} is the file {other} names: it would be "
                                     "overwritten")
        seen.append((option, path))


def _same(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)
