"""Write the student notebooks in ``exercises/`` from the worked ones in ``solutions/``.

    python -m lmgrade.make_exercises            # (re)write exercises/ and README's table
    python -m lmgrade.make_exercises --check    # exit 1 if either is out of date
    python -m lmgrade.make_exercises --term term.toml --exercises DIR   # a term's variant

Each ``solutions/exNN_*.ipynb`` becomes ``exercises/exNN_*.ipynb`` with

* every output and execution count cleared;
* in code cells, each region between ``# BEGIN SOLUTION`` and ``# END SOLUTION``
  replaced, at the region's indentation, by::

      # YOUR CODE HERE
      raise NotImplementedError("exNN: implement <function>")

  where ``<function>`` is the ``def`` that encloses the region;
* in markdown cells, each ``<!-- BEGIN SOLUTION -->...<!-- END SOLUTION -->``
  region removed (a region may not hold a display equation: the task's equations
  stay in the exercise, see :class:`SolutionMarkupError`);
* every graded cell starting with the line :data:`~lmgrade.notebook.GRADED_LINE`
  and tagged ``graded`` (a cell with either gets both);
* the grading rule (:data:`RULE`) added to the first visible markdown cell;
* code cells that are neither graded nor the check cell tagged
  ``raises-exception``, so that running the whole student notebook reaches the
  check cell even before the functions are written.

Cells tagged ``remove-cell`` (a hidden set-up cell) are carried through unchanged,
but for their outputs.

It also writes the README's table of exercises, between :data:`TABLE_BEGIN` and
:data:`TABLE_END`, from the exercise registry (:data:`lmgrade.exercises.EXERCISES`): a new
exercise joins the table by being registered, and ``--check`` fails on a stale table.
"""

from __future__ import annotations

import argparse
import copy
import re
import sys
from pathlib import Path

import nbformat

from .notebook import GRADED_LINE, has_graded_line

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "# BEGIN SOLUTION", "# END SOLUTION"
MD_REGION = re.compile(r"[ \t]*<!-- BEGIN SOLUTION -->.*?<!-- END SOLUTION -->[ \t]*\n?", re.S)
DEF = re.compile(r"^(\s*)(?:async\s+)?def\s+(\w+)\s*\(")
NOTEBOOK = re.compile(r"^(ex\d\d)_.*\.ipynb$")
# Display maths in markdown: $$ ... $$ blocks and {math} directives.
DISPLAY_MATH = re.compile(r"\$\$.+?\$\$|```\{math\}.+?```", re.S)
HIDDEN = "remove-cell"
RULE_MARK = "**How this notebook is graded.**"
RULE = f"""

{RULE_MARK} Write your code in the cells whose first line is
`{GRADED_LINE}`, and keep that line.
The grader runs only those cells, top to bottom, in a fresh Python, so every function, helper
and `import` your answer needs must be in them: a function typed into another cell is not
graded. The other cells are for trying things out. The last cell, `check(...)`, runs the
grader itself on the **saved** notebook, so save (Ctrl+S) before you run it; it prints the
grade the instructor's grader gives (the instructor may add hidden tests of their own).
Until your functions are written, the example cells stop *Run All* with
`NotImplementedError`: run the check cell on its own then.
"""


TABLE_BEGIN = ("<!-- exercise table: written by `python -m lmgrade.make_exercises` from the "
               "exercise registry; do not edit by hand -->")
TABLE_END = "<!-- end of the exercise table -->"


def exercise_table(exercises=None) -> str:
    """The README's table: one row per registered exercise (notebook, title, functions, points)."""
    if exercises is None:
        from .exercises import EXERCISES as exercises
    rows = ["| notebook | topic | functions you write | points |", "|---|---|---|---|"]
    for ex in exercises.values():
        functions = ", ".join(f"`{name}`" for name in ex.functions)
        rows.append(f"| `{Path(ex.notebook).stem}` | {ex.title} | {functions} | "
                    f"{ex.max_score:g} |")
    return "\n".join(rows)


