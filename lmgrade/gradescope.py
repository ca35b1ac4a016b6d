"""Gradescope's autograder: ``python -m lmgrade gradescope --out autograder.zip [--hidden DIR]``.

The zip is what Gradescope's "Configure Autograder" page takes: at its top level
``setup.sh`` (run once, as root, on Gradescope's Ubuntu image when the image is built)
and ``run_autograder`` (run for every submission), plus what they need:

``course/``
    lmlib and lmgrade with the course's ``pyproject.toml``, installed by ``setup.sh``.
``requirements-student.txt``
    the third-party packages a student's code may import (numpy, scipy, sympy,
    matplotlib, numba), with the ranges of the course's ``requirements.txt``.
``requirements-grader.txt``
    the third-party packages only the grader imports (nbformat).
``hidden/``
    the instructor's hidden tests (``--hidden``), if any.
``course/lmgrade/term.json``
    the term whose variant the autograder grades (``--term``), if any.
``exercises.txt``
    the exercise ids this assignment grades (``--exercises``; default every one), which set
    the maximum score.

The image ``setup.sh`` builds keeps the two sides of the grader apart (issue 21):

* ``/autograder/venv``, readable by every user: the interpreter and only the packages of
  ``requirements-student.txt``. The sandbox runs the student's code with this interpreter,
  and in the ``uid`` mode its uid must be able to read it;
* ``/autograder/source/course-lib``, root's alone (``pip install --target``): lmlib,
  lmgrade and the grader's own packages. ``run_autograder`` puts it on the grader's
  ``PYTHONPATH``; the student's code never has it on its path (the sandbox starts its
  interpreter isolated, ``-I -S``) and cannot read it (not mounted in bubblewrap; mode
  0700 for the ``uid`` mode's unprivileged uid).

So a graded cell that purges ``sys.modules`` and puts the venv's site-packages first on
``sys.path`` finds no lmlib there: only the student view the sandbox writes for it.

``run_autograder`` calls :func:`run`, which grades ``/autograder/submission`` (a folder of
notebooks, matched to exercises by the ``exNN`` their names start with) and writes
``/autograder/results/results.json``. Gradescope runs the student's code in the same
container as the grader, as root, so the protection is the grader's sandbox:

* ``bwrap`` (bubblewrap) when the container allows its namespaces: the student's code sees
  neither ``/autograder/results`` nor the tests nor ``/autograder/source`` (they are not
  mounted);
* else ``uid``: the student's code runs under an unprivileged uid; before grading,
  :func:`protect` makes ``/autograder/source`` (hidden tests and course-lib included) and
  ``/autograder/results`` readable and writable by root only;
* results.json is written by the grading process only after every test has run, by
  an atomic rename that replaces whatever is there, so a file a submission managed to
  leave behind never survives.

The mode in force is the last line of results.json's ``output``. The root folder is
``$LMLIB_AUTOGRADER_ROOT`` (default ``/autograder``) in both scripts, so the whole flow,
``setup.sh`` included, runs in a test under a folder of its own
(``tests/test_gradescope.py``); ``$LMLIB_AUTOGRADER_SANDBOX`` forces a mode
(``auto``, ``bwrap``, ``uid``).
"""

from __future__ import annotations

import json
import os
import re
import stat
import sys
import tempfile
import traceback
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROOT_ENV, SANDBOX_ENV = "LMLIB_AUTOGRADER_ROOT", "LMLIB_AUTOGRADER_SANDBOX"
#: Third-party packages a student's code may import: the world-readable venv holds these
#: (and their dependencies) and nothing of the course (names as in requirements.txt).
STUDENT_PACKAGES = ("numpy", "scipy", "sympy", "mpmath", "matplotlib", "numba")
#: Third-party packages only the grader imports: installed beside lmlib, root-only.
GRADER_ONLY_PACKAGES = ("nbformat",)
#: Every third-party package the grader's process needs.
GRADER_PACKAGES = STUDENT_PACKAGES + GRADER_ONLY_PACKAGES
#: The Python versions the project tests (setup.sh refuses others).
PYTHON_VERSIONS = ("3.10", "3.11", "3.12", "3.13")

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder image (Ubuntu 22.04
# or 24.04). Written by `python -m lmgrade gradescope`; the layout is lmgrade.gradescope's.
set -euo pipefail
root="${LMLIB_AUTOGRADER_ROOT:-/autograder}"
src="$root/source"
export DEBIAN_FRONTEND=noninteractive PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONNOUSERSITE=1
apt-get update -qq
# bubblewrap: the sandbox the student's code runs in, where the container allows it.
apt-get install -y -qq --no-install-recommends python3 python3-venv python3-pip bubblewrap
version=$(python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
case "$version" in
  @VERSIONS@) ;;
  *) echo "setup.sh: python3 is Python $version; the course is tested on @RANGE@:" \\
          "choose Gradescope's Ubuntu 22.04 or 24.04 base image" >&2
     exit 1 ;;
