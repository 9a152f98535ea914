"""The paper's Figures 2-9 (plus a residual plot) and a comparison table, from run folders.

:func:`paper_figures` overlays several controllers' runs (e.g. ``{"robust": run_a,
"nonrobust": run_b}``) in the figures of Section 6 of the paper:

==============================  ===========================================================
fig2_positions.png              q of the motion coordinates and dependent joints [m, rad]
                                against ζ_d (dashed black)
fig3_velocities.png             q̇ of the same joints [m/s, rad/s] against ζ̇_d
fig4_torques.png                τ per motor [N m]
fig5_currents.png               I per motor [A] against I_ref (dashed)
fig6_voltages.png               armature voltage u per motor [V]
fig7_constraint_force.png       λ_h [N] against λ_d, with a zoom on t ≥ 1 s
fig8_force_motor_current.png    I and I_ref [A] of the force-direction motor
fig9_force_motor_voltage.png    u [V] of the force-direction motor
fig10_residuals.png             |h| [m], ‖A v‖ [m/s], |J v| [m/s] on a log scale
==============================  ===========================================================

:func:`summary_table` gives a markdown table of tracking, force and current errors, peak
voltage and constraint residuals per controller, computed from the logged signals (see
:func:`run_metrics`).

Every figure is written atomically (:func:`mobman_pin.io.atomic_write`): saved to a hidden
temporary file in the output folder and moved into place with :func:`os.replace`. Matplotlib
runs on the non-interactive Agg backend.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mobman_pin.io import atomic_write
from mobman_pin.results import RunResult, load

__all__ = [
    "FIGURE_FILES",
    "force_motor_name",
    "paper_figures",
    "run_metrics",
    "summary_table",
]

#: The files :func:`paper_figures` writes, in order.
FIGURE_FILES = (
    "fig2_positions.png",
    "fig3_velocities.png",
    "fig4_torques.png",
    "fig5_currents.png",
    "fig6_voltages.png",
    "fig7_constraint_force.png",
    "fig8_force_motor_current.png",
    "fig9_force_motor_voltage.png",
    "fig10_residuals.png",
)

DPI = 110
#: Time [s] after which force and current errors are measured (the initial transient is left out).
T_SETTLE = 1.0
#: Lowest floor [same unit as the signal] for log-scale residual plots (exact zeros cannot be
#: drawn; they are drawn at a tenth of the smallest positive value, but not below this).
LOG_FLOOR = 1e-300

# Joints that are prismatic in every robot of the project (the planar root, see robot.py).
_PRISMATIC = frozenset({"base_x", "base_y"})

_STYLES: dict[str, dict[str, Any]] = {
    "robust": {"color": "tab:blue", "linestyle": "-", "linewidth": 1.6},
    "nonrobust": {"color": "tab:red", "linestyle": ":", "linewidth": 2.0},
}
_EXTRA_STYLES: tuple[dict[str, Any], ...] = (
    {"color": "tab:green", "linestyle": "-.", "linewidth": 1.5},
    {"color": "tab:purple", "linestyle": (0, (5, 1, 1, 1)), "linewidth": 1.5},
    {"color": "tab:orange", "linestyle": (0, (3, 1)), "linewidth": 1.5},
    {"color": "tab:brown", "linestyle": "-", "linewidth": 1.0},
)
_DESIRED: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.2}


# ---------------------------------------------------------------------------------------------
# helpers


def _as_run(run: RunResult | str | os.PathLike[str]) -> RunResult:
    return run if isinstance(run, RunResult) else load(run)


def _as_runs(runs: Mapping[str, RunResult | str | os.PathLike[str]]) -> dict[str, RunResult]:
    if not runs:
        raise ValueError("no runs given")
    return {str(name): _as_run(r) for name, r in runs.items()}


def _styles(names: Sequence[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    k = 0
    for name in names:
        if name in _STYLES:
            out[name] = dict(_STYLES[name])
        else:
            out[name] = dict(_EXTRA_STYLES[k % len(_EXTRA_STYLES)])
            k += 1
    return out


def _info(run: RunResult) -> dict[str, Any]:
    info = run.summary.get("info")
    return info if isinstance(info, dict) else {}


def _joint_names(run: RunResult) -> list[str]:
    names = _info(run).get("joint_names")
    if names:
        return list(names)
    return [f"q{i}" for i in range(run["q"].shape[1])]


def _motor_names(run: RunResult) -> list[str]:
    names = _info(run).get("motor_joints")
    if names:
        return list(names)
    return [f"motor {i}" for i in range(run["I"].shape[1])]


def _motion_names(run: RunResult) -> list[str]:
    names = _info(run).get("motion_coordinates") or run.summary.get("zeta_names")
    if names:
        return list(names)
    coords = _coordinates(run)
    if coords.get("motion"):
        return list(coords["motion"])
    return [f"zeta{i}" for i in range(run["zeta"].shape[1])]


def _coordinates(run: RunResult) -> dict[str, Any]:
    sc = run.summary.get("scenario")
    if isinstance(sc, dict) and isinstance(sc.get("coordinates"), dict):
        return sc["coordinates"]
    return {}


def _dependent_names(run: RunResult) -> list[str]:
    dep = _coordinates(run).get("dependent")
    return [str(d) for d in dep] if dep else []


def _is_prismatic(run: RunResult, joint: str) -> bool:
    types = _info(run).get("joint_types")
    if isinstance(types, dict) and joint in types:
        return str(types[joint]) == "prismatic"
    return joint in _PRISMATIC


def _unit(run: RunResult, joint: str, linear: str, angular: str) -> str:
    return linear if _is_prismatic(run, joint) else angular


def force_motor_name(run: RunResult | str | os.PathLike[str], force_motor: str | None = None) -> str:
    """The motor that acts in the force direction (the paper's "joint 2").

    Args:
        run: A run (or its folder).
        force_motor: A motor joint name to use; checked against the run's motors.

    Returns:
        ``force_motor`` if given; else the motor of the last dependent coordinate in
        ``summary["scenario"]["coordinates"]["dependent"]`` when it has one; else the motor with
        the largest mean |I| [A].

    Raises:
        ValueError: If ``force_motor`` is not one of the run's motors.
    """
    r = _as_run(run)
    motors = _motor_names(r)
    if force_motor is not None:
        if force_motor not in motors:
            raise ValueError(f"force_motor {force_motor!r} is not a motor; motors: {motors}")
        return force_motor
    for dep in reversed(_dependent_names(r)):
        if dep in motors:
            return dep
    return motors[int(np.argmax(np.mean(np.abs(r["I"]), axis=0)))]


def _save(fig: Any, path: Path) -> Path:
    """Saves a figure as PNG atomically (:func:`mobman_pin.io.atomic_write`) and closes it."""
    import matplotlib.pyplot as plt

    try:
        return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=DPI))
    finally:
        plt.close(fig)


def _grid(n: int, ncols_max: int = 2) -> tuple[int, int]:
    ncols = 1 if n <= 1 else min(ncols_max, n)
    return math.ceil(n / ncols), ncols


def _subplots(n: int, title: str, height: float = 2.6, ncols_max: int = 2
              ) -> tuple[Any, list[Any]]:
    import matplotlib.pyplot as plt

    nrows, ncols = _grid(n, ncols_max)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.6 * ncols, height * nrows + 0.8),
                             sharex=True, squeeze=False, layout="constrained")
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in flat[:n]:
        ax.grid(True, alpha=0.3)
    for ax in flat[max(0, n - ncols):n]:
        ax.set_xlabel("t [s]")
        ax.xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(title)
    return fig, flat[:n]


def _legend(fig: Any, axes: Sequence[Any]) -> None:
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if len(axes) == 1:
        axes[0].legend(handles, labels, loc="best", fontsize="small")
    else:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 6),
                   fontsize="small")


def _col(run: RunResult, signal: str, names: Sequence[str], joint: str) -> np.ndarray | None:
    arr = run.signals.get(signal)
    if arr is None or joint not in names:
        return None
    i = list(names).index(joint)
    return arr[:, i] if arr.ndim == 2 and i < arr.shape[1] else None


# ---------------------------------------------------------------------------------------------
# figures


def _fig_joints(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]], path: Path,
                velocity: bool) -> Path:
    ref = next(iter(runs.values()))
    motion = _motion_names(ref)
    joints = motion + [d for d in _dependent_names(ref) if d not in motion]
    sig, des = ("v", "zeta_dot_d") if velocity else ("q", "zeta_d")
    what = "velocities" if velocity else "positions"
    fig, axes = _subplots(len(joints), f"Fig. {3 if velocity else 2}: joint {what}")
    for ax, joint in zip(axes, joints, strict=True):
        for name, run in runs.items():
            y = _col(run, sig, _joint_names(run), joint)
            if y is None and not velocity:
                y = _col(run, "zeta", _motion_names(run), joint)
            if y is not None:
                ax.plot(run["t"], y, label=name, **styles[name])
        yd = _col(ref, des, motion, joint) if des in ref else None
        if yd is not None:
            ax.plot(ref["t"], yd, label="desired", **_DESIRED)
        elif joint not in motion:
            ax.set_title(f"{joint} (dependent: set by the contact)", fontsize="medium")
        unit = (_unit(ref, joint, "m/s", "rad/s") if velocity else _unit(ref, joint, "m", "rad"))
        sym = "q̇" if velocity else "q"
        ax.set_ylabel(f"{sym} {joint} [{unit}]")
    _legend(fig, axes)
    return _save(fig, path)


def _fig_motors(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]], path: Path,
                signal: str, title: str, ylabel: str, unit: str,
                desired: str | None = None, motors: Sequence[str] | None = None) -> Path:
    ref = next(iter(runs.values()))
    motors = list(motors) if motors is not None else _motor_names(ref)
    fig, axes = _subplots(len(motors), title, height=3.2 if len(motors) == 1 else 2.6)
    for ax, motor in zip(axes, motors, strict=True):
        for name, run in runs.items():
            y = _col(run, signal, _motor_names(run), motor)
            if y is not None:
                ax.plot(run["t"], y, label=name, **styles[name])
        for name, run in runs.items():
            yd = _col(run, desired, _motor_names(run), motor) if desired else None
            if yd is not None:
                lab = f"{desired} ({name})" if len(runs) > 1 else desired
                dstyle = dict(_DESIRED, color=styles[name]["color"], alpha=0.8, linewidth=1.0)
                if len(runs) == 1:
                    dstyle = dict(_DESIRED)
                ax.plot(run["t"], yd, label=lab, **dstyle)
        u = unit
        if unit == "N m":
            u = _unit(ref, motor, "N", "N m")
        ax.set_ylabel(f"{ylabel} {motor} [{u}]")
    _legend(fig, axes)
    return _save(fig, path)


def _fig_force(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]], path: Path,
               t_zoom: float) -> Path:
    import matplotlib.pyplot as plt

    ref = next(iter(runs.values()))
    fig, (ax, az) = plt.subplots(2, 1, figsize=(7.0, 6.4), layout="constrained",
                                 height_ratios=(1.0, 1.0))
    fig.suptitle("Fig. 7: constraint force")
    t_end = max(float(run["t"][-1]) for run in runs.values() if run["t"].size)
    if t_zoom > 0.8 * t_end:  # a short run: zoom on its second half instead of a few samples
        t_zoom = 0.5 * t_end
    zoom_vals: list[np.ndarray] = []
    for name, run in runs.items():
        t, lam = run["t"], run["lambda_h"][:, 0]
        ax.plot(t, lam, label=name, **styles[name])
        m = t >= t_zoom
        if m.any():
            az.plot(t[m], lam[m], label=name, **styles[name])
            zoom_vals.append(lam[m])
    t, lam_d = ref["t"], ref["lambda_d"][:, 0]
    ax.plot(t, lam_d, label="λ_d", **_DESIRED)
    m = t >= t_zoom
    if m.any():
        az.plot(t[m], lam_d[m], label="λ_d", **_DESIRED)
        zoom_vals.append(lam_d[m])
    if zoom_vals:
        v = np.concatenate(zoom_vals)
        v = v[np.isfinite(v)]
        if v.size:
            lo, hi = float(v.min()), float(v.max())
            pad = max(0.1 * (hi - lo), 1e-3 * max(1.0, abs(hi)))
            az.set_ylim(lo - pad, hi + pad)
    ax.set_ylabel("λ_h [N]")
    az.set_ylabel("λ_h [N]")
    az.set_title(f"zoom: t ≥ {t_zoom:g} s", fontsize="medium")
    az.ticklabel_format(axis="y", useOffset=False)
    for a in (ax, az):
        a.set_xlabel("t [s]")
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize="small")
    return _save(fig, path)


def _fig_residuals(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]],
                   path: Path) -> Path:
    items = (("h", "|h| [m]", "contact gap |h|"),
             ("Av", "‖A v‖ [m/s]", "nonholonomic ‖A v‖"),
             ("Jv", "|J v| [m/s]", "contact velocity |J v|"))
    fig, axes = _subplots(len(items), "Constraint residuals", height=2.0, ncols_max=1)
    for ax, (sig, ylabel, title) in zip(axes, items, strict=True):
        curves = [(name, run["t"], _row_norm(run[sig])) for name, run in runs.items()
                  if sig in run]
        pos = np.concatenate([y[y > 0] for _, _, y in curves] + [np.empty(0)])
        floor = max(float(pos.min()) / 10.0, LOG_FLOOR) if pos.size else LOG_FLOOR
        for name, t, y in curves:
            ax.semilogy(t, np.maximum(y, floor), label=name, **styles[name])
        ax.set_ylabel(ylabel)
        if any(np.any(y <= 0) for _, _, y in curves):
            title = f"{title} (exact zeros drawn at {floor:.1e})"
        ax.set_title(title, fontsize="medium")
    _legend(fig, axes)
    return _save(fig, path)


def paper_figures(runs: Mapping[str, RunResult | str | os.PathLike[str]],
                  out_dir: str | os.PathLike[str], *, force_motor: str | None = None,
                  t_zoom: float = T_SETTLE) -> list[Path]:
    """Writes the paper's Figures 2-9 and a residual figure as PNG files.

    Args:
        runs: Controller label → run (a :class:`RunResult` or its folder); overlaid in every
            figure ("robust" solid blue, "nonrobust" dotted red, others other styles).
            The desired signals (ζ_d, ζ̇_d, λ_d) are taken from the first run and drawn dashed
            black; desired currents I_ref are drawn dashed in each run's colour.
        out_dir: Folder for the figures (created if missing).
        force_motor: The motor joint in the force direction for Figures 8 and 9; default
            :func:`force_motor_name` of the first run.
        t_zoom: Start [s] of the zoomed panel of Figure 7 (for a run shorter than
            1.25 t_zoom, the second half of the run).

    Returns:
        The written files, in the order of :data:`FIGURE_FILES`.

    Raises:
        ValueError: If ``runs`` is empty or ``force_motor`` is not a motor.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    rs = _as_runs(runs)
    styles = _styles(list(rs))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ref = next(iter(rs.values()))
    fm = force_motor_name(ref, force_motor)
    f = dict(zip(("p", "v", "tau", "I", "u", "lam", "fI", "fu", "res"), FIGURE_FILES, strict=True))
    return [
        _fig_joints(rs, styles, out / f["p"], velocity=False),
        _fig_joints(rs, styles, out / f["v"], velocity=True),
        _fig_motors(rs, styles, out / f["tau"], "tau", "Fig. 4: joint torques", "τ", "N m"),
        _fig_motors(rs, styles, out / f["I"], "I", "Fig. 5: tracking the desired currents",
                    "I", "A", desired="I_ref"),
        _fig_motors(rs, styles, out / f["u"], "voltage", "Fig. 6: input voltages", "u", "V"),
        _fig_force(rs, styles, out / f["lam"], t_zoom),
        _fig_motors(rs, styles, out / f["fI"], "I",
                    f"Fig. 8: tracking the desired current of {fm} (force direction)", "I", "A",
                    desired="I_ref", motors=[fm]),
        _fig_motors(rs, styles, out / f["fu"], "voltage",
                    f"Fig. 9: input voltage of {fm} (force direction)", "u", "V", motors=[fm]),
        _fig_residuals(rs, styles, out / f["res"]),
    ]


# ---------------------------------------------------------------------------------------------
# table


def _row_norm(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.sum(x**2, axis=1)) if x.ndim == 2 else np.abs(x)


def _max_or_nan(x: np.ndarray) -> float:
    return float(np.nanmax(x)) if x.size else math.nan


def run_metrics(run: RunResult | str | os.PathLike[str], t_settle: float = T_SETTLE
                ) -> dict[str, float]:
    """Error, peak and residual numbers of one run, computed from its signals.

    Args:
        run: A run (or its folder).
        t_settle: Start [s] of the window for the "after" maxima and the force RMS.

    Returns:
        ``tracking_final`` and ``tracking_rms``: ‖ζ − ζ_d‖ at the end and its RMS over the run
        [m, rad mixed]; ``force_max_after`` and ``force_rms_after``: max and RMS of
        |λ_h − λ_d| [N] (largest component) over t ≥ t_settle; ``current_max_after``: max
        |I − I_ref| [A] over all motors and t ≥ t_settle; ``voltage_peak``: max |u| [V];
        ``h_max`` [m], ``Av_max`` (max ‖A v‖) [m/s], ``Jv_max`` (max ‖J v‖) [m/s]. NaN when
        the window is empty.
    """
    r = _as_run(run)
    t = np.asarray(r["t"], dtype=float)
    e = _row_norm(r["zeta"] - r["zeta_d"])
    el = np.abs(np.asarray(r["lambda_h"]) - np.asarray(r["lambda_d"]))
    el = el.max(axis=1) if el.ndim == 2 and el.shape[1] else np.zeros_like(t)
    ei = np.abs(np.asarray(r["I"]) - np.asarray(r["I_ref"]))
    after = t >= t_settle
    return {
        "tracking_final": float(e[-1]) if e.size else math.nan,
        "tracking_rms": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
        "force_max_after": _max_or_nan(el[after]),
        "force_rms_after": float(np.sqrt(np.mean(el[after] ** 2))) if after.any() else math.nan,
        "current_max_after": _max_or_nan(ei[after]),
        "voltage_peak": _max_or_nan(np.abs(r["voltage"])),
        "h_max": _max_or_nan(_row_norm(r["h"])),
        "Av_max": _max_or_nan(_row_norm(r["Av"])),
        "Jv_max": _max_or_nan(_row_norm(r["Jv"])),
    }


def _columns(t_settle: float) -> tuple[tuple[str, str], ...]:
    ts = f"{t_settle:g}"
    return (
        ("tracking_final", "final ‖Δζ‖ [m,rad]"),
        ("tracking_rms", "RMS ‖Δζ‖ [m,rad]"),
        ("force_max_after", f"max Δλ, t≥{ts} s [N]"),
        ("force_rms_after", f"RMS Δλ, t≥{ts} s [N]"),
        ("current_max_after", f"max ΔI, t≥{ts} s [A]"),
        ("voltage_peak", "peak ‖u‖∞ [V]"),
        ("h_max", "max ‖h‖ [m]"),
        ("Av_max", "max ‖Av‖ [m/s]"),
        ("Jv_max", "max ‖Jv‖ [m/s]"),
    )


def _fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.4g}"


def summary_table(runs: Mapping[str, RunResult | str | os.PathLike[str]],
                  t_settle: float = T_SETTLE) -> str:
    """A markdown table comparing controllers, one row per run.

    Args:
        runs: Controller label → run (a :class:`RunResult` or its folder).
        t_settle: Start [s] of the window for the force and current errors.

    Returns:
        The table (header, separator, one row per run, in the order given); the numbers are
        :func:`run_metrics` with 4 significant digits ("n/a" for NaN). Δζ = ζ − ζ_d,
        Δλ = |λ_h − λ_d|, ΔI = |I − I_ref| (largest over motors), ‖u‖∞ the largest |voltage|;
        the headers hold no "|" so the markdown stays a table.
    """
    rs = _as_runs(runs)
    cols = _columns(t_settle)
    lines = ["| controller | " + " | ".join(h for _, h in cols) + " |",
             "|---|" + "---:|" * len(cols)]
    for name, run in rs.items():
        m = run_metrics(run, t_settle)
        lines.append(f"| {name} | " + " | ".join(_fmt(m[k]) for k, _ in cols) + " |")
    return "\n".join(lines) + "\n"
