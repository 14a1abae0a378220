"""Test-side name of the synthetic samples (``test_replay`` and subprocess children import it)."""
from spherical_joint_sim.recording.synthetic import synthetic_samples

__all__ = ["synthetic_samples"]
