"""The exercise tests mean something: seeded wrong implementations lose points.

Each file ``tests/mutants/exNN_<what>.py`` holds one wrong version of one or more
graded functions of exercise ``exNN`` (its docstring says what is wrong).  A
submission notebook is built from ``solutions/exNN_*.ipynb`` with the mutant
swapped in: a new cell tagged ``graded`` after the solution's graded cells, so
the mutant's definitions replace the solution's.  The notebook is then graded
by the real grader (sandbox and all), and must score below full marks.  Each
mutant names (``TARGET = "test"``, ``HINT = "..."``) the test that must catch it and
a part of the hint that test must show: it must lose that test's points, and the
hint must name its mistake (in-process and in the grader).  ``CATALOGUE`` lists the
mistakes that must have a mutant.

The same mutants also run in-process against the tests (fast, no sandbox), which
reports *which* tests catch each one; that check needs every mutant to fail at
least one test, and the solution itself to pass all of them.  The other way
round, ``tests/mutants/correct/`` holds correct implementations written in
another style than the solutions (loops instead of vectorised code, information
form instead of gains, another random sampler, an own result class): they must
score full marks, so that the tests do not reward one way of writing the answer.

Three more submissions per exercise go through the real grader: the solution (full
marks), the generated exercise notebook (0, and no test passes) and the solution with
every graded function's body replaced by ``raise ValueError`` (0: a test that checks a
ValueError pays only together with the value tests it ``requires``).  The exercises are
read from the registry, so a new exercise is held to the same proofs.
"""

from __future__ import annotations

import ast
import copy
import shutil
from pathlib import Path

import nbformat
import pytest
from mutants._harness import LocalStudent, graded_source, run_exercise

from lmgrade.exercises import EXERCISES

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = sorted(p for p in (ROOT / "tests" / "mutants").glob("ex[0-9][0-9]_*.py"))
# Correct implementations written differently from the solutions: they must score full marks.
CORRECT = sorted(p for p in (ROOT / "tests" / "mutants" / "correct").glob("ex[0-9][0-9]_*.py"))
# Every registered exercise (a new one joins by its module in lmgrade/exercises, its
# solution notebook, its generated exercise and at least two mutants and a correct variant).
OWN = tuple(EXERCISES)


def _constant(mutant: Path, name: str):
    for node in ast.parse(mutant.read_text()).body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and getattr(node.targets[0], "id", None) == name):
            return ast.literal_eval(node.value)
    return None


def target_of(mutant: Path):
    """The test a mutant is written to fail (its ``TARGET = "name"`` line), or None."""
    return _constant(mutant, "TARGET")


def expected_hint(mutant: Path):
    """The hint its target test must show (its ``HINT = "..."`` line, a part of the hint)."""
    return _constant(mutant, "HINT")


def hint_of(message: str) -> str:
    """The hint of a failure message: what follows its last ``hint:``, or '' without one."""
    head, sep, hint = (message or "").rpartition("\n  hint: ")
    return " ".join(hint.split()) if sep else ""


#: The catalogue: the mistakes issue 25 names and those a teaching assistant sees, each the
#: mutant that makes it (its TARGET and HINT say where it must be caught and how it is named).
CATALOGUE = {
    "in-place update of the prior mean (mu += K @ y)": "ex03_in_place_mu_update",
    "merge_duplicates writing into its inputs": "ex08_merge_counts_in_place",
    "short covariance form (I - K H) Sigma": "ex03_short_covariance_form",
    "short covariance form Sigma - K S K^T": "ex03_covariance_minus_KSKt",
    "fixed-length Gauss-Newton loop": "ex09_five_gauss_newton_steps",
    "wrong Gauss-Newton step sign": "ex09_step_sign_wrong",
    "sigma0 for sigma0^2": "ex07_sigma0_not_squared",
    "sign of the bearing innovation": "ex03_innovation_sign",
    "wrong Jacobian row": "ex02_H_bearing_row_over_r",
    "degrees instead of radians": "ex01_bearing_in_degrees",
    "strict gate (ex06)": "ex06_strict_gate",
    "strict gate (ex07)": "ex07_strict_gate",
    "forgetting to wrap (ex01)": "ex01_no_bearing_wrap",
    "forgetting to wrap (ex03)": "ex03_no_bearing_wrap",
    "returning a list [r, bearing]": "ex01_returns_list_of_rows",
    "wrong dof in the gate": "ex04_gate_wrong_dof",
    "default dof in the Monte Carlo": "ex04_rate_gate_two_dof",
    "empty map returning None": "ex06_empty_map_returns_none",
    "standard deviation instead of the MAD (ex10)": "ex10_sigma_std_not_mad",
    "MAD without 1.4826 (ex10)": "ex10_mad_without_scale",
    "bias not removed from the MAD (ex10)": "ex10_mad_bias_not_removed",
    "wrong chi-square dof for a mean of n values (ex10)": "ex10_band_wrong_dof",
    "one-sided consistency band (ex10)": "ex10_band_one_sided",
    "sum instead of mean in the consistency test (ex10)": "ex10_consistency_sum_not_mean",
    "bearing residual in degrees (ex10)": "ex10_residual_bearing_in_degrees",
}


