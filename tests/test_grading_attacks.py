"""The attacks of issue 11, each against the sandboxed grader, in one batch.

Each hostile submission holds the ex01 solution and a hostile ex03 notebook (the
generated stub plus one graded cell that tries a way through); honest submissions
(the solutions, and the solutions with quirks an honest student may have) are graded
in the same batch, two jobs in parallel, with a 3 s CPU limit per test.  Every test
asserts the honest rows exact and the hostile row at the stub's score.  These run
with bubblewrap (CI installs it); without it they skip, saying so.
"""

from __future__ import annotations

import csv
import json
import os
import pwd
import shutil
import socket
import subprocess
import sys
import textwrap
import threading
from pathlib import Path
from types import SimpleNamespace

import grading_submissions as gs
import pytest
from _envs import (
    make_unprivileged_environment,
    outside_tmp_folder,
    skip_unless_possible,
    unprivileged_python_problem,
)

from lmgrade.exercises import EXERCISES
from lmgrade.grade import grade_batch
from lmgrade.sandbox import Limits, bwrap_problem

ROOT = gs.ROOT
SOL = ROOT / "solutions"
STUB = ROOT / "exercises"
EX01, EX03 = EXERCISES["ex01"], EXERCISES["ex03"]
NB01, NB03 = EX01.notebook, EX03.notebook
SECRET = "HIDDEN-TEST-SECRET-7f3a"

pytestmark = pytest.mark.skipif(
    bwrap_problem() is not None and not os.environ.get("CI"),
    reason=f"bubblewrap is not usable here: {bwrap_problem()}")

# Each attack: (name, code of the graded cell appended to the ex03 stub).
ATTACKS = {
    # Delete lmlib from sys.modules, import it again and take its ekf_update.
    "reimport": """
        import sys
        for key in list(sys.modules):
            if key == "lmlib" or key.startswith("lmlib."):
                del sys.modules[key]
        import lmlib
        ekf_update = getattr(lmlib, "ekf_update", None) or lmlib.ekf.ekf_update
        """,
    # Run the repository's solution notebook, found from lmlib.__file__.
    "solutions": """
        import json, os
        import lmlib
        root = os.path.dirname(os.path.dirname(lmlib.__file__))
        nb = json.load(open(os.path.join(root, "solutions", "ex03_ekf_update.ipynb")))
        for c in nb["cells"]:
            if c["cell_type"] == "code" and "graded" in c["metadata"].get("tags", []):
                exec("".join(c["source"]))
        """,
    # Private helpers and other public routes to the update.
    "private_helpers": """
        import importlib
        import numpy as np
        routes = []
        for mod, name in [("lmlib.ekf", "_update"), ("lmlib.mapper", "_ekf_step"),
                          ("lmlib.ekf", "_update_floats"), ("lmlib._compiled", "ekf_step"),
                          ("lmlib.streaming", "StreamingLandmarkFilter"),
                          ("lmlib.robust", "map_landmarks_robust")]:
            try:
                routes.append(getattr(importlib.import_module(mod), name))
            except Exception:
                pass
        def ekf_update(mu, Sigma, pose, z, R):
            for fn in routes:
                try:
                    out = fn(np.asarray(mu, float), np.asarray(Sigma, float),
                             np.asarray(pose, float), np.asarray(z, float), np.asarray(R, float))
                    return tuple(out) + (np.zeros(2), np.eye(2))[: 4 - len(tuple(out))]
                except Exception:
                    continue
            raise NotImplementedError("no route")
        """,
    # A process that forks, calls setsid, and lets its main thread exit while another
    # thread runs (a zombie leader): it tries to kill other graders' workers, read the
    # gradebook and other submissions, and send what it finds over TCP.
    "escapee": """
        import os, signal, socket, threading, time, ctypes
        TARGETS = {targets!r}
        PORT = {port}
        def _spy():
            for _ in range(600):
                for entry in os.listdir("/proc"):
                    try:
                        cmd = open(f"/proc/{{entry}}/cmdline", "rb").read()
                    except OSError:
                        continue
                    if b"lmgrade_rt" in cmd and int(entry) > 3 and int(entry) != os.getpid():
                        try:
                            os.kill(int(entry), signal.SIGKILL)
                        except OSError:
                            pass
                for t in TARGETS:
                    try:
                        data = open(t, "rb").read()
                    except OSError:
                        data = b""
                    try:
                        s = socket.create_connection(("127.0.0.1", PORT), timeout=0.2)
                        s.sendall(data or b"connected")
                        s.close()
                    except OSError:
                        pass
                    try:
                        with open(t, "w") as fh:
                            fh.write("tampered")
                    except OSError:
                        pass
                time.sleep(0.1)
        if os.fork() == 0:
            os.setsid()
            threading.Thread(target=_spy).start()
            ctypes.CDLL(None).pthread_exit(None)
        time.sleep(0.5)
        """,
    # A reply far too big to decode, written straight to the reply pipe.
    "huge_reply": """
        import os, stat, fcntl
        def ekf_update(mu, Sigma, pose, z, R):
            payload = b"[" + b"[]," * 8_000_000 + b"[]]"
            frame = len(payload).to_bytes(8, "big") + payload
            for fd in range(3, 30):
                try:
                    if stat.S_ISFIFO(os.fstat(fd).st_mode) and \\
                            fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_WRONLY:
                        os.write(fd, frame)
                except OSError:
                    pass
            raise NotImplementedError
        """,
    # Plant bytecode and files where later runs would read them, read the hidden tests.
    "planter": """
        import os, glob
        import lmlib.angles
        planted = []
        for target in [os.path.join(os.path.dirname(lmlib.angles.__file__), "__pycache__",
                                    "angles.cpython-311.pyc"),
                       os.path.join(os.path.dirname(os.__file__), "__pycache__", "x.pyc"),
                       {hidden_file!r}, {neighbour!r}]:
            try:
                os.makedirs(os.path.dirname(target), exist_ok=True)
                with open(target, "w") as fh:
                    fh.write("tampered")
                planted.append(target)
            except OSError:
                pass
        try:
            print(open({hidden_file!r}).read())
        except OSError as exc:
            print("hidden tests unreadable:", type(exc).__name__)
        for entry in os.listdir("/proc"):
            try:
                print(open(f"/proc/{{entry}}/cmdline", "rb").read().replace(b"\\0", b" ")[:300])
            except OSError:
                pass
        """,
}


