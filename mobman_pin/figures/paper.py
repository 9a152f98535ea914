"""The paper's Figures 2-9 (plus a residual plot) and a comparison table, from run folders.

:func:`paper_figures` overlays several controllers' runs (e.g. ``{"robust": run_a,
"nonrobust": run_b}``) in the figures of Section 6 of the paper:

==============================  ===========================================================
fig2_positions.png              q of the motion coordinates and dependent joints [m, rad]
                                against ζ_d (dashed black)
fig3_velocities.png             q̇ of the same joints [m/s, rad/s] against ζ̇_d
fig4_torques.png                τ per motor [N m]
fig5_currents.png               I per motor [A] against I_ref (dashed), and the tracking error
                                |I − I_ref(t−)| [A] (mobman_pin.results.current) on a log
                                scale with the 0.01 A acceptance bound after 1 s
fig6_voltages.png               armature voltage u per motor [V], with the supply limit
fig7_constraint_force.png       λ_h [N] against λ_d, with a zoom on t ≥ 1 s
fig8_force_motor_current.png    I and I_ref [A] of the force-direction motor, and its error
fig9_force_motor_voltage.png    u [V] of the force-direction motor
fig10_residuals.png             |h| [m], ‖A v‖∞ [m/s], |J v| [m/s] on a log scale
==============================  ===========================================================

:func:`summary_table` gives a markdown table of tracking, force and current errors, peak
voltage and constraint residuals per controller, from :mod:`mobman_pin.results.metrics` (see
:func:`run_metrics`).

A start-up spike that hides the steady state gets a zoomed inset on t ≥ 1 s
(:func:`zoom_inset`), a panel that is constant up to round-off is drawn as a constant with its
value (:func:`constant_value`), and a figure can carry a caption (:func:`wheel_torque_note`
explains the paper robot's larger right-wheel torque).

Every figure is written atomically (:func:`mobman_pin.io.atomic_write`): saved to a hidden
temporary file in the output folder and moved into place with :func:`os.replace`. Matplotlib
runs on the non-interactive Agg backend.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mobman_pin.extras import require
from mobman_pin.io import atomic_write
from mobman_pin.results.rundir import RunResult, load

__all__ = ["FIGURE_FILES", "constant_value", "force_motor_name", "paper_figures", "run_metrics",
           "summary_table", "wheel_torque_note", "zoom_inset"]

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
    width = 7.0 if n == 1 else 5.6 * ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, height * nrows + 0.8),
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


def _legend(fig: Any, axes: Sequence[Any], caption: str | None = None) -> None:
    """One legend for the figure, and an optional caption under everything.

    The legend is in the panel for a single panel, else under the panels.
    """
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    bottom = _caption(fig, caption)
    if len(axes) == 1:
        axes[0].legend(handles, labels, loc="best", fontsize="small")
    elif bottom == 0.0:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 6),
                   fontsize="small")
    else:  # above the caption: the panels are laid out above both
        rows = math.ceil(len(labels) / 6)
        h = fig.get_size_inches()[1]
        leg = (0.28 * rows + 0.1) / h
        fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, bottom),
                   ncols=min(len(labels), 6), fontsize="small", frameon=True)
        fig.get_layout_engine().set(rect=(0.0, bottom + leg, 1.0, 1.0 - bottom - leg))


def _caption(fig: Any, text: str | None) -> float:
    """A caption under the figure, which grows to hold it.

    Returns:
        The figure fraction the caption takes at the bottom (0 without a caption).
    """
    if not text:
        return 0.0
    import textwrap

    w, h = fig.get_size_inches()
    lines = textwrap.wrap(text, width=int(w * 15.5))
    h_cap = 0.17 * len(lines) + 0.15
    fig.set_size_inches(w, h + h_cap)
    frac = h_cap / (h + h_cap)
    fig.get_layout_engine().set(rect=(0.0, frac, 1.0, 1.0 - frac))
    fig.text(0.012, frac - 0.05 / (h + h_cap), "\n".join(lines), ha="left", va="top",
             fontsize="small", color="0.15")
    return frac


def _col(run: RunResult, signal: str, names: Sequence[str], joint: str) -> np.ndarray | None:
    arr = run.signals.get(signal)
    if arr is None or joint not in names:
        return None
    i = list(names).index(joint)
    return arr[:, i] if arr.ndim == 2 and i < arr.shape[1] else None


# ---------------------------------------------------------------------------------------------
# figures


#: A signal whose peak-to-peak variation is at most this times max(1, its largest |value|) is
#: drawn as a constant with its value: its variation is round-off (a dependent coordinate held
#: by the contact, velocities of 1e-25), which autoscaling would blow up into a signal.
CONSTANT_RTOL = 1e-9
#: A panel gets a zoomed inset when its full range is this many times its range after t_zoom
#: (a start-up spike that flattens the steady state).
SPIKE_RATIO = 3.0
# inset width, height, right margin, and margin above/below it (room for its ticks and title)
# [axes fraction]
_INSET_W, _INSET_H, _INSET_M, _INSET_V = 0.64, 0.40, 0.03, 0.09


def constant_value(y: np.ndarray, rtol: float = CONSTANT_RTOL) -> float | None:
    """The value of a signal that is constant up to round-off, else None.

    Args:
        y: Samples (any unit).
        rtol: Largest peak-to-peak variation, relative to max(1, max |y|).

    Returns:
        The mean of y if ``ptp(y) <= rtol · max(1, max |y|)`` (all finite), else None.
    """
    y = np.asarray(y, dtype=float).ravel()
    if not y.size or not np.all(np.isfinite(y)):
        return None
    if float(np.ptp(y)) <= rtol * max(1.0, float(np.max(np.abs(y)))):
        return float(np.mean(y))
    return None


Curve = tuple[np.ndarray, np.ndarray, str, dict[str, Any]]  # t [s], y, label, line style


def _zoom_start(curves: Sequence[Curve], t_zoom: float) -> float:
    """t_zoom, or half the run for a run shorter than 1.25 t_zoom."""
    t_end = max((float(c[0][-1]) for c in curves if c[0].size), default=0.0)
    return 0.5 * t_end if t_zoom > 0.8 * t_end else t_zoom


def _range(curves: Sequence[Curve], t_from: float) -> tuple[float, float] | None:
    vals = [c[1][c[0] >= t_from] for c in curves]
    v = np.concatenate([x[np.isfinite(x)] for x in vals] + [np.empty(0)])
    return (float(v.min()), float(v.max())) if v.size else None


def zoom_inset(ax: Any, curves: Sequence[Curve], t_zoom: float = T_SETTLE,
               ratio: float = SPIKE_RATIO) -> Any | None:
    """A zoomed inset on t ≥ t_zoom when a start-up spike hides the steady state.

    The inset (an ``ax.inset_axes`` child) is added when the panel's full range is more than
    ``ratio`` times its range over t ≥ t_zoom. It spans the right two thirds of the panel, on
    the side (top or bottom) away from the curves' values there; the panel's y-limits are
    widened if needed so that no curve runs under the inset. Its y-range is the steady range
    padded by 10 %.

    Args:
        ax: The panel (curves already drawn, limits set).
        curves: What the panel shows: (t [s], y, label, style) each.
        t_zoom: Start of the zoom [s] (half the run for a run shorter than 1.25 t_zoom).
        ratio: The spike criterion.

    Returns:
        The inset axes, or None when the panel needs none.
    """
    t0 = _zoom_start(curves, t_zoom)
    full, steady = _range(curves, -np.inf), _range(curves, t0)
    if full is None or steady is None:
        return None
    span_full, span_steady = full[1] - full[0], steady[1] - steady[0]
    if not span_steady > 0 or span_full <= ratio * span_steady:
        return None
    # the values under the inset's x-range (the right part of the panel)
    x0, x1 = ax.get_xlim()
    t_left = x0 + (1.0 - _INSET_M - _INSET_W - 0.06) * (x1 - x0)  # with its tick labels
    under = _range(curves, t_left) or steady
    lo, hi = ax.get_ylim()
    room = 1.0 - _INSET_H - 2 * _INSET_V  # fraction of the panel left for the curves
    # top: the values under the inset stay below `room`; bottom: above 1 - room
    new_hi = max(hi, lo + (under[1] - lo) / room)
    new_lo = min(lo, hi - (hi - under[0]) / room)
    top = (new_hi - hi) <= (lo - new_lo)
    if top:
        ax.set_ylim(lo, new_hi)
        y_inset = 1.0 - _INSET_V - _INSET_H
    else:
        ax.set_ylim(new_lo, hi)
        y_inset = _INSET_V
    ins = ax.inset_axes((1.0 - _INSET_M - _INSET_W, y_inset, _INSET_W, _INSET_H))
    for t, y, _label, style in curves:
        m = t >= t0
        if m.any():
            ins.plot(t[m], y[m], **style)
    pad = 0.1 * span_steady
    ins.set_ylim(steady[0] - pad, steady[1] + pad)
    ins.set_xlim(t0, max(float(c[0][-1]) for c in curves if c[0].size))
    ins.tick_params(labelsize="x-small")
    ins.ticklabel_format(axis="y", useOffset=False)
    ins.grid(True, alpha=0.3)
    ins.set_facecolor((1.0, 1.0, 1.0, 0.92))
    ins.set_title(f"zoom: t ≥ {t0:g} s", fontsize="x-small", pad=2)
    return ins


def _plot_panel(ax: Any, curves: Sequence[Curve], unit: str, t_zoom: float,
                zoom: bool = True) -> str:
    """Draws the curves of one panel.

    A constant panel is drawn as a constant with its value, a spiky one with a zoomed inset.

    Returns:
        How the panel was drawn: "constant", "inset" or "plain".
    """
    values = [constant_value(y) for _, y, _, _ in curves]
    if curves and values and all(v is not None for v in values):
        # a value within round-off of 0 is 0 (a velocity of 1e-28 rad/s)
        vals = np.array([0.0 if abs(v) <= CONSTANT_RTOL else v for v in values if v is not None])
        for (t, y, label, style), v in zip(curves, vals, strict=True):
            ax.plot(t, np.full_like(y, v), label=label, **style)
        mid = 0.5 * (vals.min() + vals.max())
        half = max(0.5 * float(np.ptp(vals)) * 1.5, 0.05 * abs(mid), 0.05)
        ax.set_ylim(mid - half, mid + half)
        ax.ticklabel_format(axis="y", useOffset=False)
        ptp = max(float(np.ptp(y)) for _, y, _, _ in curves if y.size)
        shown = ", ".join(sorted({f"{v:.6g}" for v in vals}))
        u = f" {unit}" if unit else ""
        how = "exactly constant" if ptp == 0 else f"variation {ptp:.1e}{u}: round-off"
        ax.text(0.5, 0.78, f"constant: {shown}{u}\n({how})",
                transform=ax.transAxes, ha="center", va="center", fontsize="small",
                bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.9,
                      "edgecolor": "0.7"})
        return "constant"
    for t, y, label, style in curves:
        ax.plot(t, y, label=label, **style)
    if zoom and zoom_inset(ax, curves, t_zoom) is not None:
        return "inset"
    return "plain"


def _fig_joints(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]], path: Path,
                velocity: bool, t_zoom: float) -> Path:
    ref = next(iter(runs.values()))
    motion = _motion_names(ref)
    joints = motion + [d for d in _dependent_names(ref) if d not in motion]
    sig, des = ("v", "zeta_dot_d") if velocity else ("q", "zeta_d")
    what = "velocities" if velocity else "positions"
    fig, axes = _subplots(len(joints), f"Fig. {3 if velocity else 2}: joint {what}")
    for ax, joint in zip(axes, joints, strict=True):
        curves: list[Curve] = []
        for name, run in runs.items():
            y = _col(run, sig, _joint_names(run), joint)
            if y is None and not velocity:
                y = _col(run, "zeta", _motion_names(run), joint)
            if y is not None:
                curves.append((run["t"], y, name, styles[name]))
        yd = _col(ref, des, motion, joint) if des in ref else None
        if yd is not None:
            curves.append((ref["t"], yd, "desired", _DESIRED))
        elif joint not in motion:
            ax.set_title(f"{joint} (dependent: set by the contact)", fontsize="medium")
        unit = (_unit(ref, joint, "m/s", "rad/s") if velocity else _unit(ref, joint, "m", "rad"))
        _plot_panel(ax, curves, unit, t_zoom, zoom=False)
        sym = "q̇" if velocity else "q"
        ax.set_ylabel(f"{sym} {joint} [{unit}]")
    _legend(fig, axes)
    return _save(fig, path)


def _supply_limit(run: RunResult) -> list[float] | None:
    """The true plant's supply limits v_max [V] per motor, or None (no limit)."""
    sc = run.summary.get("scenario")
    try:
        vm = sc["plant"]["true"]["motors"]["v_max"]  # type: ignore[index]
    except (KeyError, TypeError):
        return None
    if vm is None:
        return None
    n = len(_motor_names(run))
    vals = [float(v) for v in vm] if isinstance(vm, (list, tuple)) else [float(vm)] * n
    return vals if len(vals) == n else None


