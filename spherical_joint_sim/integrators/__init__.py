"""Integration methods, one small module each, registered by name in ``METHODS``.

Adding a method: subclass :class:`~.base.Method`, implement ``_advance_impl``, decorate with
``@register``, import the module here and add its name to ``core.parameters.SOLVER_METHODS``.
"""
from .base import METHODS, IntegrationError, Method, SolverOptions, get_method, register
from . import adaptive, paper_euler  # noqa: F401  (register)

__all__ = ["METHODS", "IntegrationError", "Method", "SolverOptions", "get_method", "register"]
