"""lmlib.booktools.glue outside the book: no myst_nb, yet no cell breaks and no figure is lost."""

import builtins
import sys

import matplotlib.pyplot as plt

from lmlib import booktools


def _without_myst_nb(monkeypatch):
    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "myst_nb" or name.startswith("myst_nb."):
            raise ImportError("no myst_nb here")
        return real(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "myst_nb", raising=False)
    monkeypatch.setattr(builtins, "__import__", fake)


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
