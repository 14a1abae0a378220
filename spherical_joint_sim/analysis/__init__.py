"""Analysis of runs: identification (eq. 27-29), accuracy against references, sweeps, the bench, plots."""
