"""Copy flags (lmgrade.similarity, copydetect's engine): trivial edits do not hide a copy
from the solution, from lmlib or from a classmate; honest independent solutions are not
flagged; the report is the same whatever Python's string-hash salt; a graded batch writes
similarity.csv and the flags column and zeroes nothing."""

from __future__ import annotations

import csv
import inspect
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from lmgrade import similarity
from lmgrade.exercises import EXERCISES

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = ROOT / "solutions"
HEADER = "# graded: the grader runs only the cells that start with this line\n"
EX03 = EXERCISES["ex03"]


def write_notebook(path: Path, sources) -> Path:
    """A notebook whose graded cells are ``sources``, in order."""
    cells = [{"cell_type": "code", "execution_count": None, "id": f"c{k}",
              "metadata": {"tags": ["graded"]}, "outputs": [], "source": HEADER + src}
             for k, src in enumerate(sources)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"cells": cells, "metadata": {}, "nbformat": 4,
                                "nbformat_minor": 5}), encoding="utf-8")
    return path


def solution_source(notebook: str) -> str:
    nb = json.loads((SOLUTIONS / notebook).read_text(encoding="utf-8"))
    cells = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
    graded = [c.split("\n", 1)[1] for c in cells if c.startswith("# graded")]
    assert len(graded) == 1, "the test expects one graded cell"
    return graded[0]


def rename(source: str, names: dict) -> str:
    for old, new in names.items():
        source = re.sub(rf"\b{re.escape(old)}\b", new, source)
    return source


# Honest and independent: the textbook gain, a validation of its own, no Joseph form.
HONEST_A = '''
import numpy as np
from lmlib import landmark_jacobian, range_bearing, wrap_angle


def ekf_update(mu, Sigma, pose, z, R):
    """My EKF update."""
    m = np.array(mu, dtype=float).reshape(2)
    P = np.array(Sigma, dtype=float).reshape(2, 2)
    x = np.array(pose, dtype=float).reshape(3)
    meas = np.array(z, dtype=float).reshape(2)
    noise = np.array(R, dtype=float).reshape(2, 2)
    if np.allclose(m, x[:2], atol=0.0):
        raise ValueError("landmark at the sensor")
    innovation = meas - np.asarray(range_bearing(x, m))
    innovation[1] = wrap_angle(innovation[1])
    J = np.asarray(landmark_jacobian(x, m))
    S = J.dot(P).dot(J.T) + noise
    gain = P.dot(J.T).dot(np.linalg.inv(S))
    new_mean = m + gain.dot(innovation)
    keep = np.eye(2) - gain.dot(J)                 # Joseph form, as the exercise asks
    new_cov = keep.dot(P).dot(keep.T) + gain.dot(noise).dot(gain.T)
    new_cov = (new_cov + new_cov.T) / 2
    return new_mean, new_cov, innovation, S
'''

# Honest and independent: everything by hand, with a helper, no lmlib.
HONEST_B = '''
import math

import numpy as np


def _predict(pose, landmark):
    dx = landmark[0] - pose[0]
    dy = landmark[1] - pose[1]
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    phi = math.atan2(dy, dx) - pose[2]
    H = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    return np.array([r, phi]), H


def _unused(x):
    return [x] * 3


def ekf_update(mu, Sigma, pose, z, R):
    mu = np.asarray(mu, float)
    Sigma = np.asarray(Sigma, float)
    zhat, H = _predict(np.asarray(pose, float), mu)
    if zhat[0] == 0:
        raise ValueError("mu equals the robot position")
    y = np.asarray(z, float) - zhat
    while y[1] >= math.pi:
        y[1] -= 2 * math.pi
    while y[1] < -math.pi:
        y[1] += 2 * math.pi
    S = H @ Sigma @ H.T + np.asarray(R, float)
    K = Sigma @ H.T @ np.linalg.inv(S)
    I_KH = np.eye(2) - K @ H
    Sigma_new = I_KH @ Sigma @ I_KH.T + K @ np.asarray(R, float) @ K.T
    return mu + K @ y, Sigma_new, y, S
'''


def renamed(src):
    return rename(src, {"Sigma_new": "post_cov", "mu": "prior", "K": "gain", "S": "Cov",
                        "y": "innov", "z_hat": "pred", "zhat": "pred", "H": "Jac",
                        "_predict": "_expected_measurement"})


def inert_line(src):
    # After the first statement of ekf_update's body: `_ = None` breaks the k-grams it
    # overlaps (the normalised-AST comparison it replaces lost the copy to this one line).
    return re.sub(r"(\n    (mu|prior) = np\.asarray\(\w+, (dtype=)?float\)\n)", r"\1    _ = None\n",
                  src, count=1)