esac
# The interpreter every user can read: only what a student's code may import.
rm -rf "$root/venv"
python3 -m venv "$root/venv"
py="$root/venv/bin/python"
"$py" -m pip install --quiet --upgrade pip
"$py" -m pip install --quiet -r "$src/requirements-student.txt"
# The trusted side, root's alone: lmlib, lmgrade and the grader's own packages, where the
# student's interpreter does not look (run_autograder puts it on the grader's PYTHONPATH).
rm -rf "$src/course-lib"
"$py" -m pip install --quiet --target "$src/course-lib" -r "$src/requirements-grader.txt"
"$py" -m pip install --quiet --no-deps --target "$src/course-lib" "$src/course"
rm -rf "$src/course"
chmod -R go-rwx "$src"
# The sandbox's unprivileged uid must be able to read the interpreter and its packages,
# and so to pass through the root (never to list it: run_autograder makes it 0711).
chmod a+x "$root"
chmod -R a+rX "$root/venv"
# The grader imports, and lmlib is not in the student's interpreter.
PYTHONPATH="$src/course-lib" "$py" -c "import lmgrade.gradescope, lmlib, nbformat"
if "$py" -I -c "import lmlib" 2>/dev/null; then
  echo "setup.sh: lmlib is importable from $root/venv: the course must not be there" >&2
  exit 1
fi
""".replace("@VERSIONS@", "|".join(PYTHON_VERSIONS)).replace(
    "@RANGE@", f"Python {PYTHON_VERSIONS[0]} to {PYTHON_VERSIONS[-1]}")

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for every submission (as root). Written by
# `python -m lmgrade gradescope`; the grading is lmgrade.gradescope.run.
set -uo pipefail
root="${LMLIB_AUTOGRADER_ROOT:-/autograder}"
# The grader's code is in source/course-lib (root's alone); the interpreter in venv/ holds
# only what students may import. Nothing else on the path: no user site, no other folder.
export PYTHONPATH="$root/source/course-lib" PYTHONNOUSERSITE=1
cd "$root/source/course-lib"
exec "$root/venv/bin/python" -m lmgrade.gradescope run --root "$root"
"""

#: Gradescope's results.json, as its autograder specification documents it (the fields
#: this grader writes, and the others it may carry).
RESULTS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "Gradescope autograder results.json",
    "type": "object",
    "properties": {
        "score": {"type": "number"},
        "execution_time": {"type": "number", "minimum": 0},
        "output": {"type": "string"},
        "output_format": {"enum": ["text", "html", "simple_format", "md", "ansi"]},
        "test_output_format": {"enum": ["text", "html", "simple_format", "md", "ansi"]},
        "test_name_format": {"enum": ["text", "html", "simple_format", "md", "ansi"]},
        "visibility": {"$ref": "#/$defs/visibility"},
        "stdout_visibility": {"$ref": "#/$defs/visibility"},
        "extra_data": {"type": "object"},
        "tests": {"type": "array", "items": {"$ref": "#/$defs/test"}},
        "leaderboard": {"type": "array", "items": {
            "type": "object", "required": ["name", "value"],
            "properties": {"name": {"type": "string"}, "value": {"type": ["number", "string"]},
                           "order": {"enum": ["asc", "desc"]}}}},
    },
    "anyOf": [{"required": ["score"]}, {"required": ["tests"]}],
    "additionalProperties": False,
    "$defs": {
        "visibility": {"enum": ["hidden", "after_due_date", "after_published", "visible"]},
        "test": {
            "type": "object",
            "properties": {
                "score": {"type": "number"},
                "max_score": {"type": "number", "minimum": 0},
                "status": {"enum": ["passed", "failed"]},
                "name": {"type": "string"},
                "name_format": {"enum": ["text", "html", "simple_format", "md", "ansi"]},
                "number": {"type": "string"},
                "output": {"type": "string"},
                "output_format": {"enum": ["text", "html", "simple_format", "md", "ansi"]},
                "tags": {"type": "array", "items": {"type": "string"}},
                "visibility": {"$ref": "#/$defs/visibility"},
                "extra_data": {"type": "object"},
            },
            "additionalProperties": False,
        },
    },
}


# --- the bundle -------------------------------------------------------------------------

