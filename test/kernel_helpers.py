"""The kernels' inputs of a scene, as a run sets them up, for tests that call kernels directly."""
from __future__ import annotations

import numpy as np

from spherical_joint_sim.integrators.base import N_COUNTERS
from spherical_joint_sim.simulation import Simulation


def kernel_model(scene):
    """(model, data): the compiled model and the per-run data with the scene's excitation written."""
    sim = Simulation(scene)
    return sim.model, sim.data


def new_counters() -> np.ndarray:
    return np.zeros(N_COUNTERS, dtype=np.int64)
