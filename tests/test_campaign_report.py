"""The campaign report's figures are readable as they are: titles inside the figure."""

from __future__ import annotations

import pytest

pytest.importorskip("matplotlib")


@pytest.mark.parametrize("width", [3.0, 4.4, 13.2])
def test_a_long_title_is_wrapped_inside_the_figure(width):
    """A title longer than the figure is wide (a campaign with one parameter has a 4.4 in
    figure) is wrapped so that, drawn, it lies within the figure's edges."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from mobman_pin.campaigns.report import fit_title

    text = ("worst bound ratio per run (< 1 passes; the marker is the worst bound; x at the "
            "top: diverged or raised)")
    fig, ax = plt.subplots(figsize=(width, 3.2), layout="constrained")
    title = fit_title(fig, text)
    fig.canvas.draw()
    box = title.get_window_extent(fig.canvas.get_renderer())
    fig_box = fig.bbox
    assert box.x0 >= fig_box.x0 and box.x1 <= fig_box.x1, (box, fig_box)
    assert box.y1 <= fig_box.y1
    assert title.get_text().replace("\n", " ") == text  # wrapped, not cut
    plain = fig.suptitle(text)
    fig.canvas.draw()
    too_wide = plain.get_window_extent(fig.canvas.get_renderer()).width > fig_box.width
    assert too_wide == (width < 8)  # what the report did before: cut off at the edges
    plt.close(fig)