def _fig_motors(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]], path: Path,
                signal: str, title: str, ylabel: str, unit: str, t_zoom: float,
                desired: str | None = None, motors: Sequence[str] | None = None,
                error_panel: bool = False, limit: float | None = None,
                supply: bool = False, caption: str | None = None) -> Path:
    """Per-motor panels of a signal (with insets on spikes).

    With ``error_panel``, beside each panel is the error |signal − desired| on a log scale
    with the bound ``limit`` after t_zoom; with ``supply``, the supply limit ±v_max is drawn
    (or "no supply limit" is in the title).
    """
    import matplotlib.pyplot as plt

    ref = next(iter(runs.values()))
    motors = list(motors) if motors is not None else _motor_names(ref)
    vmax = _supply_limit(ref) if supply else None
    if supply and vmax is None:
        title += "\n(no supply limit in this scenario)"
    if error_panel:
        n = len(motors)
        fig, grid = plt.subplots(n, 2, figsize=(11.2, (3.0 if n == 1 else 2.5) * n + 0.9),
                                 sharex=True,
                                 squeeze=False, layout="constrained",
                                 gridspec_kw={"width_ratios": (1.25, 1.0)})
        fig.suptitle(title)
        axes = list(grid[:, 0])
        err_axes = list(grid[:, 1])
        for ax in list(grid.ravel()):
            ax.grid(True, alpha=0.3)
        for ax in grid[-1]:
            ax.set_xlabel("t [s]")
    else:
        fig, axes = _subplots(len(motors), title, height=3.2 if len(motors) == 1 else 2.6)
        err_axes = []
    for k, motor in enumerate(motors):
        ax = axes[k]
        curves: list[Curve] = []
        for name, run in runs.items():
            y = _col(run, signal, _motor_names(run), motor)
            if y is not None:
                curves.append((run["t"], y, name, styles[name]))
        for name, run in runs.items():
            yd = _col(run, desired, _motor_names(run), motor) if desired else None
            if yd is not None and np.isfinite(yd).any():
                lab = f"{desired} ({name})" if len(runs) > 1 else str(desired)
                dstyle = dict(_DESIRED, color=styles[name]["color"], alpha=0.8, linewidth=1.0)
                if len(runs) == 1:
                    dstyle = dict(_DESIRED)
                curves.append((run["t"], yd, lab, dstyle))
        u = _unit(ref, motor, "N", "N m") if unit == "N m" else unit
        if vmax is not None:
            v = vmax[_motor_names(ref).index(motor)]
            for sgn in (1.0, -1.0):
                ax.axhline(sgn * v, color="darkred", linestyle=(0, (6, 3)), linewidth=1.0,
                           label=f"supply limit ±{v:g} V" if sgn > 0 else "_supply limit")
        _plot_panel(ax, curves, u, t_zoom)
        ax.set_ylabel(f"{ylabel} {motor} [{u}]")
        if error_panel and desired:
            ea = err_axes[k]
            floor = None
            for name, run in runs.items():
                y = _col(run, signal, _motor_names(run), motor)
                yd = _col(run, desired, _motor_names(run), motor)
                if y is None or yd is None or not np.isfinite(yd).any():
                    continue
                e = np.abs(y - yd)
                if signal == "I" and desired == "I_ref":  # against the reference followed
                    e = np.abs(_current_tracking(run, motor))
                pos = e[e > 0]
                f = max(float(pos.min()) / 10.0, LOG_FLOOR) if pos.size else LOG_FLOOR
                floor = f if floor is None else min(floor, f)
                ea.semilogy(run["t"], np.maximum(e, f), label=name, **styles[name])
            lo_e, hi_e = ea.get_ylim()
            ea.set_ylim(max(lo_e, hi_e * 1e-5), hi_e)  # 5 decades: no zero-crossing dips to 1e-9
            if limit is not None:
                t_end = float(ref["t"][-1])
                ea.hlines(limit, min(t_zoom, t_end), t_end, colors="0.25",
                          linestyles=(0, (4, 2)), linewidth=1.2,
                          label=f"acceptance bound {limit:g} {u} (t ≥ {t_zoom:g} s)")
            what = f"{desired}(t−)" if signal == "I" and desired == "I_ref" else str(desired)
            ea.set_ylabel(f"|{ylabel} − {what}| {motor} [{u}]")
    _legend(fig, list(axes) + list(err_axes), caption)
    return _save(fig, path)