def pinned_requirements(packages, requirements: Path = ROOT / "requirements.txt") -> str:
    """The lines of ``requirements`` that pin ``packages`` (names as in that file)."""
    lines = []
    for line in Path(requirements).read_text(encoding="utf-8").splitlines():
        name = re.match(r"\s*([A-Za-z0-9_.-]+)", line)
        if name and name.group(1).lower() in packages:
            lines.append(line.split("#")[0].strip())
    missing = sorted(set(packages) - {re.match(r"[A-Za-z0-9_.-]+", x).group(0).lower()
                                      for x in lines})
    if missing:
        raise ValueError(f"requirements: {requirements} does not pin {missing}")
    return "\n".join(lines) + "\n"


def student_requirements(requirements: Path = ROOT / "requirements.txt") -> str:
    """``requirements-student.txt``: what the world-readable interpreter holds."""
    return ("# What a student's code may import (the world-readable venv), from the course's "
            "requirements.txt\n" + pinned_requirements(STUDENT_PACKAGES, requirements))


def grader_requirements(requirements: Path = ROOT / "requirements.txt") -> str:
    """``requirements-grader.txt``: the grader's own packages (installed root-only)."""
    return ("# The grader's own packages (root-only, beside lmlib), from the course's "
            "requirements.txt\n" + pinned_requirements(GRADER_ONLY_PACKAGES, requirements))


def _zip_tree(zf: zipfile.ZipFile, folder: Path, arcname: str, skip=()) -> None:
    """``folder`` into ``arcname``; ``skip``: paths (relative, posix) left out."""
    for path in sorted(folder.rglob("*")):
        if path.relative_to(folder).as_posix() in skip:
            continue
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            _zip_write(zf, arcname + "/" + path.relative_to(folder).as_posix(), path.read_bytes())


def _zip_write(zf: zipfile.ZipFile, name: str, data, mode: int = 0o644) -> None:
    # A fixed date and explicit modes: the same course gives the same bytes, and the
    # two scripts are executable when Gradescope unpacks them.
    info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
    info.external_attr = (stat.S_IFREG | mode) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    zf.writestr(info, data)


def write_bundle(out, hidden=None, exercises=None, root: Path = ROOT, term=None) -> Path:
    """Write the autograder zip ``out``; returns its path.

    Parameters
    ----------
    out : str or Path
        The ``.zip`` to write.
    hidden : str or Path, optional
        A folder of hidden-test ``.py`` files (checked to load before they are packed).
    exercises : list of str, optional
        The exercise ids the assignment grades (default: every exercise).
    term : lmgrade.variants.Term, optional
        The term the autograder grades: shipped as ``course/lmgrade/term.json``, the file
        the installed grader reads (:data:`lmgrade.variants.SHIPPED`).  Default: none.
    """
    from .exercises import EXERCISES

    out = Path(out)
    if out.suffix != ".zip":
        raise ValueError(f"out must name a .zip file, got {out}")
    chosen = sorted(EXERCISES) if not exercises else list(exercises)
    unknown = [e for e in chosen if e not in EXERCISES]
    if unknown:
        raise ValueError(f"exercises: unknown ids {unknown}; known: {', '.join(sorted(EXERCISES))}")
    hidden_files = []
    if hidden is not None:
        # The same check as `grade` and `check` (one folder of .py files, or one .py file),
        # so a broken --hidden fails here, before anything is packed, with the same message.
        from .hidden import load_hidden

        hidden_files = list(load_hidden(hidden).files)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w") as zf:
        _zip_write(zf, "setup.sh", SETUP_SH, 0o755)
        _zip_write(zf, "run_autograder", RUN_AUTOGRADER, 0o755)
        _zip_write(zf, "requirements-student.txt", student_requirements(root / "requirements.txt"))
        _zip_write(zf, "requirements-grader.txt", grader_requirements(root / "requirements.txt"))
        _zip_write(zf, "exercises.txt", "\n".join(chosen) + "\n")
        for name in ("pyproject.toml", "README.md", "LICENSE"):
            _zip_write(zf, f"course/{name}", (root / name).read_bytes())
        _zip_tree(zf, root / "lmlib", "course/lmlib")
        _zip_tree(zf, root / "lmgrade", "course/lmgrade", skip=("term.json",))
        if term is not None and not term.is_lesson:
            _zip_write(zf, "course/lmgrade/term.json", term.to_json())
        for path in hidden_files:
            _zip_write(zf, f"hidden/{path.name}", path.read_bytes(), 0o600)
    return out


# --- on Gradescope ----------------------------------------------------------------------

