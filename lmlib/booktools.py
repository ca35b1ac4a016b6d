"""What the chapters need from their environment, with fallbacks outside the book.

The chapters run in three places: inside ``jupyter-book build`` (where ``myst_nb`` is
installed and ``glue`` stores values for the prose), in JupyterLab, Binder or Colab (where
``myst_nb`` may be missing), and as a notebook downloaded alone. ``glue`` here works in all
three: it writes what ``myst_nb.glue`` writes when myst-nb is installed, else it displays the value when
``display=True`` and always displays a matplotlib figure (which the book would have shown
through ``{glue:figure}``), so no cell breaks and no figure is lost for want of the book's
tooling.
"""

from __future__ import annotations

import importlib.util

# The key prefix under which myst-nb finds a value glued with display=False
# (``myst_nb.ext.glue.GLUE_PREFIX``; tests/test_booktools.py checks that they agree).
GLUE_PREFIX = "application/papermill.record/"


def book_tooling_present() -> bool:
    """Whether myst-nb is installed, i.e. whether glued values can reach the prose.

    Asked of the import system without importing myst-nb: importing it pulls in Sphinx,
    about 2 s of CPU in every chapter's kernel.
    """
    return importlib.util.find_spec("myst_nb") is not None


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

    Where myst-nb is installed this writes exactly the output ``myst_nb.glue`` writes
    (the value's display formats, under :data:`GLUE_PREFIX` when hidden, with a
    ``scrapbook`` entry in the metadata naming it), without importing myst-nb.
    """
    from IPython.display import display as _display

    if not book_tooling_present():
        # Outside the book's tooling (Colab, a bare Jupyter): nothing will place the value
        # into prose, so a figure the book would show through {glue:figure} is shown here.
        if display or _is_figure(value):
            _display(value)
        return None
    from IPython.core.formatters import format_display_data

    bundle, metadata = format_display_data(value)
    prefix = "" if display else GLUE_PREFIX
    metadata["scrapbook"] = {"name": name, "mime_prefix": prefix}
    _display({prefix + mime: data for mime, data in bundle.items()}, raw=True, metadata=metadata)
    return None


def roundoff_bound(value, bound: float = 1e-12) -> float:
    """The bound a round-off-sized number stays below, for the prose; checked here.

    A difference that is pure round-off (two routes to the same matrix, say) changes by
    factors of ten from one CPU to the next, so the book never prints or glues its value:
    it states ``bound`` and this function checks the claim on every run.

    Parameters
    ----------
    value : float or array_like
        The round-off-sized quantity (its largest absolute entry is checked).
    bound : float
        What the text says it stays below (default 1e-12).

    Returns
    -------
    float
        ``bound``, to glue or print in place of the value.

    Raises
    ------
    ValueError
        If the largest ``|value|`` is not below ``bound``: the sentence would be false.
    """
    import numpy as np

    worst = float(np.max(np.abs(value)))
    if not worst < bound:
        raise ValueError(f"value {worst:.1e} is not below bound {bound:.0e}: the text's claim fails")
    return float(bound)


#: Digits and minus sign as Unicode superscripts, for exponents in prose.
_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074"
                                            "\u2075\u2076\u2077\u2078\u2079")


def sci_text(value: float, digits: int = 0) -> str:
    """A number in scientific notation as prose writes it: ``10⁻¹²``, ``8.7 × 10⁻⁶``.

    For glued numbers in a sentence, where ``1e-12`` or ``inf`` would read as code.
    ``digits`` is the number of decimals of the mantissa. Numbers between 0.1 and 99 are
    written as plain decimals with as many significant digits (``0.74``), zero as ``0``;
    infinities and NaN become ``"infinity"``, ``"minus infinity"`` and ``"not a number"``.
    """
    import math

    value = float(value)
    if math.isnan(value):
        return "not a number"
    if math.isinf(value):
        return "infinity" if value > 0 else "minus infinity"
    if value == 0:
        return "0"
    minus = "\u2212"                       # a typographic minus, as in the superscript
    mantissa, exponent = f"{value:.{int(digits)}e}".split("e")
    exponent = int(exponent)
    if -1 <= exponent <= 1:                 # 0.74, 1.1, 10: plain decimals read better
        plain = f"{float(mantissa) * 10.0**exponent:.{max(int(digits) - exponent, 0)}f}"
        return plain.replace("-", minus)
    power = "10" + str(exponent).translate(_SUPERSCRIPT)
    if float(mantissa) == 1.0:
        return power
    return mantissa.replace("-", minus) + " \u00d7 " + power


def _is_figure(value) -> bool:
    return type(value).__name__ == "Figure" and type(value).__module__.startswith("matplotlib")
