"""Gains from the model: ``controller.gains = "auto"`` (or single gains given as ``"auto"``).

The robust law's motion loop (:class:`~mobman_pin.controllers.laws.RobustMotionLaw`) on one
motion coordinate with reduced inertia m (a diagonal entry of the nominal M_L) is, near r = 0,

    m r' = -K r - K_i int r + d,       r = e' + k_zeta e,      K = K_p + W Phi / rho,

(the robust term W r Phi^2 / (Phi gamma + delta) has the gain W Phi / rho at |r| < rho, Phi =
c^T Psi >= c_4 + c_5). With x = int r this is m x'' + K x' + K_i x = d: a second-order loop of
natural frequency omega (the *bandwidth*) and damping zeta for

    K = 2 zeta omega m,      K_i = omega^2 m,

and the error follows e = r / (s + k_zeta) with k_zeta = omega / 4 (a slower, separate pole).
The sizing takes m as the smallest diag(M_L) over the start pose and configurations along the
reference (the motion coordinates at zeta_d(t), the dependent joint solved on the contact), and
checks the *fastest mode*, the largest eigenvalue of M_L^{-1} K over those configurations, with
K at the largest Phi along the reference: it must stay below ``fastest_mode`` = 0.5 / dt_control
(1000 1/s at a 2 kHz loop, the rule of docs/new-robot.md: the command filter and the sampled
loop's delay leave too little phase margin beyond it). The default bandwidth puts the fastest
mode at a quarter of that limit (omega = fastest_mode / (8 zeta)); a bandwidth that would exceed
the limit is lowered to it, and said so.

K is split evenly: K_p = K / 2 and W Phi_max / rho = K / 2 (the non-robust law: K_p = K). The
drives' current loop is placed a decade above the fastest mode (K_d = 10 * 2 zeta omega L_a0 -
R_a0 on the nominal motors, at least 4 R_a0: the paper's 10 V/A on its motors), and the command
filter at a quarter of its period, at most 1 ms (tau_filter = min(1e-3, 1 / (4 * 2 zeta omega))),
or longer inside the drives when the currents' rise from zero at the start would pass
:data:`START_SUPPLY` of the supply (:func:`_start_filter`: a UR5 holding its arm on a 48 V
supply gets 4.2 ms, without which its shoulder lift sits at the supply for a millisecond).

Inside the drives (``drives`` given: sized or given motors with a rated current or a supply):
the motion law's command for a stated start error, the reference's own offset at t = 0
(zeta_d(0) - zeta(0)) and at least :data:`START_ERROR` = 1 mm or 1 mrad on every motion
coordinate, is u_a = K r0 (K = 2 zeta omega m, r0 = k_zeta |e0|), mapped to the
motors through B1 tau = L^{+T} u_a at the start pose and to currents and voltages (the currents
rising through the command filter, L_a / tau_filter + R_a). Added to the reference's own needs
(the feasibility check, mobman_pin/scenarios/feasibility.py) it must stay within each drive's
rated current and supply; the bandwidth is lowered (bisection) until it does, and said so. A
velocity step of the reference at t = 0 (a sine without a ramp) is not part of it: no gain
fits it into a small drive; the run warns of it (DiscontinuousStartWarning, and the feasibility
check's start transient).

The force loop: with the rigid plane contact the force answers u_b algebraically through the
current loop, so K_f keeps the near-deadbeat 0.995 and the integral rate K_fI = min(omega / 4,
0.05 / dt_control); a compliant contact of stiffness k_c [N/m] (``contact_stiffness``) has a
mode sqrt(k_c / m_c) with m_c = (J M^{-1} J^T)^{-1} the effective mass along the normal (the
wheel constraints not counted), and
K_fI is kept a decade below it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from mobman_pin.exceptions import GainError

__all__ = ["AUTO_SETTINGS", "GainDesign", "reference_configurations", "size_gains"]

#: the settings of [controller.auto], with their units
AUTO_SETTINGS = {"bandwidth": "rad/s", "damping": "-", "fastest_mode": "1/s",
                 "contact_stiffness": "N/m"}

_ROBUST_FAMILY = ("robust", "nonrobust", "robust_printed", "boundary_layer")


class GainDesign(dict):
    """The sized gains (name -> float or list) with the design's figures in ``report``."""

    report: dict


