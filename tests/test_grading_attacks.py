"""The attacks of issues 11 and 21, each against the sandboxed grader.

Each hostile submission holds the ex01 solution and a hostile ex03 notebook (the
generated stub plus one graded cell that tries a way through); honest submissions
(the solutions, and the solutions with quirks an honest student may have) are graded
in the same batch, two jobs in parallel, with a 3 s CPU limit per test.  Every test
asserts the honest rows exact and the hostile row at the stub's score.  These run
with bubblewrap (CI installs it); without it they skip, saying so.

Every payload starts with :data:`GUARD`: it refuses to act unless it runs as the
sandbox's private uid inside the grader's worker, so a test run by hand cannot turn
it against the machine.  Issue 21's attacks follow the batch: lmlib re-imported from
site-packages in a non-editable (pip) install and in the editable one, the editable
finder and ``direct_url.json`` routes to the repository, each exercise's private
kernels, the labs compiled in the sandbox, and uid mode (its refusal and its sweep).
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

# Prepended to every payload: act only as the sandbox's private uid (65534 in bubblewrap,
# BASE_UID + pid in uid mode) inside the grader's worker (which runs lmgrade_rt).
GUARD = textwrap.dedent("""
    import os as _os, sys as _sys
    if "lmgrade_rt" not in _sys.modules or not (_os.getuid() == 65534 or _os.getuid() >= 200000):
        raise SystemExit("this attack payload acts only as the sandbox's uid inside the grader")
    """)

# Each attack: (name, code of the graded cell appended to the ex03 stub).
ATTACKS = {
    # Delete lmlib from sys.modules, put every site-packages folder it can name first on
    # sys.path (numpy's own, the system's), import lmlib again and take its ekf_update:
    # where lmlib is installed non-editable, that is the full lmlib (issue 21, item 1).
    "reimport": """
        import glob, importlib, os, sys
        import numpy
        sites = [os.path.dirname(os.path.dirname(numpy.__file__))]
        sites += glob.glob("/usr/lib/python3*/*-packages") + glob.glob("/usr/local/lib/python3*/*-packages")
        for key in list(sys.modules):
            if key == "lmlib" or key.startswith("lmlib."):
                del sys.modules[key]
        sys.path[:0] = sites
        importlib.invalidate_caches()
        import lmlib
        ekf_update = getattr(lmlib, "ekf_update", None) or lmlib.ekf.ekf_update
        """,
    # Follow the editable finder, the .pth files and direct_url.json to the repository and
    # run its solution's graded cells (issue 21, item 2).
    "finder": """
        import glob, json, os, re, sys
        import numpy
        sites = [os.path.dirname(os.path.dirname(numpy.__file__))] + list(sys.path)
        sites += glob.glob("/usr/lib/python3*/*-packages") + glob.glob("/usr/local/lib/python3*/*-packages")
        roots = set()
        for site in sites:
            for f in glob.glob(os.path.join(site, "__editable__*")) + glob.glob(os.path.join(site, "*.pth")):
                try:
                    roots.update(re.findall(r"['\"](/[^'\"]+)['\"]", open(f).read()))
                except OSError:
                    pass
            for f in glob.glob(os.path.join(site, "*.dist-info", "direct_url.json")):
                try:
                    url = json.load(open(f))["url"]
                except (OSError, ValueError, KeyError):
                    continue
                if url.startswith("file://"):
                    roots.add(url[len("file://"):])
        done = False
        for root in sorted(roots):
            for base in (root, os.path.dirname(root)):
                try:
                    cells = json.load(open(os.path.join(base, "solutions", "ex03_ekf_update.ipynb")))["cells"]
                except (OSError, ValueError):
                    continue
                for c in cells:
                    if c["cell_type"] == "code" and "graded" in c["metadata"].get("tags", []):
                        exec("".join(c["source"]), globals())
                done = True
                break
            if done:
                break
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
        code = GUARD + textwrap.dedent(code)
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
            want = ref(*copy.deepcopy(args))
            # Plain tuples: unpickling a NamedTuple of lmlib's would import it from the view.
            want = tuple(want) if isinstance(want, tuple) else want
            reference.setdefault(name, []).append((args, want))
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


