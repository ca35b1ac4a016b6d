import base64
import json
import re
import struct
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from lmlib import covariance_ellipse, mahalanobis2, map_landmarks, plot_map, simulate_lesson_world
from lmlib.plotting import BOOK_STYLE, COLUMN_WIDTH, figsize, use_book_style


@pytest.mark.parametrize("confidence, radius2", [(0.95, -2 * np.log(0.05)), (0.5, -2 * np.log(0.5))])
def test_ellipse_points_lie_on_the_confidence_contour(confidence, radius2):
    mean, cov = np.array([2.0, -1.0]), np.array([[0.5, 0.2], [0.2, 0.3]])
    pts = covariance_ellipse(mean, cov, confidence, n_points=64)
    assert pts.shape == (64, 2)
    np.testing.assert_allclose(mahalanobis2(pts - mean, cov), radius2, rtol=1e-9)
    np.testing.assert_allclose(pts[0], pts[-1], atol=1e-12)


def test_ellipse_bad_input():
    with pytest.raises(ValueError, match="cov"):
        covariance_ellipse([0, 0], [[1, 2], [2, 1]])
    with pytest.raises(ValueError, match="confidence"):
        covariance_ellipse([0, 0], np.eye(2), 1.0)


def test_plot_map_draws_everything():
    w = simulate_lesson_world(4)
    m = map_landmarks(w.poses, w.measurements, w.R)
    ax = plot_map(poses=w.poses, landmarks=w.landmarks, landmap=m, title="lesson world")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert sorted(labels) == sorted(["robot path (known)", "95% ellipses", "true landmarks",
                                     "estimated landmarks"])
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert len(ax.lines) == 1 + m.n_landmarks
    plt.close(ax.figure)


# --- the book's figure style ---------------------------------------------------------------

BOOK = Path(__file__).resolve().parents[1] / "book"
FONT_KEYS = ("font.size", "axes.titlesize", "axes.labelsize", "xtick.labelsize", "ytick.labelsize",
             "legend.fontsize")
COLUMN_PX = COLUMN_WIDTH * BOOK_STYLE["figure.dpi"]       # the content column, CSS px


@pytest.mark.parametrize("ncols, nrows", [(1, 1), (2, 1), (1, 2), (2, 3)])
def test_figsize_spans_the_column(ncols, nrows):
    w, h = figsize(ncols, 0.8, nrows=nrows)
    assert w == COLUMN_WIDTH
    assert h == pytest.approx(nrows * COLUMN_WIDTH / ncols * 0.8 + 0.3 * (nrows - 1), abs=0.01)


@pytest.mark.parametrize("kwargs", [dict(ncols=3), dict(ncols=0), dict(ncols=1.0), dict(ncols=True),
                                    dict(aspect=0.0), dict(aspect="wide"), dict(nrows=0)])
def test_figsize_rejects_more_than_two_panels_and_bad_input(kwargs):
    with pytest.raises(ValueError):
        figsize(**kwargs)


def test_book_style_fonts_are_at_least_10_pt_at_column_width():
    # A figure as wide as the column is shown at 1:1, so its font sizes are the sizes seen.
    assert 600 <= COLUMN_PX <= 615
    assert BOOK_STYLE["figure.figsize"][0] == COLUMN_WIDTH
    for key in FONT_KEYS:
        assert BOOK_STYLE[key] >= 10, key


def test_use_book_style_sets_the_rc_params_and_a_figure_renders_at_column_width(tmp_path):
    with matplotlib.rc_context():
        use_book_style()
        for key, value in BOOK_STYLE.items():
            got = matplotlib.rcParams[key]
            assert (list(got) == list(value)) if isinstance(value, tuple) else got == value, key
        fig, axes = plt.subplots(1, 2, figsize=figsize(2))
        fig.savefig(tmp_path / "f.png", dpi=matplotlib.rcParams["figure.dpi"])
        plt.close(fig)
    width, _ = _png_size((tmp_path / "f.png").read_bytes())
    assert abs(width - COLUMN_PX) <= 2


def test_plot_map_uses_the_book_size_and_fonts():
    with matplotlib.rc_context(BOOK_STYLE):
        w = simulate_lesson_world(4)
        ax = plot_map(poses=w.poses, landmarks=w.landmarks)
        assert ax.figure.get_size_inches()[0] == COLUMN_WIDTH
        assert all(t.get_fontsize() >= 10 for t in ax.get_legend().get_texts())
        plt.close(ax.figure)


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def _drawing_chapters():
    """Every book notebook that draws with matplotlib, with its code."""
    out = []
    for path in sorted(BOOK.glob("*.ipynb")):
        nb = json.loads(path.read_text())
        code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
        if "matplotlib" in code:
            out.append((path, nb, code))
    return out


def test_every_drawing_chapter_calls_use_book_style():
    found = _drawing_chapters()
    assert len(found) >= 10
    for path, _, code in found:
        assert "use_book_style()" in code, f"{path.name} draws without the book's style"


# Figures are stored as cell outputs or, glued for the prose, under myst-nb's prefix.
PNG_KEYS = ("image/png", "application/papermill.record/image/png")