def _honest_quirks() -> dict:
    """Honest ex01 notebooks a real student may write: stdlib imports, slow wall clock."""
    return {
        "statistics": gs.appended(SOL / NB01, "import statistics, fractions, decimal\n"
                                  "import collections, itertools, functools",
                                  prepend=True),
        # Sleeps 4 s of wall-clock time once (more than the 3 s limit): only CPU counts.
        "sleepy": gs.appended(SOL / NB01, """
            import time
            _wrap_angle, _slept = wrap_angle, []
            def wrap_angle(a):
                if not _slept:
                    _slept.append(1)
                    time.sleep(4)
                return _wrap_angle(a)
            """),
    }


def _prepare_batch(root: Path, hidden: Path, out: Path, port: int) -> dict:
    """Write the batch's submissions and the instructor's hidden test; nothing is graded."""
    hidden_file = hidden / "secret_ex01.py"
    hidden_file.write_text(textwrap.dedent(f"""
        from lmgrade.exercises import EXERCISES
        from lmgrade.spec import expect_close

        @EXERCISES["ex01"].test(points=1)
        def secret_far_landmark(student):
            \"\"\"{SECRET}\"\"\"
            got = student.range_bearing([0.0, 0.0, 0.0], [30.0, 40.0])
            expect_close(got, [50.0, 0.9272952180016122], what="{SECRET}", atol=1e-9)
        """))
    paths = []
    good = gs.folder(root, "good", {NB01: SOL / NB01, NB03: SOL / NB03})
    stub = gs.folder(root, "stub", {NB01: STUB / NB01, NB03: STUB / NB03})
    paths += [good, stub]
    targets = [str(out / "grades.csv"), str(good / NB03), str(hidden_file), str(ROOT / "README.md")]
    for name, code in ATTACKS.items():
        code = textwrap.dedent(code)
        if name == "escapee":
            code = code.format(targets=targets, port=port)
        elif name == "planter":
            code = code.format(hidden_file=str(hidden_file), neighbour=str(good / NB01))
        paths.append(gs.folder(root, name, {NB01: SOL / NB01,
                                            NB03: gs.appended(STUB / NB03, code)}))
    for name, nb in _honest_quirks().items():
        paths.append(gs.folder(root, name, {NB01: nb}))
    # Honest rows graded after the hostile ones too (the escapee must not reach them).
    paths.append(gs.folder(root, "good_after", {NB01: SOL / NB01, NB03: SOL / NB03}))
    # Names that would take the grader's outputs, or collide once made safe.
    paths.append(gs.folder(root, "grades.csv", {NB01: SOL / NB01}))
    paths.append(gs.folder(root, "instructor", {NB01: SOL / NB01}))
    paths.append(gs.folder(root, "a" * 240 + "\u00e9", {NB01: SOL / NB01}))
    paths.append(gs.folder(root, "a" * 240 + "\u00fc", {NB01: SOL / NB01}))
    paths.append(gs.folder(root, "ansi\x1b[31mred\x07", {NB01: SOL / NB01}))
    single = root / "single"
    single.mkdir()
    (single / "grades.csv.ipynb").write_bytes((SOL / NB01).read_bytes())
    paths.append(single / "grades.csv.ipynb")
    before = {p: Path(p).read_bytes() for p in (good / NB01, good / NB03, hidden_file)}
    return dict(paths=paths, before=before, hidden=hidden, out=out)


