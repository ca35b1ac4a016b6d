"""The course grader: checks exercise notebooks locally and grades batches of submissions.

* ``check("ex03", globals())`` in a notebook's last cell runs the grader's own
  ``python -m lmlib.grading check`` on the saved notebook and prints its table, with a
  remark first when the kernel and the file disagree (:mod:`lmlib.grading.local`).
* ``python -m lmlib.grading check NOTEBOOK`` and ``python -m lmlib.grading grade ...``
  run the tests on the notebook's graded cells in a sandboxed worker
  (:mod:`lmlib.grading.grade`, :mod:`lmlib.grading.sandbox`).
* ``python -m lmlib.grading.make_exercises`` writes ``exercises/`` from ``solutions/``.

Imports stay lazy: the sandbox worker imports this package's codec without loading
any exercise or test.
"""


def check(exercise_id: str, namespace: dict) -> None:
    """Grade this notebook's saved file as ``python -m lmlib.grading check`` does; print it."""
    from .local import check as _check

    _check(exercise_id, namespace)


def __getattr__(name):
    if name in ("EXERCISES", "REGISTRY_ERRORS"):
        from . import exercises

        return getattr(exercises, name)
    raise AttributeError(f"module 'lmlib.grading' has no attribute {name!r}")