def raising_source(exercise_id: str) -> str:
    """The solution's graded source with every graded function's body replaced by
    ``raise ValueError``: same names and signatures, nothing computed."""
    tree = ast.parse(graded_source(_solution(exercise_id)))
    asked = set(EXERCISES[exercise_id].functions)
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name in asked:
            node.body = ast.parse("raise ValueError('raised for every input')").body
    return ast.unparse(tree)


JUNK_SOURCE = """
import itertools as _it

import numpy as _np

_JUNK = _it.cycle([None, float("nan"), "text", {"a": 1}, [], [[1.0, 2.0], [3.0]], (None, None),
                   (_np.full(2, _np.nan), _np.full((2, 2), _np.nan)), _np.zeros((3, 3, 3)),
                   1e308, -1, True, (1.0,) * 5, (_np.zeros(2), "x", [1], None)])


def _junk(*args, **kwargs):
    return next(_JUNK)
"""


def junk_source(exercise_id: str) -> str:
    """Every graded function returns the next of a cycle of answers no correct function gives."""
    return JUNK_SOURCE + "".join(f"\n{name} = _junk" for name in EXERCISES[exercise_id].functions)


def _exercise(exercise_id: str):
    return EXERCISES[exercise_id]


def _solution(exercise_id: str) -> Path:
    return ROOT / "solutions" / _exercise(exercise_id).notebook


def mutant_notebook(exercise_id: str, mutant_source: str, out: Path) -> Path:
    """The solution notebook with ``mutant_source`` as an extra graded cell after the others."""
    nb = nbformat.read(_solution(exercise_id), as_version=4)
    graded = [k for k, c in enumerate(nb.cells)
              if c.cell_type == "code" and "graded" in c.metadata.get("tags", [])]
    cell = nbformat.v4.new_code_cell(mutant_source)
    cell.metadata["tags"] = ["graded"]
    cell["id"] = "mutant"
    nb = copy.deepcopy(nb)
    nb.cells.insert(graded[-1] + 1, cell)
    nbformat.write(nb, out)
    return out


def test_every_exercise_has_two_mutants_and_a_correct_variant():
    for exercise_id in OWN:
        found = [p for p in MUTANTS if p.name.startswith(exercise_id + "_")]
        assert len(found) >= 2, f"{exercise_id} has {len(found)} mutants, expected at least 2"
        assert any(p.name.startswith(exercise_id + "_") for p in CORRECT), exercise_id


@pytest.mark.parametrize("exercise_id", OWN)
def test_solution_passes_in_process(exercise_id):
    exercise = _exercise(exercise_id)
    student = LocalStudent.from_source(graded_source(_solution(exercise_id)))
    score, results = run_exercise(exercise, student)
    failed = {k: v for k, v in results.items() if v}
    assert score == exercise.max_score, failed


@pytest.mark.parametrize("variant", CORRECT, ids=lambda p: p.stem)
def test_correct_variant_passes_in_process(variant):
    exercise = _exercise(variant.name[:4])
    score, results = run_exercise(exercise, LocalStudent.from_source(variant.read_text()))
    failed = {k: v for k, v in results.items() if v}
    assert score == exercise.max_score, failed


def test_every_mutant_names_its_test_and_its_hint():
    for mutant in MUTANTS:
        target, hint = target_of(mutant), expected_hint(mutant)
        assert isinstance(target, str) and isinstance(hint, str) and hint.strip(), mutant.name
        names = [t.name for t in _exercise(mutant.name[:4]).tests]
        assert target in names, f"{mutant.name}: no test {target} in {mutant.name[:4]}"


def test_the_catalogue_is_complete():
    stems = {p.stem for p in MUTANTS}
    missing = {k: v for k, v in CATALOGUE.items() if v not in stems}
    assert not missing, missing


def test_hint_of_takes_the_last_hint():
    assert hint_of("y: expected 1, got 2\n  inputs: a=1\n  hint: y = z - h") == "y = z - h"
    assert hint_of("no hint here") == ""