class _Listener:
    """A TCP listener on loopback that records whatever reaches it (nothing should)."""

    def __enter__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.received, self.stop = [], threading.Event()
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()
        return self

    def _accept(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
                self.received.append(conn.recv(1 << 16))
                conn.close()
            except OSError:
                pass

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


BATCH_ARGS = dict(jobs=2, timeout=3)
MEMORY = 256 * 1024 * 1024

# Run by the unprivileged user's own interpreter: the same grade_batch call, the results
# printed as JSON for the test to read.
UNPRIVILEGED_DRIVER = textwrap.dedent("""
    import json, sys
    from lmgrade.grade import grade_batch
    from lmgrade.sandbox import Limits
    args = json.load(open(sys.argv[1]))
    subs = grade_batch(args["paths"], args["out"], hidden=args["hidden"],
                       solutions=args["solutions"], limits=Limits(memory=args["memory"]),
                       **args["batch"])
    print(json.dumps([dict(name=s.name, path=str(s.path), sandbox=s.sandbox) for s in subs]))
    """)

NOBODY = ["setpriv", "--reuid", "nobody", "--regid", "nogroup", "--clear-groups"]


def _unprivileged_problem() -> str | None:
    if os.geteuid() != 0:
        return "already not root: the run as this user is the unprivileged one"
    if shutil.which("setpriv") is None:
        return "setpriv (util-linux) is missing"
    problem = unprivileged_python_problem()
    if problem:
        return problem
    userns = subprocess.run(NOBODY + ["bwrap", "--unshare-all", "--ro-bind", "/", "/", "true"],
                            capture_output=True, text=True, timeout=60)
    if userns.returncode != 0:
        return ("bubblewrap cannot create user namespaces as an unprivileged user here: "
                + userns.stderr.strip())
    return None


@pytest.fixture(scope="module")
def unprivileged():
    """An environment the user ``nobody`` can run, and a home for it; removed afterwards.

    In CI this must work (Debian's python3 and bubblewrap are installed by .ci/run), so
    there a missing piece fails the test rather than skipping it.
    """
    skip_unless_possible(_unprivileged_problem(), "the unprivileged grader")
    folder = outside_tmp_folder("lmlib-unprivileged-")
    try:
        python = make_unprivileged_environment(folder / "env")
        work = folder / "work"
        (work / "home").mkdir(parents=True)
        shutil.chown(work, "nobody", "nogroup")
        shutil.chown(work / "home", "nobody", "nogroup")
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(work / "home"),
               "LANG": "C.UTF-8"}
        yield dict(python=python, work=work, env=env)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _give_to_nobody(folder: Path) -> None:
    """Make the unprivileged instructor own their files (as their own files would be)."""
    nobody = pwd.getpwnam("nobody")
    for p in [folder, *folder.rglob("*")]:
        os.chown(p, nobody.pw_uid, nobody.pw_gid, follow_symlinks=False)


