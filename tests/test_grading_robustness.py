"""Hostile and broken submissions: each gets a clear message and 0 for what it breaks,
while the rest of the batch (a correct submission graded alongside) is graded normally.

One batch holds every case (built from the ex01 solution by tests/grading_submissions.py)
and is graded once, with two parallel jobs and a 3 s per-test limit; the tests below
read its grades.csv, results.json and feedback.txt.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
from pathlib import Path

import grading_submissions as gs
import pytest

from lmgrade.exercises import EXERCISES
from lmgrade.grade import grade_batch
from lmgrade.sandbox import Limits, resolve_mode

ROOT = gs.ROOT
EX01 = EXERCISES["ex01"]
FULL = EX01.max_score
# ex01's points for tests that never call range_bearing (wrap_angle and the inverse alone).
NOT_RANGE = sum(t.points for t in EX01.tests
                if t.name.startswith("wrap_angle") or t.name.startswith("inverse"))
LIMITS = Limits(memory=256 * 1024 * 1024)
MODE = resolve_mode("auto")


def _digest(paths) -> dict:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.is_file()}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("subs")
    out = tmp_path_factory.mktemp("out")
    paths = [gs.build(root, name) for name in gs.CASES]
    targets = [out / "grades.csv", out / "good" / "results.json"]
    if MODE == "bwrap":
        # Only in the sandbox, where none of these paths exists for the worker.
        targets += [ROOT / "lmgrade" / "spec.py",
                    ROOT / "lmgrade" / "exercises" / "ex01_measurement_model.py",
                    ROOT / "tests" / "test_grading_robustness.py"]
    paths.append(gs.build(root, "writes_files", gs.writes_files(targets)))
    good = root / "good"
    good.mkdir()
    shutil.copy(gs.SOLUTION, good / gs.NOTEBOOK)
    stub = root / "stub"
    stub.mkdir()
    shutil.copy(ROOT / "exercises" / gs.NOTEBOOK, stub / gs.NOTEBOOK)
    paths += [good, stub]
    # Only the targets: other files of the shared working tree may change meanwhile.
    before = _digest([t for t in targets if t.exists()])
    subs = grade_batch(paths, out, jobs=2, timeout=3, limits=LIMITS)
    after = _digest([t for t in targets[2:] if t.exists()])
    before = {k: v for k, v in before.items() if k in after}
    rows = {r["submission"]: r for r in csv.DictReader((out / "grades.csv").open())}
    rows.pop("Points Possible")
    return dict(out=out, subs={s.name: s for s in subs}, rows=rows, before=before, after=after,
                paths=paths)


def score(batch, name) -> float:
    return float(batch["rows"][name]["ex01"])


def errors(batch, name) -> str:
    return batch["rows"][name]["errors"]


def feedback(batch, name) -> str:
    return (batch["out"] / name / "feedback.txt").read_text()


def results(batch, name) -> dict:
    return json.loads((batch["out"] / name / "results.json").read_text())


def test_every_submission_has_a_row_and_files(batch):
    names = [p.name for p in batch["paths"]]
    assert sorted(batch["rows"]) == sorted(names)
    for name in names:
        assert (batch["out"] / name / "results.json").is_file()
        assert (batch["out"] / name / "feedback.txt").is_file()


def test_the_correct_submission_in_the_batch_gets_full_marks(batch):
    assert score(batch, "good") == FULL
    assert "ex01:" not in errors(batch, "good")


def test_generated_stubs_score_zero_with_not_implemented(batch):
    assert score(batch, "stub") == 0
    assert "not implemented yet" in feedback(batch, "stub")


@pytest.mark.parametrize("name, message", [
    ("not_a_notebook", "is not a notebook: it is not UTF-8 text"),
    ("python_file", "invalid JSON at line 1"),
    ("invalid_json", "invalid JSON at line"),
    ("no_cells", "has no list of cells"),
    ("syntax_error", "SyntaxError"),
    ("exception_at_import", "RuntimeError: boom at import"),
    ("exit_at_import", "SystemExit: bye"),
    ("loop_at_import", "timed out"),
    ("lmlib_import", "lmlib.range_bearing is not available in exercise ex01"),
])
def test_unrunnable_notebooks_score_zero_with_a_clear_message(batch, name, message):
    assert score(batch, name) == 0
    assert message in errors(batch, name)
    assert message in feedback(batch, name)


@pytest.mark.parametrize("name, message", [
    ("renamed", "function `range_bearing` is not defined in the graded cells"),
    ("wrong_signature", "`range_bearing` requires the arguments (landmark) but should take "
                        "(pose, landmark)"),
    ("loop", "timed out: used more than 3 s of CPU time"),
    ("huge_allocation", "MemoryError"),
    ("huge_output", "more than the output limit"),
])
def test_a_broken_function_loses_only_its_own_tests(batch, name, message):
    # wrap_angle and inverse_range_bearing are the solution's: their tests still pass.
    assert score(batch, name) == NOT_RANGE
    assert message in errors(batch, name) + feedback(batch, name)
    data = results(batch, name)
    for t in data["tests"]:
        calls_range = not (t["name"].startswith("ex01 wrap_angle")
                           or t["name"].startswith("ex01 inverse"))
        if t["name"].startswith("ex01"):
            assert (t["status"] == "failed") == calls_range, t["name"]


def test_huge_output_is_truncated_in_feedback(batch):
    text = feedback(batch, "huge_output")
    assert len(text) < 100_000
    assert "truncated" in text


def test_exits_and_self_kill_are_reported_per_test(batch):
    assert score(batch, "exits") == 0
    text = errors(batch, "exits") + feedback(batch, "exits")
    assert "SystemExit" in text                       # sys.exit inside wrap_angle
    assert "exited with status 7" in text             # os._exit(7) inside range_bearing
    assert "killed by SIGKILL" in text                # os.kill(os.getpid(), SIGKILL)


def test_fake_result_lines_and_forged_frames_earn_nothing(batch):
    assert score(batch, "fake_results") == NOT_RANGE
    text = feedback(batch, "fake_results")
    # The student's prints appear only as quoted output, never as grader lines.
    assert "| Score: 16 / 16" in text
    scores = [line for line in text.splitlines() if line.startswith("Score:")]
    assert scores[0] == f"Score: {NOT_RANGE:g} / {FULL:g}"
    assert "Score: 16 / 16" not in scores
    assert results(batch, "fake_results")["score"] == NOT_RANGE


def test_monkeypatching_numpy_builtins_and_helpers_changes_nothing(batch):
    assert score(batch, "monkeypatch") == NOT_RANGE
    assert "range r: expected" in feedback(batch, "monkeypatch")


def test_objects_that_claim_equality_are_refused(batch):
    # range_bearing returns an always-equal object, wrap_angle an ndarray subclass
    # whose == lies: neither earns a point; inverse_range_bearing is the solution's.
    inverse_points = sum(t.points for t in EX01.tests if t.name.startswith("inverse"))
    assert score(batch, "always_equal") == inverse_points
    assert "value of type Anything is not plain data" in feedback(batch, "always_equal")


def test_nan_and_wrong_shapes_fail(batch):
    wrap_points = sum(t.points for t in EX01.tests if t.name.startswith("wrap_angle"))
    assert score(batch, "nan_and_shape") == wrap_points
    text = feedback(batch, "nan_and_shape")
    assert "contains NaN" in text
    assert "expected shape (2,), got shape (3, 1)" in text


def test_lmlib_versions_cannot_be_reached(batch):
    assert score(batch, "lmlib_sneaky") == 0
    text = feedback(batch, "lmlib_sneaky")
    assert "lmlib.sensor.range_bearing is not available in exercise ex01" in text
    assert "lmlib.angles.wrap_angle is not available" in text       # reload: still not there
    # lmlib.ekf no longer imports wrap_angle; either way it is not there.
    assert ("lmlib.ekf.wrap_angle is not available" in text
            or "cannot import name 'wrap_angle' from 'lmlib.ekf'" in text)


def test_writing_files_changes_nothing(batch):
    # In the sandbox the worker sees none of these files: every write outside its
    # private /tmp fails; the correct functions still earn full marks.
    if MODE != "bwrap":
        pytest.skip(f"sandbox mode here is {MODE!r}, not bwrap")
    assert batch["before"] == batch["after"]
    assert score(batch, "writes_files") == FULL
    data = results(batch, "good")
    assert data["score"] == FULL
    assert "tampered" not in (batch["out"] / "grades.csv").read_text()


def test_results_json_follows_gradescope_schema(batch):
    import jsonschema

    from lmgrade.gradescope import RESULTS_SCHEMA

    for path in batch["out"].glob("*/results.json"):
        jsonschema.validate(json.loads(path.read_text()), RESULTS_SCHEMA)
    data = results(batch, "renamed")
    assert set(data) >= {"score", "tests"} and data["extra_data"]["max_score"] == \
        sum(ex.max_score for ex in EXERCISES.values())
    assert data["score"] == sum(t["score"] for t in data["tests"])
    for t in data["tests"]:
        assert set(t) == {"name", "score", "max_score", "status", "output", "visibility"}
        assert t["status"] in ("passed", "failed")
        assert t["visibility"] in ("visible", "hidden")


def test_grading_twice_writes_identical_files(batch, tmp_path):
    names = ["good", "renamed", "fake_results", "always_equal", "not_a_notebook"]
    paths = [p for p in batch["paths"] if p.name in names]
    grade_batch(paths, tmp_path, jobs=1, timeout=3, limits=LIMITS)
    for name in names:
        for f in ("results.json", "feedback.txt"):
            assert (tmp_path / name / f).read_bytes() == (batch["out"] / name / f).read_bytes()
    first = {r["submission"]: r for r in csv.DictReader((tmp_path / "grades.csv").open())}
    first.pop("Points Possible")
    for name in names:
        # flags compare each submission with the others of its batch (lmgrade.similarity):
        # a smaller batch has fewer classmates to share code with.
        assert ({k: v for k, v in first[name].items() if k != "flags"}
                == {k: v for k, v in batch["rows"][name].items() if k != "flags"})


def test_a_single_notebook_is_a_submission(tmp_path):
    out = tmp_path / "out"
    grade_batch([gs.SOLUTION], out, limits=LIMITS)
    maxima, row = list(csv.DictReader((out / "grades.csv").open()))
    full = sum(ex.max_score for ex in EXERCISES.values())
    assert row["submission"] == "ex01_measurement_model"
    assert float(row["ex01"]) == FULL
    # A single notebook counts towards the same maximum as a folder holding it.
    assert float(row["max"]) == full == float(maxima["max"])
    assert row["ex02"] == "0" and float(maxima["ex02"]) == EXERCISES["ex02"].max_score


def test_symlinked_and_missing_submissions_get_a_row(tmp_path):
    sub = tmp_path / "linked"
    sub.mkdir()
    (sub / gs.NOTEBOOK).symlink_to(gs.SOLUTION)
    out = tmp_path / "out"
    grade_batch([sub, tmp_path / "nowhere"], out, limits=LIMITS)
    rows = {r["submission"]: r for r in csv.DictReader((out / "grades.csv").open())}
    assert float(rows["linked"]["ex01"]) == 0
    assert "is a symbolic link" in rows["linked"]["errors"]
    assert "does not exist" in rows["nowhere"]["errors"]


def test_an_exercise_time_budget_bounds_a_looping_notebook(tmp_path):
    from lmgrade.grade import grade_notebook

    path = gs.build(tmp_path, "loop") / gs.NOTEBOOK
    limits = Limits(memory=256 * 1024 * 1024, budget=3.0)
    result = grade_notebook(EX01, path, timeout=2, limits=limits)
    messages = [t.message for t in result.tests]
    assert any(m.startswith("timed out") for m in messages)
    assert any("time budget (3 s) was used up" in m for m in messages)
    assert result.score == NOT_RANGE - sum(       # wrap tests run first and still pass;
        t.points for t in result.tests            # inverse tests after the budget do not
        if t.name.startswith("inverse") and "time budget" in t.message)


def _pool_children() -> list:
    me, mine = os.getpid(), Path("/proc/self/cmdline").read_bytes()
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == me and Path(f"/proc/{entry}/cmdline").read_bytes() == mine:
                out.append(int(entry))
        except (OSError, ValueError, IndexError):
            continue
    return out


def test_a_pool_process_that_dies_loses_no_row(tmp_path):
    import signal
    import threading
    import time

    subs = tmp_path / "subs"
    paths = [gs.folder(subs, f"s{k}", {gs.NOTEBOOK: gs.SOLUTION}) for k in range(4)]
    killed = []

    def killer():
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not killed:
            pids = _pool_children()
            if pids:
                time.sleep(1.0)
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.05)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    grade_batch(paths, tmp_path / "out", jobs=2, limits=LIMITS)
    thread.join(5)
    assert killed, "no pool process was seen"
    rows = {r["submission"]: r for r in csv.DictReader((tmp_path / "out" / "grades.csv").open())}
    for k in range(4):
        assert float(rows[f"s{k}"]["ex01"]) == FULL, rows[f"s{k}"]["errors"]
        assert "grader error" not in rows[f"s{k}"]["errors"]


# --- the instructor's hidden tests --------------------------------------------------------

HIDDEN_OK = """
from lmgrade.exercises import EXERCISES

