"""``spherical-joint-sim`` command line: one module per subcommand, imported only when chosen.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

SUBCOMMANDS = {
    "simulate": ("spherical_joint_sim.cli.simulate", "run a scene offline; write CSV or MCAP"),
    "analyze": ("spherical_joint_sim.cli.analyze", "ARMA eigenvalue analysis of a recording"),
    "sweep": ("spherical_joint_sim.cli.sweep", "stochastic parametric study (Monte Carlo runs per point)"),
    "bench": ("spherical_joint_sim.cli.bench", "speed against error of every method, beside peers"),
    "patterns": ("spherical_joint_sim.cli.patterns", "contact pattern of a run: contacts, frequency components, Fig. 4"),
    "modes": ("spherical_joint_sim.cli.modes", "natural modes of the truss linearised about rest (joints open, closed)"),
    "warmup": ("spherical_joint_sim.cli.warmup", "compile the kernels into this machine's cache now"),
    "node": ("spherical_joint_sim.cli.node", "the ROS 2 node (as ros2 run spherical_joint_sim node)"),
    "replay": ("spherical_joint_sim.cli.replay", "republish a recording (as ros2 run spherical_joint_sim replay)"),
}


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit 2), not the usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="spherical-joint-sim",
        description="Spherical joint with clearance and friction in a jointed truss cell.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == only:
            module = importlib.import_module(module_name)
            p.description = module.HELP            # the chosen subcommand's longer line
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


class _CurrentStderr(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a record comes: a handler that kept the stream of its
    first call wrote into a closed file once that stream was replaced (a test's captured stderr)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def _log_to_stderr() -> None:
    """The package's log (e.g. the compile notice) as plain lines on stderr."""
    log = logging.getLogger("spherical_joint_sim")
    if not log.handlers:
        handler = _CurrentStderr()
        handler.setFormatter(logging.Formatter("spherical-joint-sim: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    _log_to_stderr()
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(chosen if chosen in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    args._argv = argv                      # the words given (a subcommand may record its command)
    from ..core.parameters import ParameterError
    from ..integrators import IntegrationError     # (the methods, and numba, load only when used)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ParameterError, IntegrationError) as exc:
        print(f"spherical-joint-sim {args.command}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:                  # a file the user named: one line, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"spherical-joint-sim {args.command}: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
