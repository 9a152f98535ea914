"""Pieces every force/motion controller shares: L^{+T}, the map u -> tau -> I_d, gain checks."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from mobman_pin.exceptions import ActuationError, GainError
from mobman_pin.model._lapack import lapack
from mobman_pin.model.projections import ModelTerms
from mobman_pin.plant.motors import MotorParameters

__all__ = ["check_gain", "currents_for", "l_plus_t", "torques_for"]


def l_plus_t(L: np.ndarray) -> np.ndarray:
    """L^{+T} = L (L^T L)^{-1} (p, p - k), so that L^T L^{+T} = I (paper-notes item 13)."""
    LT = L.T
    _, x, info = lapack.dposv(LT.dot(L), LT)
    if info != 0:  # pragma: no cover - L has full column rank by construction
        raise np.linalg.LinAlgError("L^T L is not positive definite")
    return x.T


def torques_for(t: ModelTerms, u: np.ndarray, weights: np.ndarray | None = None,
                tol: float = 1e-9) -> np.ndarray:
    """Motor joint torques tau (m,) [N m, N] with B1 tau = u (p,).

    Square B1: tau = B1^{-1} u. More motors than independent velocities (m > p): the weighted
    minimum-norm solution tau = W^{-1} B1^T (B1 W^{-1} B1^T)^{-1} u (``weights`` W, default I).

    Raises:
        ActuationError: when B1 cannot realize u (m < p, or B1 singular): the residual is
            reported instead of returning a silent least-squares answer.
    """
    B1 = t.B1
    p, m = B1.shape
    if m == p:
        lu, _, x, info = lapack.dgesv(B1, u)
        # cheap screen: |det| from the LU factors against Hadamard's bound of the rows (in
        # plain floats: a controller calls it every update, numpy's calls cost more than it)
        det = abs(math.prod(lu.diagonal().tolist()))
        bound = math.prod(math.sqrt(math.fsum(b * b for b in row)) for row in B1.tolist())
        if info == 0 and det > tol * bound:
            return x
        try:
            cond = np.linalg.cond(B1)
        except np.linalg.LinAlgError:
            cond = np.inf
        if cond < 1.0 / tol:
            return np.linalg.solve(B1, u)
    if m > p:
        Winv = np.ones(m) if weights is None else 1.0 / np.asarray(weights, float)
        BW = B1 * Winv
        G = BW @ B1.T
        if np.linalg.cond(G) < 1.0 / tol:
            return BW.T @ np.linalg.solve(G, u)
    tau, *_ = np.linalg.lstsq(B1, u, rcond=None)
    res = float(np.linalg.norm(B1 @ tau - u))
    raise ActuationError(
        f"the motors cannot realize the commanded generalized force: B1 = H^T B is {p} x {m} with "
        f"rank {np.linalg.matrix_rank(B1)} (needs rank {p}); the best the motors can do misses u "
        f"by {res:.3g} N/N m. Add motors on the unactuated directions or choose other motion "
        "coordinates.")


def currents_for(tau: np.ndarray, motors: MotorParameters) -> np.ndarray:
    """Desired currents I_d = (G_r K_N)^{-1} tau [A] (paper-notes item 12)."""
    return motors.current_for_torque(tau)


def check_gain(gains: Mapping, name: str, size: int, default=None, *, positive: bool = True,
               allow_zero: bool = False) -> np.ndarray:
    """A gain as a vector of ``size`` (a scalar broadcasts), checked positive (definite).

    Raises:
        GainError: naming the gain, for a wrong shape or a non-positive entry.
    """
    if name not in gains:
        if default is None:
            raise GainError(name, "missing")
        val = default
    else:
        val = gains[name]
    arr = np.atleast_1d(np.asarray(val, dtype=float)).ravel()
    if arr.size == 1:
        arr = np.full(size, float(arr[0]))
    if arr.size != size:
        raise GainError(name, f"expected {size} values (one per coordinate/motor), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise GainError(name, "must be finite")
    if positive:
        bad = arr < 0 if allow_zero else arr <= 0
        if np.any(bad):
            raise GainError(name, f"must be {'>= 0' if allow_zero else '> 0'} (positive "
                            f"definite), got {arr.tolist()}")
    return arr
