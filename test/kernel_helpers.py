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


def held_modes(model, s_lam: float = 1.0, s_phi: float = 1.0, fmode: float | None = None) -> np.ndarray:
    """The integrators' per-joint modes array with every joint held in (s_lam, s_phi) and the friction
    mode ``fmode`` (default AUTO: decided by the state)."""
    from spherical_joint_sim.integrators import driver, switched
    from spherical_joint_sim.physics import friction
    modes = np.zeros((model.joints, driver.N_MODES))
    modes[:, switched.M_SL], modes[:, switched.M_SP] = s_lam, s_phi
    modes[:, switched.M_FMODE] = friction.AUTO if fmode is None else fmode
    return modes


def step_arrays(model, scheme):
    """What one step of ``scheme`` needs beside the state: (W, JM, piv, band) as the method sets them up."""
    from spherical_joint_sim.integrators import driver, rosenbrock
    _, W, piv, _, _ = driver.work_arrays(model.n_states, model.joints)
    band = rosenbrock.bandwidths(model.L, model.layout.nd) if scheme == driver.RODAS4 else (-1, -1)
    JM = rosenbrock.jacobian_arrays(model.n_states, band) if scheme == driver.RODAS4 else np.zeros((2, 1, 1))
    return W, JM, piv, np.array(band, dtype=np.int64)
