"""Copy flags: how much of each graded function is the solution's, lmlib's or a classmate's.

The engine is copydetect's (winnowing fingerprints over tokenised code, the method of
MOSS: Schleimer, Wilkerson and Aiken, SIGMOD 2003).  Every graded function of a
submission becomes one *unit*: its code followed by the code of the helper functions
of the notebook it uses, in the order it first names them (so reordering helpers in
the cell changes nothing), each as ``ast.unparse`` writes it without its docstring.
copydetect tokenises a unit with pygments and
replaces every name by ``V``, every string by ``S`` and drops comments and whitespace,
so renaming variables, editing comments or docstrings and reformatting do not change
it; an inserted line (``_ = None``) only breaks the k-grams that overlap it.  The
fingerprints are the hashes of all k-grams of :data:`NOISE` characters of the filtered
text (copydetect's default noise and guarantee thresholds, 25 and 25: a window of one,
so every k-gram is kept).  Keeping every k-gram also makes the result independent of
Python's per-process string-hash salt, which copydetect's winnowing would otherwise let
choose the fingerprints: the same inputs give the same file.

Fingerprints of the exercise's template (the solution's graded cells with the solution
regions stubbed out, exactly as students receive them) are boilerplate and removed, so
the signature and docstring the course hands out count for nothing.

Each unit is compared with

* the solution's unit of the same function (``kind="solution"``),
* every function of lmlib's source (``kind="lmlib"``; the best match is reported),
* the same function of every other submission of the batch (``kind="submission"``).

The score of a pair is copydetect's similarity, the share of a unit's fingerprinted
characters that lie in copied passages, taken for the unit that shares more (a copy
padded with inert lines still shows as the original's share).  A pair is *flagged*
when its score reaches :data:`THRESHOLD` and the copied passages cover at least
:data:`MIN_MATCH` filtered characters (a few shared lines of ``np.asarray`` are not a
copy).  Nothing is zeroed: a flag is a hint for a human, not a verdict.  Measured on
ex03 (tests/test_grading_similarity.py): copies of the solution or of a classmate with
renamed variables, inert lines, new comments or reordered helpers score 0.95 to 1; two
honest independent solutions score 0.12 and 0.18 against the solution and less than
0.35 against each other.
"""

from __future__ import annotations

import ast
import csv
import functools
import importlib.util
import io
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .notebook import NotebookError, graded_cells

ROOT = Path(__file__).resolve().parents[1]
LMLIB_DIR = Path(importlib.util.find_spec("lmlib").origin).resolve().parent

NOISE = 25          # copydetect's noise threshold k: the shortest match that counts, chars
WINDOW = 1          # winnowing window (guarantee threshold - noise threshold + 1)
THRESHOLD = 0.7     # flag a pair at this score or above ...
MIN_MATCH = 100     # ... when the copied passages cover at least this many filtered chars
SCORE_DIGITS = 3


class Unit(NamedTuple):
    """One graded function of one submission, as the text copydetect compares."""

    exercise: str
    function: str
    text: str


class Match(NamedTuple):
    """A scored pair: a unit of ``submission`` against ``other``.

    ``kind``: ``"solution"``, ``"lmlib"`` or ``"submission"``; ``other`` is the
    solution's notebook, lmlib's ``module.function`` or the other submission's index;
    ``score`` in [0, 1]; ``matched``: filtered characters in copied passages.
    """

    exercise: str
    function: str
    submission: int
    kind: str
    other: object
    score: float
    matched: int
    flagged: bool


class SimilarityReport(NamedTuple):
    """Every scored pair of a batch, and the flags of each submission (same order)."""

    matches: tuple
    flags: tuple


# --- units --------------------------------------------------------------------------------

def _functions(sources: Iterable[str]) -> dict:
    """``{name: (FunctionDef, source)}`` over cells run in order (a later ``def`` wins,
    as it would when the cells run); a cell that does not parse adds nothing."""
    out: dict = {}
    for src in sources:
        try:
            tree = ast.parse(src)
        except (SyntaxError, ValueError, RecursionError, MemoryError):
            continue
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[node.name] = (node, src)
    return out


def _names_used(fn) -> list:
    """Names ``fn`` reads, in order of first appearance in its source."""
    seen: dict = {}
    nodes = [n for n in ast.walk(fn) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)]
    for n in sorted(nodes, key=lambda n: (n.lineno, n.col_offset)):
        seen.setdefault(n.id, None)
    return list(seen)