def protect(root: Path) -> None:
    """Make the tests and the results folder root's alone (the ``uid`` mode relies on it)."""
    # Others may pass through the root (to the interpreter in root/venv), never list it.
    os.chmod(root, (root.stat().st_mode & 0o700) | 0o711)
    for folder in (root / "source", root / "results"):
        folder.mkdir(parents=True, exist_ok=True)
        for dirpath, _, filenames in os.walk(folder):
            os.chmod(dirpath, 0o700)
            for name in filenames:
                p = os.path.join(dirpath, name)
                if not os.path.islink(p):
                    os.chmod(p, 0o600 if not os.access(p, os.X_OK) else 0o700)


def _write_results(root: Path, text: str) -> Path:
    results = root / "results"
    results.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".results-", dir=results)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, results / "results.json")  # replaces anything a submission left there
    return results / "results.json"


def gradescope_results(text: str) -> str:
    """The batch grader's results.json restricted to the fields Gradescope documents.

    Its top-level ``max_score`` is not one of them: it goes to ``extra_data``, which
    Gradescope stores as it is.
    """
    data = json.loads(text)
    extra = {k: data.pop(k) for k in list(data) if k not in RESULTS_SCHEMA["properties"]}
    if extra:
        data["extra_data"] = {**data.get("extra_data", {}), **extra}
    return json.dumps(data, indent=1, ensure_ascii=True) + "\n"


def _error_results(message: str) -> str:
    return json.dumps({"score": 0.0, "output": message, "visibility": "visible",
                       "stdout_visibility": "hidden", "tests": []}, indent=1) + "\n"


def run(root=None, sandbox: str | None = None) -> Path:
    """Grade ``<root>/submission`` into ``<root>/results/results.json`` (never raises).

    ``root`` defaults to ``$LMLIB_AUTOGRADER_ROOT`` or ``/autograder``; ``sandbox`` to
    ``$LMLIB_AUTOGRADER_SANDBOX`` or ``"auto"``. Refuses to grade without a sandbox.
    """
    root = Path(root or os.environ.get(ROOT_ENV, "/autograder"))
    sandbox = sandbox or os.environ.get(SANDBOX_ENV, "auto")
    from .hidden import HiddenTestsError

    try:
        from .grade import grade_submission, registry, results_json
        from .sandbox import SandboxUnavailable, resolve_mode

        if sandbox not in ("auto", "bwrap", "uid"):
            raise ValueError(f"sandbox must be auto, bwrap or uid on Gradescope, got {sandbox!r}")
        protect(root)
        hidden = root / "source" / "hidden"
        exercises, registry_errors, problems = registry(hidden if hidden.is_dir() else None)
        wanted_file = root / "source" / "exercises.txt"
        if wanted_file.is_file():
            wanted = set(wanted_file.read_text(encoding="utf-8").split())
            exercises = {k: v for k, v in exercises.items() if k in wanted}
            registry_errors = {k: v for k, v in registry_errors.items() if k in wanted}
        try:
            mode = resolve_mode(sandbox)
        except SandboxUnavailable as exc:
            return _write_results(root, _error_results(f"grader error: no sandbox: {exc}"))
        if mode == "none":  # auto found neither bubblewrap nor root: never unprotected here
            return _write_results(root, _error_results(
                "grader error: refusing to run the submission without a sandbox "
                "(bubblewrap does not run and the grader is not root)"))
        sub = grade_submission(root / "submission", exercises=exercises,
                               registry_errors=registry_errors, sandbox=mode, fresh=True)
        sub.errors = problems + sub.errors
        text = gradescope_results(results_json(sub, exercises))
    except HiddenTestsError:
        # Students see this output: never the hidden files' names or messages.
        text = _error_results("grader error: the instructor's hidden tests could not be loaded; "
                              "nothing was graded (tell your instructor)")
    except Exception as exc:  # noqa: BLE001 - Gradescope needs a results.json whatever happens
        tail = traceback.format_exc().strip().splitlines()[-3:]
        text = _error_results(f"grader error: {type(exc).__name__}: {exc}\n" + "\n".join(tail))
    return _write_results(root, text)


def main(args) -> int:
    """The ``gradescope`` subcommand (``args.out``, ``args.hidden``, ``args.exercises``)."""
    chosen = args.exercises.split(",") if args.exercises else None
    from .variants import active_term

    path = write_bundle(args.out, args.hidden, chosen, term=active_term())
    print(f"wrote {path}: upload it on Gradescope's Configure Autograder page")
    return 0


if __name__ == "__main__":  # run_autograder: python -m lmgrade.gradescope run --root DIR
    import argparse

    parser = argparse.ArgumentParser(prog="python -m lmgrade.gradescope")
    parser.add_argument("command", choices=["run"])
    parser.add_argument("--root", default=None)
    a = parser.parse_args()
    print(f"wrote {run(a.root)}")
    sys.exit(0)
