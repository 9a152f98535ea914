"""Joint-space dynamics of a Pinocchio model: M(q), C(q, v) and G(q).

The terms of

    M(q) q̈ + C(q, v) v + G(q) = τ

with Pinocchio's algorithms (CRBA, the Christoffel-consistent Coriolis matrix, RNEA's gravity
term). Each function takes the model and a ``pinocchio.Data`` that it overwrites; the results
are copies, independent of ``data``. Units: q [m, rad], v [m/s, rad/s]; M in [kg, kg m, kg m^2],
C v and G in [N, N m].
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

__all__ = ["coriolis_matrix", "gravity", "mass_matrix"]

FloatArray = NDArray[np.float64]


def mass_matrix(model: pin.Model, data: pin.Data, q: ArrayLike) -> FloatArray:
    """Joint-space inertia matrix M(q), shape (nv, nv), symmetric.

    Pinocchio's CRBA fills the upper triangle; the lower one is mirrored from it.

    Args:
        model: The Pinocchio model.
        data: Its data (overwritten).
        q: Configuration [m, rad], shape (nq,).

    Returns:
        M(q) [kg, kg m, kg m^2].
    """
    M = pin.crba(model, data, np.asarray(q, dtype=float))
    return np.triu(M) + np.triu(M, 1).T


def coriolis_matrix(model: pin.Model, data: pin.Data, q: ArrayLike, v: ArrayLike) -> FloatArray:
    """Coriolis matrix C(q, v), shape (nv, nv), such that Ṁ − 2C is skew-symmetric.

    Pinocchio's ``computeCoriolisMatrix`` (Christoffel-consistent), so C v is the vector of
    Coriolis and centrifugal forces.

    Args:
        model: The Pinocchio model.
        data: Its data (overwritten).
        q: Configuration [m, rad], shape (nq,).
        v: Velocity [m/s, rad/s], shape (nv,).

    Returns:
        C(q, v) [kg/s, kg m/s, kg m^2/s]; C v in [N, N m].
    """
    C = pin.computeCoriolisMatrix(model, data, np.asarray(q, dtype=float),
                                  np.asarray(v, dtype=float))
    return np.array(C, dtype=float)


def gravity(model: pin.Model, data: pin.Data, q: ArrayLike) -> FloatArray:
    """Generalized gravity G(q), shape (nv,): the torque that holds the robot still at q.

    Args:
        model: The Pinocchio model.
        data: Its data (overwritten).
        q: Configuration [m, rad], shape (nq,).

    Returns:
        G(q) [N, N m].
    """
    G = pin.computeGeneralizedGravity(model, data, np.asarray(q, dtype=float))
    return np.array(G, dtype=float)
