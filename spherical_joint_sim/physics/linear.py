"""The truss linearised about rest: its mass, stiffness and damping matrices and its natural modes.

At rest every ball is centred in its socket, so the joints carry no force and friction acts on no
slip: the linear model is the translational chain of the bodies on their links (eq. 19), the same in
every direction (the springs are isotropic), with each joint either

* open: the ball free inside its clearance (no contact spring; a ball and the socket it is linked to
  then make a free pair, whose rigid motion is a zero-frequency mode), or
* closed: the contact spring and damper (Kp, Cp of that joint) between ball k and socket k, the
  bonded joint (the limit of small clearance, or of a ball held against its wall).

Degrees of freedom (one direction): ball k for every joint, socket k when it has states (a dynamic
first socket, and every later one); a prescribed first socket is the (fixed) base. The base of a
dynamic first socket and the ground are fixed. ``modes`` returns the undamped modes (``eigh`` of K
and M) with the damping ratio of the damped mode nearest to each (the state-space eigenvalues).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..core.scene import Scene


@dataclass(frozen=True)
class Chain:
    """M, K, C of one translational direction and the name of each degree of freedom."""

    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    labels: tuple[str, ...]


def chain_matrices(scene: Scene, closed: bool) -> Chain:
    """The truss's linear chain about rest, with the joints ``closed`` (contact springs in) or open."""
    N = scene.joints
    dynamic_first = scene.dynamic_socket
    ball = {k: i for i, k in enumerate(range(N))}
    labels = [f"ball {k + 1}" for k in range(N)]
    socket = {}
    for k in range(N):
        if k > 0 or dynamic_first:
            socket[k] = len(labels)
            labels.append(f"socket {k + 1}")
    n = len(labels)
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    for k in range(N):
        M[ball[k], ball[k]] = scene["ball.mass"]
        if k in socket:
            M[socket[k], socket[k]] = scene["socket.mass"]

    def link(a, b, k_, c_):
        """A spring-damper between DOF a and DOF b (None: fixed)."""
        for i, j, sign in ((a, a, 1.0), (b, b, 1.0), (a, b, -1.0), (b, a, -1.0)):
            if i is not None and j is not None:
                K[i, j] += sign * k_
                C[i, j] += sign * c_

    if dynamic_first:
        link(socket[0], None, scene["socket.link_stiffness"], scene["socket.link_damping"])
    for k in range(N - 1):
        link(ball[k], socket[k + 1], scene["truss.link_stiffness"], scene["truss.link_damping"])
    link(ball[N - 1], None, scene["ball.link_stiffness"], scene["ball.link_damping"])
    if closed:
        kp, cp = scene.per_joint("contact_stiffness"), scene.per_joint("contact_damping")
        if scene["joint.contact_damping_ratio"] > 0.0:           # the paper's constant ratio (m_c per joint)
            m, m1 = scene["ball.mass"], scene["socket.mass"]
            mc = np.array([m * m1 / (m + m1) if k in socket else m for k in range(N)])
            cp = 2.0 * scene["joint.contact_damping_ratio"] * np.sqrt(kp * mc)
        for k in range(N):
            link(ball[k], socket.get(k), kp[k], cp[k])
    return Chain(M, K, C, tuple(labels))


@dataclass(frozen=True)
class Mode:
    """One natural mode: frequency [rad/s], damping ratio, mass-normalised shape over the chain's DOFs."""

    frequency: float
    damping_ratio: float
    shape: np.ndarray

    @property
    def hz(self) -> float:
        return self.frequency / (2.0 * np.pi)


def modes(chain: Chain) -> list[Mode]:
    """Undamped modes by ``scipy.linalg.eigh(K, M)`` (ascending; zero for a free pair's rigid motion,
    w^2 below 1e-10 of the largest),
    each with the damping ratio -Re(s)/|s| of the damped state-space eigenvalue s nearest to it (0 for a
    rigid mode)."""
    w2, shapes = scipy.linalg.eigh(chain.K, chain.M)
    w = np.sqrt(np.clip(w2, 0.0, None))
    n = chain.M.shape[0]
    Minv = np.linalg.inv(chain.M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ chain.K, -Minv @ chain.C]])
    s = np.linalg.eigvals(A)
    s = s[s.imag >= 0.0]
    out = []
    floor = 1e-10 * max(float(np.max(w2)), 1.0)       # eigh's rounding of w^2 is ~1e-16 of the largest
    for i in range(n):
        if w2[i] <= floor:
            out.append(Mode(0.0, 0.0, shapes[:, i]))
            continue
        nearest = s[np.argmin(np.abs(np.abs(s) - w[i]) + np.abs(s.imag == 0.0) * w[i])]
        out.append(Mode(float(w[i]), float(-nearest.real / abs(nearest)), shapes[:, i]))
    return out
