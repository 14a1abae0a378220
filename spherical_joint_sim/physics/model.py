"""``TrussModel``: a scene compiled into the numbers the kernels read (built once, then constant).

The model keeps, with one row per joint (``physics.layout``), the scene's constants and structure
(dimension, rotation, socket states, law codes) in ``P`` and the state layout in ``L``; it keeps no
scene. What changes during a run lives elsewhere, as MuJoCo splits mjModel from mjData: the state
array and the per-run data ``D`` (excitation segment, phase reference, each joint's friction
coefficient in effect), both owned by the ``Simulation`` and passed to every kernel call. A run-time
parameter change builds a new model; a model's ``P`` is never written after it is built.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.scene import Scene
from . import contact, friction, layout as lt
from . import truss as tr
from . import truss_cell as tc


class TrussModel:
    """The reduced equations of a truss of ``joints`` cells (one joint: the cell) for one scene."""

    def __init__(self, scene: Scene, reduce: bool = True, rotation: bool | None = None):
        """``reduce=False`` keeps the full spatial state with rotation even where the scene needs
        less (to check that the reduced model gives the same answer); ``rotation`` keeps a run's
        rotational states when a run-time change makes the scene frictionless."""
        nd = 2 if (scene.planar and reduce) else 3
        if rotation is None:
            rotation = scene.has_friction or not reduce
        self.joints = scene.joints
        self.layouts = lt.chain_layouts(self.joints, nd, rotation, scene.dynamic_socket)
        self.L = lt.layout_table(self.layouts)
        self.P = self._constants(scene, nd, rotation)
        self._y0 = self._initial_state(scene)

    # ---- constants ---------------------------------------------------------------------------
    def _constants(self, scene: Scene, nd: int, rotation: bool) -> np.ndarray:
        """P: joint k's row. The ball's link goes to the next socket (KL, CL) or, for the last joint,
        to the ground (Ks, Cs); the socket's to the previous ball (KL, CL) or, for the first, to the
        moving base (K1, C1)."""
        N = self.joints
        P = np.zeros((N, lt.N_PARAMS))
        P[:, lt.P_ND] = nd
        P[:, lt.P_ROT] = float(rotation)
        P[:, lt.P_DYN] = [float(lay.dynamic) for lay in self.layouts]
        P[:, lt.P_FRICTION] = friction.LAW_CODES[scene["model.friction"]]
        P[:, lt.P_M] = scene["ball.mass"]
        P[:, lt.P_I] = scene["ball.inertia"]
        P[:, lt.P_KS], P[:, lt.P_CS] = scene["truss.link_stiffness"], scene["truss.link_damping"]
        P[N - 1, lt.P_KS], P[N - 1, lt.P_CS] = scene["ball.link_stiffness"], scene["ball.link_damping"]
        P[:, lt.P_M1] = scene["socket.mass"]
        P[:, lt.P_K1], P[:, lt.P_C1] = scene["truss.link_stiffness"], scene["truss.link_damping"]
        P[0, lt.P_K1], P[0, lt.P_C1] = scene["socket.link_stiffness"], scene["socket.link_damping"]
        P[:, lt.P_DELTA] = scene.per_joint("clearance")
        P[:, lt.P_R2] = scene["joint.ball_radius"]
        P[:, lt.P_KP] = scene.per_joint("contact_stiffness")
        P[:, lt.P_CP] = scene.per_joint("contact_damping")
        P[:, lt.P_EXP] = scene["joint.contact_exponent"]
        P[:, lt.P_ALPHA] = scene["joint.hunt_crossley_damping"]
        P[:, lt.P_MU] = scene.per_joint("friction_coefficient")
        P[:, lt.P_VREG] = scene["joint.friction_regularization"]
        P[:, lt.P_W1:lt.P_W1 + 3] = scene["socket.angular_velocity"]
        P[:, lt.P_W2:lt.P_W2 + 3] = scene["ball.initial_angular_velocity"]
        P[:, lt.P_CONTACT] = contact.LAW_CODES[scene["model.contact_law"]]
        P[:, lt.P_KVAR] = scene["joint.stiffness_variation"]
        P[:, lt.P_KORDER] = scene["joint.stiffness_variation_order"]
        P[:, lt.P_KCOS0] = math.cos(scene["joint.stiffness_variation_phase"])
        P[:, lt.P_KSIN0] = math.sin(scene["joint.stiffness_variation_phase"])
        P[:, lt.P_ZETA] = scene["joint.contact_damping_ratio"]
        m, m1 = scene["ball.mass"], scene["socket.mass"]
        P[:, lt.P_MC] = np.where(P[:, lt.P_DYN] != 0.0, m * m1 / (m + m1), m)   # the contact's mass
        return P

    @property
    def p(self) -> np.ndarray:
        """Joint 1's constants (the cell's, for a single joint)."""
        return self.P[0]

    @property
    def layout(self) -> lt.Layout:
        """Joint 1's state layout (the cell's, for a single joint)."""
        return self.layouts[0]

    @property
    def friction_coefficients(self) -> np.ndarray:
        """mu_c of each joint, the nominal friction coefficient (eq. 26)."""
        return self.P[:, lt.P_MU].copy()

    def new_data(self) -> np.ndarray:
        """Per-run data at rest for this model: no excitation, each joint's friction coefficient mu_c."""
        return lt.new_data(self.P[:, lt.P_MU], self.joints)

    # ---- state -------------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self.layouts[-1].end

    def _initial_state(self, scene: Scene) -> np.ndarray:
        """Every ball displaced by ball.initial_position from its socket, with ball.initial_velocity and
        spin; every socket at rest at its rest position (coordinates are displacements from rest)."""
        y = np.zeros(self.n_states)
        for lay in self.layouts:
            nd = lay.nd
            y[lay.r2] = scene["ball.initial_position"][:nd]
            y[lay.v2] = scene["ball.initial_velocity"][:nd]
            if lay.rotation:
                w = scene["ball.initial_angular_velocity"]
                y[lay.w2] = [w[2]] if nd == 2 else w
                y[lay.orientation] = [0.0] if nd == 2 else [0.0, 0.0, 0.0, 1.0]
        return y

    def initial_state(self) -> np.ndarray:
        """The initial state (a copy)."""
        return self._y0.copy()

    def rhs(self, t: float, y: np.ndarray, data: np.ndarray) -> np.ndarray:
        """dy/dt (allocating; for tests and SciPy)."""
        out = np.empty_like(y)
        tr.rhs(t, y, self.P, self.L, data, out)
        return out

    def gap(self, t: float, y: np.ndarray, data: np.ndarray, joint: int = 0) -> float:
        """lambda of joint ``joint`` (0-based; eq. 5)."""
        return tc.gap(t, y, self.P[joint], self.L[joint], data[joint])

    def energy(self, t: float, y: np.ndarray, data: np.ndarray) -> float:
        return tr.energy(t, y, self.P, self.L, data)

    # ---- views of a state --------------------------------------------------------------------
    def full_vectors(self, Y: np.ndarray, block: slice) -> np.ndarray:
        """(n, 3) world vectors of a translational block (z = 0 in a planar scene)."""
        out = np.zeros((Y.shape[0], 3))
        out[:, :self.layout.nd] = Y[:, block]
        return out

    def ball_angular_velocity(self, Y: np.ndarray, joint: int = 0) -> np.ndarray:
        lay = self.layouts[joint]
        if not lay.rotation:
            return np.tile(self.P[joint, lt.P_W2:lt.P_W2 + 3], (Y.shape[0], 1))
        if lay.nd == 2:
            out = np.zeros((Y.shape[0], 3))
            out[:, 2] = Y[:, lay.w2][:, 0]
            return out
        return Y[:, lay.w2].copy()

    def ball_orientation(self, ts: np.ndarray, Y: np.ndarray, joint: int = 0) -> np.ndarray:
        """Unit quaternions (x, y, z, w); closed form exp(w2 t) for a frictionless scene."""
        lay = self.layouts[joint]
        if not lay.rotation:
            return rotation_quaternions(self.P[joint, lt.P_W2:lt.P_W2 + 3], ts)
        if lay.nd == 2:
            half = 0.5 * Y[:, lay.orientation][:, 0]
            q = np.zeros((Y.shape[0], 4))
            q[:, 2] = np.sin(half)
            q[:, 3] = np.cos(half)
            return q
        q = Y[:, lay.orientation].copy()
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    def socket_orientation(self, ts: np.ndarray) -> np.ndarray:
        """Every socket turns at socket.angular_velocity from identity at t = 0."""
        return rotation_quaternions(self.P[0, lt.P_W1:lt.P_W1 + 3], ts)


def rotation_quaternions(omega, ts: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of a constant spin ``omega`` after times ``ts`` from identity."""
    omega = np.asarray(omega, dtype=float)
    rate = float(np.linalg.norm(omega))
    q = np.zeros((len(ts), 4))
    if rate == 0.0:
        q[:, 3] = 1.0
        return q
    half = 0.5 * rate * np.asarray(ts)
    q[:, :3] = np.sin(half)[:, None] * (omega / rate)
    q[:, 3] = np.cos(half)
    return q
