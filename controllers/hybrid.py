"""A hybrid force/motion controller composed of a motion law, a force law and a drive.

Per update (paper-notes, "A corrected formulation"):
e = zeta - zeta_d, e' = zeta' - zeta_d', e_l = lambda_h - lambda_d; u_a from the motion law,
u_b from the force law, u = L^{+T} u_a - J1^T u_b (so L^T u = u_a and lambda_h = u_b + w),
B1 tau = u, and the drive turns tau into the current loop.

Anti-windup: when an update's command is past a drive's supply (the loop's voltage at the
measured currents against the nominal motors' v_max), the laws' integrators hold at the next
update; nothing changes while no drive saturates.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from mobman_pin.control import Controller, CurrentLoop, Measurement, NominalModel, Reference
from mobman_pin.controllers.common import l_plus_t, torques_for
from mobman_pin.controllers.laws import DeltaSchedule, Drive, ForceLaw, LawInput, MotionLaw
from mobman_pin.exceptions import ControllerError, GainError

__all__ = ["HybridController"]


class HybridController(Controller):
    """Motion law + force law + drive (+ an optional delta(t) schedule for robust terms).

    Args:
        motion: the :class:`MotionLaw`.
        force: the :class:`ForceLaw`.
        drive: the :class:`Drive` (torques -> current loop).
        schedule: the :class:`DeltaSchedule` delta(t) shared by the robust terms, or None.
        name: the controller's name (in summaries and messages).
        accept: gain names that belong to sibling controllers of the same family and are
            ignored here (so one scenario's gains serve a comparison); any other gain name
            that no law declares is an error.

    Raises:
        GainError: an unknown gain name, listing the known ones.
        ControllerError: a law reads the robust smoothing delta(t) (the robust motion law, the
            printed force law, the robust current loop) and no ``schedule`` was given.
    """

    def __init__(self, motion: MotionLaw, force: ForceLaw, drive: Drive,
                 schedule: DeltaSchedule | None = None, *, name: str = "hybrid",
                 accept: Iterable[str] = ()):
        self.motion, self.force, self.drive, self.schedule = motion, force, drive, schedule
        self.name = name
        if schedule is None:
            needy = [type(law).__name__ for law in (motion, force, drive)
                     if getattr(law, "needs_delta", False)]
            if needy:
                raise ControllerError(
                    f"controller {name!r}: {', '.join(needy)} use(s) the robust smoothing "
                    f"delta(t), but no schedule was given: pass schedule=DeltaSchedule(gains) "
                    f"(mobman_pin.controllers.laws), or choose laws without robust terms")
        laws = self.laws
        known = set().union(*(law.GAINS for law in laws))
        given = set().union(*(law.gains for law in laws))
        unknown = sorted(given - known - set(accept))
        if unknown:
            raise GainError(", ".join(unknown), f"unknown gain for controller {name!r}; its "
                            f"gains are {', '.join(sorted(known))}")
        self.gain_names = sorted(known)

    @property
    def laws(self) -> list:
        """The composed laws, in order motion, force, drive, schedule."""
        return [x for x in (self.motion, self.force, self.drive, self.schedule) if x is not None]

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        """Size the laws' gains for ``nominal`` and clear their integrators and filters.

        Raises:
            ControllerError: the nominal model uses the orthonormal null space, whose
                quasi-velocities are not the time derivatives of the measured coordinates.
        """
        super().reset(nominal, t0)
        cm = nominal.model
        if cm.null_space != "partition":
            raise ControllerError(
                f"controller {self.name!r} needs a ConstrainedModel with null_space="
                f"'partition': its errors e = zeta - zeta_d are taken from q, and with the "
                f"orthonormal null space the rates e' would be quasi-velocities instead of "
                f"d/dt of those coordinates")
        for law in self.laws:
            law.reset(nominal, t0)
        self._t_last = t0
        self._hold = False

    def update(self, meas: Measurement, ref: Reference) -> CurrentLoop:
        """One update: measured state and reference in, the drives' current loop out."""
        cm = self.nominal.model
        tm = cm.evaluate(meas.q, meas.v)
        dt = meas.t - self._t_last
        self._t_last = meas.t
        dl = self.schedule(meas.t) if self.schedule is not None else None
        e = meas.q[cm.zeta_indices] - ref.zeta
        x = LawInput(meas.t, dt, meas, ref, tm, e, tm.zeta_dot - ref.zeta_dot,
                     meas.lambda_h - ref.lambda_d, dl, self._hold)
        u_a = self.motion(x)
        Lpt = l_plus_t(tm.L)
        Lpt_ua = Lpt @ u_a
        u_b = self.force(x, Lpt, Lpt_ua)
        u = Lpt_ua - tm.J1.T @ u_b
        tau = torques_for(tm, u)
        loop = self.drive(x, tau)
        vmax = self.nominal.motors.v_max
        # anti-windup: a command past a drive's supply at the measured currents holds the
        # integrators at the next update (the laws' int r and int e_l)
        self._hold = vmax is not None and bool(np.any(np.abs(loop.voltage(meas.I)) > vmax))
        diag = {"e_zeta": e, "e_lambda": x.e_lambda, "u_a": u_a, "u_b": u_b}
        for law in (self.motion, self.force, self.drive):
            diag.update(law.diagnostics)
        if dl is not None:
            diag["delta"] = dl
        return loop.with_diagnostics(**diag)
