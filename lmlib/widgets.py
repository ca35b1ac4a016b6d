"""Interactive figures that need no kernel: precomputed frames behind a slider or a player.

The published book is static HTML, read offline and from ``file://``. A figure the reader
can move therefore cannot ask Python for a new frame; instead the chapter computes every
frame when it executes and ships them in the page:

* :func:`frame_slider`: a row of frames (PNG images) with an ``<input type="range">``
  slider and a caption per frame: the reader moves a parameter and sees its effect.
* :func:`frame_player`: the same frames with play/pause and step buttons: an animation.
* :func:`frame_window`: the one pair of axis limits that holds what every frame draws, so
  that the frames share a scale and none of them clips its content.
* :func:`animation_html`: a matplotlib animation as matplotlib's own JavaScript player
  (``FuncAnimation.to_jshtml``), frames embedded, with a size check. Its frames are
  full-colour PNGs, about four times heavier than :func:`frame_player`'s quantised ones.

The frames come from :func:`figure_png`, or, for an animation in which only a few artists
move, from :func:`blitted_frames` (the same pixels, the static part rendered once).

Both return an ``IPython.display.HTML`` object whose markup is self-contained: inline
images (``data:`` URLs), an inline script, no network. :func:`html_size` says how many
bytes a page gains, so a chapter can state it.
"""

from __future__ import annotations

import base64
import html
import io
import json
import re
from typing import NamedTuple

import numpy as np

#: Largest page weight one interactive figure may add, in bytes (2 MB).
MAX_BYTES = 2_000_000
#: A quantised palette entry this close to white in every channel is drawn as white.
_NEAR_WHITE = 252


def figure_png(fig, dpi: int = 96, colors: int | None = None) -> bytes:
    """PNG bytes of a matplotlib figure, at ``dpi`` (the book column is 6.3 in = 605 px at 96).

    ``colors`` quantises the image (fast octree, near-white drawn as white) to a palette
    of that many colours: line art loses nothing visible at 64 and the file shrinks
    about fourfold, which is what lets an animation of dozens of frames ship inside a page.
    """
    if colors is not None and (isinstance(colors, bool) or not isinstance(colors, int)
                               or not 2 <= colors <= 256):
        raise ValueError(f"colors must be an int in [2, 256] or None, got {colors!r}")
    buf = io.BytesIO()
    if colors is None:
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
        return buf.getvalue()
    from PIL import Image

    # The raw RGBA pixels, the very pixels a PNG of the figure would hold: encoding a PNG
    # only to decode it again cost a third of an animation's time.
    fig.savefig(buf, format="rgba", dpi=dpi)
    width, height = (int(v) for v in fig.get_size_inches() * dpi)   # Agg's canvas truncates
    if buf.getbuffer().nbytes == 4 * width * height:
        img = Image.frombuffer("RGBA", (width, height), buf.getbuffer(), "raw", "RGBA", 0, 1)
    else:  # cropped (savefig.bbox = "tight"): the size is only known from a PNG
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
        img = Image.open(buf)
    return _png_of_image(img, colors)


