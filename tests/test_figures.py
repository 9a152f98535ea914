"""What the paper figures show (mobman_pin.figures.paper), on synthetic run folders: zoomed insets on
start-up spikes, constant panels stated as constants, current-error panels with the bound, the
supply limit, the wheel-torque caption."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobman_pin.figures import paper as plots
from mobman_pin.results import RunResult

MOTORS = ["wheel_left", "wheel_right", "arm_joint1", "arm_joint2"]
JOINTS = ["base_x", "base_y", "base_theta", "arm_joint1", "arm_joint2", "wheel_left",
          "wheel_right"]
THETA2 = -np.pi / 6


def _run(name: str, duration: float = 4.0, dt: float = 0.005, v_max: Any = None,
         seed: int = 0) -> RunResult:
    """A paper-like run: a 30x start-up spike on every motor signal but wheel_right, a constant
    dependent joint (with round-off velocities), and currents that track their references."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + dt / 2, dt)
    n = len(t)
    steady = np.column_stack([np.sin(t + k) for k in range(4)])
    spike = 30.0 * np.exp(-t / 0.02)[:, None] * np.array([-1.0, 0.0, 1.0, -1.0])
    tau = steady + spike
    I_ref = tau / 2.0
    I = I_ref + 0.003 * np.cos(3 * t)[:, None] + 0.5 * np.exp(-t / 0.05)[:, None]
    q = np.zeros((n, 7))
    q[:, 1], q[:, 2], q[:, 3] = np.sin(t), 0.5 * np.sin(t), 0.3 * t
    q[:, 4] = THETA2 + rng.normal(0, 1e-15, n)  # held by the contact, to round-off
    v = np.gradient(q, t, axis=0)
    v[:, 4] = rng.normal(0, 1e-25, n)
    zeta_d = np.column_stack([np.sin(t), 0.5 * np.sin(t), 0.3 * t])
    signals = {
        "t": t, "q": q, "v": v, "tau": tau, "I": I, "I_ref": I_ref, "voltage": 3.0 * tau,
        "zeta": q[:, 1:4], "zeta_d": zeta_d, "zeta_dot_d": np.gradient(zeta_d, t, axis=0),
        "lambda_h": 10.0 + 0.01 * np.sin(t)[:, None], "lambda_d": np.full((n, 1), 10.0),
        "h": np.full((n, 1), 1e-16), "Av": np.full((n, 3), 1e-16), "Jv": np.zeros((n, 1)),
    }
    summary = {
        "info": {"joint_names": JOINTS, "motor_joints": MOTORS,
                 "motion_coordinates": ["base_y", "base_theta", "arm_joint1"]},
        "scenario": {"coordinates": {"dependent": ["arm_joint2"]},
                     "plant": {"true": {"motors": {"v_max": v_max}}}},
    }
    return RunResult(Path(name), signals, {k: "" for k in signals}, summary, {})


@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The figures paper_figures builds, by file name, kept open (not saved)."""
    import matplotlib.pyplot as plt

    figs: dict[str, Any] = {}

    def keep(fig: Any, path: Path) -> Path:
        figs[path.name] = fig
        return path

    monkeypatch.setattr(plots, "_save", keep)
    yield figs
    for fig in figs.values():
        plt.close(fig)


def _panels(fig: Any) -> list[Any]:
    """The figure's main panels (not insets), in order."""
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "inset_axes"
            and ax.get_subplotspec() is not None]


def _text(ax: Any) -> str:
    return "\n".join(t.get_text() for t in ax.texts)


# -- constants ------------------------------------------------------------------------------


def test_constant_value_tells_round_off_from_a_signal():
    rng = np.random.default_rng(1)
    assert plots.constant_value(rng.normal(0, 1e-25, 1000)) == pytest.approx(0, abs=1e-24)
    assert plots.constant_value(THETA2 + rng.normal(0, 1e-16, 1000)) == pytest.approx(THETA2)
    assert plots.constant_value(np.full(10, 3.0)) == 3.0
    # small but real: a micro-radian oscillation is a signal, not round-off
    assert plots.constant_value(1e-6 * np.sin(np.linspace(0, 10, 1000))) is None
    assert plots.constant_value(np.array([1.0, np.nan])) is None
    assert plots.constant_value(np.empty(0)) is None


