"""The start of a run: a configuration and velocity on both constraint manifolds."""

from __future__ import annotations

import numpy as np

from mobman_pin.exceptions import UnreachableContactError
from mobman_pin.model.projections import ConstrainedModel

__all__ = ["consistent_initial_state"]


def consistent_initial_state(model: ConstrainedModel, q_guess: np.ndarray,
                             zeta_dot: np.ndarray | None = None, tol: float = 1e-12,
                             max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Solve the dependent coordinates so that h(q0) = 0 (Newton), and v0 on both manifolds.

    Args:
        model: the constrained model.
        q_guess: configuration (n,) [m, rad] with the independent coordinates set and a guess
            of the dependent ones.
        zeta_dot: initial motion-coordinate velocities (p - k,); default zero.
        tol: tolerance on |h| [m].
        max_iter: Newton iterations.

    Returns:
        (q0, v0) with h(q0) ~ 0, A v0 = 0, J v0 = 0.

    Raises:
        UnreachableContactError: Newton does not converge (the contact cannot be reached from
            these independent coordinates), with the residual left.
    """
    q = np.array(q_guess, dtype=float)
    n = model.n
    if model.k:
        dep_q = model.robot.joint_indices(model.dependent)
        for _ in range(max_iter):
            st = model.state(q, np.zeros(n), dynamics=False)
            h, J, _ = model.holonomic_terms(st)
            if np.abs(h).max() < tol:
                break
            JD = J[:, dep_q]
            if np.linalg.svd(JD, compute_uv=False).min() < 1e-9:
                raise UnreachableContactError(
                    f"the contact {model.contacts[0].name} cannot be reached by moving "
                    f"{model.dependent}: their Jacobian is singular at q = {np.round(q, 4)} "
                    f"(residual h = {h})")
            step = np.linalg.lstsq(JD, h, rcond=None)[0]
            # damped step: at most 0.5 rad/m per iteration
            sc = min(1.0, 0.5 / max(1e-12, np.abs(step).max()))
            q[dep_q] -= sc * step
        st = model.state(q, np.zeros(n), dynamics=False)
        h, _, _ = model.holonomic_terms(st)
        if not np.abs(h).max() < 1e3 * tol:
            raise UnreachableContactError(
                f"the contact {model.contacts[0].name} is not reachable from the given "
                f"independent coordinates by moving {model.dependent}: after {max_iter} Newton "
                f"steps the residual is h = {h} m. Move the surface within the arm's reach or "
                "change the initial configuration.")
    zd = np.zeros(model.p - model.k) if zeta_dot is None else np.asarray(zeta_dot, float)
    if not np.any(zd):
        # H L 0 = 0: the null-space terms (and their LAPACK calls) are not needed; a singular
        # partition at q0 then shows at the first controller update
        return q, np.zeros(n)
    t = model.evaluate(q, np.zeros(n))
    v = t.H @ (t.L @ zd)
    return q, v
