"""lmlib.widgets: self-contained sliders and animation players (the browser test drives them)."""

import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib import animation  # noqa: E402

from lmlib import widgets  # noqa: E402


def _frames(n):
    out = []
    for k in range(n):
        fig, ax = plt.subplots(figsize=(2, 1.5))
        ax.plot([0, 1], [0, k])
        out.append(widgets.figure_png(fig, dpi=50))
        plt.close(fig)
    return out


def test_slider_embeds_every_frame_and_label_and_no_network():
    frames = _frames(3)
    h = widgets.frame_slider("demo-slider", frames, ["a = 0", "a = 1", "a = 2"], title="a", initial=1)
    assert h.data.count("data:image/png;base64,") == 4          # the shown image and the 3 frames
    assert 'data-lmlib-slider="demo-slider"' in h.data
    assert 'max="2"' in h.data and 'value="1"' in h.data and "a = 1</output>" in h.data
    # A screen reader announces the value ("a = 1"), not the slider's index ("1").
    assert 'aria-valuetext="a = 1"' in h.data and 'setAttribute("aria-valuetext"' in h.data
    assert not re.search(r"(src|href)=\"(https?:)?//", h.data)  # nothing fetched from the network
    assert widgets.html_size(h) == len(h.data.encode())


def test_png_bytes_are_deterministic():
    a, b = _frames(1)[0], _frames(1)[0]
    assert a == b


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(name="Bad Name"), ValueError, "name"),
    (dict(labels=["only one"]), ValueError, "one length"),
    (dict(frames=[b"not a png", b"x"]), TypeError, "PNG"),
    (dict(initial=5), ValueError, "initial"),
])
def test_slider_rejects_bad_input(kwargs, err, match):
    args = dict(name="ok", frames=_frames(2), labels=["0", "1"], title="t")
    args.update(kwargs)
    with pytest.raises(err, match=match):
        widgets.frame_slider(args.pop("name"), args.pop("frames"), args.pop("labels"), **args)


def test_animation_player_is_inline_and_size_checked():
    fig, ax = plt.subplots(figsize=(2, 1.5))
    (line,) = ax.plot([], [])
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 5)

    def draw(k):
        line.set_data([0, 1], [0, k])
        return (line,)

    anim = animation.FuncAnimation(fig, draw, frames=5)
    h = widgets.animation_html(anim)
    assert "<script" in h.data and h.data.count("data:image/png;base64,") >= 5
    with pytest.raises(ValueError, match="weighs"):
        widgets.animation_html(anim, max_bytes=1000)
    plt.close(fig)


def test_player_has_controls_and_quantised_frames_are_smaller():
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(np.linspace(0, 1, 50), np.sin(np.linspace(0, 6, 50)))
    full, small = widgets.figure_png(fig, dpi=72), widgets.figure_png(fig, dpi=72, colors=32)
    plt.close(fig)
    assert small[:8] == b"\x89PNG\r\n\x1a\n" and len(small) < len(full)
    h = widgets.frame_player("demo-player", [small, small], ["k = 0", "k = 1"], title="scan")
    buttons = re.findall(r"<button [^>]*data-act=\"(\w+)\"[^>]*>(.*?)</button>", h.data, re.S)
    assert [act for act, _ in buttons] == ["first", "prev", "play", "next"]
    # Icons are inline SVG: no glyph that a font may lack (U+23EE and U+23F8 are in none of
    # the fonts CI installs, and showed as blank boxes), and every icon is hidden from
    # screen readers, which read the button's label instead.
    for act, inner in buttons:
        assert inner.startswith("<svg") and 'aria-hidden="true"' in inner, act
    assert not re.search(r"&#x23[0-9A-F]{2};|[\u23e9-\u23fa\u25b6\u25c0]", h.data)
    assert 'aria-pressed="false"' in h.data and 'aria-valuetext="k = 0"' in h.data
    assert 'data-lmlib-player="demo-player"' in h.data
    with pytest.raises(ValueError, match="colors"):
        widgets.figure_png(plt.figure(), colors=1)
    with pytest.raises(ValueError, match="interval_ms"):
        widgets.frame_player("p", [small], ["0"], title="t", interval_ms=5)


