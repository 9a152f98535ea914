"""A residual policy on the shipped controller, and its search by CMA-ES.

The policy of ``examples/residual_cma.py``: on :class:`~mobman_pin.gym.env.ForceMotionEnv` with
``action="residual"`` (the scenario's own controller computes its command; the action is added
to its current reference), a linear map of observation features,

    a = clip(W phi(obs), -limit, limit),
    phi = [e_zeta / s_zeta, e_zeta_dot / s_zeta_dot, e_lambda / s_lambda, 1]   (d features),

with W (m, d) [A]: the correction of each motor's current reference [A] per unit feature. The
features are the observation's measured errors (``e_zeta`` [m, rad], ``e_zeta_dot``
[m/s, rad/s], ``e_lambda`` [N]) over their scales (:data:`FEATURE_SCALES`; the force's is the
observation layout's force scale) and a constant. W = 0 is the shipped controller exactly.

:func:`search` finds W by CMA-ES (the ``cma`` package, the ``gym`` extra): each candidate is
one episode from the same seeded reset, scored by its return (the environment's reward); the
search minimizes minus the return. The result holds the baseline's return (W = 0), the best
candidate's and the progress per generation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobman_pin.gym.env import ForceMotionEnv, ObservationLayout

__all__ = ["FEATURE_SCALES", "LinearResidualPolicy", "Rollout", "SearchResult", "rollout",
           "search"]

#: The features' scales: e_zeta [m, rad], e_zeta_dot [m/s, rad/s]; e_lambda's is the
#: layout's force scale [N].
FEATURE_SCALES = {"e_zeta": 1.0, "e_zeta_dot": 1.0}


class LinearResidualPolicy:
    """a = clip(W phi(obs), -limit, limit): a linear residual on the current references.

    Args:
        layout: The environment's :class:`~mobman_pin.gym.env.ObservationLayout` (its
            observations must not be normalized).
        limit: The action bound per motor (m,) [A] (the environment's ``action_limit``).
        weights: W (m, d) [A], or a flat vector of m d values (row-major); None: zeros.

    Attributes:
        W: the weights (m, d) [A].
    """

    def __init__(self, layout: ObservationLayout, limit: np.ndarray,
                 weights: np.ndarray | None = None) -> None:
        self.layout = layout
        self.limit = np.asarray(limit, dtype=float)
        idx: list[int] = []
        scale: list[float] = []
        for name in ("e_zeta", "e_zeta_dot", "e_lambda"):
            a, b = layout.slices[name]
            idx.extend(range(a, b))
            scale.extend([FEATURE_SCALES.get(name, float(layout.scale[a]) if b > a else 1.0)]
                         * (b - a))
        self._idx = np.asarray(idx, dtype=np.intp)
        self._inv = 1.0 / np.asarray(scale, dtype=float)
        m = len(layout.motor_names)
        self.shape = (m, len(idx) + 1)
        self.W = np.zeros(self.shape)
        if weights is not None:
            self.set_weights(weights)

    @property
    def n_params(self) -> int:
        """The number of weights m d."""
        return self.shape[0] * self.shape[1]

    def set_weights(self, weights: np.ndarray) -> None:
        """Set W from an (m, d) array or a flat vector of m d values [A]."""
        w = np.asarray(weights, dtype=float)
        if w.size != self.n_params:
            raise ValueError(f"the policy has {self.n_params} weights {self.shape}, got "
                             f"{w.size}")
        self.W = w.reshape(self.shape).copy()

    def features(self, obs: np.ndarray) -> np.ndarray:
        """phi(obs) (d,): the scaled errors and a constant 1."""
        return np.append(obs[self._idx] * self._inv, 1.0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The action (m,) [A] for an observation."""
        return np.clip(self.W @ self.features(obs), -self.limit, self.limit)


@dataclass
class Rollout:
    """One episode of a policy.

    Attributes:
        ret: the return (sum of the rewards).
        steps: the steps taken.
        terms: the return's tracking, force and effort parts.
        terminated: a fault or contact loss ended it.
        t: (steps,) the time after each step [s] (with ``record``).
        tracking_error: (steps,) ||e_zeta|| measured after each step [m, rad] (``record``).
        force_error: (steps,) |e_lambda| measured after each step [N] (``record``).
        wall_s: the wall time [s].
    """

    ret: float
    steps: int
    terms: dict[str, float]
    terminated: bool
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tracking_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_s: float = 0.0


def rollout(env: ForceMotionEnv, policy: Callable[[np.ndarray], np.ndarray], *,
            seed: int = 0, max_steps: int | None = None, record: bool = False) -> Rollout:
    """Run one episode (or its first ``max_steps`` steps) of ``policy`` from ``reset(seed)``.

    Args:
        env: The environment (unwrapped or wrapped).
        policy: observation -> action.
        seed: The reset's seed.
        max_steps: Stop after this many steps (None: the whole episode).
        record: Keep the time, the tracking and the force error of every step.
    """
    lay = env.unwrapped.layout  # type: ignore[attr-defined]
    ez, efo = lay.slices["e_zeta"], lay.slices["e_lambda"]
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    ret, steps, terminated = 0.0, 0, False
    terms = {"tracking": 0.0, "force": 0.0, "effort": 0.0}
    ts: list[float] = []
    te: list[float] = []
    fe: list[float] = []
    while max_steps is None or steps < max_steps:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        ret += float(r)
        steps += 1
        for k in terms:
            terms[k] += info[k]
        if record:
            ts.append(info["t"])
            te.append(float(np.linalg.norm(obs[ez[0]:ez[1]])))
            fe.append(float(np.linalg.norm(obs[efo[0]:efo[1]])))
        if terminated or truncated:
            break
    return Rollout(ret, steps, terms, bool(terminated), np.array(ts), np.array(te),
                   np.array(fe), time.perf_counter() - t0)


@dataclass
class SearchResult:
    """What :func:`search` found.

    Attributes:
        baseline: the return of W = 0 (the scenario's controller alone).
        best: the best candidate's return.
        weights: the best W (m, d) [A].
        history: per generation {"generation", "best", "mean", "evaluations"} (returns).
        evaluations: the episodes run.
        wall_s: the wall time [s].
        options: the search's settings.
    """

    baseline: float
    best: float
    weights: np.ndarray
    history: list[dict[str, float]]
    evaluations: int
    wall_s: float
    options: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """As JSON-ready values."""
        return {"baseline_return": self.baseline, "best_return": self.best,
                "improvement": self.best - self.baseline,
                "weights_A": self.weights.tolist(), "history": self.history,
                "evaluations": self.evaluations, "wall_s": self.wall_s,
                "options": self.options}


def search(env: ForceMotionEnv, *, generations: int = 10, popsize: int = 8,
           sigma0: float = 0.1, seed: int = 0, max_steps: int | None = None,
           log: Callable[[str], None] | None = None) -> SearchResult:
    """Search the residual policy's weights W by CMA-ES (``cma``), from W = 0.

    Args:
        env: A ``ForceMotionEnv`` with ``action="residual"`` and observations not normalized.
        generations: CMA-ES iterations.
        popsize: Candidates per generation.
        sigma0: The initial step size [A per unit feature].
        seed: Seeds CMA-ES and every episode's reset.
        max_steps: Steps per episode (None: whole episodes).
        log: Called with a line per generation (e.g. ``print``), or None.

    Returns:
        The :class:`SearchResult`.

    Raises:
        ValueError: an environment of another action kind, or normalized.
    """
    from mobman_pin.extras import require

    require("gym", "cma", what="mobman_pin.gym.residual.search")
    import cma

    base = env.unwrapped
    if getattr(base, "action_kind", None) != "residual" or getattr(base, "normalize", True):
        raise ValueError("search needs ForceMotionEnv(action='residual', normalize=False)")
    policy = LinearResidualPolicy(base.layout, base.action_limit)  # type: ignore[attr-defined]
    t0 = time.perf_counter()

    def score(theta: np.ndarray) -> float:
        policy.set_weights(theta)
        r = rollout(env, policy, seed=seed, max_steps=max_steps).ret
        return -r if math.isfinite(r) else 1e300

    baseline = -score(np.zeros(policy.n_params))
    es = cma.CMAEvolutionStrategy(np.zeros(policy.n_params), sigma0,
                                  {"popsize": popsize, "seed": seed + 1, "maxiter": generations,
                                   "verbose": -9})
    best, best_theta = baseline, np.zeros(policy.n_params)
    history: list[dict[str, float]] = []
    evaluations = 1
    for g in range(generations):
        xs = es.ask()
        fs = [score(np.asarray(x)) for x in xs]
        evaluations += len(xs)
        es.tell(xs, fs)
        i = int(np.argmin(fs))
        if -fs[i] > best:
            best, best_theta = -fs[i], np.asarray(xs[i], dtype=float).copy()
        history.append({"generation": g + 1, "best": float(-min(fs)),
                        "mean": float(-np.mean(fs)), "evaluations": evaluations})
        if log is not None:
            log(f"generation {g + 1}/{generations}: best {-min(fs):.6g}, mean "
                f"{-np.mean(fs):.6g} (baseline {baseline:.6g}, best so far {best:.6g})")
    return SearchResult(baseline, best, best_theta.reshape(policy.shape), history, evaluations,
                        time.perf_counter() - t0,
                        {"generations": generations, "popsize": popsize, "sigma0": sigma0,
                         "seed": seed, "max_steps": max_steps, "n_params": policy.n_params})