def readme_with_table(text: str, table: str) -> str:
    """``text`` with the part between the table markers replaced by ``table``."""
    start, end = text.find(TABLE_BEGIN), text.find(TABLE_END)
    if start < 0 or end < start:
        raise SolutionMarkupError(f"README: the markers {TABLE_BEGIN!r} and {TABLE_END!r} "
                                  "are missing or out of order")
    return text[:start] + TABLE_BEGIN + "\n" + table + "\n" + text[end:]


class SolutionMarkupError(ValueError):
    """Unbalanced or misplaced solution markers in a solution notebook."""


def _enclosing_function(lines: list, index: int, indent: int) -> str | None:
    for line in reversed(lines[:index]):
        m = DEF.match(line)
        if m and len(m.group(1)) < indent:
            return m.group(2)
    return None


def stub_code(source: str, exercise_id: str, where: str = "") -> str:
    """``source`` with each solution region replaced by a NotImplementedError stub."""
    lines = source.split("\n")
    out, i = [], 0
    while i < len(lines):
        line = lines[i]
        if line.strip() == BEGIN:
            indent = len(line) - len(line.lstrip())
            try:
                j = next(k for k in range(i + 1, len(lines)) if lines[k].strip() == END)
            except StopIteration:
                raise SolutionMarkupError(f"{where}: {BEGIN} without {END}") from None
            if any(lines[k].strip() == BEGIN for k in range(i + 1, j)):
                raise SolutionMarkupError(f"{where}: nested {BEGIN}")
            func = _enclosing_function(lines, i, indent)
            what = f"implement {func}" if func else "complete this cell"
            pad = line[:indent]
            out += [f"{pad}# YOUR CODE HERE",
                    f'{pad}raise NotImplementedError("{exercise_id}: {what}")']
            i = j + 1
            continue
        if line.strip() == END:
            raise SolutionMarkupError(f"{where}: {END} without {BEGIN}")
        out.append(line)
        i += 1
    return "\n".join(out)


def display_equations(source: str) -> list:
    """The display equations of a markdown text, in order."""
    return DISPLAY_MATH.findall(source)


def strip_markdown(source: str, where: str = "") -> str:
    for region in MD_REGION.findall(source):
        if display_equations(region):
            raise SolutionMarkupError(
                f"{where}: a display equation inside <!-- BEGIN/END SOLUTION --> would be "
                "removed from the exercise; keep the task's equations outside the answer "
                "(say what the student should find) and write the answer in prose")
    text = MD_REGION.sub("", source)
    if "<!-- BEGIN SOLUTION -->" in text or "<!-- END SOLUTION -->" in text:
        raise SolutionMarkupError(f"{where}: unbalanced <!-- BEGIN/END SOLUTION --> markers")
    return text


def is_check_cell(cell) -> bool:
    return cell.cell_type == "code" and "lmgrade import check" in cell.source


def _mark_graded(source: str) -> str:
    """``source`` starting with the graded line (added when it has none)."""
    return source if has_graded_line(source) else f"{GRADED_LINE}\n{source}"


def term_cell(term, exercise_id: str):
    """The "This term" markdown cell of ``exercise_id`` under ``term`` (None: no variant for
    this exercise).  Its id is fixed, so the same term file writes the same notebook."""
    from .exercises import EXERCISES
    from .variants import COVERED, statement

    if term is None or term.is_lesson or exercise_id not in COVERED or exercise_id not in EXERCISES:
        return None
    cell = nbformat.v4.new_markdown_cell(statement(term, EXERCISES[exercise_id].functions))
    cell.id = "this-term"
    cell.metadata["tags"] = ["this-term"]
    return cell


