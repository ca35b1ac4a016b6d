"""Every row of the gradebook lands on the right student.

One batch (graded once, module fixture) holds the names that used to be lost or
swapped: two ``alice`` folders of two sections, ``李雷``, ``韩梅梅``, ``José`` and ``Josè``,
a Canvas bulk download (one flat folder, files ``<name>_<user id>_<submission id>_<file>``)
and a deeply nested notebook, with a Canvas roster.  The expected values are written
here by hand (the roster's ids, the paths the test made, the solution's 17 points of
ex01, Canvas's documented column names), never read back from the grader.  The LMS
layouts are synthetic downloads in each documented shape.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import unicodedata
from pathlib import Path

import grading_submissions as gs
import jsonschema
import pytest

from lmgrade import gradescope
from lmgrade.collect import collect, detect_layout
from lmgrade.exercises import EXERCISES
from lmgrade.grade import grade_batch, safe_name
from lmgrade.notebook import exercise_id_of
from lmgrade.roster import assign, parse_roster
from lmgrade.sandbox import Limits

ROOT = gs.ROOT
FULL01 = 17.0                    # ex01's points, from its test list: 16 + ... (checked below)
LIMITS = Limits(memory=256 * 1024 * 1024)
BROKEN = b"{ this is not JSON"
CANVAS_ROSTER = """Student,ID,SIS User ID,SIS Login ID,Section,Notebooks (123)
    Points Possible,,,,,126
