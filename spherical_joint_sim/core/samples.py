"""Output samples of a run at fixed sample times: the one record every consumer reads.

The simulation yields ``Samples`` blocks (chunks); CSV, MCAP, the node and the analysis read them.
Arrays are copies owned by the block, never views into integrator state.
All vectors are in world axes, SI units; quaternions are (x, y, z, w).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

CSV_HEADER = "t,ball_x,ball_y,ball_z,socket_x,socket_y,socket_z,fx,fy,fz,tx,ty,tz"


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

    @staticmethod
    def concatenate(blocks: "list[Samples]") -> "Samples":
        """One block from several consecutive ones."""
        if not blocks:
            raise ValueError("Samples.concatenate needs at least one block")
        return Samples(**{f.name: np.concatenate([getattr(b, f.name) for b in blocks])
                          for f in fields(Samples)})

    def csv_rows(self) -> np.ndarray:
        """(N, 13) array in the column order of ``CSV_HEADER``."""
        return np.column_stack([self.t, self.ball_position, self.socket_position,
                                self.force, self.torque])


def contact_force(samples) -> np.ndarray:
    """|F| on the ball (contact + friction) per sample."""
    return np.linalg.norm(np.asarray(samples.force), axis=1)


def contact_onsets(penetration, in_contact_before: bool = False) -> np.ndarray:
    """Indices of the samples where contact begins: penetration >= 0 after a sample (or, for the first
    sample, the state before the block: ``in_contact_before``) that was out of contact (eq. 4)."""
    inside = np.asarray(penetration) >= 0.0
    before = np.concatenate(([in_contact_before], inside[:-1])) if inside.size else inside
    return np.nonzero(inside & ~before)[0]
