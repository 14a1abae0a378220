"""Output samples of a run at fixed sample times: the one record every consumer reads.

The simulation yields ``Samples`` blocks (chunks); CSV, MCAP, the node and the analysis read them.
Arrays are copies owned by the block, never views into integrator state.
All vectors are in world axes, SI units; quaternions are (x, y, z, w). A cell's vectors are (n, 3); a
truss of N joints has a joint axis, (n, N, 3) and a penetration (n, N), with one excitation (joint 1's
base or socket) and one energy (the truss's) per sample; ``joint(k)`` is joint k's view as a cell.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

CSV_HEADER = "t,ball_x,ball_y,ball_z,socket_x,socket_y,socket_z,fx,fy,fz,tx,ty,tz"
#: A joint's columns of the CSV, after ``t`` (a truss prefixes them ``j{k}_``, k = 1..N).
JOINT_COLUMNS = tuple(CSV_HEADER.split(",")[1:])


def csv_header(joints: int = 1) -> str:
    """The CSV header: ``CSV_HEADER`` for a cell; ``t``, then each joint's columns prefixed ``j{k}_``."""
    if joints == 1:
        return CSV_HEADER
    return ",".join(["t"] + [f"j{k}_{c}" for k in range(1, joints + 1) for c in JOINT_COLUMNS])


#: The fields with a joint axis in a truss's block.
_PER_JOINT = ("ball_position", "ball_orientation", "ball_velocity", "ball_angular_velocity", "socket_position",
              "socket_orientation", "force", "torque", "penetration")


@dataclass(frozen=True)
class Samples:
    """A block of N consecutive output samples."""

    t: np.ndarray                      # (N,) simulation time [s]
    ball_position: np.ndarray          # (N, 3) r2 [m]
    ball_orientation: np.ndarray       # (N, 4) unit quaternion (x, y, z, w)
    ball_velocity: np.ndarray          # (N, 3) [m/s]
    ball_angular_velocity: np.ndarray  # (N, 3) [rad/s]
    socket_position: np.ndarray        # (N, 3) r1 [m]
    socket_orientation: np.ndarray     # (N, 4) unit quaternion (x, y, z, w)
    force: np.ndarray                  # (N, 3) contact + friction force on the ball [N]
    torque: np.ndarray                 # (N, 3) friction torque on the ball about its centre [N m]
    excitation: np.ndarray             # (N, 3) excitation input: socket (prescribed) or base (dynamic) displacement [m]
    penetration: np.ndarray            # (N,) lambda = |r2 - r1| - delta [m]; contact while >= 0
    energy: np.ndarray                 # (N,) mechanical energy of the cell (kinetic + link + contact potential) [J]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def joints(self) -> int:
        """N: 1 for a cell, else the truss's joints."""
        return 1 if self.ball_position.ndim == 2 else int(self.ball_position.shape[1])

    def joint(self, k: int) -> "Samples":
        """Joint k (0-based) as a cell's block (views; the truss's excitation and energy)."""
        if self.joints == 1:
            if k != 0:
                raise IndexError(f"joint {k} of a cell")
            return self
        return Samples(**{f.name: (getattr(self, f.name)[:, k] if f.name in _PER_JOINT else getattr(self, f.name))
                          for f in fields(Samples)})

    @staticmethod
    def concatenate(blocks: "list[Samples]") -> "Samples":
        """One block from several consecutive ones."""
        if not blocks:
            raise ValueError("Samples.concatenate needs at least one block")
        return Samples(**{f.name: np.concatenate([getattr(b, f.name) for b in blocks])
                          for f in fields(Samples)})

    def csv_rows(self) -> np.ndarray:
        """(n, 1 + 12 N) array in the column order of ``csv_header(N)``."""
        if self.joints == 1:
            return np.column_stack([self.t, self.ball_position, self.socket_position,
                                    self.force, self.torque])
        per_joint = np.concatenate([self.ball_position, self.socket_position, self.force, self.torque], axis=2)
        return np.column_stack([self.t, per_joint.reshape(len(self), -1)])


def contact_force(samples) -> np.ndarray:
    """|F| on the ball (contact + friction) per sample (and joint, for a truss)."""
    return np.linalg.norm(np.asarray(samples.force), axis=-1)


def contact_onsets(penetration, in_contact_before: bool = False) -> np.ndarray:
    """Indices of the samples where contact begins: penetration >= 0 after a sample (or, for the first
    sample, the state before the block: ``in_contact_before``) that was out of contact (eq. 4)."""
    inside = np.asarray(penetration) >= 0.0
    before = np.concatenate(([in_contact_before], inside[:-1])) if inside.size else inside
    return np.nonzero(inside & ~before)[0]