"Smith, John",12345,S-12345,jsmith,Tue,
"Doe, Jane",222,S-222,jdoe,Tue,
李雷,1001,S-1001,lilei,Wed,
José García,1002,S-1002,jgarcia,Wed,
alice,1003,S-1003,alice,Wed,
"""


def test_ex01_is_worth_17_points():
    assert EXERCISES["ex01"].max_score == FULL01


def _deep(depth: int = 5000) -> bytes:
    return ('{"cells": [], "metadata": ' + "[" * depth + "]" * depth + "}").encode()


def _write(folder: Path, name: str, content) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_bytes(content if isinstance(content, bytes) else Path(content).read_bytes())
    return path


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("subs")
    out = tmp_path_factory.mktemp("out") / "graded"
    _write(root / "sec1" / "alice", gs.NOTEBOOK, gs.SOLUTION)
    _write(root / "sec2" / "alice", gs.NOTEBOOK, BROKEN)
    _write(root / "李雷", gs.NOTEBOOK, gs.SOLUTION)
    _write(root / "韩梅梅", gs.NOTEBOOK, BROKEN)
    _write(root / unicodedata.normalize("NFD", "José"), gs.NOTEBOOK, BROKEN)
    _write(root / "Josè", gs.NOTEBOOK, BROKEN)
    _write(root / "deep", gs.NOTEBOOK, _deep())
    canvas = root / "canvas_download"
    _write(canvas, "smithjohn_12345_678901_ex01_measurement_model.ipynb", gs.SOLUTION)
    _write(canvas, "doejane_LATE_222_678902_ex01_measurement_model.ipynb", BROKEN)
    gsc = _gradescope_download(root, sid="1002")
    roster = root / "roster.csv"
    roster.write_text(CANVAS_ROSTER, encoding="utf-8")
    paths = [root / "sec1" / "alice", root / "sec2" / "alice", canvas, gsc] + sorted(
        p for p in root.iterdir() if p.is_dir() and p.name not in ("sec1", "sec2", canvas.name,
                                                                   gsc.name))
    subs = grade_batch(paths, out, jobs=2, timeout=3, limits=LIMITS, roster=roster,
                       lms=("canvas", "moodle"))
    rows = list(csv.DictReader((out / "grades.csv").open(encoding="utf-8")))
    return dict(root=root, out=out, subs=subs, rows=rows[1:], maxima=rows[0], paths=paths)


def _by_path(batch, path) -> dict:
    [row] = [r for r in batch["rows"] if r["path"] == str(path)]
    return row


def test_unicode_names_survive_in_rows_and_folders(batch):
    names = {r["name"] for r in batch["rows"]}
    assert {"李雷", "韩梅梅", "José", "Josè"} <= names            # NFC: José once
    assert "José" != "Josè"
    for r in batch["rows"]:
        assert (batch["out"] / r["submission"] / "feedback.txt").is_file()
    folders = {r["name"]: r["submission"] for r in batch["rows"]}
    assert folders["李雷"] == "李雷" and folders["韩梅梅"] == "韩梅梅"
    assert folders["José"] == "José" and folders["Josè"] == "Josè"


def test_every_row_carries_its_exact_path_and_its_score(batch):
    root = batch["root"]
    assert float(_by_path(batch, root / "sec1" / "alice")["ex01"]) == FULL01
    assert float(_by_path(batch, root / "sec2" / "alice")["ex01"]) == 0
    assert float(_by_path(batch, root / "李雷")["ex01"]) == FULL01
    mapping = list(csv.DictReader((batch["out"] / "mapping.csv").open(encoding="utf-8")))
    assert {m["path"] for m in mapping} == {r["path"] for r in batch["rows"]}
    for m in mapping:
        assert m["folder"] == _by_path(batch, m["path"])["submission"]


def test_two_alices_get_distinct_folders_from_their_paths(batch):
    a1 = _by_path(batch, batch["root"] / "sec1" / "alice")["submission"]
    a2 = _by_path(batch, batch["root"] / "sec2" / "alice")["submission"]
    assert a1 != a2 and a1.startswith("alice-") and a2.startswith("alice-")
    for sec, folder in (("sec1", a1), ("sec2", a2)):
        issues = _by_path(batch, batch["root"] / sec / "alice")["issues"]
        assert f"another submission has the same name (alice): this one's folder is {folder}" \
            in issues


def test_the_roster_gives_lms_ids_and_reports_the_rest(batch):
    root = batch["root"]
    lei = _by_path(batch, root / "李雷")
    assert (lei["id"], lei["student"]) == ("1001", "李雷")
    smith = next(r for r in batch["rows"] if r["name"] == "smithjohn")
    assert (smith["id"], smith["student"], float(smith["ex01"])) == ("12345", "Smith, John",
                                                                      FULL01)
    doe = next(r for r in batch["rows"] if r["name"] == "doejane")
    assert doe["id"] == "" and float(doe["ex01"]) == 0 and doe["path"].endswith(
        "doejane_LATE_222_678902_ex01_measurement_model.ipynb")
    # Gradescope's export: the metadata's sid decides (1002), not the name it gives (Li Lei).
    gsc = _by_path(batch, batch["root"] / "gradescope" / "submission_901")
    assert (gsc["id"], gsc["student"]) == ("1002", "José García")
    # Its second submission is Jane Doe's (sid 222), as is the Canvas one: a duplicate.
    jane = _by_path(batch, batch["root"] / "gradescope" / "submission_902")
    assert jane["id"] == "" and "duplicate: 2 submissions match Doe, Jane (222)" in jane["issues"]
    # Two submissions for one student: neither is given the id, both say why.
    for sec in ("sec1", "sec2"):
        row = _by_path(batch, root / sec / "alice")
        assert row["id"] == "" and "duplicate: 2 submissions match alice (1003)" in row["issues"]
    for name in ("韩梅梅", "Josè", "deep"):
        row = next(r for r in batch["rows"] if r["name"] == name)
        assert row["id"] == "" and "not in the roster" in row["issues"], row


def test_canvas_download_files_grade_as_their_exercise(batch):
    # The id is in the middle of the name; the whole download is two students.
    smith = next(r for r in batch["rows"] if r["name"] == "smithjohn")
    assert smith["path"].endswith("smithjohn_12345_678901_ex01_measurement_model.ipynb")
    late = {m["name"]: m["lms_late"] for m in
            csv.DictReader((batch["out"] / "mapping.csv").open(encoding="utf-8"))}
    assert late["doejane"] == "yes" and late["smithjohn"] == ""
    assert exercise_id_of("smithjohn_12345_678901_ex03_ekf_update.ipynb") == "ex03"
    assert exercise_id_of("alex01.ipynb") is None


def test_a_deeply_nested_notebook_gets_a_clear_message(batch):
    row = next(r for r in batch["rows"] if r["name"] == "deep")
    assert "nested" in row["errors"] and "grader error" not in row["errors"], row["errors"]


def test_lms_exports_have_the_documented_columns(batch):
    canvas = list(csv.reader((batch["out"] / "canvas.csv").open(encoding="utf-8")))
    assert canvas[0] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", "Notebooks"]
    assert canvas[1][0] == "Points Possible"
    body = {r[1]: r for r in canvas[2:]}
    assert set(body) == {"12345", "1001", "1002"}           # matched, unique students only
    assert body["12345"] == ["Smith, John", "12345", "S-12345", "jsmith", "Tue", "17"]
    moodle = list(csv.reader((batch["out"] / "moodle.csv").open(encoding="utf-8")))
    assert moodle[0] == ["ID number", "Notebooks"]           # the roster has no emails
    assert sorted(r[0] for r in moodle[1:]) == ["1001", "1002", "12345"]


def test_html_feedback_beside_the_text(batch):
    for r in batch["rows"]:
        text = (batch["out"] / r["submission"] / "feedback.txt").read_text(encoding="utf-8")
        page = (batch["out"] / r["submission"] / "feedback.html").read_text(encoding="utf-8")
        assert page.startswith("<!DOCTYPE html>") and "<pre>" in page
        first = text.splitlines()[0].replace("&", "&amp;").replace("<", "&lt;")
        assert first in page
    # For Canvas's "Re-Upload Submissions": named by the download's prefix of each student.
    upload = sorted(p.name for p in (batch["out"] / "lms_feedback" / "canvas").iterdir())
    assert upload == ["doejane_LATE_222_678902_feedback.html",
                      "smithjohn_12345_678901_feedback.html"]


def test_every_results_json_validates_against_gradescopes_schema(batch):
    files = list(batch["out"].glob("*/results.json"))
    assert len(files) == len(batch["rows"])
    for f in files:
        jsonschema.validate(json.loads(f.read_text(encoding="utf-8")), gradescope.RESULTS_SCHEMA)


def test_any_argument_order_gives_identical_files(tmp_path):
    root = tmp_path / "subs"
    a1 = _write(root / "sec1" / "alice", gs.NOTEBOOK, gs.SOLUTION).parent
    a2 = _write(root / "sec2" / "alice", gs.NOTEBOOK, BROKEN).parent
    bob = _write(root / "Bob", gs.NOTEBOOK, BROKEN).parent
    outs = []
    for k, order in enumerate(([a1, a2, bob], [bob, a2, a1])):
        out = tmp_path / f"out{k}"
        grade_batch(order, out, timeout=3, limits=LIMITS)
        outs.append(out)
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(outs[1]) for p in outs[1].rglob("*") if p.is_file())
    for f in files:
        assert (outs[0] / f).read_bytes() == (outs[1] / f).read_bytes(), f
    rows = {r["path"]: r for r in csv.DictReader((outs[0] / "grades.csv").open())}
    assert float(rows[str(a1)]["ex01"]) == FULL01 and float(rows[str(a2)]["ex01"]) == 0
    # Reused --out: refused, then (force) replaced, the stale alice folders gone.
    with pytest.raises(ValueError, match="not empty"):
        grade_batch([bob], outs[0], timeout=3, limits=LIMITS)
    grade_batch([bob], outs[0], timeout=3, limits=LIMITS, force=True)
    assert sorted(p.name for p in outs[0].iterdir()) == ["Bob", "grades.csv", "instructor",
                                                         "mapping.csv", "similarity.csv"]


def test_force_never_cleans_a_folder_that_is_not_an_output(tmp_path):
    (tmp_path / "thesis.tex").write_text("keep me")
    with pytest.raises(ValueError, match="holds no grades.csv"):
        grade_batch([tmp_path / "nowhere"], tmp_path, force=True, limits=LIMITS)
    assert (tmp_path / "thesis.tex").read_text() == "keep me"


# --- names, rosters and layouts, without grading ------------------------------------------

@pytest.mark.parametrize("name, folder", [
    ("李雷", "李雷"), ("韩梅梅", "韩梅梅"), (unicodedata.normalize("NFD", "José"), "José"),
    ("Josè", "Josè"), ("Ana María", "Ana_María"), ("../../etc", "etc"), ("a/b\\c", "a_b_c"),
    ("\x1b[31mred", "red"), ("...", "submission"), ("Ω-7", "Ω-7"), ("O'Brien", "O'Brien"),
    ("Zoë & Co.", "Zoë_&_Co"), ("tab\there", "tab_here"), ("a:b*c?", "a_b_c"),
])
def test_safe_names_keep_letters_of_any_script(name, folder):
    assert safe_name(name) == folder


def test_roster_header_spellings():
    moodle = parse_roster("First name,Surname,ID number,Email address\n"
                          "Hán,Méi,77,han@example.org\n")
    assert moodle[0].id == "77" and moodle[0].name == "Hán Méi"
    assert moodle[0].email == "han@example.org"
    plain = parse_roster("\ufeffid,name,email\n5,Bob,bob@x\n")
    assert (plain[0].id, plain[0].name) == ("5", "Bob")
    with pytest.raises(ValueError, match="no id column"):
        parse_roster("name,email\nBob,bob@x\n")
    with pytest.raises(ValueError, match="appears twice"):
        parse_roster("id,name\n5,Bob\n5,Rob\n")


def test_roster_matching_never_guesses():
    roster = parse_roster(CANVAS_ROSTER)
    keys = [dict(name="johnsmith"), dict(lms_id="222", name="someone else"),
            dict(name="Nobody"), dict(name="jsmith")]
    m = assign(keys, roster)
    assert m[1].student.id == "222"                      # the id decides, not the name
    assert m[2].student is None and "not in the roster" in m[2].issue
    # johnsmith and jsmith (the login) are the same student: a duplicate, given to neither.
    assert m[0].student is None and m[3].student is None and "duplicate" in m[0].issue


def _moodle_download(root: Path) -> Path:
    d = root / "moodle"
    _write(d / "Li Lei_31_assignsubmission_file_", "ex01_measurement_model.ipynb", BROKEN)
    _write(d / "Li Lei_31_assignsubmission_file_", "ex02_jacobians.ipynb", BROKEN)
    _write(d / "José García_32_assignsubmission_file_", "my_ex03.ipynb", BROKEN)
    return d


def _gradescope_download(root: Path, sid: str = "1001") -> Path:
    d = root / "gradescope"
    _write(d / "submission_901", "ex01_measurement_model.ipynb", BROKEN)
    _write(d / "submission_902", "ex01.ipynb", BROKEN)
    (d / "submission_metadata.yml").write_text(
        f"submission_901:\n  :submitters:\n  - :name: Li Lei\n    :sid: '{sid}'\n"
        "    :email: lilei@example.org\n  :created_at: 2026-01-01\n"
        "submission_902:\n  :submitters:\n  - :name: Jane Doe\n    :sid: '222'\n"
        "    :email: jdoe@example.org\n", encoding="utf-8")
    return d


def test_each_download_layout_is_one_submission_per_student(tmp_path):
    canvas = tmp_path / "canvas"
    _write(canvas, "smithjohn_12345_678901_ex03_ekf_update.ipynb", BROKEN)
    _write(canvas, "smithjohn_12345_678903_ex01_measurement_model.ipynb", BROKEN)
    _write(canvas, "doejane_LATE_222_678902_ex01_measurement_model.ipynb", BROKEN)
    got = collect(canvas)
    assert detect_layout(canvas) == "canvas"
    assert [(c.name, c.lms_id, len(c.files), c.late) for c in got] == [
        ("smithjohn", "12345", 2, False), ("doejane", "222", 1, True)]
    moodle = _moodle_download(tmp_path)
    assert detect_layout(moodle) == "moodle"
    assert [(c.name, len(c.files)) for c in collect(moodle)] == [("José García", 1),
                                                                  ("Li Lei", 2)]
    gsc = _gradescope_download(tmp_path)
    assert detect_layout(gsc) == "gradescope"
    assert [(c.name, c.lms_id, c.email) for c in collect(gsc)] == [
        ("Li Lei", "1001", "lilei@example.org"), ("Jane Doe", "222", "jdoe@example.org")]
    plain = tmp_path / "plain"
    _write(plain / "bob", "ex01.ipynb", BROKEN)
    _write(plain / "eve", "ex02.ipynb", BROKEN)
    assert detect_layout(plain) is None                    # never guessed
    assert [c.name for c in collect(plain, "plain")] == ["bob", "eve"]
    with pytest.raises(ValueError, match="not a Canvas, Moodle or Gradescope download"):
        collect(plain)


def test_a_moodle_download_grades_one_row_per_student(tmp_path):
    from lmgrade.grade import submissions_of

    moodle = _moodle_download(tmp_path)
    items = submissions_of([moodle])
    assert [i.name for i in items] == ["José García", "Li Lei"]
    assert items[1].feedback_as == "Li Lei_31_assignsubmission_file_/feedback.html"
    assert exercise_id_of(items[0].files[0]) == "ex03"


# --- the command line ----------------------------------------------------------------------

def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "lmgrade", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_cli_prints_the_maxima_of_grades_csv_and_the_identity_issues(tmp_path):
    sub = _write(tmp_path / "subs" / "Nobody", gs.NOTEBOOK, gs.SOLUTION).parent
    hidden = tmp_path / "hidden.py"
    hidden.write_text("from lmgrade.exercises import EXERCISES\n"
                      "@EXERCISES['ex01'].test(points=4)\n"
                      "def secret_extra(student):\n    pass\n")
    roster = tmp_path / "roster.csv"
    roster.write_text(CANVAS_ROSTER, encoding="utf-8")
    out = tmp_path / "out"
    proc = _cli("grade", sub, "--out", out, "--hidden", hidden, "--roster", roster,
                "--timeout", "3")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((out / "grades.csv").open(encoding="utf-8")))
    from lmgrade.exercises import EXERCISES

    visible = sum(t.points for e in EXERCISES.values() for t in e.tests if not t.hidden)
    maximum = f"{visible + 4:g}"                             # every exercise + the hidden 4
    assert rows[1]["max"] == maximum == rows[0]["max"]
    assert f"Nobody: 21 / {maximum}" in proc.stdout           # 17 + 4
    assert "IDENTITY ISSUES (1)" in proc.stdout and "not in the roster" in proc.stdout
    assert "no submission from 5 student(s) of the roster" in proc.stdout


def test_collect_lists_each_student_of_a_download(tmp_path, capsys):
    from lmgrade.__main__ import main

    gsc = _gradescope_download(tmp_path)
    assert main(["collect", str(gsc)]) == 0
    out = capsys.readouterr().out
    assert "Li Lei (gradescope; id 1001, email lilei@example.org): 1 notebook(s)" in out
    assert "2 submission(s)" in out
    assert main(["collect", str(tmp_path)]) == 2              # not a download: says so
    assert "not a Canvas, Moodle or Gradescope download" in capsys.readouterr().err
