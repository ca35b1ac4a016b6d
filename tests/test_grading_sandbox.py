"""The sandbox's ``student`` proxy, its limits, hidden tests, the CLI and the registry."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import grading_submissions as gs
import numpy as np
import pytest

from lmgrade.sandbox import Limits, Sandbox, SandboxStudent, Session, resolve_mode
from lmgrade.spec import Exercise, SandboxError, StudentError

ROOT = gs.ROOT
PY = sys.executable

CELLS = [("<demo cell 1>", textwrap.dedent("""
    import numpy as np
    import sympy as sp

    def derive():
        x, m_x = sp.symbols("x m_x", real=True)
        theta = sp.Symbol("theta")
        return sp.Matrix([[m_x - x, sp.cos(theta)]])

    def derive_unknown():
        return sp.Symbol("q") + 1

    class Map:
        def __init__(self, n):
            self.means = np.arange(2.0 * n).reshape(n, 2)
            self.counts = list(range(n))

    def make_map(n):
        return Map(n)

    def echo(*args, **kwargs):
        return args, kwargs

    def where_am_i():
        import os
        print("cwd", os.getcwd())
        return os.getuid()

    def slow(seconds):
        import time
        time.sleep(seconds)
        return 1
    """))]
DEMO = Exercise(id="ex90", notebook="ex90_demo.ipynb", title="demo",
                functions=("derive", "make_map"), forbidden=("lmlib.wrap_angle",))


MODE = resolve_mode("auto")


@pytest.fixture(scope="module")
def student():
    # A sandbox of its own: a sandbox runs one worker at a time, and the other tests'
    # sessions (on the shared sandbox) reset theirs while this one stays open.
    box = Sandbox("auto")
    session = Session(DEMO, CELLS, limits=Limits(), sandbox=box)
    session.start()
    assert session.setup_error is None, session.setup_error
    session.begin_test(20)
    yield SandboxStudent(session)
    session.close()
    box.close(keep_host=False)


def test_symbolic_results_are_substituted_by_symbol_name(student):
    got = student.evaluate_symbolic("derive", {"x": 1.5, "m_x": 4.0, "theta": 0.0})
    np.testing.assert_allclose(got, [[2.5, 1.0]])
    with pytest.raises(StudentError, match="not among the expected names"):
        student.evaluate_symbolic("derive_unknown", {"x": 1.0})


def test_symbolic_results_cross_as_plain_trees_and_are_substituted_in_the_grader():
    # The values never reach the worker, and a student who replaces the worker's
    # substitution helpers changes nothing: the expression crosses as data and the
    # grader rebuilds and substitutes it.
    cells = [("<c>", textwrap.dedent("""
        import sympy as sp
        import lmgrade_rt._calls as calls
        calls._substitute = lambda expr, subs: 42
        calls.substitute_tree = lambda tree, subs: 42
        def derive():
            x = sp.Symbol("x")
            return sp.Matrix([[sp.sin(x) + 1]])
        """))]
    session = Session(DEMO, cells, limits=Limits())
    try:
        session.start()
        session.begin_test(20)
        got = SandboxStudent(session).evaluate_symbolic("derive", {"x": 0.5})
    finally:
        session.close()
    np.testing.assert_allclose(got, [[np.sin(0.5) + 1]])


def test_expression_trees_admit_only_whitelisted_nodes():
    from lmgrade import _calls
    from lmgrade.codec import CodecError

    with pytest.raises(CodecError, match="not allowed"):
        _calls.substitute_tree(["Function", ["Symbol", "x"]], {"x": 1.0})
    with pytest.raises(CodecError, match="malformed"):
        _calls.substitute_tree(["Matrix", 2, 2, [["Integer", "1"]]], {})


def test_attributes_of_returned_objects_come_back_as_plain_data(student):
    got = student.call("make_map", 3, attrs=("means", "counts"))
    assert set(got) == {"means", "counts"}
    np.testing.assert_array_equal(got["means"], np.arange(6.0).reshape(3, 2))
    assert got["counts"] == [0, 1, 2]
    with pytest.raises(StudentError) as err:
        student.call("make_map", 1, attrs=("covs",))
    assert err.value.kind == "AttributeError"
    with pytest.raises(StudentError, match="not plain data"):
        student.make_map(2)                     # the object itself cannot cross


def test_arguments_cross_as_copies(student):
    args, kwargs = student.echo(np.eye(2), (1, "a"), None, flag=True, x=np.nan)
    np.testing.assert_array_equal(args[0], np.eye(2))
    assert args[1] == (1, "a") and args[2] is None and kwargs["flag"] is True
    assert np.isnan(kwargs["x"])


def test_missing_function_is_a_clear_student_error(student):
    with pytest.raises(StudentError) as err:
        student.nonexistent(1)
    assert err.value.kind == "MissingFunction"
    assert "`nonexistent` is not defined" in err.value.message


@pytest.mark.skipif(MODE == "none", reason="no sandbox here: nothing is dropped")
def test_worker_runs_unprivileged_in_a_scratch_folder(student):
    assert student.where_am_i() != 0


def test_the_view_holds_the_allow_list_and_says_why_the_rest_is_missing(monkeypatch):
    from lmgrade import allowed

    monkeypatch.setitem(allowed.ALLOWED, "ex90", ("chi2_gate",))
    cells = [("<c>", "import lmlib\ndef f():\n    return lmlib.wrap_angle(7.0)\n"
                     "def g():\n    return float(lmlib.chi2_gate(0.95))\n"
                     "def h(module, name):\n    import importlib\n"
                     "    getattr(importlib.import_module(module), name)\n    return 1\n")]
    session = Session(DEMO, cells, limits=Limits())
    try:
        session.start()
        session.begin_test(20)
        s = SandboxStudent(session)
        with pytest.raises(StudentError, match="lmlib.wrap_angle is not available in exercise "
                                               "ex90: while grading, this exercise's code may "
                                               "use only chi2_gate of lmlib"):
            s.f()
        assert abs(s.g() - 5.991464547107979) < 1e-9    # the allowed name is there
        # ... and nothing else: a private kernel, a public function of another module
        for module, name in (("lmlib.association", "_innovations"), ("lmlib.mapper",
                                                                     "map_landmarks"),
                             ("lmlib.gating", "mahalanobis2")):
            with pytest.raises(StudentError, match=f"{name} is not available"):
                s.h(module, name)
    finally:
        session.close()


def test_an_allow_list_that_contradicts_the_exercise_is_refused(monkeypatch):
    from lmgrade import allowed, view

    # range_bearing needs wrap_angle, which DEMO forbids; derive is what DEMO asks for.
    for names, match in ((("range_bearing",), "wrap_angle"), (("derive",), "what it asks for"),
                         (("no_such_name",), "definitions of lmlib's top level")):
        monkeypatch.setitem(allowed.ALLOWED, "ex90", names)
        with pytest.raises(ValueError, match=match):
            view.build_view(DEMO)


def test_timeout_kills_the_worker_and_the_next_test_gets_a_new_one():
    session = Session(DEMO, CELLS, limits=Limits())
    try:
        session.start()
        session.begin_test(1.0)
        s = SandboxStudent(session)
        with pytest.raises(SandboxError, match="timed out"):
            s.slow(60)
        assert s.crashed
        session.begin_test(20)
        assert s.slow(0) == 1 and not s.crashed
    finally:
        session.close()


def _hidden_dir(tmp_path) -> Path:
    folder = tmp_path / "hidden"
    folder.mkdir()
    (folder / "extra_ex01.py").write_text(textwrap.dedent('''
        import numpy as np
        from lmgrade.exercises import EXERCISES
        from lmgrade.spec import expect_close

        @EXERCISES["ex01"].test(points=3)
        def secret_range_case(student):
            """A landmark due east, 5 m away."""
            got = student.range_bearing(np.array([0.0, 0.0, 0.0]), np.array([5.0, 0.0]))
            expect_close(got, [5.0, 0.0], what="SECRET-DETAIL", atol=1e-9)
        '''))
    return folder


def test_grade_cli_with_hidden_tests_and_jobs(tmp_path):
    subs = tmp_path / "subs"
    good = subs / "good"
    good.mkdir(parents=True)
    shutil.copy(gs.SOLUTION, good / gs.NOTEBOOK)
    wrong = gs.build(subs, "zero", {"replace": {"range_bearing": gs.ZERO}})
    out = tmp_path / "out"
    proc = subprocess.run([PY, "-m", "lmgrade", "grade", str(good), str(wrong),
                           "--out", str(out), "--jobs", "2", "--timeout", "5",
                           "--hidden", str(_hidden_dir(tmp_path))],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = {r["submission"]: r for r in csv.DictReader((out / "grades.csv").open())}
    from lmgrade.exercises import EXERCISES

    full = EXERCISES["ex01"].max_score + 3
    assert float(rows["good"]["ex01"]) == full
    assert float(rows["zero"]["ex01"]) < full - 3
    for name in ("good", "zero"):
        data = json.loads((out / name / "results.json").read_text())
        hidden = [t for t in data["tests"] if t["name"] == "ex01 secret_range_case"]
        assert hidden and hidden[0]["visibility"] == "hidden" and hidden[0]["max_score"] == 3
        assert "SECRET-DETAIL" not in (out / name / "results.json").read_text()
        assert "SECRET-DETAIL" not in (out / name / "feedback.txt").read_text()
    assert json.loads((out / "zero" / "results.json").read_text())["tests"][-1]["status"] == \
        "failed"


def test_check_cli_exit_status(tmp_path):
    ok = subprocess.run([PY, "-m", "lmgrade", "check",
                         str(ROOT / "solutions" / "ex01_measurement_model.ipynb")],
                        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert ok.stdout.rstrip().endswith("Score: 16 / 16") or "Score:" in ok.stdout
    bad = subprocess.run([PY, "-m", "lmgrade", "check",
                          str(ROOT / "exercises" / "ex01_measurement_model.ipynb")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 1
    assert "FAIL" in bad.stdout and "not implemented yet" in bad.stdout
    other = tmp_path / "notes.ipynb"
    other.write_text("{}")
    assert subprocess.run([PY, "-m", "lmgrade", "check", str(other)], cwd=tmp_path,
                          capture_output=True, timeout=300).returncode == 2


def test_a_broken_exercise_module_costs_only_its_own_column(tmp_path):
    copy = tmp_path / "copy"
    for package in ("lmlib", "lmgrade"):
        shutil.copytree(ROOT / package, copy / package, ignore=shutil.ignore_patterns("__pycache__"))
    pkg = copy / "lmgrade" / "exercises"
    (pkg / "ex97_syntax.py").write_text("def broken(:\n")
    (pkg / "ex98_raises.py").write_text("raise ImportError('half-written module')\n")
    (pkg / "ex99_empty.py").write_text("X = 1\n")
    sub = tmp_path / "sub"
    sub.mkdir()
    shutil.copy(gs.SOLUTION, sub / gs.NOTEBOOK)
    code = ("import sys; from lmgrade.grade import grade_batch; "
            "grade_batch([sys.argv[1]], sys.argv[2])")
    proc = subprocess.run([PY, "-c", code, str(sub), str(tmp_path / "out")], cwd=copy,
                          env=dict(os.environ, PYTHONPATH=str(copy)), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    maxima, row = list(csv.DictReader((tmp_path / "out" / "grades.csv").open()))
    assert maxima["submission"] == "Points Possible" and maxima["ex97"] == "0"
    from lmgrade.exercises import EXERCISES

    assert float(row["ex01"]) == EXERCISES["ex01"].max_score
    for ex_id, text in (("ex97", "SyntaxError"), ("ex98", "half-written module"),
                        ("ex99", "does not define EXERCISE")):
        assert row[ex_id] == "0"
        assert f"{ex_id}: grader error" in row["errors"] and text in row["errors"]


def test_cpu_time_limit_kills_a_busy_worker():
    cells = [("<c>", "def spin():\n    while True:\n        pass\n")]
    session = Session(DEMO, cells, limits=Limits())
    try:
        session.start()
        session.begin_test(1)
        with pytest.raises(SandboxError, match="used more than 1 s of CPU time"):
            SandboxStudent(session).spin()
    finally:
        session.close()


def test_processes_left_behind_are_killed():
    cells = [("<c>", textwrap.dedent("""
        import subprocess
        def escape():
            # A grandchild in a session of its own: killing the worker's group misses it.
            p = subprocess.Popen(["sleep", "300"], start_new_session=True)
            return p.pid
        def alive(pid):
            import os
            try:
                os.kill(pid, 0)
                return True
            except OSError:
                return False
        """))]
    session = Session(DEMO, cells, limits=Limits())
    try:
        session.start()
        session.begin_test(20)
        s = SandboxStudent(session)
        pid = s.escape()
        assert s.alive(pid)
        session.close_worker()             # what happens between tests and exercises
        session.begin_test(20)
        session.start()
        assert not s.alive(pid)
    finally:
        session.close()


def test_the_start_up_probe_names_what_the_sandbox_cannot_import():
    from lmgrade.sandbox import SandboxUnavailable

    if os.geteuid() != 0:
        pytest.skip("the uid mode needs root")
    box = Sandbox("uid")
    try:
        box.ensure()
    except SandboxUnavailable as exc:
        # Either the course is readable by the private uid (a checkout in a world-readable
        # folder: uid mode refuses before anything runs), or the Python installation lives
        # under a root-only folder (/root/.pyenv): the private uid cannot read the standard
        # library, and the probe says so.
        if "only root can read it" not in str(exc):
            assert "cannot import what students may use" in str(exc)
            assert "statistics" in str(exc) or "numpy" in str(exc)
    else:
        assert box.mode == "uid" and box.alive()
    finally:
        box.close(keep_host=False)


@pytest.mark.skipif(os.geteuid() != 0 or MODE != "bwrap", reason="needs root and bwrap")
def test_memory_is_limited_for_the_whole_tree():
    """Several children, each under the per-process limit, together over the tree's."""
    cells = [("<c>", textwrap.dedent("""
        import os, time
        def hog(n, mb):
            pids = []
            for _ in range(n):
                pid = os.fork()
                if pid == 0:
                    block = bytearray(mb * 1024 * 1024)
                    for k in range(0, len(block), 4096):
                        block[k] = 1
                    time.sleep(3)
                    os._exit(0)
                pids.append(pid)
            ok = 0
            for pid in pids:
                _, status = os.waitpid(pid, 0)
                ok += os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
            return ok
        """))]
    limits = Limits(memory=200 * 1024 * 1024, tree_base=400 * 1024 * 1024)
    box = Sandbox("bwrap", limits)
    session = Session(DEMO, cells, limits=limits, sandbox=box)
    try:
        session.start()
        assert box.cgroup is not None and box.cgroup.active, "no cgroup: cannot test"
        session.begin_test(60)
        try:
            survivors = SandboxStudent(session).hog(6, 150)
        except SandboxError:
            survivors = 0                       # the OOM killer took the worker itself
        assert survivors < 6
    finally:
        session.close()
        box.close(keep_host=False)


