"""lmlib.booktools.glue: myst-nb's own output in the book; outside it no cell breaks, no figure is lost."""

import builtins
import sys

import matplotlib.pyplot as plt
import numpy as np
import pytest

from lmlib import booktools


def _without_myst_nb(monkeypatch):
    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "myst_nb" or name.startswith("myst_nb."):
            raise ImportError("no myst_nb here")
        return real(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "myst_nb", raising=False)
    monkeypatch.setattr(builtins, "__import__", fake)
    monkeypatch.setattr(booktools, "book_tooling_present", lambda: False)


def test_without_myst_nb_numbers_stay_quiet_and_figures_show(monkeypatch):
    shown = []
    import IPython.display

    monkeypatch.setattr(IPython.display, "display", lambda v: shown.append(v))
    _without_myst_nb(monkeypatch)
    assert booktools.glue("n", 3, display=False) is None
    booktools.glue("t", "text")                                   # display=True: shown
    fig = plt.figure()
    booktools.glue("f", fig, display=False)                        # a figure: always shown
    plt.close(fig)
    assert shown[0] == "text" and shown[1] is fig and len(shown) == 2


def _captured(monkeypatch, glue, *args, **kwargs):
    """What ``glue(*args, **kwargs)`` hands to IPython's display, as (args, kwargs)."""
    import IPython.display

    calls = []
    monkeypatch.setattr(IPython.display, "display", lambda *a, **k: calls.append((a, k)))
    import myst_nb.ext.glue as real

    monkeypatch.setattr(real, "ipy_display", lambda *a, **k: calls.append((a, k)))
    glue(*args, **kwargs)
    return calls


@pytest.mark.parametrize("value", [3, 0.123456789, np.float64(2.5), "text", [1, 2], "figure"])
@pytest.mark.parametrize("display", [True, False])
def test_glue_writes_what_myst_nb_writes(monkeypatch, value, display):
    """The light glue (no myst-nb import) against myst-nb's own, output for output."""
    from myst_nb import glue as myst_glue

    if value == "figure":
        value = plt.figure(figsize=(2, 1))
        value.add_subplot().plot([0, 1])
    ours = _captured(monkeypatch, booktools.glue, "key", value, display=display)
    theirs = _captured(monkeypatch, myst_glue, "key", value, display=display)
    if isinstance(value, plt.Figure):
        plt.close(value)
    assert ours == theirs and len(ours) == 1


def test_the_prefix_is_myst_nbs():
    import myst_nb.ext.glue

    assert booktools.GLUE_PREFIX == myst_nb.ext.glue.GLUE_PREFIX
    assert booktools.book_tooling_present()