@pytest.mark.parametrize("mutant", MUTANTS, ids=lambda p: p.stem)
def test_mutant_fails_its_test_with_its_hint_in_process(mutant):
    """The mutant loses the points of its TARGET test, and that test's hint names the mistake."""
    exercise_id = mutant.name[:4]
    exercise = _exercise(exercise_id)
    source = graded_source(_solution(exercise_id)) + "\n\n" + mutant.read_text()
    score, results = run_exercise(exercise, LocalStudent.from_source(source))
    assert score < exercise.max_score, f"{mutant.name} passes every test of {exercise_id}"
    target = target_of(mutant)
    assert results[target] is not None, f"{mutant.name} passes its target test {target}"
    assert expected_hint(mutant) in hint_of(results[target]), (
        f"{mutant.name}: {target} must hint {expected_hint(mutant)!r}; its message:\n"
        f"{results[target]}")


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """Every mutant, solution and generated stub of OWN, graded once by the real grader.

    ``grade_notebook`` (the sandbox without the batch's tamper guard, which would
    "restore" files that someone is editing in a shared working tree).
    """
    from lmgrade.grade import grade_notebook

    root = tmp_path_factory.mktemp("mutant_subs")
    paths = {}
    for mutant in MUTANTS:
        name = f"{mutant.name[:4]}_mutant_{mutant.stem[5:]}"
        paths[name] = mutant_notebook(mutant.name[:4], mutant.read_text(), root / f"{name}.ipynb")
    for variant in CORRECT:
        name = f"{variant.name[:4]}_correct_{variant.stem[5:]}"
        paths[name] = mutant_notebook(variant.name[:4], variant.read_text(), root / f"{name}.ipynb")
    for exercise_id in OWN:
        name = f"{exercise_id}_raises_everywhere"
        paths[name] = mutant_notebook(exercise_id, raising_source(exercise_id),
                                      root / f"{name}.ipynb")
        name = f"{exercise_id}_junk_answers"
        paths[name] = mutant_notebook(exercise_id, junk_source(exercise_id), root / f"{name}.ipynb")
        solution = root / f"{exercise_id}_solution.ipynb"
        shutil.copy(_solution(exercise_id), solution)
        stub = root / f"{exercise_id}_stub.ipynb"
        shutil.copy(ROOT / "exercises" / _exercise(exercise_id).notebook, stub)
        paths[solution.stem], paths[stub.stem] = solution, stub
    return {name: grade_notebook(_exercise(name[:4]), path) for name, path in paths.items()}


def _result(graded, name):
    result = graded[name]
    grader_errors = [e for e in result.errors if "grader error" in e]
    assert not grader_errors, grader_errors
    return result


@pytest.mark.parametrize("exercise_id", OWN)
def test_solution_scores_full_marks_in_the_grader(graded, exercise_id):
    result = _result(graded, f"{exercise_id}_solution")
    failed = {t.name: t.message for t in result.tests if not t.passed}
    assert result.score == _exercise(exercise_id).max_score, failed
    assert len(result.tests) == len(_exercise(exercise_id).tests)


@pytest.mark.parametrize("variant", CORRECT, ids=lambda p: p.stem)
def test_correct_variant_scores_full_marks_in_the_grader(graded, variant):
    exercise_id = variant.name[:4]
    result = _result(graded, f"{exercise_id}_correct_{variant.stem[5:]}")
    failed = {t.name: t.message for t in result.tests if not t.passed}
    assert result.score == _exercise(exercise_id).max_score, failed


@pytest.mark.parametrize("exercise_id", OWN)
def test_generated_stub_fails_every_test_in_the_grader(graded, exercise_id):
    result = _result(graded, f"{exercise_id}_stub")
    passed = [t.name for t in result.tests if t.passed]
    assert result.score == 0 and not passed, passed


@pytest.mark.parametrize("exercise_id", OWN)
def test_raising_value_error_everywhere_scores_zero_in_the_grader(graded, exercise_id):
    """Every graded function raising ValueError earns nothing (it earned 10/106 before the
    tests that check a ValueError were made to require the value tests)."""
    result = _result(graded, f"{exercise_id}_raises_everywhere")
    passed = [t.name for t in result.tests if t.passed]
    assert result.score == 0 and not passed, passed
    assert len(result.tests) == len(_exercise(exercise_id).tests)


@pytest.mark.parametrize("exercise_id", OWN)
def test_junk_answers_fail_with_messages_in_the_grader(graded, exercise_id):
    """None, NaN, text, ragged lists, wrong tuples through the real sandbox and codec: every
    test fails with a message, none with a grader error (``_result`` checks that)."""
    result = _result(graded, f"{exercise_id}_junk_answers")
    assert not [t.name for t in result.tests if t.grader_error]
    assert all(t.message.strip() for t in result.tests if not t.passed)
    assert result.score == 0, [t.name for t in result.tests if t.passed]


@pytest.mark.parametrize("mutant", MUTANTS, ids=lambda p: p.stem)
def test_mutant_loses_points_in_the_grader(graded, mutant):
    exercise_id = mutant.name[:4]
    result = _result(graded, f"{exercise_id}_mutant_{mutant.stem[5:]}")
    setup = [e for e in result.errors if "graded cells failed" in e]
    assert not setup, setup                       # it must lose points by being wrong
    assert len(result.tests) == len(_exercise(exercise_id).tests)
    assert result.score < _exercise(exercise_id).max_score, (
        f"{mutant.name} scored {result.score}/{_exercise(exercise_id).max_score}")
    target = target_of(mutant)
    failed = [t for t in result.tests if t.name == target]
    assert [t.passed for t in failed] == [False] and failed[0].score == 0, target
    assert expected_hint(mutant) in hint_of(failed[0].message), failed[0].message
