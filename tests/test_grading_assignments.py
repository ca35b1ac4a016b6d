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


# --- LMS submission times: a CSV (grade --submitted-at), Gradescope's metadata, Canvas's mark --

from lmgrade import collect as C  # noqa: E402

TIMES_TOML = """
[week1]
exercises = ["ex01"]
due = 2027-02-12T23:59:00+01:00
penalty_per_day = 10
max_penalty = 50
cutoff = 2027-02-19T23:59:00+01:00
"""


def test_a_times_csv_is_read_with_zones_and_blanks(tmp_path):
    path = _file(tmp_path, "\ufeffSubmission,Name,Submitted_At\n"
                 "12345,Smith,2027-02-14T01:00:00+01:00\n"
                 "ada@uni.example,Ada,2027-02-12T22:59:00Z\n"
                 "in/bob,Bob,2027-02-12 22:10:03.123456789 -08:00\n"
                 ",,\n"
                 "in/carol,Carol,\n", "times.csv")
    got = C.read_submission_times(path)
    assert [(e.key, e.line) for e in got] == [("12345", 2), ("ada@uni.example", 3),
                                              ("in/bob", 4), ("in/carol", 6)]
    assert got[0].when == datetime(2027, 2, 14, 1, 0, tzinfo=CET)
    assert got[1].when == datetime(2027, 2, 12, 23, 59, tzinfo=CET)        # the same instant
    assert got[2].when == datetime(2027, 2, 12, 22, 10, 3, 123456,
                                   tzinfo=timezone(timedelta(hours=-8)))
    assert got[3].when is None                                             # left blank


