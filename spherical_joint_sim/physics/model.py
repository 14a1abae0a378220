"""``TrussCellModel``: a scene turned into the numbers the kernels read (built once, then constant).

The model keeps the scene's constants in ``p`` (float64) and its structure in ``cfg`` (int64); the
mutable state lives in a state array owned by the caller (MuJoCo's model/data split). The only fields
of ``p`` that change during a run are the excitation segment (sampled sources) and mu (random friction),
both set by the run loop through the methods below.
"""
from __future__ import annotations

import numpy as np

from ..core.scene import Scene
from . import contact, friction
from . import truss_cell as tc


class TrussCellModel:
    """The reduced truss-cell equations for one scene."""

    def __init__(self, scene: Scene, reduce: bool = True):
        """``reduce=False`` keeps the full spatial state with rotation even where the scene needs
        less (to check that the reduced model gives the same answer)."""
        self.scene = scene
        nd = 2 if (scene.planar and reduce) else 3
        rotation = scene.has_friction or not reduce
        self.layout = tc.Layout(nd=nd, rotation=rotation, dynamic=scene.dynamic_socket)
        self.cfg = np.zeros(tc.N_CFG, dtype=np.int64)
        self.cfg[tc.C_ND] = nd
        self.cfg[tc.C_ROT] = int(self.layout.rotation)
        self.cfg[tc.C_DYN] = int(self.layout.dynamic)
        self.cfg[tc.C_CONTACT] = contact.LAW_CODES[scene["model.contact_law"]]
        self.cfg[tc.C_FRICTION] = friction.LAW_CODES[scene["model.friction"]]
        self.p = np.zeros(tc.N_PARAMS)
        self.set_constants(scene)
        self.set_excitation_harmonic(scene)

    # ---- parameters ------------------------------------------------------------------------
    def set_constants(self, scene: Scene) -> None:
        """Copy the scene's constants into p (also used for run-time parameter changes)."""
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
        self.cfg[tc.C_CONTACT] = contact.LAW_CODES[scene["model.contact_law"]]

    def set_excitation_harmonic(self, scene: Scene) -> None:
        """x(t) = A sin(w t) dir for ``excitation.source: harmonic``; zero otherwise."""
        p = self.p
        p[tc.P_EXC:tc.P_EXC + 3] = 0.0
        p[tc.P_EXV:tc.P_EXV + 3] = 0.0
        p[tc.P_EXT0] = 0.0
        if scene["excitation.source"] == "harmonic":
            p[tc.P_EXA:tc.P_EXA + 3] = scene["excitation.amplitude"] * np.asarray(scene["excitation.direction"])
            p[tc.P_EXW] = scene["excitation.frequency"]
        else:
            p[tc.P_EXA:tc.P_EXA + 3] = 0.0
            p[tc.P_EXW] = 0.0
        p[tc.P_PHT], p[tc.P_PHS], p[tc.P_PHC] = 0.0, 0.0, 1.0   # phase reference t_r = 0 for this w

    def set_excitation_segment(self, t0: float, x0, x1, duration: float) -> None:
        """Sampled excitation: straight from x0 at t0 to x1 at t0 + duration (x1 = x0: held)."""
        p = self.p
        x0 = np.asarray(x0, dtype=float)
        p[tc.P_EXC:tc.P_EXC + 3] = x0
        p[tc.P_EXV:tc.P_EXV + 3] = (np.asarray(x1, dtype=float) - x0) / duration
        p[tc.P_EXT0] = t0

    def set_friction_coefficient(self, mu: float) -> None:
        self.p[tc.P_MU] = mu

    # ---- state -----------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self.layout.size

    def initial_state(self) -> np.ndarray:
        """Ball at its initial position/velocity/spin; a dynamic socket at rest at the origin."""
        s, L = self.scene, self.layout
        y = np.zeros(L.size)
        nd = L.nd
        y[L.r2] = s["ball.initial_position"][:nd]
        y[L.v2] = s["ball.initial_velocity"][:nd]
        if L.rotation:
            w = s["ball.initial_angular_velocity"]
            y[L.w2] = [w[2]] if nd == 2 else w
            y[L.orientation] = [0.0] if nd == 2 else [0.0, 0.0, 0.0, 1.0]
        return y

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt (allocating; for tests and SciPy)."""
        out = np.empty_like(y)
        tc.rhs(t, y, self.p, self.cfg, out)
        return out

    def gap(self, t: float, y: np.ndarray) -> float:
        return tc.gap(t, y, self.p, self.cfg)

    def energy(self, t: float, y: np.ndarray) -> float:
        return tc.energy(t, y, self.p, self.cfg)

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
