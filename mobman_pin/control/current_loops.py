"""The drives' inner current loops: the law v(I) between two controller updates.

A controller sees what a real one would: the time, a :class:`Measurement` (q, v, motor currents
and the measured contact force), the desired signals (:class:`Reference`) and the *nominal*
model (:class:`NominalModel`), never the plant's true parameters. Every update of its (slower)
motion/force loop it returns a :class:`CurrentLoop`: the law by which the drives set the motor
voltages from the motor currents until the next update. The simulator treats that inner loop as
continuous (analog, or digital at tens of kHz) and integrates the armatures implicitly with the
loop inside (see :mod:`mobman_pin.sim.loop`).

Three loops ship; a controller may bring its own by subclassing :class:`CurrentLoop`:

* :class:`VoltageOutput`: the voltages themselves, v(I) = v_ff (no current feedback);
* :class:`PICurrentLoop`: feed-forward plus PI current feedback,
  v(I) = v_ff - K_p e - K_i z, z' = e, e = I - I_ref;
* :class:`RobustCurrentLoop`: the paper's robust law (5.11)-(5.12),
  v(I) = v_ff - K_d e - sum_i mu_i^2 e / (||e|| mu_i + delta).

A loop has two verbs: :meth:`CurrentLoop.voltage` (the law at currents I) and
:meth:`CurrentLoop.implicit_step` (one backward-Euler step of the armatures
L_a I' = v(I) - R_a I - K_e omega with the law inside).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from mobman_pin.exceptions import ControllerError, CurrentLoopError
from mobman_pin.plant.motors import MotorParameters

__all__ = ["CurrentLoop", "PICurrentLoop", "RobustCurrentLoop", "VoltageOutput",
           "loop_parameters", "shipped_loop", "solve_robust_error"]


class CurrentLoop(ABC):
    """The drives' law v(I) between two updates of the motion/force loop.

    Subclasses implement :meth:`voltage` and :meth:`implicit_step`; a loop with internal state
    (an integrator) advances it in :meth:`implicit_step`, which the simulator calls once per
    electrical substep, in order. ``diagnostics`` holds named values the simulator logs (as
    ``diag_<name>``); ``I_ref`` the current set-point [A] or None.
    """

    I_ref: np.ndarray | None = None

    def __init__(self) -> None:
        self.diagnostics: dict = {}

    @abstractmethod
    def voltage(self, I: np.ndarray) -> np.ndarray:
        """The law's voltages (m,) [V] at motor currents I (m,) [A], before any supply limit."""

    @abstractmethod
    def implicit_step(self, I: np.ndarray, emf: np.ndarray, motors: MotorParameters,
                      h: float) -> np.ndarray:
        """One backward-Euler step of the armatures with the law inside.

        Solves L_a (I+ - I) / h = v(I+) - R_a I+ - emf for the new currents I+ [A].

        Args:
            I: currents at the start of the step (m,) [A].
            emf: back-EMF K_e omega held over the step (m,) [V].
            motors: the true motor parameters (the drives act on the real circuit).
            h: step [s].
        """

    def with_diagnostics(self, **values) -> CurrentLoop:
        """Attach named values to log (arrays or floats); returns the loop itself."""
        self.diagnostics.update(values)
        return self


class VoltageOutput(CurrentLoop):
    """Voltage control: the drives apply v_ff (m,) [V] whatever the currents."""

    def __init__(self, v_ff: np.ndarray):
        super().__init__()
        self.v_ff = np.asarray(v_ff, dtype=float)

    def voltage(self, I: np.ndarray) -> np.ndarray:
        """v_ff [V]."""
        return self.v_ff

    def implicit_step(self, I, emf, motors, h):
        """Closed form: I+ = (v_ff - emf + L_a I / h) / (L_a / h + R_a) [A]."""
        La_h = motors.L_a / h
        return (self.v_ff - emf + La_h * I) / (La_h + motors.R_a)