def test_the_gradebook_line_says_1_submission(monkeypatch, capsys):
    from lmgrade import __main__ as cli
    from lmgrade import grade

    monkeypatch.setattr(grade, "grade_batch", lambda *a, **k: [
        grade.SubmissionResult("alice", "alice", sandbox="bwrap")])
    assert cli.main(["grade", "alice", "--out", "somewhere"]) == 0
    assert "(1 submission; sandbox: bwrap)" in capsys.readouterr().out


# --- wall time: CPU decides, the wall clock only backstops waiting --------------------------

SCHEDSTAT = os.path.exists("/proc/self/schedstat")


@pytest.mark.skipif(not SCHEDSTAT, reason="no /proc/<pid>/schedstat: waiting cannot be told "
                                          "from computing here")
def test_a_loop_is_stopped_by_its_cpu_limit_however_small_the_wall_allowance():
    """The wall-clock backstop counts only waiting: a loop that computes is stopped by its
    CPU limit, with the CPU message, even when the wall allowance is shorter (on a loaded
    machine the wall clock runs ahead of the CPU clock; the result must not change)."""
    cells = [("<c>", "def spin():\n    while True:\n        pass\n")]
    session = Session(DEMO, cells, limits=Limits(wall_factor=0.0, wall_extra=0.5))
    try:
        session.start()
        assert session.setup_error is None, session.setup_error
        session.begin_test(1)
        with pytest.raises(SandboxError, match="used more than 1 s of CPU time"):
            SandboxStudent(session).spin()
    finally:
        session.close()