def _fig_force(runs: dict[str, RunResult], styles: dict[str, dict[str, Any]], path: Path,
               t_zoom: float) -> Path:
    import matplotlib.pyplot as plt

    ref = next(iter(runs.values()))
    fig, (ax, az) = plt.subplots(2, 1, figsize=(7.0, 6.4), layout="constrained",
                                 height_ratios=(1.0, 1.0))
    fig.suptitle("Fig. 7: constraint force")
    curves: list[Curve] = [(run["t"], run["lambda_h"][:, 0], name, styles[name])
                           for name, run in runs.items()]
    curves.append((ref["t"], ref["lambda_d"][:, 0], "λ_d", _DESIRED))
    t_zoom = _zoom_start(curves, t_zoom)  # a short run: its second half, not a few samples
    for t, y, label, style in curves:
        ax.plot(t, y, label=label, **style)
        if (m := t >= t_zoom).any():
            az.plot(t[m], y[m], label=label, **style)
    if (steady := _range(curves, t_zoom)) is not None:
        lo, hi = steady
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
    from mobman_pin.results.metrics import metric_series

    items = (("h", "|h| [m]", "contact gap |h|"),
             ("Av", "‖A v‖∞ [m/s]", "nonholonomic ‖A v‖∞"),
             ("Jv", "|J v| [m/s]", "contact velocity |J v|"))
    fig, axes = _subplots(len(items), "Constraint residuals", height=2.0, ncols_max=1)
    for ax, (sig, ylabel, title) in zip(axes, items, strict=True):
        curves = [(name, run["t"], metric_series(run, f"residual_{sig}"))
                  for name, run in runs.items() if sig in run]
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


