"""`mobman reproduce`: figures that show what they claim, determinism, the notebook."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mobman_pin.cli.main import main
from mobman_pin.cli.reproduce import reproduce
from mobman_pin.results import load

# under pytest-xdist (make test), this module's tests share one worker:
# its module fixture runs `reproduce` twice
pytestmark = pytest.mark.xdist_group("reproduce")

DURATION = 2.0  # [s] short runs: the force settles by 0.5 s


def _strip(summary: dict) -> dict:
    """A summary without what legitimately differs between two identical runs."""
    s = json.loads(json.dumps(summary))
    s.get("info", {}).pop("wall_time_s", None)
    return s


@pytest.fixture(scope="module")
def twice(tmp_path_factory):
    a = reproduce(tmp_path_factory.mktemp("a"), duration=DURATION, progress=False, log=None)
    b = reproduce(tmp_path_factory.mktemp("b"), duration=DURATION, progress=False, log=None,
                  replay=False, figures=False)
    return a, b


def test_outputs_exist(twice):
    """One run folder and replay per controller, nine figures (Figures 2-9 and residuals), a
    summary table."""
    a, _ = twice
    assert set(a.runs) == {"robust", "nonrobust"}
    for name, run in a.runs.items():
        assert (run / "summary.json").is_file() and (run / "trajectory.npz").is_file()
        assert a.replays[name].stat().st_size > 100_000
    names = sorted(p.name for p in a.figures)
    assert len(names) == 9 and "fig7_constraint_force.png" in names
    table = a.table.read_text()
    assert "robust" in table and "nonrobust" in table


def test_figures_are_not_blank(twice):
    """Every PNG decodes and has real contrast (not one colour)."""
    a, _ = twice
    for png in a.figures:
        img = np.asarray(Image.open(png).convert("L"), dtype=float)
        assert img.shape[0] > 200 and img.shape[1] > 300
        assert img.std() > 10, png.name
        assert (img < 128).mean() > 0.005, png.name  # some dark ink: lines, text


def test_saved_constraint_force_converges_to_10N(twice):
    """The data behind Figure 7: the robust run's contact force settles at 10 N."""
    a, _ = twice
    r = load(a.runs["robust"])
    t, lam = r["t"], r["lambda_h"][:, 0]
    assert np.abs(lam[t >= 1.0] - 10.0).max() < 0.05


def test_reproduce_is_deterministic(twice):
    """Two runs give the same summaries (wall time aside) and bit-identical trajectories."""
    a, b = twice
    for name in a.runs:
        assert _strip(a.summaries[name]) == _strip(b.summaries[name])
        ra, rb = load(a.runs[name]), load(b.runs[name])
        assert np.array_equal(ra["q"], rb["q"]) and np.array_equal(ra["I"], rb["I"])


def test_cli_reproduce_bad_controller(capsys):
    """An unknown controller is an error that lists the known ones."""
    code = main(["reproduce", "--controllers", "magic", "--duration", "0.1", "--quiet",
                 "--out", os.devnull + "_unused"])
    assert code == 1
    assert "robust" in capsys.readouterr().err


def test_notebook_executes(tmp_path):
    """notebooks/reproduce_paper.ipynb runs top to bottom (short duration) and shows figures."""
    import nbformat
    from nbclient import NotebookClient

    path = Path(__file__).resolve().parents[1] / "notebooks" / "reproduce_paper.ipynb"
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    os.environ["MOBMAN_NOTEBOOK_DURATION"] = "1.5"
    os.environ["MOBMAN_NOTEBOOK_OUT"] = str(tmp_path / "nb")
    try:
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(path.parents[1])}}).execute()
    finally:
        os.environ.pop("MOBMAN_NOTEBOOK_DURATION", None)
        os.environ.pop("MOBMAN_NOTEBOOK_OUT", None)
    images = [o for c in nb.cells for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert len(images) == 9