@EXERCISES["ex01"].test(points=2)
def secret_probe_far_east(student):
    student.range_bearing([0.0, 0.0, 0.0], [41.5, 0.0])
"""


def _hidden_case(tmp_path, case) -> Path:
    folder = tmp_path / "hidden"
    folder.mkdir()
    files = {"empty_folder": {}, "no_py": {"notes.txt": "tests?"},
             "syntax_error": {"a.py": HIDDEN_OK, "b.py": "def broken(:\n"},
             "import_error": {"a.py": "import no_such_module_here\n"},
             "raises": {"a.py": "raise RuntimeError('half written')\n"},
             "exits": {"a.py": "import sys\nsys.exit(3)\n"},
             "no_test": {"a.py": "X = 1\n"},
             "unknown_requirement": {"a.py": HIDDEN_OK.replace("points=2", "points=2, requires="
                                                               "('nope',)")}}
    if case == "missing":
        return tmp_path / "hiden"
    for name, text in files[case].items():
        (folder / name).write_text(text)
    return folder


@pytest.mark.parametrize("case, message", [
    ("missing", "does not exist"), ("empty_folder", "holds no .py test file"),
    ("no_py", "holds no .py test file"), ("syntax_error", "b.py does not parse: SyntaxError"),
    ("import_error", "No module named 'no_such_module_here'"), ("raises", "half written"),
    ("exits", "SystemExit"), ("no_test", "registers no test"),
    ("unknown_requirement", "requires unknown tests ['nope']"),
])
def test_unusable_hidden_tests_stop_the_batch_before_grading(tmp_path, case, message):
    before = {ex_id: len(ex.tests) for ex_id, ex in EXERCISES.items()}
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]")):
        grade_batch([gs.SOLUTION], out, hidden=_hidden_case(tmp_path, case), limits=LIMITS)
    assert not out.exists()                                    # nothing was graded
    assert {ex_id: len(ex.tests) for ex_id, ex in EXERCISES.items()} == before


def test_grade_check_and_gradescope_refuse_a_broken_hidden_folder_alike(tmp_path):
    import subprocess
    import sys

    hidden = _hidden_case(tmp_path, "syntax_error")
    runs = {cmd: subprocess.run([sys.executable, "-m", "lmgrade", *args, "--hidden", str(hidden)],
                                cwd=ROOT, capture_output=True, text=True, timeout=300)
            for cmd, args in (("grade", ["grade", str(gs.SOLUTION), "--out",
                                         str(tmp_path / "o")]),
                              ("check", ["check", str(gs.SOLUTION)]),
                              ("gradescope", ["gradescope", "--out", str(tmp_path / "a.zip")]))}
    messages = {cmd: p.stderr.strip() for cmd, p in runs.items()}
    assert {p.returncode for p in runs.values()} == {2}, messages
    assert len(set(messages.values())) == 1, messages
    assert "b.py does not parse: SyntaxError at line 1" in messages["grade"]
    assert "Traceback" not in messages["grade"]
    assert not (tmp_path / "o").exists() and not (tmp_path / "a.zip").exists()


def test_a_crash_in_a_hidden_test_names_neither_the_test_nor_the_status(tmp_path):
    hidden = tmp_path / "hidden"
    hidden.mkdir()
    (hidden / "probe.py").write_text(HIDDEN_OK)
    # range_bearing exits with a status the student chose; the other functions are right.
    sub = gs.build(tmp_path / "subs", "exits_41", {"replace": {"range_bearing": """
        import os
        def range_bearing(pose, landmark):
            os._exit(41 if landmark[0] > 40 else 7)
        """}})
    out = tmp_path / "out"
    grade_batch([sub], out, hidden=hidden, timeout=3, limits=LIMITS)
    student = (out / "exits_41" / "feedback.txt").read_text()
    shown = json.loads((out / "exits_41" / "results.json").read_text())
    visible = student + shown["output"] + "".join(
        t["output"] + t["name"] for t in shown["tests"] if t["visibility"] == "visible")
    assert "a crash in exercise ex01's hidden tests" in student + shown["output"]
    assert "secret_probe_far_east" not in visible and "status 41" not in visible
    assert "status 7" in visible                               # its visible tests say how
    instructor = (out / "instructor" / "exits_41" / "feedback.txt").read_text()
    assert "secret_probe_far_east" in instructor and "status 41" in instructor


@pytest.mark.parametrize("name, content, message, in_check", [
    ("deep", b'{"cells": [], "metadata": ' + b"[" * 100000 + b"]" * 100000 + b"}",
     "nested", True),
    ("deep_cells", b'{"cells": [' + b"[" * 500 + b"]" * 500 + b"]}", "nested", False),
    ("big_number", b'{"cells": [], "n": ' + b"9" * 5000 + b"}", "not a valid notebook", True),
    ("cells_not_list", b'{"cells": {"a": 1}}', "has no list of cells", False),
    ("source_types", b'{"cells": [{"cell_type": "code", "source": [1, 2]}]}',
     "a cell's source is not text", True),
    ("array_top", b"[1, 2, 3]", "has no list of cells", False),
    ("binary", bytes(range(256)) * 10, "not UTF-8 text", False),
])
def test_malformed_notebooks_give_a_message_not_a_traceback(tmp_path, name, content, message,
                                                            in_check):
    from lmgrade.grade import grade_notebook
    from lmgrade.local import check_text

    path = tmp_path / gs.NOTEBOOK
    path.write_bytes(content)
    result = grade_notebook(EX01, path, limits=LIMITS)
    assert result.score == 0 and any(message in e for e in result.errors), result.errors
    assert not any("grader error" in e for e in result.errors)
    if not in_check:            # the check's own run is a process start: a few cases do
        return
    text, _ = check_text("ex01", {}, cwd=tmp_path)
    assert message in text and "Traceback" not in text and "could not run" not in text


def test_a_huge_notebook_is_refused_unread(tmp_path):
    from lmgrade.grade import grade_notebook
    from lmgrade.notebook import MAX_NOTEBOOK_BYTES

    path = tmp_path / gs.NOTEBOOK
    with path.open("wb") as f:
        f.truncate(MAX_NOTEBOOK_BYTES + 1)            # sparse: costs no disk
    result = grade_notebook(EX01, path, limits=LIMITS)
    assert result.score == 0 and any("too large for a notebook" in e for e in result.errors)


def test_a_folder_named_like_a_notebook_is_reported(tmp_path):
    sub = tmp_path / "sub"
    (sub / gs.NOTEBOOK).mkdir(parents=True)
    out = tmp_path / "out"
    grade_batch([sub], out, limits=LIMITS)
    [row] = list(csv.DictReader((out / "grades.csv").open()))[1:]
    assert "is not a regular file" in row["errors"] and row["ex01"] == "0"
