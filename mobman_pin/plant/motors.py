"""DC-motor bank: one armature-controlled DC motor per actuated joint.

Each motor i drives one joint through a gear of ratio g_ri. With B the n × m selection matrix
(column i is the unit vector of the joint that motor i drives),

    ω = G_r Bᵀ q̇                       motor shaft speeds [rad/s]
    τ = G_r K_N I                      joint torques (or forces) [N·m or N]
    L_a İ = v − R_a I − K_e ω          armature circuits (paper (3.1))

where all the motor matrices are diagonal and are stored as vectors of shape (m,).

The electrical state is stiff: its open-loop pole is R_a / L_a = 2.5 / 0.005 = 500 s⁻¹ for the
paper's motors, and the paper's current loop (voltage feedback −K_d e_I with K_d = 10 V/A) moves
it to (R_a + K_d) / L_a = 2500 s⁻¹. An explicit integrator would need steps well below 0.4 ms;
:meth:`MotorParameters.step_current` instead integrates the circuit exactly over a step in which
the voltage and the motor speed are held constant (zero-order hold), so it is stable for any step.
With a current loop sampled every h seconds, the discrete closed-loop pole is still at the edge of
instability when h (R_a + K_d) / L_a is not small; sample the current loop at 0.1 ms (product
0.25) or faster. The simulator (mobman_pin.sim.loop) treats the current loop as continuous and
takes each electrical substep's voltage from a backward-Euler step with the current law inside,
then advances the current exactly with that voltage held (:meth:`MotorParameters.step_exact`,
which also gives ∫I and ∫I² over the substep: the energy ledger and the exact mean current).

The functions here are vectorized over the motors and do no per-motor Python work: they run in
the simulation's inner loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobman_pin.exceptions import MotorParameterError

__all__ = ["PAPER_MOTOR", "ExactStep", "MotorBank", "MotorParameters", "SaturatedVoltage"]

#: The paper's motor (Section 6), the same for every joint. The paper writes both
#: K_N = diag[0.01] and K_N = 0.1; we use 0.01 N·m/A, the motor list of Section 6 (see notes,
#: error 18): with G_r K_N = 1 the force motor settles at the notes' -2.65 A and -6.6 V.
PAPER_MOTOR: dict[str, float] = {
    "L_a": 0.005,  # [H]
    "R_a": 2.5,  # [Ω]
    "K_e": 0.02,  # [V·s/rad]
    "K_N": 0.01,  # [N·m/A]
    "G_r": 100.0,  # [-]
}

_FIELDS = ("L_a", "R_a", "K_e", "K_N", "G_r")
_SCALED_BY_FACTOR = ("L_a", "R_a", "K_e", "K_N")

FloatArray = NDArray[np.float64]


class SaturatedVoltage(NamedTuple):
    """Voltages after the supply limit."""

    v: FloatArray
    """Applied voltages [V], shape (m,)."""
    saturated: NDArray[np.bool_]
    """True where the command exceeded ±v_max, shape (m,)."""


def _vector(name: str, value: ArrayLike, m: int | None) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise MotorParameterError(name, f"expected numbers, got {value!r}") from e
    if arr.ndim != 1:
        raise MotorParameterError(name, f"expected a vector of shape (m,), got shape {arr.shape}")
    if m is not None and arr.shape != (m,):
        raise MotorParameterError(
            name, f"expected shape ({m},) like the other parameters, got shape {arr.shape}"
        )
    if arr.size == 0:
        raise MotorParameterError(name, "a motor bank needs at least one motor")
    if not np.all(np.isfinite(arr)) or not np.all(arr > 0.0):
        raise MotorParameterError(name, f"every value must be finite and > 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _broadcast(name: str, value: ArrayLike, m: int) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(m, float(arr))
    if arr.shape != (m,):
        raise MotorParameterError(
            name, f"expected one number or a list of {m} numbers (one per motor), got {value!r}"
        )
    return arr


@dataclass(frozen=True, eq=False)
class MotorParameters:
    """Parameters of m DC motors, each stored as a read-only vector of shape (m,).

    The paper's values (:meth:`paper`) are L_a = 0.005 H, R_a = 2.5 Ω, K_e = 0.02 V·s/rad,
    K_N = 0.01 N·m/A and G_r = 100. The paper prints both K_N = diag[0.01] and K_N = 0.1; we use
    0.01, with which the notes' reference run (force motor at -2.65 A, -6.6 V) agrees.

    Attributes:
        L_a: Armature inductances [H].
        R_a: Armature resistances [Ω].
        K_e: Back-EMF constants [V·s/rad], on the motor shaft.
        K_N: Torque constants [N·m/A], on the motor shaft.
        G_r: Gear ratios [-] (motor speed / joint speed = joint torque / motor torque).
        v_max: Supply limits [V] (|v| ≤ v_max), or None for no limit.
        J_m: Rotor inertias [kg·m²] on the motor shaft (≥ 0), or None for zero (the paper's
            motors: the paper models no rotor inertia). Each adds the reflected inertia
            J_m G_r² [kg·m², or kg for a prismatic joint] to its joint's diagonal of M(q)
            (Pinocchio's ``model.armature``; see :attr:`armature`).
    """

    L_a: FloatArray
    R_a: FloatArray
    K_e: FloatArray
    K_N: FloatArray
    G_r: FloatArray
    v_max: FloatArray | None = None
    J_m: FloatArray | None = None

    def __post_init__(self) -> None:
        m: int | None = None
        for name in _FIELDS:
            arr = _vector(name, getattr(self, name), m)
            m = arr.shape[0]
            object.__setattr__(self, name, arr)
        if self.v_max is not None:
            object.__setattr__(self, "v_max", _vector("v_max", self.v_max, m))
        if self.J_m is not None:
            jm = np.array(self.J_m, dtype=float).reshape(-1)
            if jm.shape != (m,) or not np.all(np.isfinite(jm)) or np.any(jm < 0.0):
                raise MotorParameterError(
                    "J_m", f"expected {m} finite rotor inertias >= 0 kg m^2 (one per motor), "
                           f"got {np.asarray(self.J_m).tolist()}")
            jm.setflags(write=False)
            object.__setattr__(self, "J_m", jm)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_values(
        cls,
        m: int,
        *,
        L_a: ArrayLike,
        R_a: ArrayLike,
        K_e: ArrayLike,
        K_N: ArrayLike,
        G_r: ArrayLike,
        v_max: ArrayLike | None = None,
        J_m: ArrayLike | None = None,
    ) -> MotorParameters:
        """Builds m motors from values that are each one number (for all) or a list of m.

        Args:
            m: Number of motors.
            L_a: Inductance(s) [H].
            R_a: Resistance(s) [Ω].
            K_e: Back-EMF constant(s) [V·s/rad].
            K_N: Torque constant(s) [N·m/A].
            G_r: Gear ratio(s) [-].
            v_max: Supply limit(s) [V], or None for no limit.
            J_m: Rotor inertia(s) [kg·m²] on the motor shaft (≥ 0), or None for zero.

        Returns:
            The motor parameters.

        Raises:
            MotorParameterError: If m < 1, a list has the wrong length, or a value is not > 0.
        """
        if not isinstance(m, (int, np.integer)) or isinstance(m, bool) or m < 1:
            raise MotorParameterError("m", f"the number of motors must be an int >= 1, got {m!r}")
        values = {"L_a": L_a, "R_a": R_a, "K_e": K_e, "K_N": K_N, "G_r": G_r}
        vecs = {k: _broadcast(k, v, int(m)) for k, v in values.items()}
        vm = None if v_max is None else _broadcast("v_max", v_max, int(m))
        jm = None if J_m is None else _broadcast("J_m", J_m, int(m))
        return cls(v_max=vm, J_m=jm, **vecs)

    @classmethod
    def paper(cls, m: int, v_max: ArrayLike | None = None) -> MotorParameters:
        """The paper's motor (Section 6) repeated m times; see :data:`PAPER_MOTOR`.

        Args:
            m: Number of motors.
            v_max: Optional supply limit(s) [V].

        Returns:
            The motor parameters.
        """
        return cls.from_values(m, v_max=v_max, **PAPER_MOTOR)

    def scaled(
        self,
        factor: ArrayLike | None = None,
        *,
        L_a: ArrayLike | None = None,
        R_a: ArrayLike | None = None,
        K_e: ArrayLike | None = None,
        K_N: ArrayLike | None = None,
        G_r: ArrayLike | None = None,
    ) -> MotorParameters:
        """A copy with parameters multiplied by factors.

        ``factor`` multiplies L_a, R_a, K_e and K_N (not the gear ratio, not v_max); a per-field
        factor replaces it for that field. The paper's controller uses nominal motors at 0.8×
        the true ones: ``true.scaled(0.8)``.

        Args:
            factor: Common factor [-] (one number or one per motor), or None.
            L_a: Factor for L_a [-], overriding ``factor``.
            R_a: Factor for R_a [-], overriding ``factor``.
            K_e: Factor for K_e [-], overriding ``factor``.
            K_N: Factor for K_N [-], overriding ``factor``.
            G_r: Factor for G_r [-] (``factor`` does not touch G_r).

        Returns:
            The scaled motor parameters.

        Raises:
            MotorParameterError: If a factor has the wrong shape or is not > 0.
        """
        per_field = {"L_a": L_a, "R_a": R_a, "K_e": K_e, "K_N": K_N, "G_r": G_r}
        new = {}
        for name in _FIELDS:
            f = per_field[name]
            if f is None and name in _SCALED_BY_FACTOR:
                f = factor
            if f is None:
                continue
            fv = _broadcast(f"scale of {name}", f, self.n_motors)
            if not np.all(np.isfinite(fv)) or not np.all(fv > 0.0):
                raise MotorParameterError(
                    f"scale of {name}", f"factors must be finite and > 0, got {fv.tolist()}"
                )
            new[name] = getattr(self, name) * fv
        return dataclasses.replace(self, **new)

    def with_v_max(self, v_max: ArrayLike | None) -> MotorParameters:
        """A copy with another supply limit.

        Args:
            v_max: Supply limit(s) [V] (one number or one per motor), or None for no limit.

        Returns:
            The motor parameters with the new limit.
        """
        vm = None if v_max is None else _broadcast("v_max", v_max, self.n_motors)
        return dataclasses.replace(self, v_max=vm)

    # ------------------------------------------------------------------ properties

    @property
    def n_motors(self) -> int:
        """Number of motors m."""
        return int(self.L_a.shape[0])

    @property
    def armature(self) -> FloatArray:
        """Reflected rotor inertia J_m G_r² of each motor at its joint, shape (m,).

        In [kg·m²], or [kg] for a prismatic joint; zeros without J_m.
        """
        if self.J_m is None:
            return np.zeros(self.n_motors)
        return self.J_m * self.G_r**2

    def electrical_pole(self, K_d: ArrayLike = 0.0) -> FloatArray:
        """Pole of each armature circuit, (R_a + K_d) / L_a [1/s].

        Args:
            K_d: Proportional current-feedback gain [V/A] of a current loop (0 for open loop).

        Returns:
            Poles [1/s], shape (m,): 500 s⁻¹ open loop and 2500 s⁻¹ with K_d = 10 for the
            paper's motors.
        """
        return (self.R_a + np.asarray(K_d, dtype=float)) / self.L_a

    def as_dict(self) -> dict[str, list[float] | None]:
        """The parameters as plain lists (for JSON summaries)."""
        out: dict[str, list[float] | None] = {k: getattr(self, k).tolist() for k in _FIELDS}
        out["v_max"] = None if self.v_max is None else self.v_max.tolist()
        if self.J_m is not None:
            out["J_m"] = self.J_m.tolist()
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MotorParameters):
            return NotImplemented
        if (self.v_max is None) != (other.v_max is None):
            return False
        names = _FIELDS + (("v_max",) if self.v_max is not None else ())
        if not np.array_equal(self.armature, other.armature):
            return False
        return all(np.array_equal(getattr(self, k), getattr(other, k)) for k in names)

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------ equations

    def current_derivative(self, I: ArrayLike, v: ArrayLike, omega: ArrayLike) -> FloatArray:
        """İ = (v − R_a I − K_e ω) / L_a.

        Args:
            I: Armature currents [A], shape (m,).
            v: Applied voltages [V], shape (m,).
            omega: Motor shaft speeds [rad/s], shape (m,).

        Returns:
            Current derivatives [A/s], shape (m,).
        """
        return (np.asarray(v) - self.R_a * np.asarray(I) - self.K_e * np.asarray(omega)) / self.L_a

    def torque(self, I: ArrayLike) -> FloatArray:
        """Joint torques τ = G_r K_N I.

        Args:
            I: Armature currents [A], shape (m,).

        Returns:
            Torques at the joints [N·m, or N for a prismatic joint], shape (m,).
        """
        return self.G_r * self.K_N * np.asarray(I)

    def current_for_torque(self, tau: ArrayLike) -> FloatArray:
        """Currents that give joint torques τ: I = (G_r K_N)⁻¹ τ (notes, error 12).

        Args:
            tau: Joint torques [N·m or N], shape (m,).

        Returns:
            Currents [A], shape (m,).
        """
        return np.asarray(tau) / (self.G_r * self.K_N)

    def saturate(self, v: ArrayLike) -> SaturatedVoltage:
        """Clips voltages to ±v_max.

        Args:
            v: Commanded voltages [V], shape (m,).

        Returns:
            The applied voltages [V] and a mask of the motors that saturated (all False when
            v_max is None).
        """
        v = np.asarray(v, dtype=float)
        if self.v_max is None:
            return SaturatedVoltage(v, np.zeros(v.shape, dtype=bool))
        mask = np.abs(v) > self.v_max
        return SaturatedVoltage(np.clip(v, -self.v_max, self.v_max), mask)

    def step_current(
        self, I: ArrayLike, v: ArrayLike, omega: ArrayLike, h: float
    ) -> FloatArray:
        """Exact current after a step h with v and ω held constant (zero-order hold).

        I(t + h) = I∞ + (I(t) − I∞) exp(−R_a h / L_a), with I∞ = (v − K_e ω) / R_a.

        Exact for the circuit alone; coupled with the mechanics it is a splitting whose error
        comes only from holding ω over the step. Stable for every h ≥ 0.

        Args:
            I: Currents at the start of the step [A], shape (m,).
            v: Voltages held over the step [V], shape (m,).
            omega: Motor speeds held over the step [rad/s], shape (m,).
            h: Step [s], ≥ 0.

        Returns:
            Currents at the end of the step [A], shape (m,).
        """
        I_inf = (np.asarray(v) - self.K_e * np.asarray(omega)) / self.R_a
        ah = (h / self.L_a) * self.R_a
        # I e^{-ah} + I∞ (1 − e^{-ah}), with expm1 for accuracy when ah is small
        return np.asarray(I) * np.exp(-ah) - I_inf * np.expm1(-ah)

    def exact_coefficients(self, h: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The coefficients of :meth:`step_exact` for a step h [s], which depend only on h.

        Returns:
            (exp(−a), expm1(−a), τ [s], expm1(−2a)), each (m,), with τ = L_a / R_a and
            a = h / τ.
        """
        tau = self.L_a / self.R_a
        ah = (h / self.L_a) * self.R_a
        return np.exp(-ah), np.expm1(-ah), tau, np.expm1(-2.0 * ah)

    def step_exact(
        self, I: ArrayLike, v: ArrayLike, omega: ArrayLike, h: float,
        coefficients: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None,
    ) -> ExactStep:
        """The exact step of :meth:`step_current` with its integrals over the step.

        With v and ω held, I(s) = I∞ + D exp(−s/τ) on [0, h], D = I(0) − I∞, τ = L_a / R_a,
        a = h / τ:

            ∫I ds  = I∞ h − D τ expm1(−a)
            ∫I² ds = I∞² h − 2 I∞ D τ expm1(−a) − D² (τ / 2) expm1(−2a)

        so that v ∫I − R_a ∫I² − K_e ω ∫I = ½ L_a (I(h)² − I(0)²) holds exactly (the armature's
        energy balance over the step; to round-off in floating point).

        Args:
            I: Currents at the start of the step [A], shape (m,).
            v: Voltages held over the step [V], shape (m,).
            omega: Motor speeds held over the step [rad/s], shape (m,).
            h: Step [s], ≥ 0.
            coefficients: :meth:`exact_coefficients` of h (computed when None).

        Returns:
            The :class:`ExactStep`: the end currents [A], ∫I [A·s] and ∫I² [A²·s].
        """
        decay, em1, tau, em2 = (self.exact_coefficients(h) if coefficients is None
                                else coefficients)
        I0 = np.asarray(I, dtype=float)
        I_inf = (np.asarray(v, dtype=float) - self.K_e * np.asarray(omega, dtype=float)) / self.R_a
        D = I0 - I_inf
        I1 = I0 * decay - I_inf * em1
        int_I = I_inf * h - D * tau * em1
        int_I2 = I_inf * I_inf * h - 2.0 * I_inf * D * tau * em1 - D * D * (0.5 * tau) * em2
        return ExactStep(I1, int_I, int_I2)


class ExactStep(NamedTuple):
    """An exact armature step with held voltage and back-EMF (:meth:`MotorParameters.step_exact`)."""

    I: FloatArray
    """Currents at the end of the step [A], shape (m,)."""
    int_I: FloatArray
    """∫I ds over the step [A·s], shape (m,)."""
    int_I2: FloatArray
    """∫I² ds over the step [A²·s], shape (m,)."""


@dataclass(frozen=True, eq=False)
class MotorBank:
    """Motors attached to joints: parameters plus the velocity index of each driven joint.

    B (n × m) has B[actuated_v_indices[i], i] = 1 and zeros elsewhere, so Bᵀ q̇ picks the driven
    joint speeds and B τ spreads motor torques into generalized forces.

    Attributes:
        parameters: The m motors' parameters.
        actuated_v_indices: Velocity index (into q̇) of the joint each motor drives, shape (m,),
            distinct.
        nv: Number of generalized velocities n.
    """

    parameters: MotorParameters
    actuated_v_indices: NDArray[np.intp]
    nv: int

    def __post_init__(self) -> None:
        idx = np.array(self.actuated_v_indices)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise MotorParameterError(
                "actuated_v_indices",
                f"expected a 1-D array of ints, got {self.actuated_v_indices!r}",
            )
        idx = idx.astype(np.intp)
        if idx.shape != (self.parameters.n_motors,):
            raise MotorParameterError(
                "actuated_v_indices",
                f"{idx.shape[0]} joints for {self.parameters.n_motors} motors",
            )
        if np.any(idx < 0) or np.any(idx >= self.nv) or len(set(idx.tolist())) != idx.shape[0]:
            raise MotorParameterError(
                "actuated_v_indices",
                f"indices must be distinct and in [0, {self.nv}), got {idx.tolist()}",
            )
        idx.setflags(write=False)
        object.__setattr__(self, "actuated_v_indices", idx)
        B = np.zeros((self.nv, idx.shape[0]))
        B[idx, np.arange(idx.shape[0])] = 1.0
        B.setflags(write=False)
        object.__setattr__(self, "_B", B)

    @property
    def n_motors(self) -> int:
        """Number of motors m."""
        return self.parameters.n_motors

    @property
    def B(self) -> FloatArray:
        """Selection matrix B, shape (nv, m), read-only."""
        return self._B  # type: ignore[attr-defined]

    def motor_speed(self, qdot: ArrayLike) -> FloatArray:
        """Motor shaft speeds ω = G_r Bᵀ q̇.

        Args:
            qdot: Generalized velocities [m/s or rad/s], shape (nv,).

        Returns:
            Motor speeds [rad/s], shape (m,).
        """
        return self.parameters.G_r * np.asarray(qdot)[self.actuated_v_indices]

    def generalized_force(self, I: ArrayLike) -> FloatArray:
        """Generalized motor forces B τ = B G_r K_N I.

        Args:
            I: Currents [A], shape (m,).

        Returns:
            Generalized forces [N or N·m], shape (nv,).
        """
        out = np.zeros(self.nv)
        out[self.actuated_v_indices] = self.parameters.torque(I)
        return out

    def step_current(
        self, I: ArrayLike, v: ArrayLike, qdot: ArrayLike, h: float
    ) -> FloatArray:
        """Exact current step (see :meth:`MotorParameters.step_current`) from joint speeds.

        Args:
            I: Currents [A], shape (m,).
            v: Applied (already saturated) voltages held over the step [V], shape (m,).
            qdot: Generalized velocities held over the step, shape (nv,).
            h: Step [s].

        Returns:
            Currents at the end of the step [A], shape (m,).
        """
        return self.parameters.step_current(I, v, self.motor_speed(qdot), h)
