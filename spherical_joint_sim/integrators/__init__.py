"""Integration methods, one small module each, registered by name in ``METHODS``.

Adding a method: subclass :class:`~.base.Method`, implement ``_advance_impl``, decorate with
``@register`` and import the module here.
"""
from .base import METHODS, IntegrationError, Method, get_method, register
from . import paper_euler  # noqa: F401  (registers)

__all__ = ["METHODS", "IntegrationError", "Method", "get_method", "register"]
