"""The run loop (:mod:`.runner`, the one owner of a run's scene) and the excitation sources."""
from .runner import Simulation, simulate

__all__ = ["Simulation", "simulate"]