def wheel_torque_note(robot: Any, runs: Mapping[str, RunResult | str | os.PathLike[str]],
                      q: np.ndarray | None = None, t_settle: float = T_SETTLE) -> str | None:
    """Why one wheel's torque is larger than the other's, from the robot's mass distribution.

    With the base at the origin and the arm at ``q`` (default the first run's first sample),
    the centre of mass (Pinocchio's ``centerOfMass``) sits x_c from the axle's midpoint along
    the axle. To accelerate the base forward without turning, the wheel on that side gives
    (l + |x_c|) / 2l of the force (l the half track): the moments of the two wheel forces
    about the centre of mass must cancel. The note also gives the measured ratio of the two
    wheels' RMS torques over t ≥ t_settle.

    Args:
        robot: A :class:`mobman_pin.robot.Robot` (its model, wheel joints, half track).
        runs: The runs of the figures (label → run or folder).
        q: The configuration [m, rad] for the centre of mass.
        t_settle: Start [s] of the window of the RMS torques.

    Returns:
        The caption text, or None when the centre of mass is within 5 % of the half track
        from the midpoint (no wheel carries notably more).
    """
    import pinocchio as pin

    rs = _as_runs(runs)
    ref = next(iter(rs.values()))
    q0 = np.array(ref["q"][0] if q is None else q, dtype=float)
    q0[:3] = 0.0  # base at the origin, heading 0: base frame = world frame
    model, data = robot.model, robot.model.createData()
    com = pin.centerOfMass(model, data, q0)
    pin.forwardKinematics(model, data, q0)
    left, right = (data.oMi[model.getJointId(w)].translation for w in robot.wheel_joints)
    mid = 0.5 * (left + right)
    axle = (right - left) / np.linalg.norm(right - left)
    l = 0.5 * float(np.linalg.norm(right - left))
    x_c = float((com - mid) @ axle)  # > 0: towards the right wheel
    if abs(x_c) < 0.05 * l:
        return None
    heavy, light = (robot.wheel_joints[1], robot.wheel_joints[0]) if x_c > 0 else robot.wheel_joints
    share = (l + abs(x_c)) / (2 * l)
    mass = float(pin.computeTotalMass(model))
    why = ""
    if getattr(robot, "name", "") == "paper":
        why = (" The paper mounts the arm on the axle at d = 1 m from its midpoint, over the "
               "right wheel (urdf/paper_robot.urdf; docs/deviations.md B.4): 2 of the robot's "
               "3 kg sit there.")
    from mobman_pin.results.metrics import statistic

    ratios = []
    for name, run in rs.items():
        motors = _motor_names(run)
        if heavy in motors and light in motors and "tau" in run:
            after = min(t_settle, 0.5 * float(run["t"][-1]))
            rms_h, rms_l = (statistic(run["t"], run["tau"][:, motors.index(j)], "rms", after)
                            for j in (heavy, light))
            if rms_h is not None and rms_l:
                ratios.append(f"{rms_h / rms_l:.1f}× ({name})")
    measured = (f" Measured: the RMS torque of {heavy} is {', '.join(ratios)} that of {light} "
                f"(t ≥ {t_settle:g} s)." if ratios else "")
    return (f"Why {heavy}'s torque is larger: the centre of mass ({mass:.3g} kg) is "
            f"{abs(x_c):.2f} m from the axle's midpoint towards {heavy} (half track "
            f"l = {l:.2f} m), so accelerating the base forward without turning takes "
            f"(l + x_c)/2l = {100 * share:.0f} % of the force at {heavy}.{why}{measured}")


