"""One module per exercise: each declares an Exercise and its tests (see lmgrade.spec).

The registry finds every module ``exNN_*.py`` in this package and exposes

* ``EXERCISES``: ``{"ex01": Exercise, ...}``, sorted by id;
* ``REGISTRY_ERRORS``: ``{"ex03": "message"}`` for a module that failed to import or
  does not declare a valid ``EXERCISE``.  A broken module costs only its own exercise:
  the grader reports it as a grader error in that exercise's column.

:func:`load_hidden` adds instructor-only tests from a folder of ``.py`` files.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import re
import sys
import traceback
from dataclasses import replace
from pathlib import Path

from ..spec import Exercise

_MODULE = re.compile(r"^(ex\d\d)_\w+$")

EXERCISES: dict = {}
REGISTRY_ERRORS: dict = {}


def _last_line(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(type(exc), exc)).strip().splitlines()[-1]


def _discover() -> None:
    found = {}
    for info in pkgutil.iter_modules(__path__):
        match = _MODULE.match(info.name)
        if not match:
            continue
        ex_id = match.group(1)
        try:
            module = importlib.import_module(f"{__name__}.{info.name}")
            exercise = getattr(module, "EXERCISE", None)
            if not isinstance(exercise, Exercise):
                raise TypeError(f"{info.name} does not define EXERCISE = Exercise(...)")
            if exercise.id != ex_id:
                raise ValueError(f"{info.name} declares id {exercise.id!r}, expected {ex_id!r}")
            if not exercise.tests:
                raise ValueError(f"{info.name} registers no tests")
            names = [t.name for t in exercise.tests]
            if len(set(names)) != len(names):
                raise ValueError(f"{info.name} registers two tests of the same name")
            for t in exercise.tests:
                unknown = [r for r in t.requires if r not in names]
                if unknown:
                    raise ValueError(f"{info.name}: test {t.name} requires unknown {unknown}")
            if ex_id in found:
                raise ValueError(f"two modules for {ex_id}: {found[ex_id]} and {info.name}")
            found[ex_id] = info.name
            EXERCISES[ex_id] = exercise
        except Exception as exc:  # noqa: BLE001 - one broken module must not hide the others
            REGISTRY_ERRORS[ex_id] = f"exercise module {info.name} failed to load: {_last_line(exc)}"
            EXERCISES.pop(ex_id, None)
    for key in sorted(EXERCISES):          # keep the dict sorted by id
        EXERCISES[key] = EXERCISES.pop(key)


_LOADED_HIDDEN: set = set()


def load_hidden(folder) -> list:
    """Import every ``*.py`` in ``folder``; the tests they register become hidden.

    A hidden-test file registers tests as the exercise modules do::

        from lmgrade.exercises import EXERCISES
        @EXERCISES["ex01"].test(points=2)
        def held_out_case(student): ...

    Whatever ``hidden=`` it passes, every test added while the file loads is marked
    hidden.  Loading the same file twice is a no-op.  Returns the problems found
    (one message per file that failed to import).
    """
    problems = []
    folder = Path(folder)
    for path in [folder] if folder.is_file() else sorted(folder.glob("*.py")):
        key = str(path.resolve())
        if key in _LOADED_HIDDEN:
            continue
        _LOADED_HIDDEN.add(key)
        before = {ex_id: len(ex.tests) for ex_id, ex in EXERCISES.items()}
        stem = re.sub(r"\W", "_", path.stem)
        name = f"lmlib_hidden_tests_{len(_LOADED_HIDDEN)}_{stem}"
        try:
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            spec.loader.exec_module(module)
        except Exception as exc:  # noqa: BLE001
            problems.append(f"hidden tests {path.name} failed to load: {_last_line(exc)}")
        for ex_id, ex in EXERCISES.items():
            start = before.get(ex_id, 0)
            names = {t.name for t in ex.tests}
            for t in ex.tests[start:]:
                unknown = [r for r in t.requires if r not in names]
                if unknown:     # it could never pay: say so rather than score it 0 forever
                    problems.append(f"hidden tests {path.name}: {ex_id} {t.name} requires "
                                    f"unknown tests {unknown}")
            ex.tests[start:] = [replace(t, hidden=True) for t in ex.tests[start:]]
    return problems


_discover()
