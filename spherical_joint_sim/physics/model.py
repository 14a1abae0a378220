"""``TrussCellModel``: a scene compiled into the numbers the kernels read (built once, then constant).

The model keeps the scene's constants and its structure (dimension, rotation, socket mode, law
codes) in ``p`` (float64, ``truss_cell.P_*``) and the state layout; it keeps no scene. What changes during a run lives elsewhere, as
MuJoCo splits mjModel from mjData: the state array and the per-run data (``truss_cell.D_*``:
excitation segment, phase reference, friction coefficient in effect), both owned by the
``Simulation`` and passed to every kernel call.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.scene import Scene
from . import contact, friction
from . import truss_cell as tc


class TrussCellModel:
    """The reduced truss-cell equations for one scene."""

    def __init__(self, scene: Scene, reduce: bool = True, rotation: bool | None = None):
        """``reduce=False`` keeps the full spatial state with rotation even where the scene needs
        less (to check that the reduced model gives the same answer); ``rotation`` keeps a run's
        rotational states when a run-time change makes the scene frictionless."""
        nd = 2 if (scene.planar and reduce) else 3
        if rotation is None:
            rotation = scene.has_friction or not reduce
        self.layout = tc.Layout(nd=nd, rotation=rotation, dynamic=scene.dynamic_socket)
        self.p = np.zeros(tc.N_PARAMS)
        self.p[tc.P_ND] = nd
        self.p[tc.P_ROT] = float(self.layout.rotation)
        self.p[tc.P_DYN] = float(self.layout.dynamic)
        self.p[tc.P_FRICTION] = friction.LAW_CODES[scene["model.friction"]]
        self._set_constants(scene)
        self._y0 = self._initial_state(scene)

    # ---- parameters ------------------------------------------------------------------------
    def _set_constants(self, scene: Scene) -> None:
        """Copy the scene's constants into p (once: p is constant while the model lives)."""
        p = self.p
        p[tc.P_M] = scene["ball.mass"]
        p[tc.P_I] = scene["ball.inertia"]
        p[tc.P_KS] = scene["ball.link_stiffness"]
        p[tc.P_CS] = scene["ball.link_damping"]
        p[tc.P_M1] = scene["socket.mass"]
        p[tc.P_K1] = scene["socket.link_stiffness"]
        p[tc.P_C1] = scene["socket.link_damping"]
        p[tc.P_DELTA] = scene["joint.clearance"]
        p[tc.P_R2] = scene["joint.ball_radius"]
        p[tc.P_KP] = scene["joint.contact_stiffness"]
        p[tc.P_CP] = scene["joint.contact_damping"]
        p[tc.P_EXP] = scene["joint.contact_exponent"]
        p[tc.P_ALPHA] = scene["joint.hunt_crossley_damping"]
        p[tc.P_MU] = scene["joint.friction_coefficient"]
        p[tc.P_VREG] = scene["joint.friction_regularization"]
        p[tc.P_W1:tc.P_W1 + 3] = scene["socket.angular_velocity"]
        p[tc.P_W2:tc.P_W2 + 3] = scene["ball.initial_angular_velocity"]
        p[tc.P_CONTACT] = contact.LAW_CODES[scene["model.contact_law"]]
        p[tc.P_KVAR] = scene["joint.stiffness_variation"]
        p[tc.P_KORDER] = scene["joint.stiffness_variation_order"]
        p[tc.P_KCOS0] = math.cos(scene["joint.stiffness_variation_phase"])
        p[tc.P_KSIN0] = math.sin(scene["joint.stiffness_variation_phase"])
        p[tc.P_ZETA] = scene["joint.contact_damping_ratio"]
        m, m1 = scene["ball.mass"], scene["socket.mass"]
        p[tc.P_MC] = m * m1 / (m + m1) if self.layout.dynamic else m     # the contact's mass

    @property
    def friction_coefficient(self) -> float:
        """mu_c, the nominal friction coefficient (eq. 26)."""
        return float(self.p[tc.P_MU])

    def new_data(self) -> np.ndarray:
        """Per-run data at rest for this model: no excitation, friction coefficient mu_c."""
        return tc.new_data(self.friction_coefficient)

    # ---- state -----------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self.layout.size

    def _initial_state(self, scene: Scene) -> np.ndarray:
        L = self.layout
        y = np.zeros(L.size)
        nd = L.nd
        y[L.r2] = scene["ball.initial_position"][:nd]
        y[L.v2] = scene["ball.initial_velocity"][:nd]
        if L.rotation:
            w = scene["ball.initial_angular_velocity"]
            y[L.w2] = [w[2]] if nd == 2 else w
            y[L.orientation] = [0.0] if nd == 2 else [0.0, 0.0, 0.0, 1.0]
        return y

    def initial_state(self) -> np.ndarray:
        """Ball at its initial position/velocity/spin; a dynamic socket at rest at the origin (a copy)."""
        return self._y0.copy()

    def rhs(self, t: float, y: np.ndarray, data: np.ndarray) -> np.ndarray:
        """dy/dt (allocating; for tests and SciPy)."""
        out = np.empty_like(y)
        tc.rhs(t, y, self.p, data, out)
        return out

    def gap(self, t: float, y: np.ndarray, data: np.ndarray) -> float:
        return tc.gap(t, y, self.p, data)

    def energy(self, t: float, y: np.ndarray, data: np.ndarray) -> float:
        return tc.energy(t, y, self.p, data)

    # ---- views of a state ------------------------------------------------------------------
    def full_vectors(self, Y: np.ndarray, block: slice) -> np.ndarray:
        """(N, 3) world vectors of a translational block (z = 0 in a planar scene)."""
        out = np.zeros((Y.shape[0], 3))
        out[:, :self.layout.nd] = Y[:, block]
        return out

    def ball_angular_velocity(self, Y: np.ndarray) -> np.ndarray:
        L = self.layout
        if not L.rotation:
            return np.tile(self.p[tc.P_W2:tc.P_W2 + 3], (Y.shape[0], 1))
        if L.nd == 2:
            out = np.zeros((Y.shape[0], 3))
            out[:, 2] = Y[:, L.w2][:, 0]
            return out
        return Y[:, L.w2].copy()

    def ball_orientation(self, ts: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Unit quaternions (x, y, z, w); closed form exp(w2 t) for a frictionless scene."""
        L = self.layout
        if not L.rotation:
            return rotation_quaternions(self.p[tc.P_W2:tc.P_W2 + 3], ts)
        if L.nd == 2:
            half = 0.5 * Y[:, L.orientation][:, 0]
            q = np.zeros((Y.shape[0], 4))
            q[:, 2] = np.sin(half)
            q[:, 3] = np.cos(half)
            return q
        q = Y[:, L.orientation].copy()
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    def socket_orientation(self, ts: np.ndarray) -> np.ndarray:
        return rotation_quaternions(self.p[tc.P_W1:tc.P_W1 + 3], ts)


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