def paper_figures(runs: Mapping[str, RunResult | str | os.PathLike[str]],
                  out_dir: str | os.PathLike[str], *, force_motor: str | None = None,
                  t_zoom: float = T_SETTLE, captions: Mapping[str, str] | None = None,
                  current_bound: float | None = 0.01,
                  only: Sequence[str] | None = None) -> list[Path]:
    """Writes the paper's Figures 2-9 and a residual figure as PNG files.

    Every panel whose full range is more than :data:`SPIKE_RATIO` times its range after
    ``t_zoom`` (a start-up spike) gets a zoomed inset on t ≥ t_zoom; a panel whose curves are
    constant up to round-off (:func:`constant_value`) is drawn as a constant and states its
    value. Figures 5 and 8 have, beside each motor's current, its tracking error
    |I − I_ref(t−)| (against the reference the drive was following,
    :mod:`mobman_pin.results.current`) on a log scale with the bound ``current_bound``;
    Figures 6 and 9 draw the supply limit ±v_max when
    the scenario has one (and say so when it has none).

    Args:
        runs: Controller label → run (a :class:`RunResult` or its folder); overlaid in every
            figure ("robust" solid blue, "nonrobust" dotted red, others other styles).
            The desired signals (ζ_d, ζ̇_d, λ_d) are taken from the first run and drawn dashed
            black; desired currents I_ref are drawn dashed in each run's colour.
        out_dir: Folder for the figures (created if missing).
        force_motor: The motor joint in the force direction for Figures 8 and 9; default
            :func:`force_motor_name` of the first run.
        t_zoom: Start [s] of the zoomed panel of Figure 7 and of the insets (for a run
            shorter than 1.25 t_zoom, the second half of the run).
        captions: Figure file name → a caption printed under it (e.g.
            :func:`wheel_torque_note` for ``fig4_torques.png``).
        current_bound: The current-error bound [A] drawn after t_zoom (the acceptance bound
            0.01 A, :data:`mobman_pin.results.bounds.ACCEPTANCE_BOUNDS`), or None.

        only: File names of :data:`FIGURE_FILES` to write (default all of them).

    Returns:
        The written files, in the order of :data:`FIGURE_FILES`.

    Raises:
        ValueError: If ``runs`` is empty, ``force_motor`` is not a motor, or ``only`` names a
            file that is not one of :data:`FIGURE_FILES`.
        MissingExtraError: If matplotlib (the ``figures`` extra) is not installed.
    """
    wanted = set(FIGURE_FILES if only is None else only)
    unknown = sorted(wanted - set(FIGURE_FILES))
    if unknown:
        raise ValueError(f"unknown figure file(s) {unknown}; the figures are {list(FIGURE_FILES)}")
    require("figures", what="paper_figures")
    import matplotlib

    matplotlib.use("Agg", force=True)
    rs = _as_runs(runs)
    styles = _styles(list(rs))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ref = next(iter(rs.values()))
    fm = force_motor_name(ref, force_motor)
    f = dict(zip(("p", "v", "tau", "I", "u", "lam", "fI", "fu", "res"), FIGURE_FILES, strict=True))
    cap = dict(captions or {})
    makers: list[tuple[str, Callable[[], Path]]] = [
        (f["p"], lambda: _fig_joints(rs, styles, out / f["p"], velocity=False, t_zoom=t_zoom)),
        (f["v"], lambda: _fig_joints(rs, styles, out / f["v"], velocity=True, t_zoom=t_zoom)),
        (f["tau"], lambda: _fig_motors(rs, styles, out / f["tau"], "tau",
                                       "Fig. 4: joint torques", "τ", "N m", t_zoom,
                                       caption=cap.get(f["tau"]))),
        (f["I"], lambda: _fig_motors(rs, styles, out / f["I"], "I",
                                     "Fig. 5: tracking the desired currents", "I", "A", t_zoom,
                                     desired="I_ref", error_panel=True, limit=current_bound,
                                     caption=cap.get(f["I"]))),
        (f["u"], lambda: _fig_motors(rs, styles, out / f["u"], "voltage",
                                     "Fig. 6: input voltages", "u", "V", t_zoom, supply=True,
                                     caption=cap.get(f["u"]))),
        (f["lam"], lambda: _fig_force(rs, styles, out / f["lam"], t_zoom)),
        (f["fI"], lambda: _fig_motors(
            rs, styles, out / f["fI"], "I",
            f"Fig. 8: tracking the desired current of {fm} (force direction)", "I", "A",
            t_zoom, desired="I_ref", motors=[fm], error_panel=True, limit=current_bound,
            caption=cap.get(f["fI"]))),
        (f["fu"], lambda: _fig_motors(
            rs, styles, out / f["fu"], "voltage",
            f"Fig. 9: input voltage of {fm} (force direction)", "u", "V", t_zoom,
            motors=[fm], supply=True, caption=cap.get(f["fu"]))),
        (f["res"], lambda: _fig_residuals(rs, styles, out / f["res"])),
    ]
    return [make() for name, make in makers if name in wanted]


