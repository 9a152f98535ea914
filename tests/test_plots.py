"""The paper figures and the comparison table, from two short real runs of the paper scenario."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.figures import paper as plots
from mobman_pin.results import load
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.controller_loader import make_controller
from mobman_pin.scenarios.runner import run_scenario

# under pytest-xdist (make test), this module's tests share one worker:
# its module fixtures make the runs and draw the figures
pytestmark = pytest.mark.xdist_group("plots")

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
CONTROLLERS = ("robust", "nonrobust")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Two 1 s runs of the paper scenario (robust and nonrobust), as run folders."""
    sc = load_scenario(SCENARIO)
    base = tmp_path_factory.mktemp("plot_runs")
    out = {}
    for name in CONTROLLERS:
        ctrl = make_controller(name, sc.controller.gains, sc.controller.options)
        *_, path = run_scenario(sc, base / name, controller=ctrl, progress=False, duration=1.0)
        out[name] = Path(path)
    return out


@pytest.fixture(scope="module")
def figures(runs, tmp_path_factory) -> tuple[Path, list[Path]]:
    out_dir = tmp_path_factory.mktemp("figures")
    return out_dir, plots.paper_figures(runs, out_dir)


def _image(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg

    return np.asarray(mpimg.imread(path), dtype=float)


def test_every_figure_is_written(figures):
    out_dir, paths = figures
    assert [p.name for p in paths] == list(plots.FIGURE_FILES)
    for p in paths:
        assert p.parent == out_dir
        assert p.is_file()
    # atomic writes leave no temporary files behind
    assert sorted(f.name for f in out_dir.iterdir()) == sorted(plots.FIGURE_FILES)


@pytest.mark.parametrize("name", plots.FIGURE_FILES)
def test_figure_is_a_non_blank_png(figures, name):
    out_dir, _ = figures
    path = out_dir / name
    assert path.read_bytes()[:8] == PNG_MAGIC
    img = _image(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    rgb = img[..., :3]
    assert rgb.std() > 0.02, f"{name} looks blank (pixel std {rgb.std():.4f})"
    # distinct colours, each RGB triple packed into one integer (np.unique over rows is slow)
    packed = np.round(rgb.reshape(-1, 3) * 255).astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
    colours = np.unique(packed)
    assert len(colours) > 20, f"{name} has only {len(colours)} colours"
    # the overlaid controllers' colours (robust blue, nonrobust red) are both drawn
    blue = (rgb[..., 2] > 0.55) & (rgb[..., 0] < 0.35)
    red = (rgb[..., 0] > 0.65) & (rgb[..., 1] < 0.35) & (rgb[..., 2] < 0.35)
    assert blue.sum() > 50 and red.sum() > 50, name


def test_constraint_force_reaches_the_setpoint(runs, figures):
    for name, path in runs.items():
        r = load(path)
        t, lam = r["t"], r["lambda_h"][:, 0]
        last = t >= t[-1] - 0.2
        assert abs(float(lam[last].mean()) - 10.0) < 0.1, name
        assert np.allclose(r["lambda_d"], 10.0)


def test_force_motor_is_the_dependent_joint(runs):
    r = load(runs["robust"])
    assert r.summary["scenario"]["coordinates"]["dependent"] == ["arm_joint2"]
    assert plots.force_motor_name(r) == "arm_joint2"
    assert plots.force_motor_name(r, "wheel_left") == "wheel_left"
    with pytest.raises(ValueError, match="not a motor"):
        plots.force_motor_name(r, "base_x")


def _parse(table: str) -> tuple[list[str], dict[str, list[str]]]:
    lines = [ln for ln in table.strip().splitlines() if ln.strip()]
    cells = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines]
    header, sep, body = cells[0], cells[1], cells[2:]
    assert all(set(c) <= set("-:") for c in sep) and len(sep) == len(header)
    assert all(len(row) == len(header) for row in body)
    return header, {row[0]: row[1:] for row in body}


def test_summary_table_rows_and_numbers(runs):
    table = plots.summary_table(runs, t_settle=0.5)  # the runs are 1 s long
    header, rows = _parse(table)
    assert header[0] == "controller"
    assert list(rows) == list(CONTROLLERS)

    # one entry against a direct computation: max |I - I_ref| over t >= 0.5 s ...
    r = load(runs["nonrobust"])
    after = r["t"] >= 0.5
    direct = float(np.abs(r["I"] - r["I_ref"])[after].max())
    col = next(i for i, h in enumerate(header[1:]) if h.startswith("max ΔI"))
    assert math.isclose(float(rows["nonrobust"][col]), direct, rel_tol=1e-3)
    # ... and the final tracking error ‖ζ − ζ_d‖
    direct = float(np.linalg.norm(r["zeta"][-1] - r["zeta_d"][-1]))
    col = next(i for i, h in enumerate(header[1:]) if h.startswith("final ‖Δζ‖"))
    assert math.isclose(float(rows["nonrobust"][col]), direct, rel_tol=1e-3)


def test_run_metrics_match_the_run_summary(runs):
    # the runner's own summary computes some of the same numbers over the same signals
    r = load(runs["robust"])
    m = plots.run_metrics(r)
    s = r.summary
    assert math.isclose(m["tracking_final"], s["final"]["tracking_error"], rel_tol=1e-9)
    assert math.isclose(m["tracking_rms"], s["rms"]["tracking_error"], rel_tol=1e-9)
    assert math.isclose(m["voltage_peak"], s["peak"]["voltage_V"], rel_tol=1e-9)
    if s["max_after_1s"]["current_error_A"] is not None:
        assert math.isclose(m["current_max_after"], s["max_after_1s"]["current_error_A"],
                            rel_tol=1e-9)


def test_single_run_and_overwrite(runs, figures, tmp_path):
    # RunResult objects are accepted, one controller alone works, and re-writing replaces files:
    # drawn over a copy of the two-controller figures, every file is replaced by the new one
    out_dir, _ = figures
    shutil.copytree(out_dir, tmp_path, dirs_exist_ok=True)
    before = {name: (tmp_path / name).read_bytes() for name in plots.FIGURE_FILES}
    r = load(runs["robust"])
    written = plots.paper_figures({"robust": r}, tmp_path, force_motor="arm_joint1")
    assert written == [tmp_path / name for name in plots.FIGURE_FILES]
    assert sorted(f.name for f in tmp_path.iterdir()) == sorted(plots.FIGURE_FILES)
    for p in written:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC
        assert data != before[p.name], f"{p.name} was not re-written"
        # one controller: the robust blue is drawn, the nonrobust red of the old file is gone
        rgb = _image(p)[..., :3]
        blue = (rgb[..., 2] > 0.55) & (rgb[..., 0] < 0.35)
        red = (rgb[..., 0] > 0.65) & (rgb[..., 1] < 0.35) & (rgb[..., 2] < 0.35)
        assert blue.sum() > 50 and red.sum() <= 50, p.name
    with pytest.raises(ValueError):
        plots.paper_figures({}, tmp_path)