def reference_configurations(model, q0: np.ndarray, reference, duration: float,
                             samples: int = 9) -> list[np.ndarray]:
    """q0 and configurations along the reference, to size gains over.

    The motion coordinates are set to zeta_d(t) for ``samples`` times in ``[0, duration]`` [s] and
    the dependent joints solved on the contact; those that cannot be solved are skipped.
    """
    from mobman_pin.exceptions import MobmanError
    from mobman_pin.model.initial import consistent_initial_state

    out = [np.array(q0, float)]
    for t in np.linspace(0.0, duration, samples)[1:]:
        q = np.array(q0, float)
        q[model.zeta_indices] = reference(float(t)).zeta
        try:
            qs, _ = consistent_initial_state(model, q)
        except MobmanError:
            continue
        out.append(qs)
    return out


def _fastest(Ms: list[np.ndarray], K: np.ndarray) -> float:
    sk = np.sqrt(K)
    return max(float(np.linalg.eigvalsh(sk[:, None] * np.linalg.inv(M) * sk[None, :]).max())
               for M in Ms)


#: the start error the gains are sized for, beyond the reference's own offset at t = 0: 1 mm or
#: 1 mrad on every motion coordinate [m, rad]
START_ERROR = 1e-3


def _start_command(t0, mot, drives: Mapping, m: np.ndarray, zeta: float, omega: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The currents [A] and voltages [V] (m,) the start error's command adds at omega [rad/s].

    u_a = K r0 with K = 2 zeta omega m, r0 = (omega / 4) |e0|, mapped to the motors
    (B1 tau = L^{+T} u_a, every coordinate's part added in magnitude), the currents rising
    through the command filter.
    """
    L, B1 = np.asarray(t0.L), np.asarray(t0.B1)
    Lpt = L @ np.linalg.inv(L.T @ L)
    T = (np.linalg.solve(B1, Lpt) if B1.shape[0] == B1.shape[1]
         else np.linalg.pinv(B1) @ Lpt)  # (m, p - k): u_a -> tau
    e0 = np.maximum(np.abs(np.asarray(drives["start_error"][0], float)), START_ERROR)
    u = 2 * zeta * omega * m * (omega / 4.0 * e0)  # the velocity step: not sized for (docstring)
    dI = (np.abs(T) @ u) / (mot.G_r * mot.K_N)
    tau_f = min(1e-3, 1.0 / (4.0 * 2 * zeta * omega))
    return dI, (mot.L_a / tau_f + mot.R_a) * dI


def _margins(drives: Mapping) -> tuple[np.ndarray, np.ndarray]:
    rated = np.asarray(drives["rated_current"], float)
    supply = np.asarray(drives["supply"], float)
    aI = np.maximum(rated - np.abs(np.asarray(drives["current_need"], float)), 0.05 * rated)
    av = np.maximum(supply - np.abs(np.asarray(drives["voltage_need"], float)), 0.05 * supply)
    return aI, av


def _fits(t0, mot, drives: Mapping, m, zeta: float, omega: float) -> bool:
    dI, dv = _start_command(t0, mot, drives, m, zeta, omega)
    aI, av = _margins(drives)
    with np.errstate(invalid="ignore"):
        return not (np.any(dI > aI) or np.any(dv > av))  # NaN (no limit) compares False


def _tightest(t0, mot, drives: Mapping, m, zeta: float, omega: float) -> str:
    dI, dv = _start_command(t0, mot, drives, m, zeta, omega)
    aI, av = _margins(drives)
    with np.errstate(invalid="ignore", divide="ignore"):
        rI, rv = np.nan_to_num(dI / aI), np.nan_to_num(dv / av)
    names = list(drives.get("joints", [f"motor {i}" for i in range(len(dI))]))
    i, j = int(np.argmax(rI)), int(np.argmax(rv))
    if rI[i] >= rv[j]:
        return (f"{names[i]}: {dI[i]:.3g} A more than its reference needs, "
                f"{aI[i]:.3g} A left to its rated current")
    return f"{names[j]}: {dv[j]:.3g} V more, {av[j]:.3g} V left to its supply"


#: the share of the supply the currents' rise from zero may take at the start (the loop's own
#: overshoot past the estimate of :func:`_start_filter` takes the rest)
START_SUPPLY = 0.6
#: the longest command filter the start may get [s]
MAX_FILTER = 20e-3


def _start_filter(t0, mot, drives: Mapping, m, zeta: float, omega: float,
                  given: Mapping, robust_loop: bool = True) -> tuple[float, str]:
    """The shortest command filter tau_f [s] whose start fits the supply, and the tightest motor.

    The run starts with zero currents; the reference's currents at t = 0 plus the stated start
    error's command (a margin: with the reference's currents alone TALOS's left arm, at 2.2 ms,
    still sat at its supply for a millisecond) rise through the filter: I_d' = I0 / tau_f at
    first. The drive then needs
    about v = R_a I0 + (L_a I0 + alpha_0 ||I0||) / tau_f, the last term the robust current
    loop's bound on I_d' (mu_1 = alpha_0 ||I_d'||, laws.CurrentDrive; zero for the P loop of
    computed_torque, ``robust_loop`` False):
    tau_f = max over the motors of (L_a I0 + alpha_0 ||I0||) / (START_SUPPLY v_max - R_a I0),
    at most :data:`MAX_FILTER`. (0.0, "") when no motor has a supply or a start current.
    """
    from mobman_pin.controllers.laws import CurrentDrive

    supply = np.asarray(drives["supply"], float)
    I0 = np.abs(np.asarray(drives.get("start_current", np.zeros(len(supply))), float))
    if not I0.size or not np.any(np.isfinite(supply)):
        return 0.0, ""
    dI, _ = _start_command(t0, mot, drives, m, zeta, omega)
    I0 = I0 + dI
    a0 = float(np.atleast_1d(np.asarray(given.get("alpha", CurrentDrive.GAINS["alpha"][1]),
                                        float))[0]) if robust_loop else 0.0
    num = np.asarray(mot.L_a) * I0 + a0 * float(np.linalg.norm(I0))
    den = START_SUPPLY * supply - np.asarray(mot.R_a) * I0
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(np.isfinite(supply) & (den > 0), num / den,
                       np.where(np.isfinite(supply), MAX_FILTER, 0.0))
    i = int(np.argmax(tau))
    names = list(drives.get("joints", [f"motor {k}" for k in range(len(tau))]))
    return (min(float(tau[i]), MAX_FILTER),
            f"{names[i]}: {I0[i]:.3g} A at t = 0 on a {supply[i]:.3g} V supply")


def _inside_drives(t0, mot, drives: Mapping, m, zeta: float, omega: float) -> float:
    """The largest bandwidth <= omega whose start command fits the drives (bisection)."""
    if _fits(t0, mot, drives, m, zeta, omega):
        return omega
    lo, hi = math.log(omega * 1e-3), math.log(omega)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _fits(t0, mot, drives, m, zeta, math.exp(mid)):
            lo = mid
        else:
            hi = mid
    return math.exp(lo)


def size_gains(nominal, configurations: list[np.ndarray], reference, *, controller: str,
               dt_control: float, duration: float, settings: Mapping[str, float] | None = None,
               given: Mapping | None = None, drives: Mapping | None = None) -> GainDesign:
    """Gains for ``controller`` sized from the nominal reduced model (see the module docstring).

    Args:
        nominal: the :class:`~mobman_pin.control.interface.NominalModel`.
        configurations: configurations (nq,) [m, rad] to evaluate M_L at (the start pose first).
        reference: the scenario's reference (t -> Reference).
        controller: the controller name (the robust family, "pd" or "computed_torque").
        dt_control: control period [s].
        duration: run length [s] (the reference is sampled over it).
        settings: [controller.auto]: bandwidth [rad/s], damping [-], fastest_mode [1/s],
            contact_stiffness [N/m].
        given: gains the scenario gives (they enter the fastest-mode check: c, rho).
        drives: what the drives give and the reference needs, per motor: ``rated_current``
            [A] and ``supply`` [V] (NaN: none), ``current_need`` [A] and ``voltage_need`` [V]
            (the feasibility check's peaks along the reference), ``start_error`` (e0, e0')
            (p - k,) [m, rad; per s] (e0: the reference's own offset at t = 0), ``joints``; the
            bandwidth is lowered until the start command fits (module docstring); None: no
            check.

    Returns:
        The gains (a :class:`GainDesign`, a dict) and ``.report``: the figures.

    Raises:
        GainError: an unknown setting, a controller the sizing does not cover, or a model
            without a motion coordinate (every arm joint locked or fixed).
    """
    st = dict(settings or {})
    unknown = sorted(set(st) - set(AUTO_SETTINGS))
    if unknown:
        raise GainError("auto", f"unknown settings {unknown}; known: {sorted(AUTO_SETTINGS)}")
    given = dict(given or {})
    cm = nominal.model
    nz = cm.p - cm.k
    if nz < 1 or not configurations:
        raise GainError("auto", f"there is no motion coordinate to size gains for (the model "
                                f"has {cm.p} independent coordinates and {cm.k} contact "
                                f"constraints): the arm's joints are all locked "
                                f"(robot.locked_joints) or fixed in the URDF; unlock a joint "
                                f"or give the gains")
    lim = float(st.get("fastest_mode", 0.5 / dt_control))
    zeta = float(st.get("damping", 1.0))
    omega_req = st.get("bandwidth")
    omega = float(omega_req) if omega_req is not None else lim / (8.0 * zeta)
    notes = []
    if 2 * zeta * omega > lim:
        notes.append(f"bandwidth {omega:.4g} rad/s lowered to {lim / (2 * zeta):.4g} rad/s: its "
                     f"fastest mode 2 zeta omega = {2 * zeta * omega:.4g} 1/s exceeds the limit "
                     f"{lim:.4g} 1/s (0.5 / dt_control)")
        omega = lim / (2 * zeta)
    terms = [cm.evaluate(q, np.zeros(cm.n)) for q in configurations]
    Ms = [np.array(t.M_L) for t in terms]
    # the apparent inertia of each coordinate with the others free, 1 / (M_L^{-1})_ii (<= the
    # diagonal entry; with it, strongly coupled coordinates do not get a mode far faster than
    # their design, as a light wrist coupled to its neighbours would with diag(M_L))
    m = np.min([1.0 / np.diag(np.linalg.inv(M)) for M in Ms], axis=0)
    if np.any(m <= 0):
        raise GainError("auto", f"the nominal M_L has a non-positive diagonal {m.tolist()}")
    # Phi along the reference (e = 0): c0 |zd''| + c1 |zd'| + c2 |zd'|^2 + c3 + c4
    c = np.atleast_1d(np.asarray(given.get("c", 2.0), float))
    c = np.full(5, c[0]) if c.size == 1 else c
    rho = float(given.get("rho", 0.5))
    phi = 0.0
    for t in np.linspace(0.0, duration, 101):
        r = reference(float(t))
        zd, zdd = np.linalg.norm(r.zeta_dot), np.linalg.norm(r.zeta_ddot)
        phi = max(phi, c[0] * zdd + c[1] * zd + c[2] * zd * zd + c[3] + c[4])
    K = 2 * zeta * omega * m
    Ki = omega**2 * m
    fastest = _fastest(Ms, K)
    if fastest > 2 * zeta * omega * 1.25 and fastest > lim / 2:  # coupling makes a mode faster
        s = (lim / 2) / fastest
        K, Ki = K * s, Ki * s * s
        notes.append(f"bandwidth lowered from {omega:.4g} to {omega * s:.4g} rad/s: the coupled "
                     f"fastest mode {fastest:.4g} 1/s exceeded {lim / 2:.4g} 1/s")
        omega *= s  # K = 2 zeta omega m and K_i = omega^2 m still hold
        fastest = _fastest(Ms, K)
    if drives is not None:  # the command for the start error inside the drives
        w = _inside_drives(terms[0], nominal.motors, drives, m, zeta, omega)
        if w < omega:
            why = _tightest(terms[0], nominal.motors, drives, m, zeta, omega)
            notes.append(f"bandwidth lowered from {omega:.4g} to {w:.4g} rad/s: the command for "
                         f"the start error (module docstring) would pass a drive's rated "
                         f"current or supply ({why})")
            K, Ki = K * (w / omega), Ki * (w / omega) ** 2
            omega = w
            fastest = _fastest(Ms, K)
    w_fast = 2 * zeta * omega
    mot = nominal.motors
    K_d = np.maximum(10.0 * w_fast * mot.L_a - mot.R_a, 4.0 * mot.R_a)
    tau_f = min(1e-3, 1.0 / (4.0 * w_fast))
    if drives is not None and controller in ("robust", "robust_printed", "boundary_layer",
                                             "computed_torque"):
        tau_s, why = _start_filter(terms[0], mot, drives, m, zeta, omega, given,
                                   robust_loop=controller != "computed_torque")
        if tau_s > tau_f:
            notes.append(f"command filter lengthened from {tau_f * 1e3:.3g} to "
                         f"{tau_s * 1e3:.3g} ms: the currents' rise from zero at the start "
                         f"(module docstring) would need more than {START_SUPPLY:g} x the "
                         f"supply ({why})")
            tau_f = tau_s
    K_fI = min(omega / 4.0, 0.05 / dt_control)
    m_c = None
    k_c = st.get("contact_stiffness")
    if cm.k:
        t0 = terms[0]
        Jc = np.asarray(t0.J) if hasattr(t0, "J") else None
        if Jc is not None and hasattr(t0, "M"):
            m_c = float(1.0 / (Jc @ np.linalg.solve(np.asarray(t0.M), Jc.T))[0, 0])
    if k_c is not None and m_c is not None:
        K_fI = min(K_fI, math.sqrt(k_c / m_c) / 10.0)
    k_zeta = omega / 4.0
    g: dict[str, object] = {}
    if controller in _ROBUST_FAMILY:
        robust = controller != "nonrobust"
        K_p = K / 2 if robust else K
        g.update(K_p=K_p.tolist(), K_i=Ki.tolist(), k_zeta=k_zeta, K_f=0.995,
                 K_fI=K_fI, K_d=K_d.tolist(), tau_filter=tau_f)
        if robust:
            g.update(W=(K / 2 * rho / phi).tolist(), c=c.tolist(), rho=rho)
    elif controller == "pd":
        g.update(K_p=(omega**2 * m).tolist(), K_v=(2 * zeta * omega * m).tolist(),
                 K_fI=K_fI, K_d=K_d.tolist())
    elif controller == "computed_torque":
        g.update(K_pp=omega**2, K_v=2 * zeta * omega, K_f=0.995, K_fI=K_fI,
                 K_d=K_d.tolist(), tau_filter=tau_f)
    else:
        raise GainError("gains", f"automatic gains cover the controllers "
                                 f"{(*_ROBUST_FAMILY, 'pd', 'computed_torque')}, not "
                                 f"{controller!r}: give its gains")
    out = GainDesign(g)
    out.report = {
        "bandwidth_rad_s": omega, "damping": zeta, "fastest_mode_limit_1_s": lim,
        "fastest_mode_1_s": fastest, "dt_control_s": dt_control,
        "apparent_inertia_min": m.tolist(), "phi_max": phi, "rho": rho,
        "configurations": len(configurations), "current_loop_pole_1_s":
            ((mot.R_a + K_d) / mot.L_a).tolist(),
        "contact_effective_mass_kg": m_c, "contact_stiffness_N_m": k_c, "notes": notes,
        "motion": list(cm.motion), "n_motion": nz,
    }
    return out
