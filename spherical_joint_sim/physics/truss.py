"""The truss as one state equation: its joints' kernels (``truss_cell``) over the layout table.

Kernels take ``(t, y, P, L, D)``: the state, the constants, layout and per-run data with one row per
joint (``physics.layout``). Joint k's block of dy/dt is the cell's (eq. 19, 23) with its ball's link
pulling to its anchor and its socket's to its base; a link between ball k and socket k+1 is one
spring-damper, whose force each end computes from the same difference (so the two are exactly
opposite). With one joint these are the cell's kernels, number for number.
"""
from __future__ import annotations

from ..core.jit import njit
from . import truss_cell as tc


@njit
def rhs(t, y, P, L, D, out):
    """dy/dt of the reduced truss state into ``out`` (eq. 19, 23 for every joint)."""
    for k in range(P.shape[0]):
        tc.joint_rhs(t, y, P[k], L[k], D[k], out)


@njit
def energy(t, y, P, L, D):
    """Mechanical energy of the truss: kinetic + link springs + contact springs."""
    e = 0.0
    for k in range(P.shape[0]):
        e += tc.joint_energy(y, P[k], L[k], tc.joint_state(t, y, P[k], L[k], D[k]))
    return e


@njit
def outputs(ts, Y, P, L, D, out):
    """Per sample and joint: socket position, force, torque, base, lambda, energy share -> out
    (n, joints, N_OUT).

    Each sample is its own phase reference, so an output does not depend on where the last
    integration interval started (the node's per-sample and ``simulate``'s block outputs agree)."""
    for i in range(ts.shape[0]):
        tc.set_phase_reference(ts[i], D[0])
        for k in range(P.shape[0]):
            tc.joint_outputs(ts[i], Y[i], P[k], L[k], D[k], out[i, k])