@pytest.mark.parametrize("bbox", [None, "tight"])
def test_quantised_frames_are_the_pixels_of_the_figures_png(bbox):
    """figure_png(colors=k) quantises exactly the image a PNG of the figure holds."""
    import io

    from PIL import Image

    with plt.rc_context({"savefig.bbox": bbox}):
        fig, ax = plt.subplots(figsize=(3.1, 2.05))
        for k in range(6):
            ax.plot(np.linspace(0, 1, 40), np.sin(np.linspace(0, 6, 40) + k), lw=1 + k / 3)
        ax.set_title("frame")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=73)
        want = Image.open(buf).convert("RGB").quantize(
            colors=40, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        # the octree's near-white bucket is drawn as the page's white
        want.putpalette([255 if min(want.getpalette()[i - i % 3:i - i % 3 + 3]) >= 252 else v
                         for i, v in enumerate(want.getpalette())])
        formats, savefig = [], fig.savefig
        fig.savefig = lambda *a, **kw: (formats.append(kw.get("format")), savefig(*a, **kw))
        got = Image.open(io.BytesIO(widgets.figure_png(fig, dpi=73, colors=40)))
        plt.close(fig)
    # the raw pixels when the figure is not cropped; a PNG only when its size is unknown
    assert formats == (["rgba"] if bbox is None else ["rgba", "png"])
    assert got.size == want.size
    assert got.convert("RGB").tobytes() == want.convert("RGB").tobytes()



def test_quantised_frames_keep_white_and_the_lines_colours_exact():
    """A quantised frame's white background stays the page's white; with room in the
    palette, its lines' colours stay exact."""
    import io

    from PIL import Image

    colours = ["#0072B2", "#7A5195", "#D55E00"]            # chapter 10's outcome colours
    fig, ax = plt.subplots(figsize=(3.1, 2.05))
    for k, c in enumerate(colours):
        ax.plot([0, 1], [k, k + 0.5], color=c, lw=4)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=73)
    want = np.asarray(Image.open(buf).convert("RGB"))
    got = np.asarray(Image.open(io.BytesIO(widgets.figure_png(fig, dpi=73, colors=48))).convert("RGB"))
    plt.close(fig)
    white = (want == 255).all(axis=2)
    assert white.mean() > 0.5 and (got[white] == 255).all()
    for c in colours:
        rgb = np.array([int(c[i:i + 2], 16) for i in (1, 3, 5)])
        exact = (want == rgb).all(axis=2)
        assert exact.sum() > 20, c
        assert (got[exact] == rgb).all(), c

def _moving_figure():
    """A laid-out figure whose lines, spines and title change per frame, as chapter 10's player."""
    fig, ax = plt.subplots(figsize=(3.1, 2.05), layout="constrained")
    ax.plot([0.2, 0.8], [0.5, 0.5], "kx", ms=6)                  # static, but drawn over a moving line
    lines = [ax.plot([], [], lw=1 + k / 2)[0] for k in range(3)]
    (marker,) = ax.plot([], [], ms=8, color="k")
    ax.set_xlim(0, 1)
    ax.set_ylim(-1.2, 1.2)
    ax.set_xlabel("x")
    ax.grid(True)

    def draw(k):
        t = np.linspace(0, 1, 60)
        for j, line in enumerate(lines):
            line.set_visible(j <= k % 3)                          # visibility changes too
            line.set_data(t, np.sin(6 * t + k + j))
            line.set_color(f"C{(k + j) % 4}")
        marker.set_data([k / 5], [0])
        marker.set_marker((3, 0, 30 * k))
        ax.set_title(f"frame {k}: {k % 3 + 1} lines")

    return fig, ax, draw, ax.lines + list(ax.spines.values()) + [ax.title]


@pytest.mark.parametrize("colors", [None, 40])
def test_blitted_frames_are_figure_png_with_the_layout_kept(colors):
    """blitted_frames gives the bytes figure_png gives for every frame, the first one's layout kept."""
    keys = [0, 3, 1, 4, 2]
    fig, _, draw, _ = _moving_figure()
    want = []
    for n, k in enumerate(keys):
        draw(k)
        want.append(widgets.figure_png(fig, dpi=73, colors=colors))
        if n == 0:
            fig.set_layout_engine("none")
    plt.close(fig)
    fig, ax, draw, moving = _moving_figure()
    canvas, dpi, engine = fig.canvas, fig.dpi, fig.get_layout_engine()
    got = widgets.blitted_frames(fig, draw, keys, moving, dpi=73, colors=colors)
    assert (fig.canvas, fig.dpi, fig.get_layout_engine()) == (canvas, dpi, engine)   # left as it was
    plt.close(fig)
    assert len(got) == len(keys) and got == want


