"""A surface that cannot pull, and friction at the sliding contact (the Python engine).

The ideal plant (:class:`mobman_pin.plant.plant.Plant`) holds the tool on the plane with a
bilateral constraint: its multiplier lambda_h [N] may become negative (the surface pulling).
This module adds, per :class:`ContactModel`:

Unilateral contact (``contact.unilateral = true``)
    While in contact the plant is the ideal one. When the step's lambda_h < 0 the contact
    constraint is dropped (a *separation* event): the tool then moves with the wheel
    constraints only (the KKT system without the contact row, Baumgarte on the wheels only),
    the force sensor reads 0, and the gap h(q) > 0 is logged. When the gap closes
    (h <= 0 with J v < 0) the contact is re-established by an *inelastic impact*: the velocity
    jumps to its M-orthogonal projection onto {A v = 0, J v = 0},

        v+ = v- + M^-1 Abar^T Lambda,   Abar v+ = 0,

    the same projection the ideal plant applies every step (KKTStep.project): the impulse
    Lambda [N s] removes the normal approach velocity J v- with the least kinetic energy
    change (a perfectly plastic impact, restitution 0). The penetration at the detection (at
    most |J v-| dt_sim) is removed by the analogous M-weighted position correction, dq with
    J dq = -h and A dq = 0 (Newton, to 1e-13 m): the step's configuration moves by dq. Each switch
    is an event in the run's ``info["contact_events"]`` (time, kind, gap, J v before and
    after, impulse).

Friction (``[contact.friction]``)
    Coulomb plus viscous friction at the contact point, against its sliding velocity
    v_t = (I - n n^T) J_c v (J_c the point's world-frame Jacobian):

        f = -mu |lambda_h| tanh(|v_t| / v_eps) v_t / |v_t| - b v_t   [N],

    acting as the generalized force J_c^T f that the controller does not model. The tanh
    regularization replaces the sign function within about v_eps [m/s] of sticking (a
    smoothed Coulomb law; there is no true stick phase). Because f is linear in lambda_h for a
    given v, the KKT system is solved exactly with it: with the frictionless solution x0 and
    the responses x_f (to the unit-lambda friction direction) and x_b (to the viscous force),
    lambda_h = (lambda_0 + lambda_b) / (1 - s lambda_f), s = sign(lambda_h), and
    x = x0 + x_b + s lambda_h x_f. The change of the accelerations with the motor currents
    (the simulator's step) is exact in the same way. The friction force and its power
    f . v_c [W] (<= 0: it dissipates) are logged.

Contact loss (either contact model)
    :func:`contact_loss_report` lists the intervals with lambda_h < 0 (bilateral: the surface
    would have pulled) or without contact (unilateral), from the logged signals; the runner
    puts it in summary.json (``contact_loss``) and warns. It works on both engines' logs.

The compiled engine implements the same model in C++ (src/mobman/contact.hpp,
``mobman::ContactStepper``, operation by operation; tests/test_compiled_contact.py and
tests/test_engines.py keep the two equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, model_validator

from mobman_pin.schema_base import ConfigModel, NonNegativeNumber, PositiveNumber, fail

if TYPE_CHECKING:  # imported on use: a scenario file's parser needs no Pinocchio
    from mobman_pin.model.projections import KKTStep

__all__ = ["ContactModel", "ContactStepper", "FrictionSpec", "RealStep", "contact_loss_report"]


class FrictionSpec(ConfigModel):
    """[contact.friction]: friction at the contact point."""

    mu: NonNegativeNumber = Field(0.0, description="Coulomb coefficient [-]")
    viscous: NonNegativeNumber = Field(0.0, description="viscous coefficient b [N s/m]")
    v_eps: PositiveNumber = Field(1e-3, description="tanh regularization velocity [m/s]")

    @model_validator(mode="before")
    @classmethod
    def _coulomb(cls, data: Any) -> Any:
        if isinstance(data, dict) and "v_eps" in data and not data.get("mu"):
            fail("regularizes the Coulomb friction, and there is none without mu > 0: give mu, "
                 "or drop the key", key="v_eps")
        return data


@dataclass(frozen=True)
class ContactModel:
    """How the tool touches the surface, beyond the ideal bilateral constraint.

    Attributes:
        unilateral: the surface cannot pull (separation and inelastic impacts).
        friction: friction at the contact point, or None.
    """

    unilateral: bool = False
    friction: FrictionSpec | None = None

    @property
    def ideal(self) -> bool:
        """True when this is the ideal frictionless bilateral contact."""
        f = self.friction
        return not self.unilateral and (f is None or (f.mu == 0 and f.viscous == 0))

    def describe(self) -> str:
        """What is not ideal, e.g. "unilateral contact, contact friction (mu = 0.3)"."""
        parts = []
        if self.unilateral:
            parts.append("unilateral contact (contact.unilateral)")
        f = self.friction
        if f is not None and (f.mu or f.viscous):
            parts.append(f"contact friction (mu = {f.mu:g}, viscous = {f.viscous:g} N s/m)")
        return ", ".join(parts)


class RealStep:
    """The plant at one instant with the contact model.

    It has the interface of :class:`mobman_pin.plant.plant.PlantStep`.

    Attributes:
        q, v, qdd, lambda_n, lambda_h, h, Av, Jv, contact_points: as PlantStep (lambda_h is 0
            while separated; h is then the gap [m] and Jv the normal velocity [m/s]).
        in_contact: whether the contact constraint is active.
        friction_force: the friction force at the contact point (3,) [N] (world frame).
        friction_power: f . v_c [W].
    """

    def __init__(self, kkt: KKTStep, n: int, k: int, B: np.ndarray, GrKN: np.ndarray,
                 in_contact: bool, h: np.ndarray, Jv: np.ndarray):
        self.kkt, self._n, self._k, self._B, self._GrKN = kkt, n, k, B, GrKN
        self.in_contact = in_contact
        self.q, self.v = kkt.q, kkt.v
        self.qdd, self.lambda_n = kkt.qdd, kkt.lambda_n
        self.lambda_h = kkt.lambda_h if in_contact else np.zeros(k)
        self.h, self.Av, self.Jv = h, kkt.Av, Jv
        self.contact_points = kkt.contact_points
        self.friction_force = np.zeros(3)
        self.friction_power = 0.0
        self._xf: np.ndarray | None = None  # the friction response (x_f) times s
        self._den = 1.0

    def project(self, v: np.ndarray) -> np.ndarray:
        """M-weighted projection of v onto the active constraints at q [m/s, rad/s]."""
        return self.kkt.project(v)

    def acceleration_change(self, dI: np.ndarray) -> np.ndarray:
        """Change of qdd [m/s^2, rad/s^2] when the currents change by dI (m,) [A].

        It is exact with friction: the friction force follows the change of lambda_h.
        """
        n = self._n
        rhs = np.zeros(self.kkt.size)
        rhs[:n] = self._B.dot(self._GrKN * dI)
        y = self.kkt.solve(rhs)
        if self._xf is None:
            return y[:n]
        dlam = y[-self._k] / self._den
        return y[:n] + dlam * self._xf[:n]


class ContactStepper:
    """The per-run contact state (in contact or not), its events, and the plant's steps.

    Args:
        plant: the :class:`~mobman_pin.plant.plant.Plant` (its ``contact`` is the model).
    """

    def __init__(self, plant):
        self.plant = plant
        self.cm: ContactModel = plant.contact
        model = plant.model
        if model.k != 1 or not hasattr(model.contacts[0], "normal"):
            raise ValueError("the contact model (unilateral contact, friction) needs exactly one "
                             "PlaneContact")
        self.contact = model.contacts[0]
        self.in_contact = True
        self.switched = False
        self.events: list[dict] = []
        #: the velocities just before and after the latest impact [m/s, rad/s]
        self.last_impact: tuple[np.ndarray, np.ndarray] | None = None

    # -- the two kinds of step -------------------------------------------------------------------

    def _disturbance(self, t: float):
        d = self.plant.disturbance
        return d(t) if d is not None else None

    def _contact_step(self, q, v, I, t, project: bool) -> RealStep:
        p = self.plant
        model = p.model
        kkt = model.kkt_step(q, v, p.torque_per_current * I, self._disturbance(t), p.baumgarte,
                             project=project)
        s = RealStep(kkt, model.n, model.k, model.B, p.torque_per_current, True, kkt.h, kkt.Jv)
        f = self.cm.friction
        if f is not None and (f.mu or f.viscous):
            self._friction(s, f)
        return s

    def _friction(self, s: RealStep, f: FrictionSpec) -> None:
        model = self.plant.model
        n = model.n
        c = self.contact
        st = model.state(s.q, s.v, dynamics=False)
        J6 = st.frame_jacobian(c.frame_id)
        Jc = J6[:3].copy()
        if np.any(c.point):
            rp = st.frame_placement(c.frame_id).rotation @ c.point
            Jc -= np.array([[0.0, -rp[2], rp[1]], [rp[2], 0.0, -rp[0]],
                            [-rp[1], rp[0], 0.0]]) @ J6[3:]
        nrm = c.normal
        vc = Jc @ s.v
        vt = vc - nrm * nrm.dot(vc)
        speed = math.sqrt(float(vt.dot(vt)))
        u = vt * (math.tanh(speed / f.v_eps) / speed) if speed > 0 else np.zeros(3)
        N = s.kkt.size
        rhs = np.zeros((N, 2))
        rhs[:n, 0] = Jc.T @ (-f.mu * u)
        rhs[:n, 1] = Jc.T @ (-f.viscous * vt)
        X = s.kkt.solve(rhs)
        lam0 = float(s.kkt.lambda_h[0])
        lam_b, lam_f = X[-1, 1], X[-1, 0]
        sign = 1.0
        den = 1.0 - lam_f
        lam = (lam0 + lam_b) / den
        if lam < 0:
            sign, den = -1.0, 1.0 + lam_f
            lam = (lam0 + lam_b) / den
        # lam (1 - sign lam_f) = lam0 + lam_b holds for the sign of lam only: with lam_f > 1
        # neither sign is consistent, and near den = 0 lam is indeterminate (Painleve's paradox:
        # the run stops as a divergence, data saved)
        if not den > 0.1 or (lam != 0.0 and math.copysign(1.0, lam) != sign):
            from mobman_pin.exceptions import ContactProblemError

            raise ContactProblemError(f.mu, min(den, 1.0 - lam_f))
        xf = sign * X[:, 0]
        s.qdd = s.kkt.qdd + X[:n, 1] + lam * xf[:n]
        s.lambda_n = s.kkt.lambda_n + X[n:-1, 1] + lam * xf[n:-1]
        s.lambda_h = np.array([lam])
        s._xf, s._den = xf, den
        s.friction_force = -f.mu * abs(lam) * u - f.viscous * vt
        s.friction_power = float(s.friction_force.dot(vc))

    def _free_step(self, q, v, I, t, project: bool) -> RealStep:
        """The wheels only: [[M, -A^T], [A, 0]] [qdd; lambda_n] = [B tau - nle - d; -Adot v - a A v]."""
        p = self.plant
        model = p.model
        kkt = model.kkt_step(q, v, p.torque_per_current * I, self._disturbance(t), p.baumgarte,
                             project=project, contact=False)
        return RealStep(kkt, model.n, model.k, model.B, p.torque_per_current, False, kkt.h,
                        kkt.Jv)

    # -- the simulator's verbs ------------------------------------------------------------------

    def step(self, q, v, I, t, project: bool = True) -> RealStep:
        """The plant at step k, the step that logs and may switch the contact state.

        Sets :attr:`switched` when it did: a multistep integrator restarts there.

        Args:
            q: configuration (n,) [m, rad].
            v: velocity (n,) [m/s, rad/s].
            I: motor currents (m,) [A].
            t: time [s] (for the disturbance).
            project: project v onto the active constraints first.
        """
        was = self.in_contact
        s = self._step(q, v, I, t, project)
        self.switched = self.in_contact != was or (bool(self.events) and
                                                     self.events[-1]["t"] == float(t))
        return s

    def _step(self, q, v, I, t, project: bool) -> RealStep:
        if not self.cm.unilateral:
            return self._contact_step(q, v, I, t, project)
        if not self.in_contact:
            s = self._free_step(q, v, I, t, project)
            if not (s.h[0] <= 0.0 and s.Jv[0] < 0.0):
                return s
            # the gap closed: inelastic impact (the contact step projects v onto Abar v = 0),
            # and the penetration (at most |J v| dt_sim) removed by the M-weighted position
            # correction dq with J dq = -h, A dq = 0 (the projection's position analogue)
            v_minus, Jv_minus, gap = s.v, float(s.Jv[0]), float(s.h[0])
            q = self._close_gap(q, v_minus, I, t)
            c = self._contact_step(q, v_minus, I, t, True)
            M = self.plant.model.state(q, np.zeros(q.size), dynamics="mass").M
            dv = c.v - v_minus
            self.in_contact = True
            self.last_impact = (v_minus, c.v)
            self.events.append({"t": float(t), "kind": "impact", "gap_m": gap,
                                "Jv_before_m_s": Jv_minus, "Jv_after_m_s": float(c.Jv[0]),
                                "dv_norm": float(np.linalg.norm(dv)),
                                "kinetic_energy_loss_J": float(0.5 * dv @ M @ dv)})
            if c.lambda_h[0] >= 0.0:
                return c
            v = c.v  # pulls right after the impact: separate again, from v+
        else:
            c = self._contact_step(q, v, I, t, project)
            if c.lambda_h[0] >= 0.0:
                return c
            v = c.v
        self.in_contact = False
        self.events.append({"t": float(t), "kind": "separation", "gap_m": float(c.h[0]),
                            "lambda_h_N": float(c.lambda_h[0])})
        return self._free_step(q, v, I, t, False)

    def _close_gap(self, q, v, I, t, iterations: int = 3) -> np.ndarray:
        p = self.plant
        model = p.model
        n = model.n
        for _ in range(iterations):
            kkt = model.kkt_step(q, v, p.torque_per_current * I, None, 0.0)
            if abs(float(kkt.h[0])) < 1e-13:
                break
            rhs = np.zeros(kkt.size)
            rhs[n + model.l:] = -kkt.h
            q = q + kkt.solve(rhs)[:n]
        return q

    def predict(self, q, v, I, t, project: bool = False) -> RealStep:
        """The plant at a predictor state (no switching: the present contact state)."""
        if self.in_contact:
            return self._contact_step(q, v, I, t, project)
        return self._free_step(q, v, I, t, project)

    def log_values(self, s: RealStep) -> dict[str, tuple[object, str]]:
        """The contact model's logged values at a step: name -> (value, unit)."""
        out: dict[str, tuple[object, str]] = {}
        if self.cm.unilateral:
            out["in_contact"] = (s.in_contact, "bool")
        f = self.cm.friction
        if f is not None and (f.mu or f.viscous):
            out["friction_force"] = (s.friction_force, "N")
            out["friction_power"] = (s.friction_power, "W")
        return out


