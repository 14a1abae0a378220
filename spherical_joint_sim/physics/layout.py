"""The truss's numbers as the kernels read them: one row per joint of constants, of per-run data and of
the state layout (MuJoCo's mjModel / mjData split, and its address tables).

A truss of N joints is a chain of N cells (eq. 19): joint k joins ball body b_k and socket body s_k;
the links are  base -(K1, C1)- s_1,  b_k -(KL, CL)- s_(k+1) (k < N),  b_N -(Ks, Cs)- ground.
Seen from joint k, its ball pulls on its *anchor* (socket k+1, or the ground for the last joint)
and its socket on its *base* (ball k-1, or the moving base / the excitation for the first joint), so
each joint's equations are the cell's with two moving ends. N = 1 is exactly the cell.

* ``P`` float64 (N, N_PARAMS): joint k's constants (``P_*``), written once by the model; a run-time
  change builds a new model. ``P_KS, P_CS`` are the ball's link to its anchor, ``P_K1, P_C1`` the
  socket's link to its base.
* ``D`` float64 (N, N_DATA): per-run data (``D_*``), written by the excitation source (row 0: the
  excitation moves joint 1's socket or base) and the run loop (each joint's friction coefficient in
  effect, eq. 26).
* ``L`` int64 (N, N_LAYOUT): where joint k's states are in y (``L_*``): its block (the cell's layout,
  ``Layout``) and the positions of its base and anchor, -1 for the excitation and the ground.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ---- constants: one row per joint ------------------------------------------------------------
P_M, P_I, P_KS, P_CS, P_M1, P_K1, P_C1 = 0, 1, 2, 3, 4, 5, 6
P_DELTA, P_R2, P_KP, P_CP, P_EXP, P_ALPHA, P_MU, P_VREG = 7, 8, 9, 10, 11, 12, 13, 14   # P_MU: mu_c
P_W1 = 15        # 3: socket spin
P_W2 = 18        # 3: ball spin (frictionless scenes: constant)
# the joint's structure, kept with its constants: nd = 2 or 3, rotation states (0/1), socket states
# (0/1: prescribed socket 1 has none), contact and friction law codes
P_ND, P_ROT, P_DYN, P_CONTACT, P_FRICTION = 21, 22, 23, 24, 25
# the paper's two contact assumptions ("Simulation Study of a Jointed Truss-Cell Model"), off by default:
# stiffness varying with the contact direction, Kp(n) = Kp (1 + eps r^k cos k(theta - theta0)) in the
# socket's axes; and a constant contact damping ratio, Cp = 2 zeta sqrt(Kp(n) m_c)
P_KVAR, P_KORDER, P_KCOS0, P_KSIN0 = 26, 27, 28, 29   # eps, k, cos theta0, sin theta0
P_ZETA, P_MC = 30, 31                                 # zeta (0: Cp = P_CP), contact mass m_c
N_PARAMS = 32

# ---- per-run data: one row per joint ---------------------------------------------------------
D_EXC = 0        # 3: c     excitation c + v (t - t0) + a sin(w t) (row 0)
D_EXV = 3        # 3: v
D_EXA = 6        # 3: a
D_EXW = 9        # w
D_EXT0 = 10      # t0
D_PHT, D_PHS, D_PHC = 11, 12, 13   # phase reference t_r and sin, cos(w t_r) (``set_phase_reference``)
D_MU = 14        # friction coefficient in effect (eq. 26: mu_c + D R(u), drawn per output interval)
N_DATA = 15

# ---- layout table: one row per joint (int64) -------------------------------------------------
L_OFF = 0        # the joint's block in y: [L_OFF, L_OFF + L_SIZE)
L_SIZE = 1
L_NTRANS = 2     # translational states at the block's start (r2, v2 and, with socket states, r1, v1)
L_BASE = 3       # y offset of the socket's base position (ball k-1's r2), -1: the excitation
L_ANCHOR = 4     # y offset of the position the ball's link pulls to (socket k+1's r1), -1: the ground
L_W = 5          # y offset of the ball's spin, -1: none (frictionless)
L_Q = 6          # y offset of the ball's orientation, -1: none
N_LAYOUT = 8


def new_data(mu, joints: int = 1) -> np.ndarray:
    """Per-run data at rest: no excitation, phase reference t_r = 0, each joint's friction
    coefficient ``mu`` (a number or one per joint)."""
    data = np.zeros((joints, N_DATA))
    data[:, D_PHC] = 1.0
    data[:, D_MU] = mu
    return data


@dataclass(frozen=True)
class Layout:
    """Offsets of each block of one joint's states (the cell's layout), from its block's start
    ``start``; -1 (None for slices) where a block is absent."""

    nd: int
    rotation: bool
    dynamic: bool
    start: int = 0

    @property
    def nr(self) -> int:
        return (1 if self.nd == 2 else 3) if self.rotation else 0

    @property
    def no(self) -> int:
        return (1 if self.nd == 2 else 4) if self.rotation else 0

    def _at(self, lo: int, n: int) -> slice:
        return slice(self.start + lo, self.start + lo + n)

    @property
    def r2(self) -> slice:
        return self._at(0, self.nd)

    @property
    def v2(self) -> slice:
        return self._at(self.nd, self.nd)

    @property
    def r1(self) -> slice | None:
        return self._at(2 * self.nd, self.nd) if self.dynamic else None

    @property
    def v1(self) -> slice | None:
        return self._at(3 * self.nd, self.nd) if self.dynamic else None

    @property
    def translational(self) -> int:
        return (4 if self.dynamic else 2) * self.nd

    @property
    def w2(self) -> slice | None:
        return self._at(self.translational, self.nr) if self.rotation else None

    @property
    def orientation(self) -> slice | None:
        return self._at(self.translational + self.nr, self.no) if self.rotation else None

    @property
    def size(self) -> int:
        return self.translational + self.nr + self.no

    @property
    def end(self) -> int:
        return self.start + self.size


def chain_layouts(joints: int, nd: int, rotation: bool, first_dynamic: bool) -> list[Layout]:
    """The blocks of a chain, one after the other: socket 1 has states when it is dynamic, the
    others always (they hang between two balls)."""
    out, start = [], 0
    for k in range(joints):
        lay = Layout(nd=nd, rotation=rotation, dynamic=first_dynamic or k > 0, start=start)
        out.append(lay)
        start = lay.end
    return out


def layout_table(layouts: list[Layout]) -> np.ndarray:
    """``L``: each joint's row (see the module docstring); ball k-1 is socket k's base and socket
    k+1 ball k's anchor."""
    table = np.full((len(layouts), N_LAYOUT), -1, dtype=np.int64)
    for k, lay in enumerate(layouts):
        row = table[k]
        row[L_OFF], row[L_SIZE], row[L_NTRANS] = lay.start, lay.size, lay.translational
        if k > 0:
            row[L_BASE] = layouts[k - 1].r2.start
        if k + 1 < len(layouts):
            row[L_ANCHOR] = layouts[k + 1].r1.start
        if lay.rotation:
            row[L_W], row[L_Q] = lay.w2.start, lay.orientation.start
    return table
