"""The report's figures stay small: palette PNGs at the report's resolution, no metadata that changes.

The committed ``report/`` must stay within a few megabytes (issue 23), and its PNGs are half of
it: each is quantised to :data:`~cartpole_lab.report.figures.PNG_COLOURS` colours (about a quarter
of the full-colour file) at :data:`~cartpole_lab.report.figures.DPI`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from cartpole_lab.report.figures import DPI, PNG_COLOURS, save_png

REPORT = Path(__file__).resolve().parents[1] / "report"
MAX_FIGURE_BYTES = 200_000
"""No committed figure is larger (the largest, a 100-row probability-of-improvement chart, is ~190 kB)."""


def _busy_figure() -> plt.Figure:
    """Thirty thin translucent curves, a thick one and a band: the report's curve figures in small."""
    rng = np.random.default_rng(0)
    fig, ax = plt.subplots(figsize=(4.0, 3.0))
    curves = np.cumsum(rng.normal(size=(30, 300)), axis=1)
    for curve in curves:
        ax.plot(curve, lw=0.6, alpha=0.4)
    ax.plot(curves.mean(axis=0), lw=2, color="tab:blue", label="mean")
    ax.fill_between(np.arange(300), curves.min(axis=0), curves.max(axis=0), alpha=0.2, lw=0)
    ax.legend(fontsize=7)
    return fig


def test_a_saved_figure_is_a_palette_png_at_the_report_resolution(tmp_path):
    path = tmp_path / "curves.png"
    save_png(_busy_figure(), path)
    with Image.open(path) as image:
        assert image.mode == "P"
        assert len(image.getcolors(maxcolors=256) or []) <= PNG_COLOURS
        assert {"Software", "Date"}.isdisjoint(image.info)  # rebuilt records give the same bytes
        width, height = image.size
    assert width <= 4.0 * DPI and height <= 3.0 * DPI  # tight bounding box: at most the figure's size
    assert path.stat().st_size < 0.5 * width * height  # under half a byte per pixel (RGBA holds four)


def test_the_same_figure_gives_the_same_bytes(tmp_path):
    save_png(_busy_figure(), tmp_path / "a.png")
    save_png(_busy_figure(), tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


@pytest.mark.parametrize(
    "path", sorted(REPORT.glob("**/figures/*.png")), ids=lambda p: str(p.relative_to(REPORT))
)
def test_every_committed_figure_is_a_small_palette_png(path):
    with Image.open(path) as image:
        assert image.mode == "P", "a full-colour PNG: rebuild the report with the current figures code"
        assert len(image.getcolors(maxcolors=256) or []) <= PNG_COLOURS
    assert path.stat().st_size <= MAX_FIGURE_BYTES