@pytest.mark.parametrize("text, message", [
    ("student,time\n1,2027-02-12T23:59:00Z\n", "columns submission and submitted_at"),
    ("submission,submitted_at\n1,next friday\n", r"line 2 \(1\): expected an ISO 8601"),
    ("submission,submitted_at\n1,2027-02-12T23:59:00\n", r"line 2 \(1\).*no time zone"),
    ("submission,submitted_at\n1,2027-02-30T23:59:00Z\n", "no such date"),
    ("submission,submitted_at\n1,2027-02-12T23:59:00Z\n1,2027-02-13T23:59:00Z\n",
     r"line 3: '1' is given twice \(line 2\)"),
    ("submission,submitted_at\n,2027-02-12T23:59:00Z\n", "line 2: no submission"),
])
def test_a_wrong_times_csv_is_refused_naming_the_line(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        C.read_submission_times(_file(tmp_path, text, "times.csv"))


def _gradescope_export(folder: Path, created: dict) -> Path:
    """A Gradescope "Export Submissions" folder: metadata, one folder per submission."""
    folder.mkdir(parents=True)
    lines = []
    for k, (name, (email, when)) in enumerate(created.items()):
        lines += [f"submission_{k + 1}:", "  :submitters:", f"  - :name: {name}",
                  f"    :sid: '{900 + k}'", f"    :email: {email}",
                  f"  :created_at: {when}"]
        _solution_notebook(folder / f"submission_{k + 1}" / EXERCISES["ex01"].notebook,
                           EXERCISES["ex01"].notebook)
    (folder / C.GRADESCOPE_METADATA).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


def test_gradescope_metadata_gives_each_submission_its_time(tmp_path):
    export = _gradescope_export(tmp_path / "gs", {
        "Ada Lovelace": ("ada@uni.example", "2027-02-12 22:10:03.123456000 -08:00"),
        "Bob": ("bob@uni.example", "2027-02-11T09:00:00Z")})
    found = C.collect(export)
    assert [(c.name, c.submitted_at) for c in found] == [
        ("Ada Lovelace", datetime(2027, 2, 13, 7, 10, 3, 123456, tzinfo=CET)),
        ("Bob", datetime(2027, 2, 11, 10, 0, tzinfo=CET))]
    (export / C.GRADESCOPE_METADATA).write_text(
        "submission_1:\n  :submitters:\n  - :name: Ada\n  :created_at: 2027-02-12 22:10:03\n",
        encoding="utf-8")
    ada = C.collect(export)[0]            # collected all the same, dated by its files
    assert ada.submitted_at is None
    assert re.match(r"submission_metadata.yml: submission_1: :created_at:: the time "
                    r"2027-02-12 22:10:03 has no time zone.*its files' times were used",
                    ada.time_note)


def _canvas_item(folder: Path, name: str, uid: str, late=False) -> C.Collected:
    path = folder / f"{name}{'_LATE' if late else ''}_{uid}_7{uid}_ex01_measurement_model.ipynb"
    return C.Collected(name, str(folder), (str(path),), "canvas", lms_id=uid, late=late)


def test_times_are_matched_by_path_or_id_and_problems_are_named(tmp_path):
    from lmgrade.grade import given_times
    from lmgrade.roster import Student

    smith, doe = _canvas_item(tmp_path, "smithjohn", "12345"), _canvas_item(
        tmp_path, "doejane", "22222", late=True)
    gs = C.Collected("Ada", str(tmp_path / "gs" / "submission_1"), (), "gradescope",
                     lms_id="900", email="Ada@Uni.example",
                     submitted_at=datetime(2027, 2, 1, tzinfo=timezone.utc))
    items = [smith, doe, gs]
    roster = [Student("12345", "Smith, John", "js@uni.example", sis_id="s-1"),
              Student("22222", "Doe, Jane"), Student("900", "Ada"), Student("4", "Ghost")]
    t1 = datetime(2027, 2, 14, 1, 0, tzinfo=CET)
    t2 = datetime(2027, 2, 15, 1, 0, tzinfo=CET)
    # by the roster's SIS id, by a file's path, by an email in another case
    got = given_times(items, {"s-1": t1, doe.files[0]: t2, "ada@uni.EXAMPLE": t1}, roster)
    assert got == [(t1, "lms"), (t2, "lms"), (t1, "lms")]
    # not given: the download's own metadata (Gradescope), else nothing (file times later)
    assert given_times(items, None) == [None, None, (gs.submitted_at,
                                                     "lms (gradescope metadata)")]
    csv_file = _file(tmp_path, "submission,submitted_at\n22222,2027-02-15T01:00:00+01:00\n",
                     "lms-times.csv")
    assert given_times(items, csv_file)[1] == (t2, "lms (lms-times.csv)")
    with pytest.raises(ValueError) as info:
        given_times(items, {"99999": t1, "4": t1, "12345": t1, "js@uni.example": t2}, roster)
    message = str(info.value)
    assert "no submission or student '99999' in this batch" in message
    assert "Ghost (4) has no submission in this batch" in message
    assert f"{smith.path} has a time already" in message
    with pytest.raises(ValueError, match="no time zone"):
        given_times(items, {"12345": datetime(2027, 2, 14)})
    with pytest.raises(TypeError, match="submitted_at must be a mapping"):
        given_times(items, [("12345", t1)])


def test_grade_with_lms_times_from_the_cli(tmp_path, capsys):
    """A Canvas download (one time from the CSV, by user id; one marked _LATE whose files
    say on time) and a Gradescope export (its own :created_at:, after the cut-off)."""
    from lmgrade.__main__ import main

    ex01 = EXERCISES["ex01"]
    canvas = tmp_path / "canvas"
    smith = _solution_notebook(canvas / f"smithjohn_12345_678901_{ex01.notebook}", ex01.notebook)
    doe = _solution_notebook(canvas / f"doejane_LATE_22222_678902_{ex01.notebook}", ex01.notebook)
    before_due = datetime(2027, 2, 10, 12, 0, tzinfo=CET).timestamp()
    for path in (smith, doe):
        os.utime(path, (before_due, before_due))
    gs = _gradescope_export(tmp_path / "gs", {
        "Ada Lovelace": ("ada@uni.example", "2027-02-20 10:00:00.5 -08:00"),
        "Bob": ("bob@uni.example", "2027-02-20 10:00:00")})        # no zone: not usable
    bob = next((gs / "submission_2").glob("*.ipynb"))
    os.utime(bob, (before_due, before_due))
    times = _file(tmp_path, "submission,submitted_at\n"
                  "12345,2027-02-14T01:00:00+01:00\n"           # 1 d 1 h 1 min late: 2 days
                  f"{doe},\n", "times.csv")                       # blank: not known
    out = tmp_path / "out"
    args = ["grade", str(canvas), str(gs), "--out", str(out), "--assignment", "week1",
            "--assignments", str(_file(tmp_path, TIMES_TOML)), "--timeout", "20",
            "--no-similarity", "--submitted-at", str(times)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    rows = {r["name"]: r for r in csv.DictReader(
        (out / "grades.csv").read_text(encoding="utf-8").splitlines())}
    full = sum(t.points for t in ex01.tests)
    r = rows["smithjohn"]
    assert (r["submitted_at"], r["submitted_from"], r["late_days"], r["penalty"]) == (
        "2027-02-14T01:00:00+01:00", "lms (times.csv)", "2", "20%")
    assert float(r["total"]) == pytest.approx(0.8 * full) and r["score_before_penalty"] == \
        f"{full:g}"
    r = rows["Ada Lovelace"]                    # 2027-02-20 19:00 +01:00: after the cut-off
    assert (r["submitted_at"], r["submitted_from"], r["late_days"], r["penalty"],
            r["total"]) == ("2027-02-20T19:00:00+01:00", "lms (gradescope metadata)", "8",
                            "100%", "0")
    r = rows["Bob"]                             # dated by its files, and the row says why
    assert (r["submitted_from"], r["late_days"]) == ("file mtime", "0")
    assert ":created_at:: the time 2027-02-20 10:00:00 has no time zone" in r["issues"]
    r = rows["doejane"]
    assert (r["submitted_from"], r["late_days"], r["total"]) == ("file mtime", "0", f"{full:g}")
    assert "Canvas marks this submission late" in r["issues"]
    assert "Canvas marks this submission late" in printed
    feedback = next(out.glob("Ada*/feedback.txt")).read_text(encoding="utf-8")
    assert "(from the LMS)" in feedback and "after the cut-off" in feedback
    # An unknown student stops the run before grading, naming the line.
    bad = _file(tmp_path, "submission,submitted_at\n55555,2027-02-14T01:00:00+01:00\n",
                "bad.csv")
    args[args.index(str(times))] = str(bad)
    args[args.index(str(out))] = str(tmp_path / "out2")
    assert main(args) == 2
    assert "bad.csv line 2: no submission or student '55555'" in capsys.readouterr().err
    assert not (tmp_path / "out2").exists()


def test_collect_writes_a_times_file_that_grade_reads(tmp_path, capsys):
    from lmgrade.__main__ import main

    gs = _gradescope_export(tmp_path / "gs", {
        "Ada": ("ada@uni.example", "2027-02-12 22:10:03 -08:00"),
        "Bob": ("bob@uni.example", "2027-02-11T09:00:00Z")})
    target = tmp_path / "times.csv"
    assert main(["collect", str(gs), "--times", str(target)]) == 0
    assert "submitted 2027-02-12T22:10:03-08:00" in capsys.readouterr().out
    entries = C.read_submission_times(target)
    assert [(e.key, e.when) for e in entries] == [
        ("900", datetime(2027, 2, 13, 7, 10, 3, tzinfo=CET)),
        ("901", datetime(2027, 2, 11, 10, 0, tzinfo=CET))]
    assert main(["collect", str(gs), "--times", str(target)]) == 2     # never overwritten
    assert main(["grade", str(gs), "--out", str(tmp_path / "o"), "--submitted-at",
                 str(target)]) == 2
    assert "--submitted-at needs --assignment" in capsys.readouterr().err