def unit_text(name: str, functions: Mapping, graded: Iterable[str] = ()) -> str | None:
    """The text of the unit of function ``name``: its source, then the sources of the
    notebook's helpers it uses (transitively, in order of first use; other graded
    functions excluded, they are units of their own); None when ``name`` is not defined."""
    if name not in functions:
        return None
    skip = set(graded) - {name}
    order, stack = [], [name]
    while stack:
        current = stack.pop()
        if current in order or current in skip or current not in functions:
            continue
        order.append(current)
        # Depth first, in order of first use: push in reverse.
        stack += reversed([n for n in _names_used(functions[current][0]) if n not in order])
    return "\n\n".join(_canonical(functions[fname][0]) for fname in order) + "\n"


def _canonical(fn) -> str:
    """``fn``'s code as ``ast.unparse`` writes it, docstrings left out: formatting,
    comments and redundant parentheses are gone before copydetect sees it, and the long
    docstrings (the template's, for students) cost no tokenising time.  The tree is
    changed in place (it is ours, parsed for this; once per node)."""
    for node in ast.walk(fn):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                and not getattr(node, "_lmgrade_bare", False)):
            node._lmgrade_bare = True
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]
            node.decorator_list = []
    return ast.unparse(fn)


def notebook_units(exercise, sources: Iterable[str]) -> dict:
    """``{function: text}`` for each of ``exercise.functions`` defined in ``sources``."""
    functions = _functions(sources)
    out = {}
    for name in exercise.functions:
        text = unit_text(name, functions, exercise.functions)
        if text is not None:
            out[name] = text
    return out


def _safe_units(exercise, path) -> dict:
    """:func:`notebook_units` of a submitted notebook; nothing for one that defeats the
    parser or the tokeniser (a flag is a hint, never a reason to fail the batch)."""
    try:
        return notebook_units(exercise, _cells(path))
    except Exception:  # noqa: BLE001 - hostile text: no units, no flags, the row stands
        return {}


def _cells(path) -> list:
    try:
        cells, _ = graded_cells(path)
    except (NotebookError, OSError, RecursionError):
        return []
    return [src for _, src in cells]


# --- the engine ------------------------------------------------------------------------------

def engine_problem() -> str | None:
    """Why copydetect cannot run here (a sentence saying what to do), or None."""
    try:
        import copydetect  # noqa: F401
    except ImportError as exc:
        return (f"the copy-similarity engine copydetect cannot be imported ({exc}): "
                "pip install -r requirements.txt (or copydetect alone), or grade with "
                "--no-similarity (similarity=False)")
    return None


def fingerprint(text: str, boilerplate=frozenset()):
    """copydetect's fingerprint of Python ``text`` with the ``boilerplate`` hashes removed.

    Removed here rather than by copydetect's own ``boilerplate=`` argument, whose
    ``np.intersect1d(..., assume_unique=True)`` also drops k-grams that merely repeat
    within the text.
    """
    from copydetect import CodeFingerprint
    from copydetect.utils import get_token_coverage

    fp = CodeFingerprint("unit.py", NOISE, WINDOW, fp=io.StringIO(text), language="python")
    if boilerplate:
        fp.hashes = fp.hashes - boilerplate
        fp.hash_idx = {h: i for h, i in fp.hash_idx.items() if h not in boilerplate}
        fp.token_coverage = get_token_coverage(fp.hash_idx, fp.k, len(fp.filtered_code))
    # Arrays once here rather than lists turned into arrays in every comparison (the
    # same values: compare_files concatenates them).
    fp.hash_idx = {h: np.asarray(i, dtype=np.int64) for h, i in fp.hash_idx.items()}
    return fp


def compare(fp_a, fp_b) -> tuple:
    """``(score, matched)``: copydetect's similarity of the pair, the larger of the two
    shares, and the filtered characters in copied passages (of that unit)."""
    from copydetect import compare_files

    if not fp_a.hashes or not fp_b.hashes:
        return 0.0, 0
    overlap, (sim_a, sim_b), slices = compare_files(fp_a, fp_b)
    if overlap == 0:
        return 0.0, 0
    # compare_files returns the slices mapped back to the raw text; the filtered lengths
    # are the shares times the coverage.
    share_a, share_b = float(sim_a), float(sim_b)
    if share_a >= share_b:
        return round(share_a, SCORE_DIGITS), int(round(share_a * fp_a.token_coverage))
    return round(share_b, SCORE_DIGITS), int(round(share_b * fp_b.token_coverage))


def flagged(score: float, matched: int, threshold: float = THRESHOLD) -> bool:
    return score >= threshold and matched >= MIN_MATCH


# --- references --------------------------------------------------------------------------------