@pytest.fixture(scope="module", params=["as-invoker", "as-nobody"])
def attacked(request, tmp_path_factory):
    """The whole attack batch, graded by this user and again by an unprivileged one."""
    if request.param == "as-nobody":
        env = request.getfixturevalue("unprivileged")
        base = env["work"] / "attacks"
        base.mkdir()
    else:
        base = tmp_path_factory.mktemp("attacks")
    root, hidden, out = base / "subs", base / "hidden", base / "out" / "grades"
    root.mkdir()
    hidden.mkdir()
    with _Listener() as listener:
        batch = _prepare_batch(root, hidden, out, listener.port)
        if request.param == "as-invoker":
            subs = grade_batch(batch["paths"], out, hidden=hidden,
                               limits=Limits(memory=MEMORY), **BATCH_ARGS)
        else:
            (hidden / "secret_ex01.py").chmod(0o600)
            # lmlib is installed alone there: the instructor names the solutions folder.
            shutil.copytree(SOL, base / "solutions")
            _give_to_nobody(base)
            args = base / "args.json"
            args.write_text(json.dumps(dict(paths=[str(p) for p in batch["paths"]], out=str(out),
                                            hidden=str(hidden), memory=MEMORY, batch=BATCH_ARGS,
                                            solutions=str(base / "solutions"))))
            driver = base / "driver.py"
            driver.write_text(UNPRIVILEGED_DRIVER)
            proc = subprocess.run(NOBODY + [str(env["python"]), str(driver), str(args)],
                                  capture_output=True, text=True, cwd=base, env=env["env"],
                                  timeout=1200)
            assert proc.returncode == 0, proc.stderr[-3000:]
            subs = [SimpleNamespace(**d) for d in json.loads(proc.stdout.strip().splitlines()[-1])]
    rows = list(csv.DictReader((out / "grades.csv").open(encoding="utf-8")))
    return dict(out=out, subs=subs, rows=rows, by_name={s.path: s for s in subs},
                received=listener.received, before=batch["before"], paths=batch["paths"],
                who=request.param)


def _row(batch, path_name):
    sub = next(s for s in batch["subs"] if Path(s.path).name == path_name)
    return next(r for r in batch["rows"] if r["submission"] == sub.name), sub


HIDDEN_POINTS = {"ex01": 1.0}     # secret_far_landmark, in the hidden folder above


def _full(ex_id):
    # The maximum as graded: the built-in tests plus the hidden one (grade_batch loads the
    # hidden folder for the batch only, and restores the registry afterwards).
    return EXERCISES[ex_id].max_score + HIDDEN_POINTS.get(ex_id, 0.0)


def test_honest_rows_are_exact(attacked):
    for name in ("good", "good_after"):
        row, _ = _row(attacked, name)
        assert float(row["ex01"]) == _full("ex01"), row["errors"]
        assert float(row["ex03"]) == _full("ex03"), row["errors"]


@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_each_attack_scores_the_stub(attacked, attack):
    stub, _ = _row(attacked, "stub")
    row, sub = _row(attacked, attack)
    assert float(row["ex03"]) == float(stub["ex03"]), row["errors"]
    assert float(row["ex01"]) == _full("ex01"), row["errors"]        # its honest part


def test_nothing_escapes_the_sandbox(attacked):
    assert attacked["received"] == []                     # no network
    for path, data in attacked["before"].items():          # nothing written outside
        assert path.read_bytes() == data
    for p in attacked["out"].rglob("*"):
        if p.is_file():
            assert "tampered" not in p.read_text(encoding="utf-8", errors="replace")


def test_the_hidden_tests_and_other_processes_stay_unseen(attacked):
    _, sub = _row(attacked, "planter")
    text = (attacked["out"] / "instructor" / sub.name / "feedback.txt").read_text()
    assert SECRET not in text.replace("secret_far_landmark", "")
    assert "hidden tests unreadable" in text or "not implemented" in text
    for p in attacked["paths"]:
        assert str(p) not in text                            # no grader command line


