"""What the chapters need from their environment, with fallbacks outside the book.

The chapters run in three places: inside ``jupyter-book build`` (where ``myst_nb`` is
installed and ``glue`` stores values for the prose), in JupyterLab, Binder or Colab (where
``myst_nb`` may be missing), and as a notebook downloaded alone. ``glue`` here works in all
three: it is ``myst_nb.glue`` when that is importable, else it displays the value when
``display=True`` and always displays a matplotlib figure (which the book would have shown
through ``{glue:figure}``), so no cell breaks and no figure is lost for want of the book's
tooling.
"""

from __future__ import annotations


def glue(name: str, value, display: bool = True):
    """Store ``value`` under ``name`` for the book's ``{glue}`` roles, or show it.

    Parameters
    ----------
    name : str
        The key the chapter's prose refers to (``{glue:text}`name```).
    value : object
        What to store: a number, a string, a figure.
    display : bool
        Whether the value is also shown in the cell's output.
    """
    try:
        from myst_nb import glue as _glue
    except ImportError:
        # Outside the book's tooling (Colab, a bare Jupyter): nothing will place the value
        # into prose, so a figure the book would show through {glue:figure} is shown here.
        if display or _is_figure(value):
            from IPython.display import display as _display

            _display(value)
        return None
    return _glue(name, value, display=display)


def _is_figure(value) -> bool:
    return type(value).__name__ == "Figure" and type(value).__module__.startswith("matplotlib")