def default_solutions() -> Path | None:
    """The repository's ``solutions/`` beside lmlib, or None (lmlib installed alone)."""
    folder = ROOT / "solutions"
    return folder if folder.is_dir() else None


@functools.lru_cache(maxsize=64)
def _solution_cells(solutions: Path | None, notebook: str) -> tuple:
    if solutions is None:
        return ()
    return tuple(_cells(Path(solutions) / notebook))


def template_cells(exercise, solutions: Path | None) -> list:
    """The exercise's graded cells as students receive them (solution regions stubbed)."""
    from .make_exercises import SolutionMarkupError, stub_code

    out = []
    for src in _solution_cells(solutions, exercise.notebook):
        try:
            out.append(stub_code(src, exercise.id))
        except SolutionMarkupError:
            continue
    if not out:
        template = ROOT / "exercises" / exercise.notebook
        out = _cells(template) if template.is_file() else []
    return out


def boilerplate(exercise, solutions: Path | None) -> frozenset:
    """Hashes of the template's functions, written as units are (:func:`_canonical`):
    what every student starts from."""
    functions = _functions(template_cells(exercise, solutions))
    return frozenset().union(*[fingerprint(_canonical(node)).hashes
                               for node, _ in functions.values()])


@functools.lru_cache(maxsize=1)
def _lmlib_sources() -> tuple:
    """``((module.function, text), ...)`` for every function of lmlib's source."""
    out = []
    for path in sorted(LMLIB_DIR.rglob("*.py")):
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            continue
        module = ".".join(("lmlib", *path.relative_to(LMLIB_DIR).with_suffix("").parts))
        for name, (node, _) in sorted(_functions([text]).items()):
            out.append((f"{module}.{name}", _canonical(node) + "\n"))
    return tuple(out)


@functools.lru_cache(maxsize=1)
def _lmlib_index():
    return _Index((label, fingerprint(text)) for label, text in _lmlib_sources())


class _Index:
    """An inverted index from fingerprint hash to the references holding it."""

    def __init__(self, items):
        self.items = list(items)                     # [(label, fingerprint)]
        self.where: dict = {}
        for k, (_, fp) in enumerate(self.items):
            for h in fp.hashes:
                self.where.setdefault(h, []).append(k)

    def best(self, fp, top: int = 5):
        """``(label, score, matched)`` of the best of the ``top`` references sharing most
        hashes with ``fp`` (ties: first label), or None."""
        counts: dict = {}
        for h in fp.hashes:
            for k in self.where.get(h, ()):
                counts[k] = counts.get(k, 0) + 1
        if not counts:
            return None
        candidates = sorted(counts, key=lambda k: (-counts[k], self.items[k][0]))[:top]
        scored = [(self.items[k][0], *compare(fp, self.items[k][1])) for k in candidates]
        return max(scored, key=lambda s: (s[1], s[2]))      # the first of equals


# --- a batch -----------------------------------------------------------------------------------

def compare_batch(notebooks: list, exercises: Mapping, *, solutions: Path | None = None,
                  threshold: float = THRESHOLD, lmlib: bool = True) -> SimilarityReport:
    """Score every graded function of every submission against the solution, lmlib and
    the same function of every other submission.

    Parameters
    ----------
    notebooks : list of mapping
        Per submission, ``{exercise id: notebook path}`` (the notebooks that were graded).
    exercises : mapping
        ``{exercise id: Exercise}``.
    solutions : folder of the worked notebooks, optional
        Compared with, and the source of the template (boilerplate).  None: lmlib and
        the batch only, with ``exercises/`` beside lmlib as the template when present.
    threshold : float
        The score in [0, 1] at which a pair is flagged.
    lmlib : bool
        Compare with lmlib's source too.

    Returns
    -------
    SimilarityReport
        ``matches``: a solution and an lmlib row per unit, and each pair of submissions
        whose score reaches ``threshold / 2``; ``flags``: per submission, its flag texts.
    """
    if not 0.0 < float(threshold) <= 1.0:
        raise ValueError(f"threshold must be a share in (0, 1], got {threshold!r}")
    threshold = float(threshold)
    solutions = Path(solutions) if solutions is not None else None
    lm_index = _lmlib_index() if lmlib else None
    matches, flags = [], [[] for _ in notebooks]
    for ex_id in sorted(exercises):
        exercise = exercises[ex_id]
        paths = {i: nbs[ex_id] for i, nbs in enumerate(notebooks) if ex_id in nbs}
        if not paths:
            continue
        bp = boilerplate(exercise, solutions)
        units = {i: _safe_units(exercise, p) for i, p in paths.items()}
        reference = notebook_units(exercise, _solution_cells(solutions, exercise.notebook))
        for name in exercise.functions:
            fps = {i: fingerprint(u[name], bp) for i, u in units.items() if name in u}
            ref = fingerprint(reference[name], bp) if name in reference else None
            for i, fp in sorted(fps.items()):
                if ref is not None:
                    score, matched = compare(fp, ref)
                    matches.append(Match(ex_id, name, i, "solution", exercise.notebook, score,
                                         matched, flagged(score, matched, threshold)))
                if lm_index is not None:
                    best = lm_index.best(fp)
                    label, score, matched = best if best else ("", 0.0, 0)
                    matches.append(Match(ex_id, name, i, "lmlib", label, score, matched,
                                         flagged(score, matched, threshold)))
            matches += _peer_matches(ex_id, name, fps, threshold)
    for m in matches:
        if m.flagged:
            flags[m.submission].append(m)
            if m.kind == "submission":
                flags[m.other].append(m._replace(submission=m.other, other=m.submission))
    return SimilarityReport(tuple(matches), tuple(tuple(f) for f in flags))