class PICurrentLoop(CurrentLoop):
    """Feed-forward plus PI current feedback: v = v_ff - K_p e - K_i z, z' = e, e = I - I_ref.

    Args:
        v_ff: feed-forward voltages (m,) [V].
        I_ref: current set-points (m,) [A].
        K_p: proportional gains (m,) or scalar [V/A].
        K_i: integral gains (m,) or scalar [V/(A s)]; 0 for a P loop.
        z0: initial integral state (m,) [A s]; pass the previous loop's :attr:`z` to keep the
            integrator across updates of the motion/force loop.

    Anti-windup (conditional integration): where the voltage at the new integral would lie
    past the drive's supply (``motors.v_max``) and the integration step pushes it further out,
    the integral holds for that substep; it never changes a loop that does not saturate.
    """

    def __init__(self, v_ff, I_ref, K_p, K_i=0.0, z0=None):
        super().__init__()
        self.v_ff = np.asarray(v_ff, dtype=float)
        self.I_ref = np.asarray(I_ref, dtype=float)
        self.K_p = K_p
        self.K_i = K_i
        self.z = np.zeros(self.v_ff.shape) if z0 is None else np.array(z0, dtype=float)

    def voltage(self, I: np.ndarray) -> np.ndarray:
        """v(I) [V] with the current integral state."""
        return self.v_ff - self.K_p * (I - self.I_ref) - self.K_i * self.z

    def implicit_step(self, I, emf, motors, h):
        """Backward Euler with z+ = z + h e+; linear in e+, solved in closed form."""
        Ir = self.I_ref
        La_h = motors.L_a / h
        D = La_h + motors.R_a + self.K_p + self.K_i * h
        b = self.v_ff - self.K_i * self.z - motors.R_a * Ir - emf + La_h * (I - Ir)
        e = b / D
        if np.any(self.K_i):
            z = self.z + h * e
            if motors.v_max is not None:  # anti-windup: hold where it winds past the supply
                v = self.v_ff - self.K_p * e - self.K_i * z
                wind = (np.abs(v) > motors.v_max) & (self.K_i * e * v < 0.0)
                if wind.any():
                    z = np.where(wind, self.z, z)
            self.z = z
        return Ir + e


class RobustCurrentLoop(CurrentLoop):
    """The paper's robust current loop (5.11)-(5.12), with the notes' corrections.

    The law is

        v(I) = v_ff - K_d e - e sum_i mu_i^2 / (||e|| mu_i + delta),  e = I - I_ref.

    Args:
        v_ff: feed-forward voltages (m,) [V] (L_0 I_d' + R_0 I_d + K_e0 omega).
        I_ref: current set-points (m,) [A].
        K_d: current-loop gains (m,) or scalar [V/A].
        mu: robust bounds (r,) [V]; empty for none.
        delta: smoothing delta [A V] (> 0 when mu is given).

    Attributes:
        s_prev: ||e|| [A] of the last implicit step, the next one's starting guess (None before
            the first; the compiled engine writes back the one its loop reached).

    The implicit step has a unique solution (the robust term is the gradient of a convex
    function of e); it reduces to a scalar equation in ||e||, solved by
    :func:`solve_robust_error`.
    """

    def __init__(self, v_ff, I_ref, K_d, mu=(), delta: float = 1.0):
        super().__init__()
        self.v_ff = np.asarray(v_ff, dtype=float)
        self.I_ref = np.asarray(I_ref, dtype=float)
        self.K_d = K_d
        self.mu = np.asarray(mu, dtype=float).ravel()
        self.delta = float(delta)
        if self.mu.size and not self.delta > 0:
            raise ControllerError(f"the robust current loop needs delta > 0, got {self.delta}")
        self.s_prev: float | None = None

    def voltage(self, I: np.ndarray) -> np.ndarray:
        """v(I) [V]."""
        e = I - self.I_ref
        v = self.v_ff - self.K_d * e
        if self.mu.size:
            s = math.sqrt(float(e.dot(e)))
            v = v - e * float(np.sum(self.mu**2 / (s * self.mu + self.delta)))
        return v

    def implicit_step(self, I, emf, motors, h):
        """Backward Euler with the law inside: (D + phi(||e+||)) e+ = b, D = L_a/h + R_a + K_d."""
        Ir = self.I_ref
        La_h = motors.L_a / h
        D = La_h + motors.R_a + self.K_d
        b = self.v_ff - motors.R_a * Ir - emf + La_h * (I - Ir)
        if self.mu.size:
            e, self.s_prev = solve_robust_error(b, np.broadcast_to(D, b.shape), self.mu,
                                                self.delta, self.s_prev)
        else:
            e = b / D
        return Ir + e