def _png_of_image(img, colors: int) -> bytes:
    # One home for the quantised encoding: figure_png and blitted_frames give the same bytes.
    from PIL import Image

    img = img.convert("RGB")
    # Fast octree, not median cut: on chapter 10's frames it keeps the outcome colours exact
    # (median cut moved them by up to 88 of 255) with a smaller worst pixel error, in about
    # a third of the time. Its bucket for white is (254, 254, 254); snap such near-white
    # entries back to the page's white so that a frame's background is the page's.
    small = img.quantize(colors=colors, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    palette = np.asarray(small.getpalette(), dtype=np.uint8).reshape(-1, 3)
    palette[(palette >= _NEAR_WHITE).all(axis=1)] = 255
    small.putpalette(palette.ravel().tolist())
    out = io.BytesIO()
    # zlib level 8, not 9 (optimize=True): an animation's frames come out 1.5 % larger in a
    # third of the time (level 9 was a quarter of a 71-frame animation's cost); same pixels.
    small.save(out, format="PNG", compress_level=8)
    return out.getvalue()


def blitted_frames(fig, draw, keys, moving, *, dpi: int = 96, colors: int | None = None) -> list[bytes]:
    """PNG frames of one figure of which only a few artists change: :func:`figure_png` per frame, faster.

    ``draw(key)`` sets the figure up for one frame; it may change only the artists listed in
    ``moving`` (their data, colours, visibility, text). The first frame is rendered in full
    by :func:`figure_png`, which also lays the figure out; that layout is then kept, the
    figure without the moving artists (axes, grid, ticks, labels) is rendered once as the
    background, and every later frame is that background with only the moving artists drawn
    over it (Agg blitting), in a full render's order (by zorder; ties in the given order, so
    list them in the order they were added). Every static artist must be drawn before
    every moving one (lower zorder, as the axes, grid and ticks are below the lines); then
    each frame holds the very pixels :func:`figure_png` gives with the layout kept.
    Artists drawn above something that moves, such as the spines over the lines, belong in
    ``moving``.

    Returns the frames as PNG bytes, one per key. The figure keeps its canvas, dpi and
    layout engine. Under ``savefig.bbox = "tight"`` every frame is cropped to its own extent,
    so there is no fixed background: each frame is then plain :func:`figure_png`.
    """
    import matplotlib
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    keys, moving = list(keys), list(moving)
    if not keys:
        raise ValueError("keys must name at least one frame")
    if matplotlib.rcParams["savefig.bbox"] == "tight":     # cropped frames: no fixed canvas
        return [draw(key) or figure_png(fig, dpi=dpi, colors=colors) for key in keys]
    order = sorted(range(len(moving)), key=lambda i: moving[i].get_zorder())   # stable
    moving = [moving[i] for i in order]
    draw(keys[0])
    frames = [figure_png(fig, dpi=dpi, colors=colors)]        # lays the figure out
    if len(keys) == 1:
        return frames
    canvas, engine, fig_dpi = fig.canvas, fig.get_layout_engine(), fig.dpi
    try:
        fig.set_layout_engine("none")                         # keep the first frame's layout
        agg = FigureCanvasAgg(fig)                            # no window to resize with the dpi
        fig.dpi = dpi
        shown = [a for a in moving if a.get_visible()]
        for artist in shown:
            artist.set_visible(False)
        agg.draw()
        background = agg.copy_from_bbox(fig.bbox)
        for artist in shown:
            artist.set_visible(True)
        renderer = agg.get_renderer()
        for key in keys[1:]:
            draw(key)
            agg.restore_region(background)
            for artist in moving:
                artist.draw(renderer)                         # nothing if it is hidden
            if colors is None:                                # as savefig writes a PNG
                out = io.BytesIO()
                matplotlib.image.imsave(out, agg.buffer_rgba(), format="png", dpi=dpi,
                                        metadata={"Software": None})
                frames.append(out.getvalue())
            else:
                frames.append(_png_of_image(Image.fromarray(np.asarray(agg.buffer_rgba())), colors))
    finally:
        fig.dpi = fig_dpi
        fig.set_canvas(canvas)
        fig.set_layout_engine(engine if engine is not None else "none")
    return frames


def _slug(name: str) -> str:
    if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9-]{0,40}", name):
        raise ValueError(f"name must be a short lowercase id such as 'gate-slider' (letters, digits, "
                         f"hyphens), got {name!r}")
    return name