SLEEPER = """
    import time
    def _sleep(*args, **kwargs):
        time.sleep(1000)
    for _name in {names!r}:
        globals()[_name] = _sleep
    """


def _sleeping_submission(root: Path) -> Path:
    from lmgrade.exercises import EXERCISES

    files = {}
    for ex_id in ("ex01", "ex04"):
        ex = EXERCISES[ex_id]
        files[ex.notebook] = gs.appended(ROOT / "exercises" / ex.notebook,
                                         SLEEPER.format(names=list(ex.functions)))
    return gs.folder(root, "sleeper", files)


def test_a_sleeping_submission_costs_a_stated_wait_and_regrades_identically(tmp_path):
    """Issue 21/22: calls that only sleep held a job slot 153 s per exercise, and timeouts
    read differently under load.  Now: each call waits at most its allowance, a function
    that timed out twice is not called again, the submission stops after its waiting
    allowance; every message is built from the limits alone, so grading twice gives the
    same rows."""
    from lmgrade.exercises import EXERCISES
    from lmgrade.grade import grade_submission

    folder = _sleeping_submission(tmp_path)
    limits = Limits(wall_factor=0.0, wall_extra=1.0, submission_wait=4.0)
    runs = []
    for _ in range(2):
        sub = grade_submission(folder, exercises={k: EXERCISES[k] for k in ("ex01", "ex04")},
                               registry_errors={}, timeout=1, limits=limits, sandbox=MODE)
        runs.append({ex_id: [(t.name, t.score, t.message.splitlines()[0] if t.message else "")
                             for t in r.tests] for ex_id, r in sub.exercises.items()})
    assert runs[0] == runs[1]
    messages = [m for rows in runs[0].values() for _, _, m in rows]
    waited = "timed out: waited more than 1 s without computing"
    # wrap_angle twice, range_bearing twice: 4 s of waiting, the whole allowance.
    assert sum(m.startswith(waited) for m in messages) == 4
    refused = [m for m in messages if m.startswith("not run: `")]
    assert refused and all("timed out 2 times in earlier tests" in m for m in refused)
    spent = [m for m in messages if m.startswith("not run: this submission's code waited")]
    assert spent and all("4 s" in m for m in spent)
    assert all(m.startswith(spent[0]) for _, _, m in runs[0]["ex04"])    # none of ex04 ran
    assert len(messages) == 4 + len(refused) + len(spent)
    assert all(score == 0.0 for rows in runs[0].values() for _, score, _ in rows)


def test_the_machines_waits_never_reach_the_submissions_budget():
    """Each call's first CALL_GRACE seconds of waiting (a loaded machine's pipes and page-ins)
    are not charged: five calls of 0.2 s leave the budget whole, where charging them would
    have taken a second off it; a longer wait is charged beyond the grace, in tenths."""
    from lmgrade.sandbox import CALL_GRACE, Budget, Session

    session = Session.__new__(Session)          # the accounting alone, no worker
    session.budget = Budget(Limits(submission_wait=4.0))
    session.limit, session.test_waited, session.test_charged, session._charged = 1.0, 0, 0, 0
    waits = iter([0.2] * 5 + [CALL_GRACE + 0.35])
    session._waited = lambda: next(waits)
    for _ in range(5):
        session._end_call()
    assert session.budget.wait_left == 4.0 and session.test_waited == pytest.approx(1.0)
    session._end_call()
    assert session.budget.wait_left == pytest.approx(3.7)
