"""The instructor's hidden tests: loaded once, checked loudly, before anything is graded.

``--hidden`` names a folder of ``.py`` files (or one ``.py`` file) that register extra
tests (see :func:`lmgrade.exercises.load_hidden`).  A mistyped path, a folder with no
test file, a file that does not parse or fails to import, or a file that registers no
test would silently lower every student's maximum, or print the error into every
student's feedback: :func:`load_hidden` raises :class:`HiddenTestsError` instead, and
``grade``, ``check`` and ``gradescope`` all stop with its message (:func:`refusal`)
before a single submission is graded.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import NamedTuple


class HiddenTestsError(ValueError):
    """The ``--hidden`` tests cannot be used; the message says which file and why."""


class HiddenTests(NamedTuple):
    """What :func:`load_hidden` loaded."""

    files: tuple        # the test files, sorted (Path)
    tests: dict         # exercise id -> names of its hidden tests, in registration order


def hidden_files(path) -> tuple:
    """The ``.py`` files ``path`` names (itself, or the folder's ``*.py``), sorted.

    Raises
    ------
    HiddenTestsError
        ``path`` does not exist, is neither a folder nor a ``.py`` file, or holds none.
    """
    path = Path(path)
    if not path.exists():
        raise HiddenTestsError(f"hidden tests: {path} does not exist (expected a folder of "
                               ".py test files, or one .py file)")
    if path.is_file():
        if path.suffix != ".py":
            raise HiddenTestsError(f"hidden tests: {path} is not a .py file (expected a folder "
                                   "of .py test files, or one .py file)")
        return (path,)
    if not path.is_dir():
        raise HiddenTestsError(f"hidden tests: {path} is neither a folder nor a .py file")
    files = tuple(sorted(p for p in path.glob("*.py") if p.is_file()))
    if not files:
        raise HiddenTestsError(f"hidden tests: the folder {path} holds no .py test file")
    return files


def _parse_problem(path: Path) -> str | None:
    """Why ``path`` cannot be compiled (checked before any of it runs), or None."""
    try:
        source = path.read_bytes()
    except OSError as exc:
        return f"cannot be read: {exc.strerror}"
    try:
        ast.parse(source, filename=str(path))
    except SyntaxError as exc:
        return f"does not parse: SyntaxError at line {exc.lineno}: {exc.msg}"
    except ValueError as exc:          # null bytes
        return f"is not Python source: {exc}"
    return None


def _hidden_names(exercises) -> dict:
    return {ex_id: [t.name for t in ex.tests if t.hidden] for ex_id, ex in exercises.items()}


def load_hidden(path) -> HiddenTests:
    """Add the hidden tests of ``path`` to the registry, or raise and add none.

    Parameters
    ----------
    path : str or Path
        A folder of ``.py`` test files, or one ``.py`` file.

    Returns
    -------
    HiddenTests
        The files and the hidden tests now registered (loading the same files twice in
        one process is a no-op and returns the same).

    Raises
    ------
    HiddenTestsError
        When ``path`` is missing or empty, a file does not parse, fails to import,
        registers no test, or registers a test that requires an unknown one.  The
        registry is then left as it was.
    """
    from .exercises import _LOADED_HIDDEN, EXERCISES
    from .exercises import load_hidden as register

    files = hidden_files(path)
    for f in files:
        problem = _parse_problem(f)
        if problem:
            raise HiddenTestsError(f"hidden tests: {f} {problem}")
    saved = {ex_id: list(ex.tests) for ex_id, ex in EXERCISES.items()}
    saved_loaded = set(_LOADED_HIDDEN)
    try:
        for f in files:
            fresh = str(f.resolve()) not in _LOADED_HIDDEN
            before = sum(len(ex.tests) for ex in EXERCISES.values())
            try:
                problems = register(f)
            except BaseException as exc:  # noqa: BLE001 - sys.exit() in a test file, too
                if isinstance(exc, KeyboardInterrupt):
                    raise
                problems = [f"hidden tests {f.name} failed to load: "
                            f"{type(exc).__name__}: {exc}"]
            if problems:
                raise HiddenTestsError(f"hidden tests: {f}: " + "; ".join(problems))
            if fresh and sum(len(ex.tests) for ex in EXERCISES.values()) == before:
                raise HiddenTestsError(
                    f"hidden tests: {f} registers no test (a hidden test is a function "
                    "decorated with @EXERCISES['exNN'].test(points=...))")
    except BaseException:
        for ex_id, tests in saved.items():
            EXERCISES[ex_id].tests[:] = tests
        _LOADED_HIDDEN.clear()
        _LOADED_HIDDEN.update(saved_loaded)
        raise
    return HiddenTests(files, {k: v for k, v in _hidden_names(EXERCISES).items() if v})


def refusal(exc: HiddenTestsError) -> str:
    """The one line every command prints before it stops (exit status 2)."""
    return f"error: {exc}; nothing was graded"