def student_notebook(nb, exercise_id: str, name: str = "", term=None):
    """The student version of solution notebook ``nb`` (a new notebook object).

    ``term`` (a :class:`lmgrade.variants.Term`): its statement becomes a cell after the
    first markdown cell, and the notebook's metadata records it (the grader compares)."""
    nb = copy.deepcopy(nb)
    rule_added = False
    for k, cell in enumerate(nb.cells):
        where = f"{name} cell {k + 1}"
        cell.metadata.pop("execution", None)
        tags = list(cell.metadata.get("tags", []))
        if HIDDEN in tags:
            if cell.cell_type == "code":
                cell.outputs = []
                cell.execution_count = None
            continue
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
            graded = "graded" in tags or has_graded_line(cell.source)
            cell.source = stub_code(cell.source, exercise_id, where)
            if graded:
                cell.source = _mark_graded(cell.source)
                if "graded" not in tags:
                    tags.append("graded")
            elif not is_check_cell(cell) and "raises-exception" not in tags:
                tags.append("raises-exception")
            if tags:
                cell.metadata["tags"] = tags
        elif cell.cell_type == "markdown":
            cell.source = strip_markdown(cell.source, where)
            if not rule_added:
                rule_added = True
                if RULE_MARK not in cell.source:
                    cell.source = cell.source.rstrip("\n") + RULE.rstrip("\n")
    # Only what the student needs: executing the solution adds interpreter versions
    # and the like, which must not make exercises/ look out of date.
    nb.metadata = nbformat.from_dict({
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"}})
    if term is not None and not term.is_lesson:
        from .variants import METADATA_KEY, notebook_metadata

        nb.metadata[METADATA_KEY] = notebook_metadata(term)
        cell = term_cell(term, exercise_id)
        if cell is not None:
            first = next((k for k, c in enumerate(nb.cells) if c.cell_type == "markdown"
                          and HIDDEN not in c.metadata.get("tags", [])), -1)
            nb.cells.insert(first + 1, cell)
    return nb


def generate(solutions: Path, exercises: Path, term=None) -> dict:
    """``{exercises/name: text}`` for every solution notebook (under ``term``, if given)."""
    out = {}
    for path in sorted(solutions.glob("ex*.ipynb")):
        m = NOTEBOOK.match(path.name)
        if not m:
            continue
        nb = nbformat.read(path, as_version=4)
        text = nbformat.writes(student_notebook(nb, m.group(1), path.name, term))
        out[exercises / path.name] = text if text.endswith("\n") else text + "\n"
    return out


def stale(solutions: Path, exercises: Path, term=None) -> list:
    """Messages for every exercise notebook that is missing, different or orphaned."""
    wanted = generate(solutions, exercises, term)
    problems = []
    for path, text in wanted.items():
        if not path.exists():
            problems.append(f"missing: {path.name}")
        elif path.read_text(encoding="utf-8") != text:
            problems.append(f"out of date: {path.name}")
    for path in sorted(exercises.glob("ex*.ipynb")):
        if path not in wanted:
            problems.append(f"no solution notebook for: {path.name}")
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="only check that exercises/ is up to date (exit 1 if not)")
    parser.add_argument("--solutions", type=Path, default=ROOT / "solutions")
    parser.add_argument("--exercises", type=Path, default=ROOT / "exercises")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--term", type=Path, default=None,
                        help="write this term's variant (a term file, see term.example.toml; "
                             "default: the lesson's exercises)")
    args = parser.parse_args(argv)
    term = None
    if args.term is not None:
        from .variants import TermError, read_term

        try:
            term = read_term(args.term)
        except TermError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    try:
        readme = args.readme.read_text(encoding="utf-8") if args.readme.exists() else None
        new_readme = None if readme is None else readme_with_table(readme, exercise_table())
        if args.check:
            problems = stale(args.solutions, args.exercises, term)
            if new_readme is not None and new_readme != readme:
                problems.append(f"out of date: the exercise table in {args.readme.name}")
            for p in problems:
                print(p)
            if problems:
                print("exercises/ or the README's table is out of date: run "
                      "python -m lmgrade.make_exercises")
                return 1
            print("exercises/ and the README's table are up to date")
            return 0
        if new_readme is not None and new_readme != readme:
            args.readme.write_text(new_readme, encoding="utf-8")
            print(f"wrote the exercise table in {args.readme.name}")
        args.exercises.mkdir(parents=True, exist_ok=True)
        for path, text in generate(args.solutions, args.exercises, term).items():
            old = path.read_text(encoding="utf-8") if path.exists() else None
            if old != text:
                path.write_text(text, encoding="utf-8")
                print(f"wrote {path.relative_to(args.exercises.parent)}")
        for path in sorted(args.exercises.glob("ex*.ipynb")):
            if not (args.solutions / path.name).exists():
                print(f"note: {path.name} has no solution notebook (left in place)")
        return 0
    except SolutionMarkupError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