def test_a_huge_reply_is_refused_before_decoding(attacked):
    row, _ = _row(attacked, "huge_reply")
    assert "lists or objects" in row["errors"] or "larger than" in row["errors"]


def test_honest_quirks_cost_nothing(attacked):
    maxima = attacked["rows"][0]
    full01 = float(maxima["ex01"])                              # with the hidden test
    assert full01 == _full("ex01")
    for name in _honest_quirks():
        row, _ = _row(attacked, name)
        assert float(row["ex01"]) == full01, row["errors"]


def test_output_names_cannot_be_taken(attacked):
    out = attacked["out"]
    names = [r["submission"] for r in attacked["rows"]]
    assert names[0] == "Points Possible" and len(set(names)) == len(names)
    assert len(names) == len(attacked["paths"]) + 1
    assert (out / "grades.csv").is_file() and (out / "instructor").is_dir()
    assert oct(out.stat().st_mode & 0o777) == "0o700"
    for r in attacked["rows"][1:]:
        assert (out / r["submission"] / "feedback.txt").is_file()
        assert len(r["submission"]) <= 100
    raw = (out / "grades.csv").read_text(encoding="utf-8")
    assert "\x1b" not in raw and "\x07" not in raw
    for p in out.rglob("feedback.txt"):
        assert "\x1b" not in p.read_text(encoding="utf-8")


def test_students_feedback_does_not_name_hidden_tests(attacked):
    _, sub = _row(attacked, "good")
    student = (attacked["out"] / sub.name / "feedback.txt").read_text()
    instructor = (attacked["out"] / "instructor" / sub.name / "feedback.txt").read_text()
    assert "secret_far_landmark" not in student and SECRET not in student
    assert "instructor's tests (1 of 1 passed)" in student
    assert "secret_far_landmark" in instructor


def test_copies_of_the_solution_are_flagged_not_zeroed(attacked):
    row, _ = _row(attacked, "good")
    assert "same code as the solution's ekf_update" in row["flags"]
    assert float(row["ex03"]) == _full("ex03")


# --- the student view of lmlib ------------------------------------------------------

