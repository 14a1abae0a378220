"""Integration methods, one class each (SciPy ``integrate._ivp`` style), and ``METHODS``, their
registry: the one list of the names a scene's ``solver.method`` may take.

Adding a method: subclass :class:`~.base.Method` in a module of its own, implement ``_advance_impl``
(and ``advance_many`` for a compiled block loop), and add the class to ``_method_classes`` below.
The method modules (and numba) load on first use of ``METHODS`` or ``get_method``, so importing
``IntegrationError`` costs nothing.
"""
from __future__ import annotations

from ..core.parameters import ParameterError
from .base import IntegrationError, Method, SolverOptions

__all__ = ["METHODS", "IntegrationError", "Method", "SolverOptions", "get_method"]


def _method_classes() -> tuple[type[Method], ...]:
    from .adaptive import Dop853, Dopri5, Rodas4
    from .paper_euler import PaperEuler
    return Dop853, Dopri5, Rodas4, PaperEuler


def __getattr__(name):
    if name == "METHODS":
        methods = {cls.name: cls for cls in _method_classes()}
        globals()["METHODS"] = methods
        return methods
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def get_method(method: "str | type[Method]") -> type[Method]:
    """The method class of a name in ``METHODS`` (or a class, returned as it is)."""
    if isinstance(method, type) and issubclass(method, Method):
        return method
    methods = __getattr__("METHODS") if "METHODS" not in globals() else globals()["METHODS"]
    try:
        return methods[method]
    except (KeyError, TypeError):
        raise ParameterError(f"solver.method = {method!r} is not allowed: one of "
                             + ", ".join(repr(m) for m in methods)) from None