def _peer_matches(ex_id, name, fps: dict, threshold: float) -> list:
    """Pairs of submissions (i < j) sharing fingerprints, scored; those from
    ``threshold / 2`` kept (the near misses are worth a look too)."""
    where: dict = {}
    for i, fp in sorted(fps.items()):
        for h in fp.hashes:
            where.setdefault(h, []).append(i)
    pairs = set()
    for holders in where.values():
        for a in range(len(holders)):
            for b in range(a + 1, len(holders)):
                pairs.add((holders[a], holders[b]))
    out = []
    for i, j in sorted(pairs):
        score, matched = compare(fps[i], fps[j])
        if score >= threshold / 2:
            out.append(Match(ex_id, name, i, "submission", j, score, matched,
                             flagged(score, matched, threshold)))
    return out


# --- outputs -------------------------------------------------------------------------------------

PEERS_NAMED = 3      # classmates named in one flag; the rest are counted (similarity.csv)


def flag_text(m: Match, names: list) -> str:
    """The ``flags`` column's item for match ``m`` (``names``: per submission)."""
    if m.kind == "solution":
        what = f"the solution's {m.function}"
    elif m.kind == "lmlib":
        what = f"lmlib's {m.other}"
    else:
        what = f"{names[m.other]}'s {m.function}"
    return f"{m.exercise} {m.function}: {m.score:.0%} same code as {what}"


def _peers_text(peers: list, names: list) -> str:
    """One item for all the classmates a function is flagged with (strongest first)."""
    if len(peers) == 1:
        return flag_text(peers[0], names)
    m = peers[0]
    shown = ", ".join(f"{names[p.other]} {p.score:.0%}" for p in peers[:PEERS_NAMED])
    more = len(peers) - PEERS_NAMED
    tail = f" and {more} more, see similarity.csv" if more > 0 else ""
    return (f"{m.exercise} {m.function}: {m.score:.0%} same code as {len(peers)} classmates' "
            f"{m.function} ({shown}{tail})")


def flag_texts(report: SimilarityReport, names: list) -> list:
    """Per submission, its flag texts: per flagged function, the solution's and lmlib's
    matches, then one item for its classmates; strongest first."""
    out = []
    for flags in report.flags:
        ranked = sorted(flags, key=lambda m: (-m.score, m.exercise, m.function, m.kind,
                                              names[m.other] if m.kind == "submission"
                                              else str(m.other)))
        items, peers = [], {}
        for m in ranked:
            if m.kind == "submission":
                key = (m.exercise, m.function)
                if key not in peers:
                    peers[key] = []
                    items.append(key)          # placed at its strongest match
                peers[key].append(m)
            else:
                items.append(m)
        out.append([flag_text(i, names) if isinstance(i, Match) else
                    _peers_text(peers[i], names) for i in items])
    return out


CSV_HEADER = ("exercise", "function", "submission", "compared_with", "kind", "score",
              "matched_chars", "flagged")


def similarity_csv(report: SimilarityReport, names: list) -> str:
    """``similarity.csv``: one row per scored pair, sorted; ``names`` per submission."""
    rows = []
    for m in report.matches:
        other = names[m.other] if m.kind == "submission" else m.other
        rows.append((m.exercise, m.function, names[m.submission], str(other), m.kind,
                     f"{m.score:.{SCORE_DIGITS}f}", str(m.matched), "yes" if m.flagged else ""))
    order = {"solution": 0, "lmlib": 1, "submission": 2}
    rows.sort(key=lambda r: (r[0], r[1], order[r[4]], r[2], r[3]))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    writer.writerows(rows)
    return buf.getvalue()