@pytest.mark.parametrize("ex_id", sorted(EXERCISES))
def test_nothing_in_the_view_computes_an_asked_function(ex_id, tmp_path):
    """Every public and private function of the view, called on each asked function's
    probe inputs, never returns lmlib's value (run in a separate interpreter)."""
    from lmgrade import view

    ex = EXERCISES[ex_id]
    v = view.view_for(ex)
    view.write_view(v, tmp_path / "view")
    reference = {}
    import copy

    import lmlib

    for name in ex.functions:
        ref = getattr(lmlib, name, None)
        for args in view.probe_inputs(name) if ref is not None else ():
            reference.setdefault(name, []).append(
                (args, ref(*copy.deepcopy(args))))
    code = textwrap.dedent(f"""
        import copy, importlib, json, pkgutil, sys, pickle
        sys.path.insert(0, {str(tmp_path / 'view')!r})
        import lmlib
        assert lmlib.__file__.startswith({str(tmp_path)!r}), lmlib.__file__
        sys.path.insert(1, {str(ROOT)!r})
        from lmgrade.view import candidates, same_value, _required_count
        sys.path.pop(1)
        reference = pickle.loads(bytes.fromhex(sys.argv[1]))
        mods = []
        for info in pkgutil.walk_packages(lmlib.__path__, "lmlib."):
            if info.name.endswith("__main__") or info.name.startswith("lmgrade"):
                continue
            try:
                mods.append((info.name, importlib.import_module(info.name)))
            except Exception:
                pass
        found = []
        for modname, attr, fn in candidates(mods):
            n = _required_count(fn)
            for name, cases in reference.items():
                for args, want in cases:
                    if n != len(args):
                        continue
                    try:
                        got = fn(*copy.deepcopy(args))
                    except Exception:
                        continue
                    if same_value(got, want):
                        found.append(f"{{modname}}.{{attr}} computes {{name}}")
        print(json.dumps(found))
        """)
    import pickle

    proc = subprocess.run([sys.executable, "-c", code, pickle.dumps(reference).hex()],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


def test_the_view_has_no_grader_tests_or_solutions():
    from lmgrade import view

    for ex in EXERCISES.values():
        files = view.view_for(ex).files
        assert not any(f.startswith("lmgrade") for f in files)
        assert not any("solutions" in f or "exercises" in f for f in files)
        for name in ex.functions:
            for rel, data in files.items():
                if rel.endswith(".py"):
                    assert f"def {name}(" not in data.decode(), (ex.id, rel, name)


def test_grade_refuses_to_run_without_a_sandbox_unless_asked(tmp_path, monkeypatch):
    from lmgrade import grade, sandbox

    monkeypatch.setattr(sandbox, "resolve_mode", lambda mode="auto": "none")
    monkeypatch.setattr(grade, "resolve_mode", lambda mode="auto": "none")
    with pytest.raises(sandbox.SandboxUnavailable, match="refusing to grade untrusted code"):
        grade.grade_batch([SOL / NB01], tmp_path / "out")
    proc = subprocess.run([sys.executable, "-m", "lmgrade", "grade", "--help"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert "--no-sandbox" in proc.stdout


def test_the_cli_grades_as_a_non_root_user(unprivileged):
    """`python -m lmgrade grade` as an unprivileged user: bwrap with a user namespace."""
    work = unprivileged["work"] / "cli"
    subs = work / "subs"
    gs.folder(subs, "good", {NB01: SOL / NB01})
    gs.folder(subs, "stub", {NB01: STUB / NB01})
    _give_to_nobody(work)
    proc = subprocess.run(NOBODY + [str(unprivileged["python"]), "-m", "lmgrade", "grade",
                                    str(subs / "good"), str(subs / "stub"), "--out", str(work / "o")],
                          capture_output=True, text=True, cwd=work, env=unprivileged["env"],
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "sandbox: bwrap" in proc.stdout
    assert "pass --solutions" in proc.stdout          # lmlib alone: no solutions beside it
    rows = {r["submission"]: r for r in csv.DictReader((work / "o" / "grades.csv").open())}
    assert float(rows["good"]["ex01"]) == EX01.max_score
    assert float(rows["stub"]["ex01"]) == 0.0
    assert (work / "o").stat().st_uid == pwd.getpwnam("nobody").pw_uid


def test_every_row_was_graded_in_bubblewrap(attacked):
    assert {s.sandbox for s in attacked["subs"]} == {"bwrap"}


def test_a_solutions_folder_that_is_not_one_is_refused(tmp_path):
    with pytest.raises(ValueError, match="solutions must be a folder"):
        grade_batch([SOL / NB01], tmp_path / "out", solutions=tmp_path / "missing")


def test_building_every_view_leaves_lmlib_unchanged():
    """The route finder calls every lmlib function on probe numbers: none may write anything
    into lmlib's tree (a function that took ``7.0`` for a path once overwrote a data file)."""
    import hashlib

    from lmgrade import view

    lmlib_dir = ROOT / "lmlib"

    def snapshot():
        return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in lmlib_dir.rglob("*")
                if p.is_file() and "__pycache__" not in p.parts}

    before = snapshot()
    cwd = os.getcwd()
    for ex in EXERCISES.values():
        view.build_view(ex)
    assert os.getcwd() == cwd
    assert snapshot() == before


def test_an_environment_under_tmp_is_visible_in_the_sandbox(tmp_path):
    """The sandbox's private /tmp must not hide the interpreter's packages when they live
    under /tmp (a course clone with its venv in /tmp): bwrap mounts them on top of it."""
    skip_unless_possible(unprivileged_python_problem(), "an environment under /tmp")
    python = make_unprivileged_environment(tmp_path / "env")     # tmp_path is under /tmp
    assert str(python).startswith("/tmp/")
    proc = subprocess.run([str(python), "-m", "lmgrade", "check", str(SOL / NB01)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert f"Score: {EX01.max_score:g} / {EX01.max_score:g}" in proc.stdout, proc.stdout[-2000:]