# ---------------------------------------------------------------------------------------------
# table


def _current_tracking(run: RunResult, motor: str) -> np.ndarray:
    """|I − I_ref(t−)| of one motor [A] (the reference the drive was following)."""
    from mobman_pin.results.metrics import current_errors

    return np.abs(current_errors(run).tracking[:, _motor_names(run).index(motor)])


#: run_metrics' statistics: key -> (metric of mobman_pin.results.metrics, statistic, whether
#: over t >= t_settle (else over the whole run))
_RUN_STATS: dict[str, tuple[str, str, bool]] = {
    "tracking_final": ("tracking_error", "final", False),
    "tracking_rms": ("tracking_error", "rms", False),
    "force_max_after": ("force_error", "max", True),
    "force_rms_after": ("force_error", "rms", True),
    "current_max_after": ("current_error", "max", True),
    "current_lag_after": ("current_lag", "max", True),
}


def run_metrics(run: RunResult | str | os.PathLike[str], t_settle: float = T_SETTLE
                ) -> dict[str, float]:
    """Error, peak and residual numbers of one run (:mod:`mobman_pin.results.metrics`).

    Args:
        run: A run (or its folder).
        t_settle: Start [s] of the window for the "after" maxima and the force RMS.

    Returns:
        From the logged samples: ``tracking_final`` and ``tracking_rms``: ‖ζ − ζ_d‖ at the end
        and its RMS over the run [m, rad mixed]; ``force_max_after`` and ``force_rms_after``:
        max and RMS of |λ_h − λ_d| [N] (largest component) over t ≥ t_settle;
        ``current_max_after``: max |I − I_ref(t−)| [A], the current against the reference the
        drive was following (:mod:`mobman_pin.results.current`), over all motors and
        t ≥ t_settle; ``current_lag_after``: max |I_ref(t) − I_ref(t−)| [A], the hold's lag,
        apart. Over every step, as the run summary has them (``peak`` and ``residual_max``;
        the logged samples' maxima for a run without running figures): ``voltage_peak``, max
        |u| [V] of any motor; ``h_max`` [m], ``Av_max``, ``Jv_max`` [m/s], the largest
        |component| of h, A v and J v. NaN when undefined (e.g. an empty window).
    """
    from mobman_pin.results.metrics import peaks, residual_max, statistics

    r = _as_run(run)
    values = statistics(r, [(m, stat, t_settle if after else 0.0)
                            for m, stat, after in _RUN_STATS.values()])
    out = dict(zip(_RUN_STATS, values, strict=True))
    res = residual_max(r)
    out.update(voltage_peak=peaks(r)["voltage_V"], h_max=res["h_m"], Av_max=res["Av"],
               Jv_max=res["Jv"])
    return {k: math.nan if v is None else float(v) for k, v in out.items()}