def test_constant_panels_show_their_value_not_round_off(captured, tmp_path):
    """The dependent joint's position and velocity panels are flat lines with their value
    written out; their y-range is not the round-off's."""
    plots.paper_figures({"robust": _run("a"), "nonrobust": _run("b", seed=1)}, tmp_path)
    pos = _panels(captured["fig2_positions.png"])[3]
    vel = _panels(captured["fig3_velocities.png"])[3]
    assert "constant: -0.523599 rad" in _text(pos) and "round-off" in _text(pos)
    assert "constant: 0 rad/s" in _text(vel)
    for ax, centre in ((pos, THETA2), (vel, 0.0)):
        lo, hi = ax.get_ylim()
        assert lo < centre < hi and hi - lo >= 0.05  # a readable range, not 1e-25 wide
        for line in ax.get_lines():
            assert np.ptp(line.get_ydata()) == 0  # drawn flat
    # a panel with a real signal is left as it is
    assert "constant" not in _text(_panels(captured["fig2_positions.png"])[0])


# -- insets ----------------------------------------------------------------------------------


def _inset(ax: Any) -> Any | None:
    kids = [c for c in ax.child_axes]
    assert len(kids) <= 1
    return kids[0] if kids else None


def test_spikes_get_an_inset_that_covers_the_steady_state(captured, tmp_path):
    """Each torque, current and voltage panel with a start-up spike has an inset on t >= 1 s
    whose y-range covers the steady values (and is not much wider); the spike-free wheel has
    none; no curve runs under the inset."""
    runs = {"robust": _run("a"), "nonrobust": _run("b", seed=1)}
    plots.paper_figures(runs, tmp_path)
    r = runs["robust"]
    after = r["t"] >= 1.0
    for fig_name, signal in (("fig4_torques.png", "tau"), ("fig6_voltages.png", "voltage")):
        axes = _panels(captured[fig_name])
        for k, motor in enumerate(MOTORS):
            ins = _inset(axes[k])
            if motor == "wheel_right":
                assert ins is None, f"{fig_name} {motor}: no spike, no inset"
                continue
            assert ins is not None, f"{fig_name} {motor}: the spike hides the steady state"
            steady = r[signal][after, k]
            lo, hi = ins.get_ylim()
            assert lo <= steady.min() and steady.max() <= hi
            assert (hi - lo) < 1.5 * np.ptp(steady)
            assert ins.get_xlim()[0] == pytest.approx(1.0)
            # the main curves under the inset's x-range stay out of its vertical span
            (x0, y0), (x1, y1) = ins.get_position().get_points()
            pos = axes[k].get_position()
            y_lo = (y0 - pos.y0) / pos.height
            y_hi = (y1 - pos.y0) / pos.height
            ax_lo, ax_hi = axes[k].get_ylim()
            t_left = axes[k].get_xlim()[0] + (x0 - pos.x0) / pos.width * np.ptp(
                axes[k].get_xlim())
            for line in axes[k].get_lines():
                t, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
                if t.size < 3:
                    continue  # axhline
                frac = (y[t >= t_left] - ax_lo) / (ax_hi - ax_lo)
                assert np.all((frac < y_lo) | (frac > y_hi)), f"{fig_name} {motor}"


def test_zoom_inset_not_added_without_a_spike():
    import matplotlib.pyplot as plt

    t = np.linspace(0, 10, 2001)
    fig, ax = plt.subplots()
    curves = [(t, np.sin(t), "a", {}), (t, 0.5 * np.cos(t), "b", {})]
    for c in curves:
        ax.plot(c[0], c[1])
    assert plots.zoom_inset(ax, curves) is None
    spiky = [(t, np.sin(t) + 10 * np.exp(-t / 0.05), "a", {})]
    ax.plot(t, spiky[0][1])
    assert plots.zoom_inset(ax, spiky) is not None
    plt.close(fig)


# -- current errors, supply limit, caption ---------------------------------------------------


def test_current_figures_have_error_panels_with_the_bound(captured, tmp_path):
    """Beside each current panel, the tracking error |I - I_ref(t-)| on a log scale (the data
    of the run: mobman_pin.results.current) and the 0.01 A acceptance bound from t = 1 s."""
    from mobman_pin.results.current import current_errors, run_timing

    r = _run("a")
    plots.paper_figures({"robust": r}, tmp_path)
    for fig_name, motors in (("fig5_currents.png", MOTORS), ("fig8_force_motor_current.png",
                                                             ["arm_joint2"])):
        axes = _panels(captured[fig_name])
        assert len(axes) == 2 * len(motors)
        for k, motor in enumerate(motors):
            ea = axes[2 * k + 1]
            assert ea.get_yscale() == "log" and "I_ref" in ea.get_ylabel()
            ce = current_errors(r["t"], r["I"], r["I_ref"], run_timing(r)[0])
            err = np.abs(ce.tracking)[:, MOTORS.index(motor)]
            (line,) = [ln for ln in ea.get_lines() if ln.get_label() == "robust"]
            np.testing.assert_allclose(line.get_ydata(), np.maximum(err, np.nanmin(line.get_ydata())))
            (bound,) = [c for c in ea.collections
                        if "acceptance bound" in str(c.get_label())]
            (seg,) = bound.get_segments()
            assert seg[0][0] == pytest.approx(1.0) and seg[1][0] == pytest.approx(r["t"][-1])
            assert seg[0][1] == seg[1][1] == pytest.approx(0.01)


