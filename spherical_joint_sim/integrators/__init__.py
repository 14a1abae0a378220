"""Integration methods, one small module each, registered by name in ``METHODS``.

Adding a method: subclass :class:`~.base.Method`, implement ``_advance_impl``, decorate with
``@register``, import the module in ``base.load_methods`` and add its name to
``core.parameters.SOLVER_METHODS``. The method modules (and numba) load on first use of
``METHODS`` or ``get_method``, so importing ``IntegrationError`` costs nothing.
"""
from . import base as _base
from .base import IntegrationError, Method, SolverOptions, get_method, register

__all__ = ["METHODS", "IntegrationError", "Method", "SolverOptions", "get_method", "register"]


def __getattr__(name):
    if name == "METHODS":
        return _base.load_methods()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
