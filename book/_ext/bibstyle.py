"""Sphinx extension: an author-year reference list that matches the in-text citations.

The book cites with ``bibtex_reference_style: author_year``, so a citation reads
"[Neira and Tardós, 2001]". sphinxcontrib-bibtex takes the labels of the reference list
from the pybtex formatting style, and pybtex's styles only make alphabetic ("[NT01]") or
numeric labels. This registers a formatting style ``authoryear``: entries sorted by
author, year and title, each labelled exactly as the in-text citation names it
("Neira and Tardós, 2001"; three or more authors "Thrun et al., 2005"; a letter after the
year when two entries would share a label). ``book/bibliography.md`` selects it with
``:style: authoryear``.

It also registers a referencing style ``authoryear`` (``bibtex_reference_style`` in
``_config.yml``): sphinxcontrib-bibtex's ``author_year`` with a semicolon between the
works of one citation, "[Montemerlo et al., 2002; Thrun et al., 2005, ch. 13]", where the
default comma would run into the comma between author and year.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from pybtex.plugin import register_plugin
from pybtex.richtext import Text
from pybtex.style.formatting.unsrt import Style as UnsrtStyle
from pybtex.style.labels import BaseLabelStyle
from sphinxcontrib.bibtex.plugin import register_plugin as register_bibtex_plugin
from sphinxcontrib.bibtex.style.referencing import BracketStyle
from sphinxcontrib.bibtex.style.referencing.author_year import AuthorYearReferenceStyle


def _last_name(person) -> str:
    return Text.from_latex(" ".join(person.prelast_names + person.last_names)).render_as("text")


def _authors(entry) -> str:
    persons = entry.persons.get("author") or entry.persons.get("editor") or []
    names = [_last_name(p) for p in persons]
    if not names:
        return entry.fields.get("key", entry.key)
    if len(names) == 1:
        return names[0]
    if len(names) == 2:
        return f"{names[0]} and {names[1]}"
    return f"{names[0]} et al."


class AuthorYearLabelStyle(BaseLabelStyle):
    """Label "Author, Year", "A and B, Year" or "A et al., Year" (suffix a, b on ties)."""

    def format_labels(self, sorted_entries):
        entries = list(sorted_entries)
        labels = [f"{_authors(e)}, {e.fields.get('year', 'n.d.')}" for e in entries]
        counts = Counter(labels)
        seen: Counter = Counter()
        for label in labels:
            if counts[label] > 1:
                seen[label] += 1
                yield label + "abcdefghijklmnopqrstuvwxyz"[seen[label] - 1]
            else:
                yield label


class AuthorYearStyle(UnsrtStyle):
    default_sorting_style = "author_year_title"
    default_label_style = "authoryear"


def _brackets() -> BracketStyle:
    return BracketStyle(sep="; ")


@dataclass
class SemicolonAuthorYearReferenceStyle(AuthorYearReferenceStyle):
    """Author-year citations, works separated by semicolons (textual and parenthetical)."""

    bracket_parenthetical: BracketStyle = field(default_factory=_brackets)
    bracket_textual: BracketStyle = field(default_factory=_brackets)


register_plugin("pybtex.style.labels", "authoryear", AuthorYearLabelStyle)
register_plugin("pybtex.style.formatting", "authoryear", AuthorYearStyle)
register_bibtex_plugin("sphinxcontrib.bibtex.style.referencing", "authoryear",
                       SemicolonAuthorYearReferenceStyle)


def setup(app):
    return {"parallel_read_safe": True, "parallel_write_safe": True}