def new_comments(src):
    """Other comments everywhere, and a docstring of ekf_update's own."""
    src = "# my own work, honestly\n" + re.sub(r"#.*", "# my own idea", src)
    return re.sub(r"(def ekf_update\(.*\):\n)(?!\s*r?['\"]{3})",
                  r'\1    """An EKF update, as I derived it."""\n', src, count=1)


def reordered_helpers(src):
    """``ekf_update`` first, its helpers after it (and the unused one last)."""
    parts = re.split(r"\n(?=def )", src)
    head, defs = parts[0], parts[1:]
    main = [d for d in defs if d.startswith("def ekf_update")]
    return "\n".join([head, *main, *reversed([d for d in defs if d not in main])])


EDITS = {"renamed variables": renamed, "an inert `_ = None` line": inert_line,
         "new comments and docstring": new_comments, "reordered helpers": reordered_helpers,
         "all of them": lambda s: new_comments(inert_line(renamed(reordered_helpers(s))))}


def _report(tmp_path, sources: dict, exercise=EX03, **kw):
    notebooks = [{exercise.id: write_notebook(tmp_path / name / exercise.notebook, [src])}
                 for name, src in sources.items()]
    return similarity.compare_batch(notebooks, {exercise.id: exercise},
                                    solutions=kw.pop("solutions", SOLUTIONS), **kw)


def _kinds(report, k):
    return {m.kind for m in report.flags[k]}


@pytest.mark.parametrize("edit", sorted(set(EDITS) - {"reordered helpers"}))
def test_trivial_edits_of_the_solution_are_flagged(edit, tmp_path):
    # (ex03's solution has no helpers to reorder: the classmates' test below does.)
    source = EDITS[edit](solution_source(EX03.notebook))
    assert source != solution_source(EX03.notebook)
    report = _report(tmp_path, {"copier": source})
    (row,) = [m for m in report.matches if m.kind == "solution"]
    assert row.flagged and row.score >= similarity.THRESHOLD, row
    assert "solution" in _kinds(report, 0)


def test_a_verbatim_copy_scores_one(tmp_path):
    """Every fingerprint of the solution is in its verbatim copy: share 1 by definition."""
    report = _report(tmp_path, {"copier": solution_source(EX03.notebook)})
    (row,) = [m for m in report.matches if m.kind == "solution"]
    assert row.score == 1.0 and row.flagged


@pytest.mark.parametrize("edit", sorted(EDITS))
def test_a_classmates_copy_with_trivial_edits_is_flagged_for_both(edit, tmp_path):
    report = _report(tmp_path, {"bob": HONEST_B, "carol": EDITS[edit](HONEST_B),
                                "dave": HONEST_A})
    pairs = [m for m in report.matches if m.kind == "submission" and m.flagged]
    assert [(m.submission, m.other) for m in pairs] == [(0, 1)], report.matches
    assert _kinds(report, 0) == _kinds(report, 1) == {"submission"}
    assert report.flags[2] == ()
    names = ["bob", "carol", "dave"]
    texts = similarity.flag_texts(report, names)
    assert texts[0][0].startswith("ex03 ekf_update: ") and "carol's ekf_update" in texts[0][0]
    assert "bob's ekf_update" in texts[1][0] and texts[2] == []


def test_honest_independent_solutions_are_not_flagged(tmp_path):
    report = _report(tmp_path, {"ann": HONEST_A, "ben": HONEST_B})
    assert report.flags == ((), ())
    kinds = sorted({m.kind for m in report.matches})
    assert kinds[:2] == ["lmlib", "solution"]       # both were compared with both
    for m in report.matches:
        assert m.score < similarity.THRESHOLD, m


def test_a_pasted_lmlib_function_is_flagged(tmp_path):
    import lmlib.gating

    ex04 = EXERCISES["ex04"]
    pasted = textwrap.dedent(inspect.getsource(lmlib.gating.mahalanobis2))
    pasted = rename(pasted, {"y_arr": "v", "S_arr": "C", "L": "chol", "u": "w"})
    source = ("import numpy as np\nfrom lmlib.validation import as_float_array, check_spd\n\n\n"
              + pasted)
    report = _report(tmp_path, {"paster": source}, exercise=ex04)
    lm = [m for m in report.flags[0] if m.kind == "lmlib"]
    assert [(m.function, m.other) for m in lm] == [("mahalanobis2", "lmlib.gating.mahalanobis2")]


def test_bad_threshold_is_refused(tmp_path):
    with pytest.raises(ValueError, match="threshold"):
        _report(tmp_path, {"a": HONEST_A}, threshold=1.5)


_SEEDED = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
import test_grading_similarity as t
from lmgrade import similarity
tmp = Path({tmp!r})
r = t._report(tmp, {{"bob": t.HONEST_B, "carol": t.EDITS["all of them"](t.HONEST_B),
                    "sol": t.EDITS["renamed variables"](t.solution_source(t.EX03.notebook))}},
              lmlib={lmlib})