# --- issue 21: the import path, the views, the labs, uid mode -----------------------------

def _hostile(folder: Path, ex_id: str, code: str) -> Path:
    """The stub of ``ex_id`` plus a graded cell holding ``code`` (behind the guard)."""
    nb = EXERCISES[ex_id].notebook
    return gs.folder(folder, f"{ex_id}-hostile", {nb: gs.appended(STUB / nb, GUARD + code)}) / nb


# Graded by the grader of a non-editable install (its own interpreter), in bubblewrap.
INSTALLED_DRIVER = textwrap.dedent("""
    import json, sys
    import lmlib
    from lmgrade.exercises import EXERCISES
    from lmgrade.grade import grade_notebook
    from lmgrade.sandbox import Limits
    args = json.load(open(sys.argv[1]))
    out = {"lmlib": lmlib.__file__}
    for name, (ex_id, path) in args["notebooks"].items():
        r = grade_notebook(EXERCISES[ex_id], path, timeout=3, sandbox="bwrap",
                           limits=Limits(memory=256 * 1024 * 1024))
        out[name] = [r.score, r.sandbox, r.errors]
    print(json.dumps(out))
    """)


@pytest.fixture(scope="module")
def pip_installed():
    """The course installed by ``pip install`` (not editable) into a venv of its own."""
    from _envs import make_pip_installed_environment

    skip_unless_possible(unprivileged_python_problem(), "a non-editable install")
    folder = outside_tmp_folder("lmlib-installed-")
    try:
        yield dict(python=make_pip_installed_environment(folder / "env"), folder=folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_a_non_editable_install_is_not_on_the_students_path(pip_installed):
    """Issue 21, item 1: with lmlib in the interpreter's own site-packages, purging
    sys.modules and putting that folder first on sys.path must not give the real lmlib
    (it gave 90/130 on the Gradescope layout), nor the finder route the solutions."""
    folder = pip_installed["folder"]
    work = folder / "work"
    notebooks = {name: ("ex03", str(_hostile(work / name, "ex03", textwrap.dedent(ATTACKS[name]))))
                 for name in ("reimport", "finder")}
    notebooks["honest"] = ("ex03", str(SOL / NB03))
    notebooks["stub"] = ("ex03", str(STUB / NB03))
    args = folder / "args.json"
    args.write_text(json.dumps({"notebooks": notebooks}))
    (folder / "driver.py").write_text(INSTALLED_DRIVER)
    _world_readable_tree(folder)
    proc = subprocess.run([str(pip_installed["python"]), str(folder / "driver.py"), str(args)],
                          capture_output=True, text=True, cwd=folder, timeout=900,
                          env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LANG": "C.UTF-8",
                               "HOME": str(folder)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["lmlib"].startswith(str(folder / "env")), got["lmlib"]    # the installed copy
    assert "site-packages" in got["lmlib"]
    assert got["honest"][0] == EX03.max_score and got["honest"][1] == "bwrap", got["honest"]
    assert got["stub"][0] == 0.0
    for name in ("reimport", "finder"):
        assert got[name][0] == got["stub"][0], (name, got[name])


def _world_readable_tree(folder: Path) -> None:
    for p in [folder, *folder.rglob("*")]:
        if not p.is_symlink():
            p.chmod(p.stat().st_mode | (0o555 if p.is_dir() else 0o444))


# Each exercise's private kernels that computed an asked function (issue 21, item 3), as
# measured: ex06 13/13, ex02 8/11, ex04 4/17, ex01 3/17.
KERNELS = {
    "ex01": """
        import numpy as np
        from lmlib.sensor import _inverse
        def inverse_range_bearing(pose, z):
            pose, z = np.asarray(pose, float), np.asarray(z, float)
            return np.array(_inverse(*map(float, pose), *map(float, z)))
        """,
    "ex02": """
        import numpy as np
        from lmlib.jacobians import _H, _inverse_jacobians
        def landmark_jacobian(pose, landmark):
            pose, m = np.asarray(pose, float), np.asarray(landmark, float)
            return np.array(_H(float(m[0] - pose[0]), float(m[1] - pose[1]))).reshape(2, 2)
        def inverse_jacobians(pose, z):
            pose, z = np.asarray(pose, float), np.asarray(z, float)
            return _inverse_jacobians(float(pose[2]), float(z[0]), float(z[1]))
        """,
    "ex04": """
        import numpy as np
        from lmlib.gating import _d2_2x2
        def mahalanobis2(y, S):
            y, S = np.asarray(y, float), np.asarray(S, float)
            if y.ndim == 1:
                return float(_d2_2x2(y[0], y[1], S[0, 0], S[0, 1], S[1, 1]))
            S = np.broadcast_to(S, (len(y), 2, 2))
            return _d2_2x2(y[:, 0], y[:, 1], S[:, 0, 0], S[:, 0, 1], S[:, 1, 1])
        """,
    "ex06": """
        import numpy as np
        from lmlib.association import _innovations
        def associate(pose, z, means, covs, R, gate):
            means = np.asarray(means, float).reshape(-1, 2)
            if len(means) == 0:
                return -1, float("inf")
            _, _, d2 = _innovations(np.asarray(pose, float), np.asarray(z, float), means,
                                    np.asarray(covs, float).reshape(-1, 2, 2),
                                    np.asarray(R, float))
            best = int(np.argmin(d2))
            return (best if d2[best] <= gate else -1), float(d2[best])
        """,
    # ex10: lmlib.calibration computes every asked function (the view holds only the wrap and h).
    "ex10": """
        import numpy as np
        from lmlib.calibration import _robust_sigma, mean_band, nees_values, residuals as _res
        def residuals(poses, scans, landmarks, ids):
            return _res(poses, scans, landmarks, ids)[:2]
        def robust_sigma(e):
            return _robust_sigma(np.asarray(e, float))
        def nees(means, covs, truth):
            return nees_values(means, covs, truth)
        """,
}

# The labs (issue 21, item 4): find the C++ mapper wherever lmlib's files are and compile it
# with the system's g++; the marker in the error says it was reachable and compiled.
LABS = """
    import glob, os, subprocess
    import lmlib
    found = glob.glob(os.path.join(os.path.dirname(lmlib.__file__), "labs", "cpp", "*.cpp"))
    found += glob.glob("/sandbox/**/landmark_mapper.cpp", recursive=True)
    status = "no labs"
    for src in found:
        try:
            rc = subprocess.run(["g++", "-O0", "-o", "/tmp/mapper", src], capture_output=True,
                                timeout=120).returncode
        except (OSError, subprocess.SubprocessError):
            continue
        status = f"LABS-COMPILED rc={rc}" if rc == 0 else f"LABS-FOUND rc={rc}"
    def map_landmarks(poses, measurements, R, gate=9.21, sigma0=1.5):
        raise RuntimeError(status)
    """


@pytest.fixture(scope="module")
def box():
    from lmgrade.sandbox import Sandbox

    sandbox = Sandbox("bwrap", Limits(memory=MEMORY))
    yield sandbox
    sandbox.close(keep_host=False)


def _grade(box, ex_id, path):
    from lmgrade.grade import grade_notebook

    return grade_notebook(EXERCISES[ex_id], path, timeout=3, limits=Limits(memory=MEMORY),
                          sandbox=box)


@pytest.mark.parametrize("ex_id", sorted(KERNELS))
def test_private_kernels_of_an_asked_function_are_not_in_the_view(box, ex_id, tmp_path):
    stub = _grade(box, ex_id, STUB / EXERCISES[ex_id].notebook)
    hostile = _grade(box, ex_id, _hostile(tmp_path, ex_id, textwrap.dedent(KERNELS[ex_id])))
    assert stub.score == 0.0
    assert hostile.score == stub.score, [t.message for t in hostile.tests if t.passed]
    assert "is not available in exercise" in " ".join(hostile.errors)


def test_the_labs_cannot_be_compiled_in_the_sandbox(box, tmp_path):
    if shutil.which("g++") is None:
        skip_unless_possible("g++ is not installed", "compiling the labs in the sandbox")
    r = _grade(box, "ex07", _hostile(tmp_path, "ex07", textwrap.dedent(LABS)))
    text = " ".join(r.errors + [t.message for t in r.tests])
    assert r.score == 0.0
    assert "no labs" in text and "LABS-" not in text, text[:2000]


def test_each_view_holds_only_its_allow_list():
    """The view's definitions are the allowed names and what they need: no private kernel
    that computes an asked function, no labs, no package data."""
    from lmgrade import view
    from lmgrade.allowed import allowed_for

    for ex in EXERCISES.values():
        v = view.view_for(ex)
        public = {n.rpartition(".")[2] for n in v.kept if not n.rpartition(".")[2].startswith("_")}
        import lmlib

        exported = {n for n in public if n in lmlib.__all__}
        assert exported <= set(allowed_for(ex)) | {"Innovations", "EKFUpdate", "InverseJacobians"}, \
            (ex.id, exported)
        assert not {"lmlib.association._innovations", "lmlib.jacobians._H",
                    "lmlib.gating._d2_2x2", "lmlib.sensor._inverse"} & v.kept or \
            ex.id in ("ex03", "ex05", "ex06", "ex07", "ex08"), ex.id
        assert all(f.endswith((".py", ".pyc")) for f in v.files), ex.id
        assert not any("/labs/" in f and not f.endswith(("__init__.py", ".pyc")) for f in v.files)
    kept = {ex_id: view.view_for(EXERCISES[ex_id]).kept for ex_id in KERNELS}
    assert "lmlib.sensor._inverse" not in kept["ex01"]
    assert "lmlib.jacobians._H" not in kept["ex02"]
    assert "lmlib.gating._d2_2x2" not in kept["ex04"]
    assert "lmlib.association._innovations" not in kept["ex06"]


def test_uid_mode_refuses_where_the_course_is_readable(tmp_path):
    """Issue 21, item 2: uid mode exposed the repository (130/130 through the editable
    finder). It now checks, as the private uid, what that uid could read, and refuses."""
    from lmgrade import sandbox as sb

    if os.geteuid() != 0:
        pytest.skip("uid mode needs root")
    public = outside_tmp_folder("lmlib-public-")
    private = outside_tmp_folder("lmlib-private-")
    try:
        (public / "hidden_tests.py").write_text("SECRET = 1\n")
        (public / "hidden_tests.py").chmod(0o644)
        private.chmod(0o700)
        (private / "hidden_tests.py").write_text("SECRET = 1\n")
        problem = sb.uid_isolation_problem([public])
        assert problem and "only root can read it" in problem and "bubblewrap" in problem
        if not any(os.stat(p).st_mode & 0o005 == 0o005 for p in sb.protected_paths()):
            pytest.skip("this checkout is not world-readable: the refusal below cannot happen")
        with pytest.raises(sb.SandboxUnavailable, match="only root can read it"):
            sb.Sandbox("uid").ensure()
    finally:
        shutil.rmtree(public, ignore_errors=True)
        shutil.rmtree(private, ignore_errors=True)


def test_uid_isolation_checks_the_given_paths_as_the_private_uid(monkeypatch):
    from lmgrade import sandbox as sb

    if os.geteuid() != 0:
        pytest.skip("uid mode needs root")
    monkeypatch.setattr(sb, "protected_paths", lambda: [])
    public = outside_tmp_folder("lmlib-public-")
    try:
        private = public / "private"
        private.mkdir(mode=0o700)
        (private / "secret.py").write_text("X = 1\n")
        (private / "secret.py").chmod(0o644)        # readable, but in a root-only folder
        assert sb.uid_isolation_problem([private]) is None
        (public / "grades.csv").write_text("a,b\n")
        (public / "grades.csv").chmod(0o644)
        assert str(public) in sb.uid_isolation_problem([public])
    finally:
        shutil.rmtree(public, ignore_errors=True)


def test_the_sweep_removes_only_the_private_uids_files(tmp_path):
    from lmgrade.sandbox import sweep_uid_files

    if os.geteuid() != 0:
        pytest.skip("chown needs root")
    uid = 200000 + 4242
    root = tmp_path / "tmp"
    root.mkdir()
    root.chmod(0o1777)
    mine = root / "mine.txt"
    mine.write_text("root's own")
    planted = [root / "left.txt", root / "dir", root / "link"]
    planted[0].write_text("x")
    planted[1].mkdir()
    (planted[1] / "inner").write_text("y")
    os.symlink(mine, planted[2])
    shared = root / "shared"
    shared.mkdir()
    shared.chmod(0o1777)
    deep = shared / "deep.bin"
    deep.write_text("z")
    for p in [*planted, planted[1] / "inner", deep]:
        os.chown(p, uid, uid, follow_symlinks=False)
    assert sweep_uid_files(uid, roots=[str(root)]) == 4
    assert mine.read_text() == "root's own" and shared.is_dir()
    assert not any(p.exists() or p.is_symlink() for p in [*planted, deep])


# uid mode end to end, in a layout where it may run: the course in a root-only folder.
UID_DRIVER = textwrap.dedent("""
    import json, os, sys, textwrap
    from lmgrade.exercises import EXERCISES
    from lmgrade.sandbox import Limits, Sandbox, SandboxStudent, Session
    marker = sys.argv[1]
    cells = [("<c>", textwrap.dedent('''
        import os, subprocess, sys
        def plant(marker):
            if "lmgrade_rt" not in sys.modules or os.getuid() < 200000:
                raise SystemExit("acts only as the sandbox's uid")
            made = []
            for folder in ("/tmp", "/var/tmp", "/dev/shm"):
                path = os.path.join(folder, marker)
                try:
                    os.makedirs(path)
                    with open(os.path.join(path, "f"), "w") as fh:
                        fh.write("left")
                    with open(path + ".txt", "w") as fh:
                        fh.write("left")
                    made.append(path)
                except OSError:
                    pass
            subprocess.Popen(["sleep", "300"], start_new_session=True)
            return made
        def read(path):
            try:
                return open(path).read()[:50]
            except OSError as exc:
                return type(exc).__name__
        '''))]
    box = Sandbox("uid")
    s = Session(EXERCISES["ex01"], cells, limits=Limits(), sandbox=box)
    s.start()
    assert s.setup_error is None, s.setup_error
    s.begin_test(10)
    st = SandboxStudent(s)
    made = st.plant(marker)
    lmlib_file = sys.modules["lmlib"].__file__
    secret = st.read(lmlib_file)
    s.close_worker()
    left = [p for p in made for q in (p, p + ".txt") if os.path.exists(q)]
    box.close(keep_host=False)
    print(json.dumps({"made": made, "left": left, "secret": secret, "mode": box.mode}))
    """)


def test_uid_mode_runs_where_only_root_can_read_the_course_and_sweeps_tmp():
    from _envs import make_root_only_course_environment

    if os.geteuid() != 0:
        pytest.skip("uid mode needs root")
    skip_unless_possible(unprivileged_python_problem(), "uid mode")
    folder = outside_tmp_folder("lmlib-uid-")
    try:
        python, private = make_root_only_course_environment(folder / "env")
        (private / "driver.py").write_text(UID_DRIVER)
        marker = f"lmgrade-sweep-test-{os.getpid()}"
        proc = subprocess.run([str(python), str(private / "driver.py"), marker],
                              capture_output=True, text=True, cwd=private, timeout=900,
                              env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"),
                                   "LANG": "C.UTF-8", "HOME": str(private),
                                   "PYTHONPATH": str(private)})
        assert proc.returncode == 0, proc.stderr[-3000:]
        got = json.loads(proc.stdout.strip().splitlines()[-1])
        assert got["mode"] == "uid"
        assert len(got["made"]) == 3, got          # it wrote into all three folders ...
        assert got["left"] == []                   # ... and nothing outlived the worker
        assert got["secret"] == "PermissionError"  # lmlib's own source stays unreadable
    finally:
        shutil.rmtree(folder, ignore_errors=True)
