"""The course grader: checks exercise notebooks locally and grades batches of submissions.

* ``check("ex03", globals())`` in a notebook's last cell runs the grader's own
  ``python -m lmgrade check`` on the saved notebook and prints its table, with a
  remark first when the kernel and the file disagree (:mod:`lmgrade.local`).
* ``python -m lmgrade check NOTEBOOK`` and ``python -m lmgrade grade ...``
  run the tests on the notebook's graded cells in a sandboxed worker
  (:mod:`lmgrade.grade`, :mod:`lmgrade.sandbox`).
* ``python -m lmgrade.make_exercises`` writes ``exercises/`` from ``solutions/``.

Imports stay lazy: the sandbox worker imports this package's codec without loading
any exercise or test.
"""


def check(exercise_id: str, namespace: dict) -> None:
    """Grade this notebook's saved file as ``python -m lmgrade check`` does; print it."""
    from .local import check as _check

    _check(exercise_id, namespace)


def __getattr__(name):
    if name in ("EXERCISES", "REGISTRY_ERRORS"):
        from . import exercises

        return getattr(exercises, name)
    raise AttributeError(f"module 'lmgrade' has no attribute {name!r}")