sys.stdout.write(similarity.similarity_csv(r, ["bob", "carol", "sol"]))
"""


def test_the_report_does_not_depend_on_the_hash_salt(tmp_path):
    """copydetect hashes k-grams with Python's salted ``hash``: with a window of one the
    fingerprints chosen do not depend on the salt, so two interpreters with different
    PYTHONHASHSEEDs write the same similarity.csv."""
    outs = []
    for seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        # lmlib's index is left out to keep the test short: it is built the same way.
        code = _SEEDED.format(tests=str(Path(__file__).parent), tmp=str(tmp_path / seed),
                              lmlib=False)
        outs.append(subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                   capture_output=True, text=True, timeout=300).stdout)
    assert outs[0] == outs[1]
    rows = list(csv.DictReader(outs[0].splitlines()))
    assert {r["kind"] for r in rows} == {"solution", "submission"}
    assert any(r["flagged"] == "yes" for r in rows)


def test_a_graded_batch_writes_similarity_csv_and_flags_and_zeroes_nothing(tmp_path):
    from lmgrade.grade import grade_batch

    subs = {"bob": HONEST_B, "carol": EDITS["all of them"](HONEST_B),
            "sol": inert_line(solution_source(EX03.notebook)), "dave": HONEST_A}
    paths = [write_notebook(tmp_path / "in" / n / EX03.notebook, [s]).parent
             for n, s in subs.items()]
    out = tmp_path / "out"
    grade_batch(paths, out, timeout=20)
    rows = {r["submission"]: r for r in csv.DictReader(
        (out / "grades.csv").read_text(encoding="utf-8").splitlines())}
    full = float(rows["Points Possible"]["ex03"])
    for name in subs:
        assert float(rows[name]["ex03"]) == full, rows[name]["errors"]   # nothing zeroed
    assert "same code as carol's ekf_update" in rows["bob"]["flags"]
    assert "same code as bob's ekf_update" in rows["carol"]["flags"]
    assert "same code as the solution's ekf_update" in rows["sol"]["flags"]
    assert rows["dave"]["flags"] == ""
    table = list(csv.DictReader((out / "similarity.csv").read_text(encoding="utf-8")
                                .splitlines()))
    assert tuple(table[0]) == similarity.CSV_HEADER
    pairs = [(r["submission"], r["compared_with"]) for r in table
             if r["kind"] == "submission" and r["flagged"] == "yes"]
    assert pairs == [("bob", "carol")]
    assert {r["submission"] for r in table if r["kind"] == "solution"} == set(subs)
    instructor = (out / "instructor" / "bob" / "feedback.txt").read_text(encoding="utf-8")
    student = (out / "bob" / "feedback.txt").read_text(encoding="utf-8")
    assert "carol" in instructor and "carol" not in student


def test_a_notebook_that_defeats_the_parser_costs_only_its_own_flags(tmp_path):
    """500 unary minuses parse but ``ast.unparse`` recurses too deep on them."""
    deep = "def ekf_update(mu, Sigma, pose, z, R):\n    return " + "-" * 500 + "1\n"
    report = _report(tmp_path, {"deep": deep, "bob": HONEST_B, "carol": renamed(HONEST_B)})
    assert report.flags[0] == ()
    assert [(m.submission, m.other) for m in report.matches
            if m.kind == "submission" and m.flagged] == [(1, 2)]


def test_untouched_templates_are_not_copies_of_each_other(tmp_path):
    """Two blank hand-ins (the exercise as released) share only the boilerplate."""
    nb = json.loads((ROOT / "exercises" / EX03.notebook).read_text(encoding="utf-8"))
    (template,) = ["".join(c["source"]).split("\n", 1)[1] for c in nb["cells"]
                   if c["cell_type"] == "code" and "".join(c["source"]).startswith("# graded")]
    assert "NotImplementedError" in template
    report = _report(tmp_path, {"blank1": template, "blank2": template})
    assert report.flags == ((), ())
    # Nothing but boilerplate is left to compare: no pair is listed, every score is 0.
    assert {m.kind for m in report.matches} == {"solution", "lmlib"}
    assert {(m.score, m.matched) for m in report.matches} == {(0.0, 0)}


def test_a_function_copied_by_many_is_one_flag_naming_three(tmp_path):
    variants = [HONEST_B, renamed(HONEST_B), inert_line(HONEST_B), new_comments(HONEST_B),
                reordered_helpers(HONEST_B)]
    names = [f"s{k}" for k in range(len(variants))]
    report = _report(tmp_path, dict(zip(names, variants)))
    for texts in similarity.flag_texts(report, names):
        (text,) = texts
        assert text.startswith("ex03 ekf_update: ") and "4 classmates' ekf_update (" in text
        assert text.endswith(" and 1 more, see similarity.csv)")
        assert len(re.findall(r"\bs\d \d+%", text)) == similarity.PEERS_NAMED
