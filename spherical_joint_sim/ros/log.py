"""The package's Python log (the kernels' compile notice) into the node's rclpy log while it lives."""
from __future__ import annotations

import logging

PACKAGE_LOG = logging.getLogger("spherical_joint_sim")


class ToRclpyLog(logging.Handler):
    """Python log records as rclpy log lines of the same level."""

    def __init__(self, logger):
        super().__init__()
        self._logger = logger

    def emit(self, record: logging.LogRecord) -> None:
        level = ("error" if record.levelno >= logging.ERROR else
                 "warning" if record.levelno >= logging.WARNING else "info")
        getattr(self._logger, level)(record.getMessage())


def route_package_log(logger) -> tuple:
    """The package's log into ``logger`` alone (the command's stderr handler would print each line
    a second time); returns what ``restore_package_log`` puts back."""
    saved = (PACKAGE_LOG.handlers[:], PACKAGE_LOG.level, PACKAGE_LOG.propagate)
    PACKAGE_LOG.handlers, PACKAGE_LOG.propagate = [ToRclpyLog(logger)], False
    PACKAGE_LOG.setLevel(logging.INFO)
    return saved


def restore_package_log(saved: tuple) -> None:
    PACKAGE_LOG.handlers, level, PACKAGE_LOG.propagate = saved
    PACKAGE_LOG.setLevel(level)