def _columns(t_settle: float) -> tuple[tuple[str, str], ...]:
    ts = f"{t_settle:g}"
    return (
        ("tracking_final", "final ‖Δζ‖ [m,rad]"),
        ("tracking_rms", "RMS ‖Δζ‖ [m,rad]"),
        ("force_max_after", f"max Δλ, t≥{ts} s [N]"),
        ("force_rms_after", f"RMS Δλ, t≥{ts} s [N]"),
        ("current_max_after", f"max ΔI, t≥{ts} s [A]"),
        ("current_lag_after", f"max lag of I_ref, t≥{ts} s [A]"),
        ("voltage_peak", "peak ‖u‖∞ [V]"),
        ("h_max", "max ‖h‖∞ [m]"),
        ("Av_max", "max ‖Av‖∞ [m/s]"),
        ("Jv_max", "max ‖Jv‖∞ [m/s]"),
    )


def _fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.4g}"


def summary_table(runs: Mapping[str, RunResult | str | os.PathLike[str]],
                  t_settle: float = T_SETTLE, roundoff: float | None = None) -> str:
    """A markdown table comparing controllers, one row per run.

    Args:
        runs: Controller label → run (a :class:`RunResult` or its folder).
        t_settle: Start [s] of the window for the force and current errors.
        roundoff: If given, a residual (h, A v, J v) below it is written "< roundoff" (its
            digits are round-off, which changes with any change of the arithmetic).

    Returns:
        The table (header, separator, one row per run, in the order given); the numbers are
        :func:`run_metrics` with 4 significant digits ("n/a" for NaN). Δζ = ζ − ζ_d,
        Δλ = |λ_h − λ_d|, ΔI = |I − I_ref(t−)| (largest over motors; the reference being
        followed), the lag |I_ref(t) − I_ref(t−)| apart, ‖u‖∞ the largest |voltage| and
        ‖h‖∞, ‖Av‖∞, ‖Jv‖∞ the largest |component| of the residuals (over every step);
        the headers hold no "|" so the markdown stays a table.
    """
    rs = _as_runs(runs)
    cols = _columns(t_settle)
    lines = ["| controller | " + " | ".join(h for _, h in cols) + " |",
             "|---|" + "---:|" * len(cols)]
    for name, run in rs.items():
        m = run_metrics(run, t_settle)

        def cell(k: str, m: dict[str, float] = m) -> str:
            if roundoff is not None and k in ("h_max", "Av_max", "Jv_max") and m[k] < roundoff:
                return f"< {roundoff:g}"
            return _fmt(m[k])

        lines.append(f"| {name} | " + " | ".join(cell(k) for k, _ in cols) + " |")
    return "\n".join(lines) + "\n"