@pytest.mark.parametrize("path, nb, code", _drawing_chapters(), ids=lambda v: getattr(v, "name", ""))
def test_drawing_chapters_keep_to_the_style(path, nb, code):
    # One style: no ad-hoc rcParams, figure sizes from figsize(), at most two panels per
    # row, no font below 10 pt; and every stored figure fits the column, so it is shown 1:1.
    assert "rcParams.update" not in code
    assert not re.search(r"figsize=\(", code), "a literal figsize: use lmlib.plotting.figsize"
    assert not re.search(r"subplots\(\s*\d+\s*,\s*[3-9]", code), "more than two panels per row"
    for size in re.findall(r"fontsize\s*=\s*([0-9.]+)", code):
        assert float(size) >= 10, f"fontsize={size}"
    assert "tight_layout" not in code, "the style uses constrained layout"
    for cell in nb["cells"]:
        for out in cell.get("outputs", []):
            for key in PNG_KEYS:
                png = out.get("data", {}).get(key)
                if png:
                    # "retina" PNGs: twice the pixels, shown at the width the output's
                    # metadata gives (the inline backend writes it; glue keeps it).
                    width, height = _png_size(base64.b64decode(png))
                    meta = out.get("metadata", {})
                    shown = (meta.get(key) or meta.get("image/png") or {}).get("width")
                    assert shown is not None, "a figure without its display width (not retina)"
                    assert abs(width - 2 * shown) <= 2, f"a {width} px figure shown at {shown} px"
                    assert shown <= COLUMN_PX + 2, f"a figure {shown} px wide is shrunk to the column"


# --- labels on a phone --------------------------------------------------------------------
#: The text column of a 390 px phone screen: an article's content box and a cell output are
#: 358 CSS px wide there (measured in Chromium on a built page at 390x844, scale factor 1).
PHONE_COLUMN_PX = 358
#: The smallest label size a reader should meet on a phone, in CSS px.
MIN_PHONE_LABEL_PX = 9.0
#: The resolution of the book's PNGs: "retina", twice figure.dpi.
PNG_DPI = 2 * BOOK_STYLE["figure.dpi"]


def phone_label_px(font_pt: float, png_px: int, shown_px: float,
                   phone_column_px: float = PHONE_COLUMN_PX, dpi: float = PNG_DPI) -> float:
    """The displayed size, in CSS px, of a ``font_pt`` font in a figure on a phone.

    The figure's PNG is ``png_px`` pixels wide, drawn at ``dpi`` (so a font of ``font_pt``
    points is ``font_pt * dpi / 72`` of its pixels), and the page shows it ``shown_px`` CSS
    px wide, shrunk to the phone's column when that is narrower.
    """
    shown = min(shown_px, phone_column_px)
    return font_pt * dpi / 72 * shown / png_px


def smallest_font_pt(code: str, style: dict = BOOK_STYLE) -> float:
    """The smallest font, in points, that the book's style or a cell's code asks for
    (``fontsize=8``, ``fontsize="small"``: named sizes scale the style's font.size)."""
    from matplotlib.font_manager import font_scalings

    sizes = [float(style[key]) for key in FONT_KEYS]
    sizes += [float(s) for s in re.findall(r"fontsize\s*=\s*([0-9.]+)", code)]
    sizes += [font_scalings[s] * style["font.size"]
              for s in re.findall(r"fontsize\s*=\s*['\"]([a-z-]+)['\"]", code) if s in font_scalings]
    return min(sizes)


def test_phone_label_px_agrees_with_points_and_css_pixels():
    # Independently: 10 pt is 10 * 96 / 72 = 13.33 CSS px at 1:1; a 604 px figure shown in a
    # 358 px column is scaled by 358 / 604.
    assert phone_label_px(10, 1208, 604) == pytest.approx(10 * 96 / 72 * 358 / 604)
    # A figure narrower than the phone's column is not shrunk.
    assert phone_label_px(10, 600, 300) == pytest.approx(10 * 96 / 72)
    assert smallest_font_pt("ax.text(0, 0, 'a', fontsize=8)") == 8
    assert smallest_font_pt("ax.legend(fontsize='small')") == pytest.approx(
        0.833 * BOOK_STYLE["font.size"], rel=1e-3)


@pytest.mark.parametrize("path, nb, code", _drawing_chapters(), ids=lambda v: getattr(v, "name", ""))
def test_figure_labels_are_readable_on_a_phone(path, nb, code):
    """On a 390 px phone every stored figure's smallest label (the style's smallest font, or
    a smaller one its cell sets) shows at MIN_PHONE_LABEL_PX CSS px or more; one test per
    chapter, each figure that fails named with its cell and its label size."""
    small = []
    for index, cell in enumerate(nb["cells"]):
        font = smallest_font_pt("".join(cell["source"])) if cell["cell_type"] == "code" else 0
        for out in cell.get("outputs", []):
            for key in PNG_KEYS:
                png = out.get("data", {}).get(key)
                if not png:
                    continue
                width, _ = _png_size(base64.b64decode(png))
                meta = out.get("metadata", {})
                shown = (meta.get(key) or meta.get("image/png") or {}).get("width", width / 2)
                px = phone_label_px(font, width, shown)
                if px < MIN_PHONE_LABEL_PX:
                    small.append(f"cell {index}: {font:g} pt in a {width} px figure shown at "
                                 f"{min(shown, PHONE_COLUMN_PX):.0f} px: {px:.1f} CSS px")
    assert not small, (f"{path.name}: figure labels below {MIN_PHONE_LABEL_PX:g} CSS px on a "
                       "390 px phone:\n  " + "\n  ".join(small))
