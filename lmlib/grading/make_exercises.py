"""Write the student notebooks in ``exercises/`` from the worked ones in ``solutions/``.

    python -m lmlib.grading.make_exercises            # (re)write exercises/
    python -m lmlib.grading.make_exercises --check    # exit 1 if exercises/ is out of date

Each ``solutions/exNN_*.ipynb`` becomes ``exercises/exNN_*.ipynb`` with

* every output and execution count cleared;
* in code cells, each region between ``# BEGIN SOLUTION`` and ``# END SOLUTION``
  replaced, at the region's indentation, by::

      # YOUR CODE HERE
      raise NotImplementedError("exNN: implement <function>")

  where ``<function>`` is the ``def`` that encloses the region;
* in markdown cells, each ``<!-- BEGIN SOLUTION -->...<!-- END SOLUTION -->``
  region removed;
* code cells that are neither graded nor the check cell tagged
  ``raises-exception``, so that running the whole student notebook reaches the
  check cell even before the functions are written.
"""

from __future__ import annotations

import argparse
import copy
import re
import sys
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[2]
BEGIN, END = "# BEGIN SOLUTION", "# END SOLUTION"
MD_REGION = re.compile(r"[ \t]*<!-- BEGIN SOLUTION -->.*?<!-- END SOLUTION -->[ \t]*\n?", re.S)
DEF = re.compile(r"^(\s*)(?:async\s+)?def\s+(\w+)\s*\(")
NOTEBOOK = re.compile(r"^(ex\d\d)_.*\.ipynb$")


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


def strip_markdown(source: str, where: str = "") -> str:
    text = MD_REGION.sub("", source)
    if "<!-- BEGIN SOLUTION -->" in text or "<!-- END SOLUTION -->" in text:
        raise SolutionMarkupError(f"{where}: unbalanced <!-- BEGIN/END SOLUTION --> markers")
    return text


def is_check_cell(cell) -> bool:
    return cell.cell_type == "code" and "lmlib.grading import check" in cell.source


def student_notebook(nb, exercise_id: str, name: str = ""):
    """The student version of solution notebook ``nb`` (a new notebook object)."""
    nb = copy.deepcopy(nb)
    for k, cell in enumerate(nb.cells):
        where = f"{name} cell {k + 1}"
        cell.metadata.pop("execution", None)
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
            cell.source = stub_code(cell.source, exercise_id, where)
            tags = list(cell.metadata.get("tags", []))
            if "graded" not in tags and not is_check_cell(cell) and "raises-exception" not in tags:
                tags.append("raises-exception")
            if tags:
                cell.metadata["tags"] = tags
        elif cell.cell_type == "markdown":
            cell.source = strip_markdown(cell.source, where)
    # Only what the student needs: executing the solution adds interpreter versions
    # and the like, which must not make exercises/ look out of date.
    nb.metadata = nbformat.from_dict({
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"}})
    return nb


def generate(solutions: Path, exercises: Path) -> dict:
    """``{exercises/name: text}`` for every solution notebook."""
    out = {}
    for path in sorted(solutions.glob("ex*.ipynb")):
        m = NOTEBOOK.match(path.name)
        if not m:
            continue
        nb = nbformat.read(path, as_version=4)
        text = nbformat.writes(student_notebook(nb, m.group(1), path.name))
        out[exercises / path.name] = text if text.endswith("\n") else text + "\n"
    return out


def stale(solutions: Path, exercises: Path) -> list:
    """Messages for every exercise notebook that is missing, different or orphaned."""
    wanted = generate(solutions, exercises)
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
    args = parser.parse_args(argv)
    try:
        if args.check:
            problems = stale(args.solutions, args.exercises)
            for p in problems:
                print(p)
            if problems:
                print("exercises/ is out of date: run python -m lmlib.grading.make_exercises")
                return 1
            print("exercises/ is up to date")
            return 0
        args.exercises.mkdir(parents=True, exist_ok=True)
        for path, text in generate(args.solutions, args.exercises).items():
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
