"""Weekly assignments (lmgrade.assignments): the file is checked, lateness and its penalty
follow the stated policy at fixed timestamps, and ``grade --assignment`` grades only the
assignment's exercises, shows the policy in the row and the feedback, and names nothing else."""

from __future__ import annotations

import csv
import json
import os
import re
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest

from lmgrade import assignments as A
from lmgrade.exercises import EXERCISES

ROOT = Path(__file__).resolve().parents[1]
CET = timezone(timedelta(hours=1))
DUE = datetime(2027, 2, 12, 23, 59, tzinfo=CET)
CUTOFF = datetime(2027, 2, 19, 23, 59, tzinfo=CET)

GOOD = """
[week3]
title = "The EKF update"
exercises = ["ex03"]
due = 2027-02-12T23:59:00+01:00
penalty_per_day = 10
max_penalty = 30
cutoff = "2027-02-19T23:59:00+01:00"

[week4]
exercises = ["ex04", "ex01"]
due = "2027-02-19T22:59:00Z"
"""


def _file(tmp_path, text, name="assignments.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_the_file_is_read(tmp_path):
    table = A.load_assignments(_file(tmp_path, GOOD), known=EXERCISES)
    w3, w4 = table["week3"], table["week4"]
    assert w3 == A.Assignment("week3", ("ex03",), DUE, A.LatePolicy(10.0, 30.0, CUTOFF),
                              "The EKF update")
    assert w4.exercises == ("ex01", "ex04")
    assert w4.due == datetime(2027, 2, 19, 23, 59, tzinfo=CET)       # the same instant
    assert w4.policy == A.LatePolicy(0.0, 100.0, None)


def test_the_repositorys_example_file_is_the_guides_schedule():
    table = A.load_assignments(ROOT / "assignments.toml", known=EXERCISES)
    covered = sorted(e for a in table.values() for e in a.exercises)
    assert covered == sorted(EXERCISES)        # every exercise is due once
    guide = (ROOT / "book" / "lecturers_guide.md").read_text(encoding="utf-8")
    schedule = {f"week{w}": tuple(re.findall(r"`(ex\d\d)`", due))
                for w, due in re.findall(r"^\| (\d+) \|[^|]*\|([^|]*)\|$", guide, re.M)}
    assert {k: v for k, v in schedule.items() if v} == {k: a.exercises for k, a in table.items()}


@pytest.mark.parametrize("text, message", [
    ('[w]\nexercises = ["ex03"]\ndue = 2027-02-12T23:59:00\n', "no time zone"),
    ('[w]\nexercises = ["ex03"]\ndue = 2027-02-12\n', "with a zone"),
    ('[w]\nexercises = ["ex03"]\ndue = "next friday"\n', "ISO 8601"),
    ('[w]\nexercises = ["ex03"]\n', "no due date"),
    ('[w]\nexercises = ["ex99"]\ndue = 2027-02-12T23:59:00Z\n', "no such exercise ex99"),
    ('[w]\nexercises = "ex03"\ndue = 2027-02-12T23:59:00Z\n', "list of exercise ids"),
    ('[w]\nexercises = ["ex03", "ex03"]\ndue = 2027-02-12T23:59:00Z\n', "twice"),
    ('[w]\nexercises = ["ex03"]\ndue = 2027-02-12T23:59:00Z\npenalty_per_day = 150\n',
     "penalty_per_day must be a percentage"),
    ('[w]\nexercises = ["ex03"]\ndue = 2027-02-12T23:59:00Z\ncutoff = 2027-02-01T00:00:00Z\n',
     "before the due date"),
    ('[w]\nexercises = ["ex03"]\ndue = 2027-02-12T23:59:00Z\nlate = 3\n', "unknown key"),
    ('[w\n', "not valid TOML"),
])
def test_a_wrong_file_is_refused_with_the_reason(tmp_path, text, message):
    with pytest.raises(A.AssignmentError, match=message) as info:
        A.load_assignments(_file(tmp_path, text), known=EXERCISES)
    assert isinstance(info.value, ValueError)


def test_an_unknown_assignment_or_missing_file_names_what_exists(tmp_path):
    with pytest.raises(A.AssignmentError, match=r"no assignment 'week9'.*week3, week4"):
        A.find_assignment("week9", _file(tmp_path, GOOD))
    with pytest.raises(A.AssignmentError, match="no assignments file"):
        A.find_assignment("week3", tmp_path / "absent.toml")
    with pytest.raises(TypeError, match="assignment must be a name"):
        A.find_assignment(3, _file(tmp_path, GOOD))


# Expected by hand: due 2027-02-12 23:59 +01:00, 10 % per started day, cap 30 %, zero
# after the cut-off of 2027-02-19 23:59 +01:00.
@pytest.mark.parametrize("submitted, days, penalty", [
    ("2027-02-10T08:00:00+01:00", 0, 0.0),
    ("2027-02-12T23:59:00+01:00", 0, 0.0),       # at the due time: on time
    ("2027-02-12T22:59:01Z", 1, 10.0),           # one second late (23:59:01 +01:00)
    ("2027-02-13T22:59:00Z", 1, 10.0),           # exactly 24 h late
    ("2027-02-13T23:00:00Z", 2, 20.0),           # 24 h 1 min
    ("2027-02-16T12:00:00+01:00", 4, 30.0),      # 3 d 12 h 1 min: 40 %, capped at 30 %
    ("2027-02-19T23:59:00+01:00", 7, 30.0),      # at the cut-off: still capped
    ("2027-02-20T00:00:00+01:00", 8, 100.0),     # after it: zero
])
def test_lateness_follows_the_policy(submitted, days, penalty):
    assignment = A.Assignment("w", ("ex03",), DUE, A.LatePolicy(10.0, 30.0, CUTOFF))
    late = A.lateness(assignment, A.SubmissionTime(datetime.fromisoformat(submitted), "lms"))
    assert (late.late_days, late.penalty) == (days, penalty)
    assert late.after_cutoff == (penalty == 100.0)
    assert late.submitted.utcoffset() == timedelta(hours=1)      # shown in the due's zone
    assert A.penalised(13.0, late) == pytest.approx(13.0 * (1 - penalty / 100))


def test_submission_time_is_the_lms_else_the_newest_file(tmp_path):
    a, b = tmp_path / "a.ipynb", tmp_path / "b.ipynb"
    a.write_text("{}"), b.write_text("{}")
    t_a = datetime(2027, 2, 13, 10, 0, tzinfo=timezone.utc).timestamp()
    os.utime(a, (t_a, t_a))
    os.utime(b, (t_a - 3600, t_a - 3600))
    got = A.submission_time([a, b])
    assert got == A.SubmissionTime(datetime(2027, 2, 13, 10, 0, tzinfo=timezone.utc),
                                   "file mtime")
    lms = datetime(2027, 2, 11, 9, 30, tzinfo=CET)
    assert A.submission_time([a, b], lms) == A.SubmissionTime(lms, "lms")
    assert A.submission_time([tmp_path / "absent"]) is None
    with pytest.raises(A.AssignmentError, match="no time zone"):
        A.submission_time([a], datetime(2027, 2, 11, 9, 30))


def _solution_notebook(path: Path, notebook: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text((ROOT / "solutions" / notebook).read_text(encoding="utf-8"),
                    encoding="utf-8")
    return path


def test_grade_an_assignment_only_its_exercises_with_the_penalty(tmp_path):
    from lmgrade.grade import grade_batch

    assignment = A.load_assignments(_file(tmp_path, GOOD), known=EXERCISES)["week3"]
    ex03, ex01 = EXERCISES["ex03"], EXERCISES["ex01"]
    subs = tmp_path / "in"
    ontime = _solution_notebook(subs / "ontime" / ex03.notebook, ex03.notebook)
    _solution_notebook(subs / "ontime" / ex01.notebook, ex01.notebook)       # not due now
    late = _solution_notebook(subs / "late" / ex03.notebook, ex03.notebook)
    lms = _solution_notebook(subs / "lms" / ex03.notebook, ex03.notebook)
    stamp = {ontime: datetime(2027, 2, 12, 20, 0, tzinfo=CET),
             late: datetime(2027, 2, 14, 9, 0, tzinfo=CET),                 # 1 d 9 h 1 min
             lms: datetime(2027, 3, 1, 0, 0, tzinfo=CET)}                   # the file lies
    for path, when in stamp.items():
        os.utime(path, (when.timestamp(), when.timestamp()))
    out = tmp_path / "out"
    grade_batch([subs / "ontime", subs / "late", subs / "lms"], out, timeout=20,
                assignment=assignment,
                submitted_at={str(subs / "lms"): datetime(2027, 2, 12, 12, 0, tzinfo=CET)})
    reader = csv.DictReader((out / "grades.csv").read_text(encoding="utf-8").splitlines())
    assert [c for c in reader.fieldnames if c.startswith("ex")] == ["ex03"]
    rows = {r["submission"]: r for r in reader}
    full = sum(t.points for t in ex03.tests)                 # ex03 alone is the maximum
    assert float(rows["Points Possible"]["max"]) == full
    r = rows["ontime"]
    assert (r["total"], r["max"], r["late_days"], r["penalty"], r["submitted_from"]) == (
        f"{full:g}", f"{full:g}", "0", "0%", "file mtime")
    assert r["submitted_at"] == "2027-02-12T20:00:00+01:00" and r["errors"] == ""
    r = rows["late"]
    assert (r["late_days"], r["penalty"], r["score_before_penalty"]) == ("2", "20%", f"{full:g}")
    assert float(r["total"]) == pytest.approx(0.8 * full)
    r = rows["lms"]
    assert (r["submitted_from"], r["late_days"], r["total"]) == ("lms", "0", f"{full:g}")
    feedback = (out / "late" / "feedback.txt").read_text(encoding="utf-8")
    assert "Late by 2 days: penalty 20%" in feedback and "Assignment: week3" in feedback
    for name in ("ontime", "late", "lms"):
        for text in ((out / name / "feedback.txt").read_text(encoding="utf-8"),
                     (out / "instructor" / name / "feedback.txt").read_text(encoding="utf-8"),
                     (out / name / "results.json").read_text(encoding="utf-8")):
            assert "ex01" not in text and "no notebook" not in text, name
    result = json.loads((out / "late" / "results.json").read_text(encoding="utf-8"))
    assert result["score"] == pytest.approx(0.8 * full) and result["extra_data"]["max_score"] == full


def test_the_cli_refuses_an_unknown_assignment_before_grading(tmp_path, capsys):
    from lmgrade.__main__ import main

    code = main(["grade", str(tmp_path), "--out", str(tmp_path / "out"),
                 "--assignment", "week9", "--assignments", str(_file(tmp_path, GOOD))])
    assert code == 2
    assert "no assignment 'week9'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
