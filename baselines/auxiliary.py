"""The auxiliary switching law of section 3.4: rotated coordinates, eq. (20)-(23).

In ``z = R(theta) (p - p_ref)`` every motion is affine, ``z+ = A_sigma z + B_sigma``, with
``A_sigma`` a rotation by ``omega_sigma T``. For ``V(z) = |z|^2`` the one-step variation is
``DeltaV_sigma(z) = 2 (A_sigma z) . B_sigma + |B_sigma|^2``, affine in ``z``; the law picks the
motion of least ``DeltaV`` (ties go to the lowest index, motion 0 spins, SPEC 5.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env.scenario import RobotModel


def rotated_coordinates(poses: np.ndarray, references: np.ndarray) -> np.ndarray:
    """Change of coordinates (20): ``z = [e_x sin th - e_y cos th, e_x cos th + e_y sin th]``.

    Args:
        poses: ``(..., 3)`` robot poses.
        references: ``(..., 2)`` reference positions.

    Returns:
        ``(..., 2)`` coordinates ``(z1, z2)``.
    """
    e = poses[..., :2] - references
    s, c = np.sin(poses[..., 2]), np.cos(poses[..., 2])
    return np.stack([e[..., 0] * s - e[..., 1] * c, e[..., 0] * c + e[..., 1] * s], axis=-1)


@dataclass(frozen=True)
class SwitchedAffine:
    """The switched affine system (21) of a motion set: ``A`` ``(M, 2, 2)``, ``B`` ``(M, 2)``."""

    A: np.ndarray
    B: np.ndarray

    @classmethod
    def from_robot(cls, robot: RobotModel, dt: float) -> SwitchedAffine:
        """``A_sigma`` of eq. (22) and ``B_sigma`` of eq. (23) for every motion."""
        v, omega = robot.v, robot.omega
        angle = omega * dt
        c, s = np.cos(angle), np.sin(angle)
        A = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # (M, 2, 2)
        turning = np.abs(omega) > 1e-12
        safe = np.where(turning, omega, 1.0)
        # omega -> 0 limit of (23): B = [0, v T]
        B = np.stack([np.where(turning, -v * (c - 1.0) / safe, 0.0), np.where(turning, v * s / safe, v * dt)], -1)
        return cls(A, B)

    def delta_v(self, z: np.ndarray) -> np.ndarray:
        """``DeltaV_sigma(z) = |A z + B|^2 - |z|^2`` for every motion, ``(..., M)``."""
        az = np.einsum("mij,...j->...mi", self.A, z)  # (..., M, 2)
        return 2.0 * np.einsum("...mi,mi->...m", az, self.B) + np.einsum("mi,mi->m", self.B, self.B)

    def law(self, z: np.ndarray) -> np.ndarray:
        """Auxiliary switching law ``argmin_sigma DeltaV_sigma(z)``, ``(...)`` ints."""
        return np.argmin(self.delta_v(z), axis=-1)

    def step(self, z: np.ndarray, motions: np.ndarray) -> np.ndarray:
        """Closed-loop affine step ``A_sigma z + B_sigma`` for given ``motions``, ``(..., 2)``."""
        return np.einsum("...ij,...j->...i", self.A[motions], z) + self.B[motions]


def auxiliary_motions(poses: np.ndarray, references: np.ndarray, system: SwitchedAffine) -> np.ndarray:
    """Motion chosen by the auxiliary law for each robot, ``(...)`` ints."""
    return system.law(rotated_coordinates(poses, references))