def test_blitted_frames_of_a_cropped_figure_are_figure_png():
    with plt.rc_context({"savefig.bbox": "tight"}):
        fig, _, draw, moving = _moving_figure()
        got = widgets.blitted_frames(fig, draw, [0, 1], moving, dpi=50, colors=32)
        draw(1)
        assert got[1] == widgets.figure_png(fig, dpi=50, colors=32)
        plt.close(fig)
    with pytest.raises(ValueError, match="keys"):
        widgets.blitted_frames(fig, draw, [], moving)


# ------------------------------------------------------------------ frame_window

def test_frame_window_holds_every_frame_with_its_margin():
    # By hand: x spans -1..3 over the two sets, y spans -2..5.
    w = widgets.frame_window([[[0.0, 0.0], [3.0, -2.0]], [[-1.0, 5.0]]], margin=0.5)
    assert w == widgets.Window(-1.5, 3.5, -2.5, 5.5)
    assert widgets.frame_window([[[1.0, 2.0]]], margin=0).xmin == 1.0


@pytest.mark.parametrize("sets, margin, match", [
    ([], 0.5, "at least one point"),
    ([np.zeros((3, 3))], 0.5, r"shape \(n, 2\)"),
    ([[[0.0, np.nan]]], 0.5, "finite"),
    ([[[0.0, 0.0]]], -1.0, "margin"),
    ([[[0.0, 0.0]]], True, "margin"),
])
def test_frame_window_rejects_bad_input(sets, margin, match):
    with pytest.raises(ValueError, match=match):
        widgets.frame_window(sets, margin=margin)


def _gate_net(sigma0):
    """Chapter 7's slider: landmark A started 6 m ahead with sigma0^2 I; the net is every
    point whose noise-free measurement passes A's 99% gate. Returns (outline, S, z_hat)."""
    import lmlib

    R, gate, pose = lmlib.LESSON_R, lmlib.chi2_gate(0.99), np.zeros(3)
    mu, Sigma = lmlib.init_landmark_isotropic(pose, [6.0, 0.0], sigma0)
    H = lmlib.landmark_jacobian(pose, mu)
    S = H @ Sigma @ H.T + R
    t = np.linspace(0.0, 2.0 * np.pi, 721)
    z = [6.0, 0.0] + np.sqrt(gate) * (np.linalg.cholesky(S) @ np.vstack([np.cos(t), np.sin(t)])).T
    r = np.maximum(z[:, 0], 0.0)
    return np.column_stack([r * np.cos(z[:, 1]), r * np.sin(z[:, 1])]), S, gate


def _net_area_polar(S, gate, r0=6.0):
    """Area of the net by the polar integral of r dr dphi over the gate ellipse (r > 0):
    an independent route from counting grid cells."""
    P = np.linalg.inv(S)
    b = np.linspace(-np.sqrt(gate * S[1, 1]), np.sqrt(gate * S[1, 1]), 20001)
    disc = np.maximum((P[0, 1] * b) ** 2 - P[0, 0] * (P[1, 1] * b**2 - gate), 0.0)
    lo = np.maximum(r0 + (-P[0, 1] * b - np.sqrt(disc)) / P[0, 0], 0.0)
    hi = np.maximum(r0 + (-P[0, 1] * b + np.sqrt(disc)) / P[0, 0], 0.0)
    return float(np.trapezoid((hi**2 - lo**2) / 2.0, b))


def _grid_area(S, gate, window, step=0.05):
    xs = np.arange(window.xmin, window.xmax + 1e-9, step)
    ys = np.arange(window.ymin, window.ymax + 1e-9, step)
    X, Y = np.meshgrid(xs, ys)
    y = np.column_stack([np.hypot(X.ravel(), Y.ravel()) - 6.0, np.arctan2(Y.ravel(), X.ravel())])
    d2 = np.einsum("ni,ij,nj->n", y, np.linalg.inv(S), y)
    return float(np.sum(d2 <= gate) * step * step)


def test_a_window_fitted_to_the_largest_net_counts_all_of_it():
    """The sigma0 slider of chapter 7: with the window fitted to the sigma0 = 2 m net, the
    net's area counted on the grid equals the polar integral (about 117 m^2); the old fixed
    window (x 0.5..11.5, y -5..5) cut it to about 94 m^2."""
    outline, S, gate = _gate_net(2.0)
    exact = _net_area_polar(S, gate)
    assert 110.0 < exact < 125.0
    window = widgets.frame_window([outline, np.zeros((1, 2))], margin=0.5)
    assert _grid_area(S, gate, window) == pytest.approx(exact, rel=0.01)
    assert _grid_area(S, gate, widgets.Window(0.5, 11.5, -5.0, 5.0)) < 0.85 * exact