class Window(NamedTuple):
    """Axis limits in data units (metres in the book's maps)."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float


def frame_window(point_sets, *, margin: float = 0.5) -> Window:
    """The smallest axis-aligned window that holds every frame's points, plus a margin.

    A slider's frames share one set of axes (so the reader compares them at one scale); the
    window must then follow the largest frame's content, or that frame is clipped and any
    area read off it is too small.

    Parameters
    ----------
    point_sets : sequence of array_like, each shape (n_k, 2)
        What each frame draws (outlines, markers), in data units.
    margin : float >= 0
        Space added on every side, in data units.

    Returns
    -------
    Window
        ``min(x) - margin, max(x) + margin, min(y) - margin, max(y) + margin`` over all the
        points.

    Raises
    ------
    ValueError
        When no point is given, a set is not of shape (n, 2), a point is not finite, or the
        margin is negative or not finite.
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float, np.floating)) \
            or not np.isfinite(margin) or margin < 0:
        raise ValueError(f"margin must be a finite number >= 0 (data units), got {margin!r}")
    sets = [np.asarray(p, dtype=float) for p in point_sets]
    for k, p in enumerate(sets):
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"point_sets[{k}] must have shape (n, 2), got shape {p.shape}")
    pts = np.concatenate(sets) if sets else np.zeros((0, 2))
    if len(pts) == 0:
        raise ValueError("point_sets must hold at least one point")
    if not np.all(np.isfinite(pts)):
        raise ValueError("point_sets must hold finite coordinates only")
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    return Window(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def frame_slider(name: str, frames, labels, *, title: str, initial: int = 0, alt: str = ""):
    """A slider over precomputed images: the figure changes as the reader drags it.

    Parameters
    ----------
    name : str
        A page-unique id (lowercase letters, digits, hyphens); the browser test finds the
        slider by it (``data-lmlib-slider="<name>"``).
    frames : sequence of bytes
        PNG images, one per slider position (see :func:`figure_png`).
    labels : sequence of str
        The caption shown under the image for each position (e.g. ``"gamma = 9.21"``).
    title : str
        The slider's label: what the reader is moving.
    initial : int
        The position shown first.
    alt : str
        Alternative text for the image (what the figure shows).

    Returns
    -------
    IPython.display.HTML
    """
    from IPython.display import HTML

    name = _slug(name)
    uris, labels = _check_frames(frames, labels)
    if isinstance(initial, bool) or not isinstance(initial, int) or not 0 <= initial < len(uris):
        raise ValueError(f"initial must be an index in [0, {len(uris)}), got {initial!r}")
    # The frames live in a JSON array in the page; the script swaps the image's src.
    markup = f"""<div class="lmlib-slider" data-lmlib-slider="{name}">
<img src="{uris[initial]}" alt="{html.escape(alt or title)}" style="max-width:100%;height:auto;display:block">
<label style="display:flex;align-items:center;gap:0.6em;flex-wrap:wrap;margin-top:0.3em">
<span>{html.escape(title)}</span>
<input type="range" min="0" max="{len(uris) - 1}" step="1" value="{initial}"
 aria-label="{html.escape(title)}" aria-valuetext="{html.escape(labels[initial])}"
 style="flex:1 1 12em;min-width:8em">
<output>{html.escape(labels[initial])}</output>
</label>
<script type="application/json">{json.dumps({"frames": uris, "labels": labels})}</script>
<script>
(function () {{
  // Bind every copy of this slider not bound yet (a notebook front end may render it twice;
  // document.currentScript is not set everywhere scripts in outputs run).
  document.querySelectorAll('[data-lmlib-slider="{name}"]').forEach(function (box) {{
    if (box.dataset.bound) return;
    box.dataset.bound = "1";
    var data = JSON.parse(box.querySelector('script[type="application/json"]').textContent);
    var img = box.querySelector("img"), input = box.querySelector("input"), out = box.querySelector("output");
    input.addEventListener("input", function () {{
      var k = parseInt(input.value, 10);
      img.src = data.frames[k];
      out.textContent = data.labels[k];
      input.setAttribute("aria-valuetext", data.labels[k]);   // read out as the value, not "6"
    }});
  }});
}})();
</script>
</div>"""
    if len(markup) > MAX_BYTES:
        raise ValueError(f"the slider's frames weigh {len(markup)} bytes, over {MAX_BYTES}: use fewer "
                         f"frames or a lower dpi")
    return HTML(markup)


def _check_frames(frames, labels):
    frames, labels = list(frames), [str(s) for s in labels]
    if not frames or len(frames) != len(labels):
        raise ValueError(f"frames and labels must be non-empty and of one length, got {len(frames)} "
                         f"frames and {len(labels)} labels")
    if not all(isinstance(f, (bytes, bytearray)) and f[:8] == b"\x89PNG\r\n\x1a\n" for f in frames):
        raise TypeError("frames must be PNG images as bytes (see lmlib.widgets.figure_png)")
    return ["data:image/png;base64," + base64.b64encode(f).decode("ascii") for f in frames], labels


def _icon(path: str) -> str:
    """An inline SVG icon (no font needed: the glyphs U+23EE and U+23F8 are in no common font)."""
    return ('<svg viewBox="0 0 16 16" width="16" height="16" aria-hidden="true" focusable="false" '
            f'style="display:block"><path d="{path}" fill="currentColor"/></svg>')


#: The player's controls: skip to start, step back, play, pause, step forward.
_ICONS = {
    "first": _icon("M3 3h2v10H3zM14 3v10L6 8z"),
    "prev": _icon("M12 3v10L4 8z"),
    "play": _icon("M4 3v10l9-5z"),
    "pause": _icon("M4 3h3v10H4zM9 3h3v10H9z"),
    "next": _icon("M4 3v10l8-5zM11 3h2v10h-2z"),
}


def frame_player(name: str, frames, labels, *, title: str, interval_ms: int = 400, alt: str = ""):
    """An animation from precomputed frames: play/pause, step buttons and a scrubber.

    Like :func:`frame_slider` (same arguments) with a player's controls; the frames are
    inline PNGs (quantise them with ``figure_png(..., colors=64)`` to keep the page light).
    The browser test finds it by ``data-lmlib-player="<name>"``.

    Returns
    -------
    IPython.display.HTML
    """
    from IPython.display import HTML

    name = _slug(name)
    uris, labels = _check_frames(frames, labels)
    if isinstance(interval_ms, bool) or not isinstance(interval_ms, int) or interval_ms < 20:
        raise ValueError(f"interval_ms must be an int >= 20, got {interval_ms!r}")
    style = "font:inherit;padding:0.2em 0.5em;cursor:pointer;line-height:0"
    controls = "\n".join(
        f'<button type="button" data-act="{act}" style="{style}" aria-label="{label}" '
        f'title="{label}"{extra}>{_ICONS[act]}</button>'
        for act, label, extra in (("first", "first frame", ""), ("prev", "previous frame", ""),
                                  ("play", "play", ' aria-pressed="false"'),
                                  ("next", "next frame", "")))
    markup = f"""<div class="lmlib-player" data-lmlib-player="{name}">
<img src="{uris[0]}" alt="{html.escape(alt or title)}" style="max-width:100%;height:auto;display:block">
<div style="display:flex;align-items:center;gap:0.4em;flex-wrap:wrap;margin-top:0.3em">
{controls}
<input type="range" min="0" max="{len(uris) - 1}" step="1" value="0" aria-label="{html.escape(title)}"
 aria-valuetext="{html.escape(labels[0])}" style="flex:1 1 10em;min-width:6em">
<output>{html.escape(labels[0])}</output>
</div>
<script type="application/json">{json.dumps({"frames": uris, "labels": labels})}</script>
<script>
(function () {{
  document.querySelectorAll('[data-lmlib-player="{name}"]').forEach(function (box) {{
    if (box.dataset.bound) return;
    box.dataset.bound = "1";
    var data = JSON.parse(box.querySelector('script[type="application/json"]').textContent);
    var img = box.querySelector("img"), input = box.querySelector("input"), out = box.querySelector("output");
    var play = box.querySelector('[data-act="play"]'), timer = null, n = data.frames.length;
    function show(k) {{
      k = Math.max(0, Math.min(n - 1, k));
      input.value = k; img.src = data.frames[k]; out.textContent = data.labels[k];
      input.setAttribute("aria-valuetext", data.labels[k]);
    }}
    function playing(on) {{     // the button says what it will do, and that it is pressed
      play.innerHTML = on ? {json.dumps(_ICONS["pause"])} : {json.dumps(_ICONS["play"])};
      play.setAttribute("aria-label", on ? "pause" : "play");
      play.setAttribute("title", on ? "pause" : "play");
      play.setAttribute("aria-pressed", on ? "true" : "false");
    }}
    function stop() {{ if (timer) {{ clearInterval(timer); timer = null; playing(false); }} }}
    input.addEventListener("input", function () {{ stop(); show(parseInt(input.value, 10)); }});
    box.querySelector('[data-act="first"]').addEventListener("click", function () {{ stop(); show(0); }});
    box.querySelector('[data-act="prev"]').addEventListener("click", function () {{
      stop(); show(parseInt(input.value, 10) - 1); }});
    box.querySelector('[data-act="next"]').addEventListener("click", function () {{
      stop(); show(parseInt(input.value, 10) + 1); }});
    play.addEventListener("click", function () {{
      if (timer) {{ stop(); return; }}
      if (parseInt(input.value, 10) >= n - 1) show(0);
      playing(true);
      timer = setInterval(function () {{
        var k = parseInt(input.value, 10) + 1;
        if (k >= n) {{ stop(); return; }}
        show(k);
      }}, {interval_ms});
    }});
  }});
}})();
</script>
</div>"""
    if len(markup) > MAX_BYTES:
        raise ValueError(f"the player's frames weigh {len(markup)} bytes, over {MAX_BYTES}: use fewer "
                         f"frames, fewer colours or a lower dpi")
    return HTML(markup)


def animation_html(anim, *, max_bytes: int = MAX_BYTES):
    """A matplotlib animation as a self-contained JavaScript player (frames inline).

    Parameters
    ----------
    anim : matplotlib.animation.Animation
    max_bytes : int
        Refuse a player heavier than this (the page must stay light).

    Returns
    -------
    IPython.display.HTML
    """
    import matplotlib
    from IPython.display import HTML

    with matplotlib.rc_context({"animation.embed_limit": max_bytes / 1e6 * 1.5}):
        markup = anim.to_jshtml(default_mode="once")
    if len(markup) > max_bytes:
        raise ValueError(f"the animation weighs {len(markup)} bytes, over {max_bytes}: use fewer "
                         f"frames, a smaller figure or a lower dpi")
    return HTML(markup)


def html_size(obj) -> int:
    """Bytes of markup an HTML object adds to the page."""
    data = getattr(obj, "data", obj)
    if not isinstance(data, str):
        raise TypeError(f"obj must be an IPython HTML object or a string, got {type(obj).__name__}")
    return len(data.encode("utf-8"))