@pytest.mark.parametrize("v_max", [None, 24.0, [20.0, 20.0, 12.0, 12.0]])
def test_voltage_figures_draw_the_supply_limit(captured, tmp_path, v_max):
    plots.paper_figures({"robust": _run("a", v_max=v_max)}, tmp_path)
    for fig_name, motors in (("fig6_voltages.png", MOTORS),
                             ("fig9_force_motor_voltage.png", ["arm_joint2"])):
        fig = captured[fig_name]
        axes = _panels(fig)
        title = fig._suptitle.get_text()
        for ax, motor in zip(axes, motors, strict=True):
            limits = sorted(ln.get_ydata()[0] for ln in ax.get_lines()
                            if "supply limit" in str(ln.get_label()))
            if v_max is None:
                assert limits == [] and "no supply limit" in title
            else:
                v = v_max if isinstance(v_max, float) else v_max[MOTORS.index(motor)]
                assert limits == [-v, v], (motor, limits)
                lo, hi = ax.get_ylim()
                assert lo < -v and v < hi  # the limit is in view
                assert "no supply limit" not in title


def test_wheel_torque_caption_on_the_paper_robot(captured, tmp_path):
    """With the arm at theta1 = 0 the centre of mass is at x = (0 + 1 + 1)/3 = 2/3 m along the
    axle (base at 0, both arm links over the right wheel at x = 1 m): the right wheel takes
    (1 + 2/3)/2 = 83 % of a forward push; the measured RMS ratio is the run's."""
    from mobman_pin.robot import load_robot

    robot = load_robot("paper")
    r = _run("a")
    q = np.zeros(7)
    q[4] = THETA2
    note = plots.wheel_torque_note(robot, {"robust": r}, q=q)
    assert "0.67 m" in note and "83 %" in note and "wheel_right" in note
    assert "B.4" in note
    after = r["t"] >= 1.0
    ratio = (np.sqrt(np.mean(r["tau"][after, 1] ** 2))
             / np.sqrt(np.mean(r["tau"][after, 0] ** 2)))
    assert f"{ratio:.1f}× (robust)" in note
    plots.paper_figures({"robust": r}, tmp_path, captions={"fig4_torques.png": note})
    texts = [t.get_text() for t in captured["fig4_torques.png"].texts]
    assert any("0.67 m" in t for t in texts)


# -- summary.md ------------------------------------------------------------------------------


def _tables(md: str) -> list[list[list[str]]]:
    """The markdown tables of a text: rows of cells (an escaped pipe would break a row)."""
    tables, cur = [], []
    for line in md.splitlines():
        if line.startswith("|"):
            cur.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif cur:
            tables.append(cur)
            cur = []
    if cur:
        tables.append(cur)
    return tables


def test_summary_md_says_what_it_shows_and_puts_the_bounds_beside_the_values():
    from mobman_pin.cli.reproduce import summary_markdown
    from mobman_pin.results.targets import evaluate_targets
    from mobman_pin.scenarios import load_scenario

    root = Path(__file__).resolve().parents[1]
    runs = {"robust": _run("a"), "nonrobust": _run("b", seed=1, duration=6.0)}
    md = summary_markdown(runs, load_scenario(root / "scenarios" / "paper.toml"))
    paragraph = md.split("\n\n")[1]
    assert len(paragraph) > 400 and "acceptance bounds" in paragraph and "Δλ" in paragraph
    assert "docs/acceptance.md" in paragraph and "paper's" not in paragraph
    targets, numbers = _tables(md)
    for table in (targets, numbers):
        assert all(len(row) == len(table[0]) for row in table), "a broken markdown row"
    assert targets[0] == ["target", "bound", "robust", "nonrobust"]
    body = targets[2:]
    assert [row[1] for row in body] == ["< 0.01 (of the set-point)", "< 0.02 (m, rad)",
                                        "< 0.01 A", "< 1e-06 m", "< 1e-06 m/s"]
    for col, run in enumerate(runs.values(), start=2):
        for row, tg in zip(body, evaluate_targets(run), strict=True):
            if tg.value is None:
                assert row[col].startswith("n/a") and "5 s" in row[col]  # a 4 s run
            else:
                assert row[col].startswith(f"{tg.value:.3g} ")
                assert ("met" if tg.met else "missed") in row[col]
    assert body[1][2].startswith("n/a") and not body[1][3].startswith("n/a")
    assert [row[0] for row in numbers[2:]] == ["robust", "nonrobust"]
