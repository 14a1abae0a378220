"""Synthetic ``Samples`` for recording tests and benchmarks (deterministic from a seed; no physics).

In the package, not under ``test/``, so that ``tools/bench_recording.py`` may use it too."""
from __future__ import annotations

import numpy as np

from spherical_joint_sim.core.samples import Samples


def synthetic_samples(n: int, *, start: int = 0, dt: float = 1e-3, seed: int = 0) -> Samples:
    """Samples ``start .. start+n-1`` at ``t = k * dt``; values depend only on (seed, k)."""
    k = np.arange(start, start + n)
    rng = np.random.default_rng([seed, start, n])

    def unit_quaternions() -> np.ndarray:
        q = rng.normal(size=(n, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    def vec(scale: float = 1.0) -> np.ndarray:
        return scale * rng.normal(size=(n, 3))

    return Samples(t=k * dt, ball_position=vec(1e-3), ball_orientation=unit_quaternions(),
                   ball_velocity=vec(), ball_angular_velocity=vec(), socket_position=vec(1e-3),
                   socket_orientation=unit_quaternions(), force=vec(100.0), torque=vec(0.1),
                   excitation=vec(1e-3), penetration=rng.normal(size=n) * 1e-5,
                   energy=rng.random(n))