def solve_robust_error(b: np.ndarray, D: np.ndarray, mu: np.ndarray, delta: float,
                       s_guess: float | None = None, *, max_iter: int = 200
                       ) -> tuple[np.ndarray, float]:
    """Solve (D + phi(||e||)) e = b, phi(s) = sum_i mu_i^2 / (s mu_i + delta), for e.

    e = b / (D + phi(s)) elementwise, so only s = ||e|| is unknown: the root of
    F(s) = ||b / (D + phi(s))|| - s on [0, ||b / D||] (phi >= 0 gives F(0) >= 0 >= F(||b/D||)).
    The solution e is unique (D e + phi(||e||) e is strongly monotone: the robust term is the
    gradient of the convex sum_i (mu_i s - delta log(1 + mu_i s / delta))), hence so is the
    root. A Newton iteration safeguarded by bisection keeps the bracket, so it converges for
    any per-motor D; ``s_guess`` (the previous root) only warm-starts it.

    Args:
        b: right-hand side (m,) [V].
        D: diagonal (m,) [V/A], > 0.
        mu: robust bounds (r,) [V], >= 0.
        delta: smoothing (> 0) [A V].
        s_guess: a starting point for s [A].
        max_iter: iteration limit.

    Returns:
        (e (m,) [A], s = ||e|| [A]).

    Raises:
        CurrentLoopError: the iteration did not converge (non-finite input, or the limit).
    """
    nb = math.sqrt(float(b.dot(b)))
    if nb == 0.0:
        return np.zeros_like(b), 0.0
    mus = [float(x) for x in mu]
    dl = float(delta)
    bD = b / D
    lo, hi = 0.0, math.sqrt(float(bD.dot(bD)))
    if not (math.isfinite(hi) and dl > 0):
        raise CurrentLoopError(f"the robust current solve got non-finite or invalid input "
                               f"(||b/D|| = {hi}, delta = {dl})")
    b2 = b * b

    def F(s: float) -> tuple[float, float, np.ndarray]:
        phi = 0.0
        dphi = 0.0
        for m in mus:
            d = s * m + dl
            phi += m * m / d
            dphi -= m * m * m / (d * d)
        den = D + phi
        g2 = float(np.sum(b2 / (den * den)))
        g = math.sqrt(g2)
        dg = -float(np.sum(b2 / (den * den * den))) * dphi / g if g > 0 else 0.0
        return g - s, dg - 1.0, den

    s = s_guess if (s_guess is not None and lo < s_guess < hi) else 0.5 * (lo + hi)
    for _ in range(max_iter):
        f, df, den = F(s)
        if f > 0:
            lo = s
        else:
            hi = s
        if abs(f) <= 1e-14 * s or hi - lo <= 4e-16 * hi:
            return b / den, s
        s_new = s - f / df if df != 0 else -1.0
        if not lo < s_new < hi:
            s_new = 0.5 * (lo + hi)  # Newton left the bracket: bisect
        s = s_new
    raise CurrentLoopError(f"the robust current solve did not converge in {max_iter} iterations "
                           f"(bracket [{lo:.6g}, {hi:.6g}] A, ||b|| = {nb:.6g} V)")


def _overrides(cls: type, base: type) -> bool:
    """Whether ``cls`` defines a method (a non-dunder callable or a property) over ``base``."""
    for klass in cls.__mro__:
        if klass is base:
            return False
        for name, val in vars(klass).items():
            if name.startswith("__") and name.endswith("__"):
                continue
            if callable(val) or isinstance(val, (property, classmethod, staticmethod)):
                return True
    return True  # pragma: no cover - base is in cls.__mro__


#: loop type -> the shipped class it behaves as, or None
_SHIPPED_LOOPS: dict[type, type | None] = {}


def shipped_loop(loop: object) -> type | None:
    """The shipped loop class that ``loop`` behaves as, or None for a loop of one's own.

    The shipped loops are :class:`VoltageOutput`, :class:`PICurrentLoop` and
    :class:`RobustCurrentLoop`. A subclass of a shipped loop that overrides none of its
    methods (it may rename it, set attributes or have its own ``__init__``) behaves as the
    shipped one: its voltage is the shipped law of its parameters (:func:`loop_parameters`),
    and the compiled engine runs it in C++.
    """
    cls = type(loop)
    try:
        return _SHIPPED_LOOPS[cls]
    except KeyError:
        pass
    found = None
    for klass in cls.__mro__:
        if klass in (VoltageOutput, PICurrentLoop, RobustCurrentLoop):
            found = None if _overrides(cls, klass) else klass
            break
    if len(_SHIPPED_LOOPS) < 1024:
        _SHIPPED_LOOPS[cls] = found
    return found


def loop_parameters(loop: CurrentLoop, kind: type) -> dict[str, Any]:
    """The parameters of a shipped loop's law, by name (as the loop holds them).

    Args:
        loop: The loop.
        kind: Its :func:`shipped_loop` class.

    Returns:
        VoltageOutput: v_ff; PICurrentLoop: v_ff, I_ref, K_p, K_i, z; RobustCurrentLoop: v_ff,
        I_ref, K_d, mu, delta.
    """
    d = loop.__dict__
    g = d.get
    if kind is VoltageOutput:
        return {"v_ff": g("v_ff")}
    if kind is PICurrentLoop:
        return {"v_ff": g("v_ff"), "I_ref": g("I_ref"), "K_p": g("K_p"), "K_i": g("K_i"),
                "z": g("z")}
    return {"v_ff": g("v_ff"), "I_ref": g("I_ref"), "K_d": g("K_d"), "mu": g("mu"),
            "delta": g("delta")}