def contact_loss_report(t: np.ndarray, lambda_h: np.ndarray, in_contact: np.ndarray | None = None,
                        h: np.ndarray | None = None, max_intervals: int = 20) -> dict:
    """Where the surface would have pulled (bilateral) or the tool left it (unilateral).

    Args:
        t: logged times (N,) [s].
        lambda_h: logged contact force (N, k) [N] (the first contact is used).
        in_contact: logged contact state (N,) (unilateral runs), or None (bilateral: the
            intervals with lambda_h < 0).
        h: logged gap (N, k) [m] (unilateral: the largest gap of each interval).
        max_intervals: intervals listed in full (the count and totals cover all).

    Returns:
        {"model", "count", "first_s", "total_s", "most_negative_N" (bilateral) or
        "max_gap_m" (unilateral), "intervals": [{"start_s", "end_s" (None: to the end),
        "duration_s", "min_lambda_h_N" | "max_gap_m"}]}. The start and end of a bilateral
        interval are the zero crossings of lambda_h, linearly interpolated between samples.
    """
    t = np.asarray(t, float)
    lam = np.asarray(lambda_h, float).reshape(t.size, -1)[:, 0] if t.size else np.zeros(0)
    uni = in_contact is not None
    lost = ~np.asarray(in_contact, bool) if uni else lam < 0
    gap = np.asarray(h, float).reshape(t.size, -1)[:, 0] if h is not None else None
    intervals = []
    i, N = 0, t.size
    while i < N:
        if not lost[i]:
            i += 1
            continue
        j = i
        while j + 1 < N and lost[j + 1]:
            j += 1

        def cross(a: int, b: int) -> float:  # lambda_h's zero between samples a and b
            if uni or not (0 <= a < N and 0 <= b < N) or lam[a] == lam[b]:
                return float(t[b] if b < N and b >= 0 else t[a])
            return float(t[a] + (t[b] - t[a]) * lam[a] / (lam[a] - lam[b]))

        start = cross(i - 1, i) if i > 0 else float(t[i])
        end = cross(j, j + 1) if j + 1 < N else None
        item: dict = {"start_s": start, "end_s": end,
                      "duration_s": (end if end is not None else float(t[j])) - start}
        if uni and gap is not None:
            item["max_gap_m"] = float(gap[i:j + 1].max())
        elif not uni:
            item["min_lambda_h_N"] = float(lam[i:j + 1].min())
        intervals.append(item)
        i = j + 1
    out: dict = {"model": "unilateral" if uni else "bilateral", "count": len(intervals),
                 "first_s": intervals[0]["start_s"] if intervals else None,
                 "total_s": float(sum(x["duration_s"] for x in intervals))}
    if uni:
        out["max_gap_m"] = max((x.get("max_gap_m", 0.0) for x in intervals), default=0.0)
    else:
        out["most_negative_N"] = min((x["min_lambda_h_N"] for x in intervals), default=0.0)
    out["intervals"] = intervals[:max_intervals]
    return out
