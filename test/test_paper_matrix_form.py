"""The vector-form kernels equal the paper's matrix form (eq. 14-17 with the links of eq. 19-21).

Independent check: [M] W'' + Cp S [eta] dW' + Kp S [eta] dW + [Cs] W2' + [Ks] W2 = Kp delta S {eta'}
with eta = {u} (cos theta_x, cos theta_y, cos theta_z, 0, 0, 0), u of eq. 15 and the rows ordered
(X, Y, Z, phi_z, phi_y, phi_x) as printed.
"""
from __future__ import annotations

import numpy as np
import pytest

from kernel_helpers import kernel_model
from spherical_joint_sim.core.scene import Scene


def paper_accelerations(s: Scene, r2, v2, w2, r1, v1, w1):
    m, inertia = s["ball.mass"], s["ball.inertia"]
    kp, cp, delta = s["joint.contact_stiffness"], s["joint.contact_damping"], s["joint.clearance"]
    ks, cs, mu, R2 = s["ball.link_stiffness"], s["ball.link_damping"], s["joint.friction_coefficient"], s["joint.ball_radius"]
    d = r2 - r1
    U = np.linalg.norm(d)
    c = d / U                                                    # eq. 3
    S = 1.0 if U - delta >= 0 else 0.0                           # eq. 4, 5
    dphi = w2 - w1                                               # eq. 7
    sig = np.cross(d, dphi)
    sig = sig / np.linalg.norm(sig)                              # eq. 12
    u = np.array([c[0] - mu * sig[0], c[1] - mu * sig[1], c[2] - mu * sig[2],     # eq. 15a-c
                  mu * R2 * (sig[0] * c[1] - sig[1] * c[0]),                      # 15d (phi_z)
                  mu * R2 * (sig[2] * c[0] - sig[0] * c[2]),                      # 15e (phi_y)
                  mu * R2 * (sig[1] * c[2] - sig[2] * c[1])])                     # 15f (phi_x)
    eta = np.outer(u, np.r_[c, 0.0, 0.0, 0.0])                   # eq. 17a
    M = np.diag([m, m, m, inertia, inertia, inertia])
    dW = np.r_[d, 0.0, 0.0, 0.0]
    dWd = np.r_[v2 - v1, dphi[2], dphi[1], dphi[0]]
    Ks = np.diag([ks, ks, ks, 0.0, 0.0, 0.0])
    Cs = np.diag([cs, cs, cs, 0.0, 0.0, 0.0])
    W2 = np.r_[r2, 0.0, 0.0, 0.0]
    W2d = np.r_[v2, w2[2], w2[1], w2[0]]
    rhs = kp * delta * S * u - cp * S * eta @ dWd - kp * S * eta @ dW - Cs @ W2d - Ks @ W2   # eq. 16, 19
    acc = np.linalg.solve(M, rhs)
    return acc[:3], np.array([acc[5], acc[4], acc[3]])           # translational, (wx', wy', wz')


@pytest.mark.parametrize("seed", range(5))
def test_kernels_equal_paper_matrix_form(seed):
    rng = np.random.default_rng(seed)
    s = Scene.default().with_values({"model.friction": "paper", "model.contact_law": "kelvin_voigt",
                                     "excitation.source": "none", "joint.friction_regularization": 1e-12,
                                     "socket.angular_velocity": list(rng.normal(size=3) * 20)})
    model, data = kernel_model(s)
    L = model.layout
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    r2 = n * (s["joint.clearance"] + rng.uniform(1e-5, 3e-4))
    v2 = -n * rng.uniform(0.1, 1.0) + rng.normal(size=3) * 0.1     # moving inwards: F_c compressive
    w2 = rng.normal(size=3) * 30
    y = model.initial_state()
    y[L.r2], y[L.v2], y[L.w2] = r2, v2, w2
    dy = model.rhs(0.0, y, data)
    a_ref, wd_ref = paper_accelerations(s, r2, v2, w2, np.zeros(3), np.zeros(3),
                                        np.array(s["socket.angular_velocity"]))
    assert np.allclose(dy[L.v2], a_ref, rtol=1e-10, atol=1e-9 * np.abs(a_ref).max())
    assert np.allclose(dy[L.w2], wd_ref, rtol=1e-10, atol=1e-9 * np.abs(wd_ref).max())
    assert np.array_equal(dy[L.r2], v2)
