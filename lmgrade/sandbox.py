"""The grader's side of the sandbox: start it, run student functions in it, bound everything.

Protection modes (:func:`resolve_mode`; the mode in force is reported with every result):

``bwrap``
    The worker runs inside bubblewrap: new user, PID, network, IPC, UTS, cgroup and
    mount namespaces, ``--die-with-parent``, ``--new-session``, no network, a private
    ``/tmp`` (tmpfs), a minimal ``/dev`` and its own ``/proc``.  It sees read-only
    ``/usr`` (system libraries and tools) and the Python installation
    (``sys.base_prefix``), with every site-packages or dist-packages folder under them,
    and lmlib's and lmgrade's own folders wherever they lie, covered by an empty tmpfs;
    the allowed third-party packages (:data:`ALLOWED_DISTRIBUTIONS` and what they
    require, resolved with :mod:`importlib.metadata`), each top-level package, module
    and ``.libs`` folder bound one by one under ``/sandbox/site``; the runtime package
    (:mod:`._worker`, :mod:`._calls`, :mod:`.codec`); and the exercise's student view
    of lmlib (:mod:`.view`, its allow-list in :mod:`.allowed`).  Never a whole
    site-packages folder (it would hold lmlib installed non-editable, the editable
    finders, ``*.pth`` and ``direct_url.json``), the repository, the tests, the
    solutions, the hidden-test folder, another submission or the output folder.  The
    student's uid inside is an unprivileged one (65534) with no capabilities; run as
    root, that uid maps to root outside, which is what lets it read a Python installed
    under a root-only folder; nothing writable by that uid is mounted but the private
    tmpfs.
``uid``
    For containers that refuse bwrap (needs root): the workers run as a private
    unprivileged uid, with the same import path as bwrap (links to the allowed
    packages, the view, the runtime).  Before the first worker it checks, as that uid
    (a forked child that drops to it), that it cannot read lmlib's and lmgrade's
    installed folders and the repository around them (:func:`protected_paths`), nor
    the submissions, hidden tests and output folder (:func:`check_uid_isolation`, which
    :func:`lmgrade.grade.grade_batch` and the Gradescope set-up call), and refuses,
    saying what to do, where it could.  After each worker every process of that uid is
    killed and every file it owns in ``/tmp``, ``/var/tmp`` and ``/dev/shm`` removed
    (:func:`sweep_uid_files`).  What it cannot contain, having no namespaces: the
    network (loopback included), ``/proc`` of other processes (their command lines,
    the grader's included), and any world-readable file on the machine.
``none``
    No isolation (a student's own laptop, macOS): the same runtime, the same student
    view of lmlib and the same limits, in a plain child process.

Why one zygote per sandbox, and why it is safe.  Starting Python with numpy, scipy
and sympy costs about 1.5 s of CPU; a fresh bwrap per exercise (9 per submission)
would cost 13 s of CPU per submission, far over the 10 s target (measured with
``tools/bench_grading.py`` on 2 cores, CPU of the whole tree: one submission of
every exercise 6.6 s, a batch of 50 with 2 jobs 195 s, 3.9 s per submission, so
about 100 s on 2 idle cores; the wall-clock figures depended on the shared
machine's load).  So each sandbox
holds one fork server (:mod:`._worker`) that preloads the third-party libraries
only; lmlib is imported by each forked child from the view written for its
exercise.  Because exercise k's view contains exercise k+1's functions, before each
new worker :meth:`Sandbox.reset` kills every process in the sandbox but the zygote
(inside a PID namespace, that is everything else) and wipes ``/tmp``, the only
writable place; the view is then rewritten.  The zygote is non-dumpable (a child
cannot ptrace it or read its memory); a child that kills it ends the whole sandbox,
which fails that submission's current test and starts a new sandbox.  By default a
batch also starts a fresh sandbox for every submission (``fresh`` in
:func:`lmgrade.grade.grade_batch`), so students never share one.

Limits: memory and process count of the whole tree through a cgroup (v1 memory and
pids controllers, or v2) when the grader may create one (root), else an address-space
limit per process and RLIMIT_NPROC; CPU time per test (RLIMIT_CPU, lowered before
each call), which decides every timeout; a wall-clock backstop that counts only the
time the worker waits (wall time minus the time its busiest thread ran or queued for
a CPU, from its schedstat), so a loaded machine changes neither results nor messages,
and a submission that only sleeps costs at most ``Limits.wall`` per test and
``Limits.submission_wait`` in all (:class:`Budget`); output bytes.  Replies are capped
in bytes, element count and nesting before they are decoded.
"""

from __future__ import annotations

import atexit
import json
import math
import multiprocessing.util
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from . import codec
from ._worker import HEADER, reap_child_report, recv_message, send_message
from .spec import SandboxError, StudentError

GRADING_DIR = Path(__file__).resolve().parent
RUNTIME_FILES = ("_worker.py", "_calls.py", "codec.py")
MODES = ("auto", "bwrap", "uid", "none")
SANDBOX_UID = 65534           # the student's uid inside bwrap
BASE_UID = 200000             # + pid: the private uid of "uid" mode

MAX_REPLY = 32 * 1024 * 1024          # bytes of one reply
#: Seconds of waiting per call that the submission's waiting budget does not count: a
#: loaded machine's pipes, page-ins and scheduler (an honest call waits milliseconds idle
#: and tenths under load), never a student's sleep, which times out and pays its limit.
CALL_GRACE = 0.25
MAX_ELEMENTS = 4_000_000              # values in one reply (commas, roughly)
MAX_CONTAINERS = 200_000              # lists and objects in one reply
SIGNAL_NAMES = {signal.SIGKILL: "SIGKILL", signal.SIGXCPU: "SIGXCPU", signal.SIGSEGV: "SIGSEGV",
                signal.SIGABRT: "SIGABRT", signal.SIGTERM: "SIGTERM", signal.SIGBUS: "SIGBUS",
                signal.SIGXFSZ: "SIGXFSZ"}

# What a student may import in graded cells; checked in the sandbox before grading.
PROBE_MODULES = ("math", "cmath", "statistics", "random", "itertools", "functools",
                 "collections", "dataclasses", "typing", "fractions", "decimal", "heapq",
                 "bisect", "copy", "json", "re", "time", "warnings", "numbers", "operator",
                 "enum", "string", "textwrap", "numpy", "numpy.linalg", "scipy",
                 "scipy.linalg", "scipy.stats", "scipy.optimize", "scipy.spatial", "sympy")


class SandboxUnavailable(RuntimeError):
    """The requested protection mode cannot run here; the message says why and what to do."""


@dataclass
class Limits:
    """Resource limits of one worker (per exercise), of its sandbox, and of a submission.

    CPU time decides every timeout; the wall clock is only a backstop, and it counts
    only time the worker *waits* (sleeps, blocks), never time it computes or queues
    for a CPU on a loaded machine, so a regrade under load gives the same results and
    messages (:class:`Session`).

    ``memory`` bounds each process's address space beyond the preloaded libraries
    and, with a cgroup, the whole sandbox tree (plus ``tree_base`` for the
    libraries themselves); ``cpu`` is a worker's lifetime CPU cap, while each test
    gets its own timeout in CPU seconds; ``wall_factor`` and ``wall_extra`` make a
    test's waiting allowance ``factor * timeout + extra`` (:meth:`wall`).  Per
    submission (:class:`Budget`): at most ``submission_wait`` seconds of waiting in
    all; a function that timed out ``function_timeouts`` times is not called again
    in that exercise (its other tests fail at once, the other functions' still run),
    and after ``submission_timeouts`` timed-out calls in all, nothing runs.  ``budget``
    (seconds of wall-clock time per exercise, off by default) is the old, load-dependent
    bound, kept for callers that set it.
    """

    memory: int = 512 * 1024 * 1024
    cpu: int = 120
    output: int = 1024 * 1024
    setup_timeout: float = 20.0
    budget: float | None = None
    processes: int = 64
    tree_base: int = 768 * 1024 * 1024
    wall_factor: float = 2.0
    wall_extra: float = 5.0
    tmp_size: int = 256 * 1024 * 1024
    submission_wait: float = 60.0
    function_timeouts: int = 2
    submission_timeouts: int = 10
    hard_factor: float = 10.0

    def wall(self, seconds: float) -> float:
        """The waiting allowance of a test (or of the graded cells) with ``seconds`` of CPU."""
        return self.wall_factor * float(seconds) + self.wall_extra

    def hard_wall(self, seconds: float) -> float:
        """The absolute wall-clock cap of one call, whatever the worker does (a safety net
        for a machine so loaded that nothing runs; never reached by an honest test)."""
        return self.hard_factor * self.wall(seconds) + 60.0


class Budget:
    """What one submission may still spend: seconds of waiting, and timed-out tests.

    Shared by the sessions of a submission's exercises (:func:`lmgrade.grade.grade_submission`).
    """

    def __init__(self, limits: Limits | None = None):
        limits = limits or Limits()
        self.limits = limits
        self.wait_left = float(limits.submission_wait)
        self.timeouts = 0
        self.by_function: dict = {}      # (exercise id, function) -> timed-out calls

    def spend(self, seconds: float) -> None:
        self.wait_left = max(0.0, self.wait_left - max(0.0, float(seconds)))

    def count_timeout(self, exercise_id: str, function) -> None:
        self.timeouts += 1
        key = (exercise_id, function)
        self.by_function[key] = self.by_function.get(key, 0) + 1

    def function_refusal(self, exercise_id: str, function: str) -> str | None:
        """Why ``function`` must not be called again in this exercise, or None."""
        n = self.by_function.get((exercise_id, function), 0)
        if n >= self.limits.function_timeouts:
            return (f"not run: `{function}` timed out {n} times in earlier tests (after "
                    f"{self.limits.function_timeouts}, it is not called again)")
        return None

    def refusal(self) -> str | None:
        """Why the next test must not run at all (a deterministic message), or None."""
        lim = self.limits
        if self.timeouts >= lim.submission_timeouts:
            return (f"not run: this submission's tests timed out {self.timeouts} times "
                    f"(after {lim.submission_timeouts}, its other tests are not run)")
        if self.wait_left <= 0:
            return (f"not run: this submission's code waited without computing (a sleep, "
                    f"a blocking call) for its whole allowance of {lim.submission_wait:g} s")
        return None


def _worker_env() -> dict:
    return {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8",
            "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0", "PYTHONDONTWRITEBYTECODE": "1"}


# --- what the sandbox must see ---------------------------------------------------------

# The third-party distributions the student's code may import, and why each is there.
# Only these (and the distributions they require, found from their metadata: mpmath for
# sympy, numpy for scipy) are on the worker's path, each of their top-level packages,
# modules and ``.libs`` folders bound one by one; never a whole site-packages folder,
# which would also hold lmlib, lmgrade, the editable finders and ``direct_url.json``.
ALLOWED_DISTRIBUTIONS = {
    "numpy": "arrays and linear algebra: every exercise",
    "scipy": "scipy.stats (chi-square quantiles, ex04), scipy.linalg, scipy.optimize and "
             "scipy.spatial (PROBE_MODULES)",
    "sympy": "ex02 derives the Jacobians symbolically (its mpmath comes with it)",
}
SITE_INSIDE = "/sandbox/site"       # where bwrap shows the allowed packages


def _requirements(dist) -> list:
    """Names of the distributions ``dist`` needs at run time (no extras)."""
    import re

    out = []
    for req in dist.requires or ():
        name, _, marker = req.partition(";")
        if "extra" in marker:
            continue
        m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", name)
        if m:
            out.append(m.group(1))
    return out


def allowed_site_entries(names=None) -> dict:
    """``{entry: path}``: the top-level packages, modules and ``.libs`` folders of the
    allowed distributions (:data:`ALLOWED_DISTRIBUTIONS` and what they require).

    Returns
    -------
    dict
        Entry names (``"numpy"``, ``"numpy.libs"``, ``"isympy.py"``) to absolute paths
        in the grader's environment; a distribution that is not installed is left out
        (the start-up probe then names what cannot be imported).
    """
    from importlib import metadata

    todo = list(ALLOWED_DISTRIBUTIONS if names is None else names)
    seen, entries = set(), {}
    while todo:
        name = todo.pop(0)
        key = name.lower().replace("_", "-")
        if key in seen:
            continue
        seen.add(key)
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
        todo += _requirements(dist)
        base = Path(dist.locate_file("")).resolve()
        for f in dist.files or ():
            top = f.parts[0] if f.parts else ""
            if not top or top in ("..", "__pycache__") or top.endswith((".dist-info", ".data",
                                                                         ".pth", ".egg-info")):
                continue
            path = base / top
            if path.exists() and top not in entries:
                entries[top] = str(path)
    return entries


def _installed_dir(module: str) -> Path | None:
    import importlib.util

    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).resolve().parent


def protected_paths() -> list:
    """What the student's code must never read, found from this installation: lmlib's and
    lmgrade's installed folders (the ones the grader imports) and, for an editable or
    in-place install, the repository around them (tests, solutions, .git)."""
    out = []
    for module in ("lmlib", "lmgrade"):
        d = _installed_dir(module)
        if d is not None:
            out.append(d)
            root = d.parent
            if any((root / marker).exists() for marker in ("pyproject.toml", ".git", "solutions")):
                out.append(root)
    seen, unique = set(), []
    for p in out:
        if str(p) not in seen:
            seen.add(str(p))
            unique.append(p)
    return unique


def _site_dirs() -> list:
    """Every site-packages or dist-packages folder this interpreter or the system has."""
    import glob
    import site

    found = list(site.getsitepackages()) + [site.getusersitepackages(),
                                            sysconfig.get_paths()["purelib"],
                                            sysconfig.get_paths()["platlib"]]
    for pattern in ("/usr/lib*/python3*/*-packages", "/usr/local/lib*/python3*/*-packages",
                    os.path.join(sys.base_prefix, "lib*", "python3*", "*-packages")):
        found += glob.glob(pattern)
    out = []
    for p in found:
        p = os.path.realpath(p)
        if os.path.isdir(p) and p not in out:
            out.append(p)
    return out


def python_paths() -> dict:
    """The interpreter, its standard library, and what must be hidden under them."""
    base = os.path.realpath(sys.base_prefix)
    exe = os.path.realpath(sys.executable)
    stdlib = [os.path.realpath(p) for p in (sysconfig.get_paths()["stdlib"],
                                            sysconfig.get_paths()["platstdlib"])]
    hide = _site_dirs() + [str(p) for p in protected_paths()]
    return {"base": base, "exe": exe, "stdlib": stdlib, "hide": list(dict.fromkeys(hide))}


def _which_bwrap():
    return shutil.which("bwrap")


_BWRAP_OK: dict = {}


def bwrap_problem() -> str | None:
    """None when bubblewrap runs here, else why not (cached)."""
    if "problem" in _BWRAP_OK:
        return _BWRAP_OK["problem"]
    exe = _which_bwrap()
    problem = None
    if exe is None:
        problem = "bubblewrap (bwrap) is not installed (Debian/Ubuntu: apt-get install bubblewrap)"
    else:
        args = [exe, "--unshare-all", "--unshare-user", "--uid", str(SANDBOX_UID), "--gid",
                str(SANDBOX_UID), "--die-with-parent", "--ro-bind", "/", "/", "--proc", "/proc",
                "--dev", "/dev", "true"]
        try:
            proc = subprocess.run(args, capture_output=True, text=True, timeout=30)
            if proc.returncode != 0:
                problem = f"bubblewrap cannot create its namespaces here: {proc.stderr.strip()}"
        except (OSError, subprocess.SubprocessError) as exc:
            problem = f"bubblewrap failed to run: {exc}"
    _BWRAP_OK["problem"] = problem
    return problem


def resolve_mode(mode: str = "auto") -> str:
    """The protection mode to use: ``"bwrap"``, ``"uid"`` or ``"none"``.

    ``"auto"`` picks bwrap when it runs here, else ``uid`` when root, else ``none``.
    An explicit mode that cannot run raises :class:`SandboxUnavailable`.
    """
    if mode not in MODES:
        raise ValueError(f"sandbox must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "auto":
        if bwrap_problem() is None:
            return "bwrap"
        return "uid" if os.geteuid() == 0 else "none"
    if mode == "bwrap" and bwrap_problem() is not None:
        raise SandboxUnavailable(bwrap_problem())
    if mode == "uid" and os.geteuid() != 0:
        raise SandboxUnavailable("sandbox='uid' needs root (it runs the workers under a "
                                 "private unprivileged uid)")
    return mode


MODE_NOTES = {
    "bwrap": "sandbox: bubblewrap (namespaces, no network, private /tmp, limits on the tree)",
    "uid": "sandbox: a private unprivileged uid (no namespaces: bubblewrap is not available)",
    "none": ("sandbox: none (no bubblewrap here, or --no-sandbox): the code ran in a plain "
             "child process, with the grader's student view of lmlib and the same limits"),
}


# --- uid mode: what it can and cannot contain -----------------------------------------

# Folders not walked when listing the files a private uid must not read: large trees
# of third-party code (a venv) whose readability says nothing about the course's files.
_SKIP_WALK = {".venv", "venv", "node_modules", "__pycache__", "_build", ".ipynb_checkpoints"}
_MAX_CHECKED = 4000
UID_ADVICE = ("install the course where only root can read it (for example "
              "`chmod 700` the folder holding lmlib, lmgrade and the repository, with numpy, "
              "scipy and sympy installed in a world-readable Python), keep submissions, "
              "hidden tests and the output folder readable by root only, or enable "
              "bubblewrap (apt-get install bubblewrap; unprivileged user namespaces allowed)")


def _files_to_check(paths) -> list:
    """Each path, and the files under each folder (a bounded walk): what to try to read."""
    out = []
    for p in paths:
        p = os.path.realpath(p)
        if not os.path.exists(p):
            continue
        out.append(p)
        if not os.path.isdir(p):
            continue
        for folder, dirs, files in os.walk(p):
            dirs[:] = sorted(d for d in dirs if d not in _SKIP_WALK)
            out += [os.path.join(folder, f) for f in sorted(files)]
            if len(out) > _MAX_CHECKED:
                break
    return out


def _readable_as(uid: int, candidates: list) -> str | None:
    """In a forked child that drops to ``uid``: the first candidate it can read, or None."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                     # the child: report one path, exit
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            found = b""
            for p in candidates:
                try:
                    if os.path.isdir(p):
                        os.listdir(p)
                    else:
                        with open(p, "rb") as fh:
                            fh.read(1)
                    found = p.encode("utf-8", "surrogateescape")
                    break
                except OSError:
                    continue
            os.write(w, found[:4000])
        finally:
            os._exit(0)
    os.close(w)
    return reap_child_report(pid, r).decode("utf-8", "surrogateescape") or None


def uid_isolation_problem(paths=(), *, uid: int | None = None) -> str | None:
    """Why uid mode cannot contain the student's code here, or None when it can.

    Checked as the private uid itself (a forked child drops to it and tries): it must
    not be able to read lmlib's and lmgrade's installed folders and the repository
    around them (:func:`protected_paths`), nor any of ``paths`` (the submissions, the
    hidden tests, the output folder).  The Gradescope set-up calls this (through
    :func:`check_uid_isolation`) after installing the course.

    Parameters
    ----------
    paths : iterable of path-like
        Further files or folders the students' code must not read.
    uid : int, optional
        The uid to try as (default: one unused private uid).  Needs root.

    Returns
    -------
    str or None
        A message naming the first readable path and what to do.
    """
    if os.geteuid() != 0:
        return "uid mode needs root (it runs the workers under a private unprivileged uid)"
    uid = BASE_UID + os.getpid() if uid is None else int(uid)
    candidates = _files_to_check([*protected_paths(), *[Path(p) for p in paths]])
    found = _readable_as(uid, candidates)
    if found is None:
        return None
    return (f"uid mode cannot protect this installation: the students' code could read "
            f"{found}. To grade in uid mode, {UID_ADVICE}.")


def check_uid_isolation(paths=(), *, uid: int | None = None) -> None:
    """Raise :class:`SandboxUnavailable` when :func:`uid_isolation_problem` finds one."""
    problem = uid_isolation_problem(paths, uid=uid)
    if problem:
        raise SandboxUnavailable(problem)


SWEPT_FOLDERS = ("/tmp", "/var/tmp", "/dev/shm")


def sweep_uid_files(uid: int, roots=SWEPT_FOLDERS, keep=()) -> int:
    """Remove every file and folder owned by ``uid`` under ``roots``; returns how many.

    A uid can create entries only in folders it may write: those it owns (removed
    whole) and world-writable ones (``/tmp``, searched further), so only those are
    descended into; symbolic links are removed, never followed.  ``keep``: folders
    left alone (the sandbox's own scratch folder, wiped by the zygote).
    """
    keep = {os.path.realpath(k) for k in keep}
    removed = 0
    todo = [r for r in roots if os.path.isdir(r)]
    while todo:
        folder = todo.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for entry in entries:
            if entry.path in keep:
                continue
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            if st.st_uid == uid:
                try:
                    if entry.is_dir(follow_symlinks=False):
                        shutil.rmtree(entry.path, ignore_errors=True)
                    else:
                        os.unlink(entry.path)
                    removed += 1
                except OSError:
                    pass
            elif entry.is_dir(follow_symlinks=False) and st.st_mode & 0o002:
                todo.append(entry.path)
    return removed


# --- cgroups --------------------------------------------------------------------------

class _Cgroup:
    """A memory+pids cgroup for one sandbox tree, under this process's own cgroups."""

    def __init__(self, name: str, memory: int, pids: int):
        self.dirs = []
        if os.geteuid() != 0:
            return
        try:
            own = dict(line.strip().split(":", 2)[1:] for line in open("/proc/self/cgroup"))
        except (OSError, ValueError):
            return
        root = Path("/sys/fs/cgroup")
        if (root / "cgroup.controllers").exists():              # v2, unified
            self._make(root / own.get("", "/").lstrip("/") / name,
                       {"memory.max": memory, "pids.max": pids, "memory.swap.max": 0})
            return
        for ctrl, files in (("memory", {"memory.limit_in_bytes": memory,
                                        "memory.memsw.limit_in_bytes": memory}),
                            ("pids", {"pids.max": pids})):
            key = next((k for k in own if ctrl in k.split(",")), None)
            if key is None or not (root / ctrl).is_dir():
                continue
            self._make(root / ctrl / own[key].lstrip("/") / name, files)

    def _make(self, path: Path, files: dict) -> None:
        try:
            path.mkdir()
        except OSError:
            return
        ok = False
        for fname, value in files.items():
            try:
                (path / fname).write_text(str(value))
                ok = True
            except OSError:
                pass
        if ok:
            self.dirs.append(path)
        else:
            self._remove(path)

    @property
    def active(self) -> bool:
        return bool(self.dirs)

    def join(self) -> None:
        """Move the calling process into the cgroups (run in the child before exec)."""
        for d in self.dirs:
            try:
                with open(d / "cgroup.procs", "w") as fh:
                    fh.write(str(os.getpid()))
            except OSError:
                pass

    def kill_all(self) -> None:
        for d in self.dirs:
            try:
                pids = [int(p) for p in (d / "cgroup.procs").read_text().split()]
            except OSError:
                continue
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass

    @staticmethod
    def _remove(path: Path) -> None:
        for _ in range(100):
            try:
                path.rmdir()
                return
            except FileNotFoundError:
                return
            except OSError:
                time.sleep(0.02)

    def close(self) -> None:
        self.kill_all()
        for d in self.dirs:
            self._remove(d)
        self.dirs = []


# --- the sandbox -----------------------------------------------------------------------

class Sandbox:
    """One sandbox (bwrap, uid or none) with its zygote; workers are forked from it.

    Parameters
    ----------
    mode : {"auto", "bwrap", "uid", "none"}
        See the module docstring; ``mode`` (after :func:`resolve_mode`) is the mode
        in force.
    limits : Limits
    """

    def __init__(self, mode: str = "auto", limits: Limits | None = None):
        self.mode = resolve_mode(mode)
        self.limits = limits or Limits()
        self.owner = os.getpid()
        self.proc = None
        self.sock = None
        self.cgroup = None
        self.uid = BASE_UID + os.getpid() if self.mode == "uid" else None
        self.host = Path(tempfile.mkdtemp(prefix="lmgrade-"))
        os.chmod(self.host, 0o711)
        self._runtime()
        (self.host / "view").mkdir(mode=0o755)
        os.chmod(self.host / "view", 0o755)
        self.view_id = None
        self.serial = 0
        self.workers = 0            # workers forked since this sandbox started
        self.probed = False
        self.isolation_checked = False

    # Paths as the zygote sees them.
    @property
    def inside(self) -> dict:
        if self.mode == "bwrap":
            return {"rt": "/sandbox/rt", "view": "/sandbox/view", "scratch": "/tmp"}
        return {"rt": str(self.host / "rt"), "view": str(self.host / "view"),
                "scratch": str(self.host / "tmp")}

    def _runtime(self) -> None:
        pkg = self.host / "rt" / "lmgrade_rt"
        pkg.mkdir(parents=True)
        (pkg / "__init__.py").write_text('"""The grader\'s worker runtime (a copy)."""\n')
        for name in RUNTIME_FILES:
            shutil.copy(GRADING_DIR / name, pkg / name)
        for p in [self.host / "rt", pkg, *pkg.iterdir()]:
            p.chmod(0o755 if p.is_dir() else 0o644)

    def _bwrap_args(self, paths: dict, entries: dict) -> list:
        args = [_which_bwrap(), "--unshare-all", "--unshare-user", "--uid", str(SANDBOX_UID),
                "--gid", str(SANDBOX_UID), "--disable-userns", "--die-with-parent",
                "--new-session", "--ro-bind", "/usr", "/usr"]
        roots = ["/usr"]
        for top in ("/lib", "/lib64", "/lib32", "/bin", "/sbin"):
            if os.path.islink(top):
                args += ["--symlink", os.readlink(top), top]
            elif os.path.isdir(top):
                args += ["--ro-bind", top, top]
                roots.append(top)
        for f in ("/etc/ld.so.cache", "/etc/localtime", "/etc/nsswitch.conf"):
            if os.path.exists(f):
                args += ["--ro-bind", f, f]
        # The private /tmp first: bwrap mounts in order, so an interpreter that lives
        # under /tmp (a clone in /tmp, say) is bound on top of it instead of hidden by it.
        args += ["--proc", "/proc", "--dev", "/dev",
                 "--size", str(self.limits.tmp_size), "--tmpfs", "/tmp"]
        if not paths["base"].startswith("/usr/"):
            args += ["--ro-bind", paths["base"], paths["base"]]
            roots.append(paths["base"])
        # Every site-packages folder (the system's and the interpreter's) and the course's
        # own folders that lie under a bound tree are covered by an empty tmpfs: /usr holds
        # the Debian and /usr/local site-packages, where a non-editable install puts lmlib.
        for p in sorted(paths["hide"]):
            if any(p == r or p.startswith(r.rstrip("/") + "/") for r in roots):
                args += ["--tmpfs", p]
        # The allowed third-party packages, one by one (sources are read outside the
        # sandbox's mount namespace, so the tmpfs above does not hide them).
        for name, src in sorted(entries.items()):
            args += ["--ro-bind", src, f"{SITE_INSIDE}/{name}"]
        args += ["--ro-bind", str(self.host / "rt"), "/sandbox/rt",
                 "--ro-bind", str(self.host / "view"), "/sandbox/view",
                 "--chdir", "/tmp", "--setenv", "HOME", "/tmp"]
        return args

    def _site_links(self, entries: dict) -> str:
        """uid and none modes: a folder of links to the allowed packages (the worker's
        only site folder; the uid check makes sure lmlib's own files are unreadable)."""
        site = self.host / "site"
        shutil.rmtree(site, ignore_errors=True)
        site.mkdir()
        for name, src in entries.items():
            os.symlink(src, site / name)
        os.chmod(site, 0o755)
        return str(site)

    def _start(self) -> None:
        paths = python_paths()
        inside = self.inside
        cfg = {"view": inside["view"], "scratch": inside["scratch"],
               "pidns": self.mode == "bwrap", "sweep_uid": self.uid}
        if self.mode != "bwrap":
            scratch = self.host / "tmp"
            scratch.mkdir(exist_ok=True)
            if self.uid is not None:
                os.chown(scratch, self.uid, self.uid)
            os.chmod(scratch, 0o700)
        if self.mode == "uid" and not self.isolation_checked:
            check_uid_isolation(uid=self.uid)
            self.isolation_checked = True
        entries = allowed_site_entries()
        site_dirs = [SITE_INSIDE] if self.mode == "bwrap" else [self._site_links(entries)]
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        boot = ("import sys, json; sys.path.extend(json.loads(sys.argv[1])); "
                "sys.path.insert(0, sys.argv[2]); from lmgrade_rt._worker import main; "
                "main(int(sys.argv[3]), json.loads(sys.argv[4]))")
        command = [paths["exe"], "-I", "-S", "-c", boot, json.dumps(site_dirs), inside["rt"],
                   str(child.fileno()), json.dumps(cfg)]
        self.serial += 1
        self.cgroup = _Cgroup(f"lmgrade-{os.getpid()}-{id(self):x}-{self.serial}",
                              self.limits.memory + self.limits.tree_base,
                              self.limits.processes)
        if self.mode == "bwrap":
            command = self._bwrap_args(paths, entries) + command
        cgroup = self.cgroup
        self.proc = subprocess.Popen(
            command, pass_fds=[child.fileno()], stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_worker_env(),
            cwd="/", start_new_session=True, preexec_fn=cgroup.join if cgroup.active else None)
        child.close()
        self.sock = parent
        self.sock.settimeout(120)
        try:
            ready, _ = recv_message(self.sock)
        except (OSError, ValueError):
            ready = None
        if not ready or ready.get("ready") is not True:
            err = b""
            try:
                self.proc.kill()
                err = self.proc.stderr.read()[-2000:]
            except (OSError, ValueError):
                pass
            self.close()
            raise SandboxUnavailable(f"the {self.mode} sandbox failed to start: "
                                     f"{err.decode('utf-8', 'replace').strip()}")
        self.sock.settimeout(15)
        self.view_id = None
        self.workers = 0
        if not self.probed:
            self.probed = True
            missing = self._request({"op": "probe", "modules": list(PROBE_MODULES),
                                     "uid": self.uid})["missing"]
            if missing:
                self.close()
                listed = "; ".join(f"{k} ({v})" for k, v in sorted(missing.items()))
                raise SandboxUnavailable(
                    f"the {self.mode} sandbox cannot import what students may use: {listed}. "
                    "Install the missing packages, or (uid mode) make the Python "
                    "installation readable by other users.")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def _request(self, message: dict, fds=()) -> dict:
        if not self.alive():
            self.close()
            self._start()
        try:
            send_message(self.sock, message, fds)
            reply, _ = recv_message(self.sock)
            if reply is not None:
                return reply
        except (OSError, ValueError):
            pass
        # The zygote died or hangs (a student can kill or stop it): end this sandbox.
        self.close()
        raise SandboxError("the sandbox stopped answering (the submission's code killed or "
                           "stopped the grader's worker process)")

    def spawn(self, fds, request: dict) -> int:
        self.workers += 1
        return self._request(dict(op="spawn", **request), fds)["pid"]

    def status(self, pid: int, wait: float = 0.0) -> dict:
        try:
            return self._request({"op": "status", "pid": pid, "wait": wait})
        except SandboxError:
            return {"gone": True}

    def reset(self) -> None:
        """Kill everything the workers started and wipe the scratch folder."""
        if not self.alive():
            return
        try:
            clean = self._request({"op": "reset"}).get("reset")
        except SandboxError:
            return
        self._sweep()
        if not clean:
            self.close()                 # something survived: never reuse this sandbox

    def _sweep(self) -> None:
        """uid mode: remove what the private uid left in /tmp, /var/tmp and /dev/shm
        (its processes are already dead; the scratch folder is the zygote's to wipe)."""
        if self.uid is not None:
            sweep_uid_files(self.uid, keep=[self.host / "tmp"])

    def use_view(self, exercise) -> None:
        """Show ``exercise``'s student view of lmlib (after a reset)."""
        from .view import view_for, write_view

        view = view_for(exercise)
        if self.view_id is view and self.alive():
            return
        self.reset()
        write_view(view, self.host / "view")
        self.view_id = view

    def ensure(self) -> None:
        if not self.alive():
            self.close()
            self._start()

    def recycle(self) -> None:
        """A fresh sandbox (new namespaces, new zygote) for what follows, unless this one
        has not run any worker yet."""
        if self.workers:
            self.close(keep_host=True)

    def close(self, keep_host: bool = True) -> None:
        if os.getpid() != self.owner:
            return          # a forked copy (a pool process): the sandbox is not ours
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
            self.sock = None
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except OSError:
                pass
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            if self.proc.stderr is not None:
                self.proc.stderr.close()
            self.proc = None
        if self.cgroup is not None:
            self.cgroup.close()
            self.cgroup = None
        if self.uid is not None:
            _kill_uid(self.uid)
            sweep_uid_files(self.uid)
        self.view_id = None
        if not keep_host:
            shutil.rmtree(self.host, ignore_errors=True)


def _kill_uid(uid: int) -> None:
    """SIGKILL every live process owned by ``uid`` (zombie leaders with live threads too)."""
    for _ in range(50):
        found = False
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/status") as fh:
                    fields = dict(line.split(":", 1) for line in fh if ":" in line)
                owner = int(fields.get("Uid", "-1").split()[0])
                threads = int(fields.get("Threads", "1").strip() or 1)
            except (OSError, ValueError, IndexError):
                continue
            zombie = fields.get("State", "").strip().startswith("Z")
            if owner == uid and not (zombie and threads <= 1):
                found = True
                try:
                    os.kill(int(entry), signal.SIGKILL)
                except OSError:
                    pass
        if not found:
            return
        time.sleep(0.01)


_SANDBOXES: dict = {}


def shared_sandbox(mode: str = "auto", limits: Limits | None = None) -> Sandbox:
    """This process's sandbox for ``mode`` (created on first use, closed at exit)."""
    resolved = resolve_mode(mode)
    box = _SANDBOXES.get(resolved)
    if box is None or box.owner != os.getpid():
        box = Sandbox(resolved, limits)
        _SANDBOXES[resolved] = box
        atexit.register(box.close, False)
        multiprocessing.util.Finalize(box, box.close, args=(False,), exitpriority=10)
    if limits is not None:
        box.limits = limits
    return box


def forget_sandboxes() -> None:
    """In a forked pool process: never use (or close) the parent's sandboxes."""
    _SANDBOXES.clear()


# --- replies ---------------------------------------------------------------------------

MAX_NESTING = codec.MAX_DEPTH + 8     # the codec's depth, plus the message's own levels


def _nesting(raw: bytes) -> int:
    """Deepest bracket nesting of ``raw`` (brackets inside strings count too: an upper
    bound for honest replies, whose strings are short messages)."""
    import numpy as np

    deepest, level = 0, 0
    for start in range(0, len(raw), 1 << 22):
        arr = np.frombuffer(raw, dtype=np.uint8, count=min(1 << 22, len(raw) - start),
                            offset=start)
        step = ((arr == 91).astype(np.int8) + (arr == 123) - (arr == 93) - (arr == 125))
        depth = np.cumsum(step, dtype=np.int32) + level
        if depth.size:
            deepest = max(deepest, int(depth.max()))
            level = int(depth[-1])
    return deepest


def check_reply_size(raw: bytes) -> str | None:
    """Why ``raw`` is too big to decode (containers, values, nesting), or None.

    Counted on the bytes, before any decoding, so a hostile reply costs the grader one
    pass over at most :data:`MAX_REPLY` bytes.
    """
    containers = raw.count(b"[") + raw.count(b"{")
    if containers > MAX_CONTAINERS:
        return f"the reply holds more than {MAX_CONTAINERS} lists or objects"
    if raw.count(b",") > MAX_ELEMENTS:
        return f"the reply holds more than {MAX_ELEMENTS} values"
    if containers > MAX_NESTING and _nesting(raw) > MAX_NESTING:
        return f"the reply is nested more than {MAX_NESTING} levels deep"
    return None


class Session:
    """One worker running one notebook's graded cells, in ``sandbox``."""

    def __init__(self, exercise, cells, *, limits: Limits, sandbox: Sandbox | None = None,
                 budget: Budget | None = None):
        self.exercise, self.cells, self.limits = exercise, cells, limits
        self.budget = budget if budget is not None else Budget(limits)
        self.allowance = 0.0        # seconds this test may wait in all
        self.test_waited = 0.0      # ... and has waited in its earlier calls
        self.test_charged = 0.0     # ... of which the submission's budget is charged
        self.limit = self._charged = 0.0
        self._calling = None        # the function being called (None: the graded cells)
        self._t0, self._b0, self.hard_deadline = 0.0, None, 0.0
        self.sandbox = sandbox or shared_sandbox("auto", limits)
        self.pid = None
        self._reaped = False
        self.seq = 0
        self.deadline = None
        self.timeout = None
        self.cpu = None
        self.defined = {}
        self.setup_error = None
        self.crashed = False
        self._tmp = Path(tempfile.mkdtemp(prefix="lmout-"))
        os.chmod(self._tmp, 0o700)
        self._out_path = self._tmp / "output.txt"
        self._out_read = 0

    @property
    def mode(self) -> str:
        return self.sandbox.mode

    # --- lifecycle ------------------------------------------------------------------
    def start(self) -> None:
        """Fork a worker and run the graded cells; sets ``defined`` or ``setup_error``."""
        self.close_worker()
        self.crashed = False
        self._reaped = False
        self.setup_error = None
        try:
            self.sandbox.ensure()
            self.sandbox.use_view(self.exercise)
        except SandboxError as exc:
            self.crashed = True
            self.setup_error = {"kind": "WorkerCrash", "message": exc.reason, "traceback": ""}
            return
        out_fd = os.open(self._out_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        req_r, self.req_w = os.pipe()
        self.resp_r, resp_w = os.pipe()
        uid = self.sandbox.uid
        nproc = None if self.sandbox.cgroup and self.sandbox.cgroup.active else \
            self.limits.processes + (0 if uid is not None else _processes_of(os.getuid()))
        try:
            self.pid = self.sandbox.spawn(
                [req_r, resp_w, out_fd],
                {"uid": uid, "gid": uid,
                 "limits": {"memory": self.limits.memory, "cpu": self.limits.cpu,
                            "fsize": self.limits.output, "nproc": nproc}})
        except SandboxError as exc:
            self.pid = None
            self.crashed = True
            self.setup_error = {"kind": "WorkerCrash", "message": exc.reason, "traceback": ""}
            return
        finally:
            for fd in (req_r, resp_w, out_fd):
                os.close(fd)
        self._set_deadline(self.limits.setup_timeout)
        self._calling = None
        try:
            try:
                self._send({"cells": [list(c) for c in self.cells], "exercise": self.exercise.id,
                            "functions": list(self.exercise.functions), "cpu": self.cpu})
            except OSError:
                self._died()
            reply = self._receive(0)
        except SandboxError as exc:
            self.setup_error = {"kind": "WorkerCrash", "message": exc.reason, "traceback": ""}
            return
        if reply["status"] == "ok":
            self.defined = reply["defined"]
        else:
            err = reply.get("error") or {}
            self.setup_error = {k: self._clean(err.get(k, "")) for k in
                                ("kind", "message", "traceback")}

    def _set_deadline(self, seconds: float) -> None:
        """A new test (or the graded cells) with ``seconds`` of CPU time."""
        self.cpu = float(seconds)
        self.timeout = self.allowance = self.limits.wall(seconds)
        # What this test may wait: its allowance, or less when the submission's is nearly
        # spent (decided here, at the start, so the message does not depend on timing).
        self.limit = min(self.allowance, self.budget.wait_left)
        self.test_waited = self.test_charged = self._charged = 0.0
        self.deadline = time.monotonic() + self.timeout
        self.hard_deadline = time.monotonic() + self.limits.hard_wall(seconds)

    # The wall-clock backstop counts waiting only: wall time minus the time the worker's
    # busiest thread ran or queued for a CPU (the zygote reads its schedstat).  A loop
    # on a loaded machine is therefore stopped by its CPU limit, with the same message
    # as on an idle one; a sleep is stopped after ``allowance`` seconds of sleeping.
    def _busy(self):
        if self.pid is None or not self.sandbox.alive():
            return None
        try:
            return self.sandbox._request({"op": "stat", "pid": self.pid}).get("busy")
        except SandboxError:
            return None

    def _wait_left(self) -> float:
        return max(0.0, self.limit - self.test_waited)

    def _begin_call(self) -> None:
        # The clock starts after the worker's statistics are read: the zygote's answer
        # (slow on a loaded machine) is the grader's time, not the call's waiting.
        self._b0 = self._busy()
        self._t0 = time.monotonic()
        self.deadline = self._t0 + self._wait_left()

    def _waited(self) -> float:
        """Seconds the current call has waited without computing (all of its wall time
        when the worker's scheduling statistics cannot be read)."""
        elapsed = time.monotonic() - self._t0
        b1 = self._busy() if self._b0 is not None else None
        if b1 is None:
            return elapsed
        return max(0.0, elapsed - max(0.0, b1 - self._b0))

    def _charge(self, upto: float) -> None:
        """Charge the submission's budget with this test's waiting so far, in whole tenths
        of a second: the milliseconds an honest call waits (page-ins, pipes) never add
        up to a different budget, and so to different results, from one run to the next."""
        due = math.floor(upto * 10.0 + 1e-9) / 10.0
        if due > self._charged:
            self.budget.spend(due - self._charged)
            self._charged = due

    def _end_call(self) -> None:
        waited = self._waited()
        self.test_waited += waited
        # The submission's budget is charged what the call waited beyond CALL_GRACE: the
        # pipes, page-ins and scheduler of a loaded machine never reach it, so they cannot
        # make two gradings of one submission differ (a call that times out is charged its
        # whole limit in _timeout, whatever the grace).
        self.test_charged += max(0.0, waited - CALL_GRACE)
        self._charge(min(self.test_charged, self.limit))

    def _deadline_reached(self) -> None:
        """At the wall-clock deadline: time out if the call waited its allowance away (or
        hit the absolute cap), else move the deadline to when it would have."""
        now = time.monotonic()
        waited = self._waited()
        left = self._wait_left() - waited
        if now >= self.hard_deadline or left <= 0:
            self.test_waited += waited
            self._timeout()
        self.deadline = now + max(left, 0.05)

    def close_worker(self) -> None:
        if self.pid is None:
            return
        self.sandbox.reset()
        for fd in (self.req_w, self.resp_r):
            try:
                os.close(fd)
            except OSError:
                pass
        self.pid = None

    def close(self) -> None:
        self.close_worker()
        shutil.rmtree(self._tmp, ignore_errors=True)

    # --- calls ------------------------------------------------------------------------
    def begin_test(self, timeout: float) -> None:
        if self.pid is None or self.crashed:
            self.seq += 1
            self.start()
        self._set_deadline(timeout)

    def call(self, name, args, kwargs, attrs=None, symbolic=False):
        if self.setup_error is not None:
            raise StudentError(self.setup_error["kind"], self.setup_error["message"],
                               self.setup_error.get("traceback", ""))
        refusal = self.budget.function_refusal(self.exercise.id, name)
        if refusal:
            raise SandboxError(refusal)
        self._calling = name
        self.seq += 1
        message = {"seq": self.seq, "name": name, "args": list(args), "kwargs": dict(kwargs),
                   "attrs": None if attrs is None else [str(a) for a in attrs],
                   "symbolic": bool(symbolic), "cpu": self.cpu}
        try:
            self._send(message)
        except OSError:
            self._died()
        reply = self._receive(self.seq)
        if reply["status"] == "ok":
            try:
                value = codec.from_plain(reply["value"])
            except (codec.CodecError, RecursionError) as exc:
                self._fail(f"the worker's reply was corrupted: {exc}")
            return value
        err = reply.get("error") or {}
        raise StudentError(str(err.get("kind", "Error")), self._clean(err.get("message", "")),
                           self._clean(err.get("traceback", "")))

    def _clean(self, text) -> str:
        """``text`` without this run's temporary paths, so feedback is the same every run."""
        text = str(text).replace(str(self._tmp), "<scratch>")
        for p in (str(self.sandbox.host / "tmp"), str(self.sandbox.host / "view"),
                  str(self.sandbox.host)):
            text = text.replace(p, "<sandbox>")
        return text

    def _send(self, message) -> None:
        payload = codec.dumps(message)      # the grader's work: before the call's clock
        self._begin_call()
        data = len(payload).to_bytes(HEADER, "big") + payload
        view = memoryview(data)
        while view:
            _, writable, _ = select.select([], [self.req_w], [], self._remaining())
            if not writable:
                self._deadline_reached()
                continue
            view = view[os.write(self.req_w, view[: 1 << 16]):]

    def _remaining(self) -> float:
        return max(0.0, self.deadline - time.monotonic())

    def _read(self, n: int) -> bytes:
        chunks, got = [], 0
        while got < n:
            readable, _, _ = select.select([self.resp_r], [], [], self._remaining())
            if not readable:
                self._deadline_reached()
                continue
            chunk = os.read(self.resp_r, min(n - got, 1 << 20))
            if not chunk:
                self._died()
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def _receive(self, seq: int) -> dict:
        size = int.from_bytes(self._read(HEADER), "big")
        if size > MAX_REPLY:
            self._fail(f"the reply is larger than {MAX_REPLY // (1024 * 1024)} MB "
                       "(or the worker's pipe was written to by the student's code)")
        raw = self._read(size)
        self._end_call()                    # parsing the reply is the grader's time
        problem = check_reply_size(raw)
        if problem:
            self._fail(problem + ": return less")
        try:
            reply = json.loads(raw)
            ok = isinstance(reply, dict) and reply.get("seq") == seq and \
                reply.get("status") in ("ok", "error")
        except (ValueError, UnicodeDecodeError, RecursionError):
            ok = False
        if not ok:
            self._fail("the worker's reply was corrupted (did the code write to the "
                       "grader's pipe?)")
        if self.test_waited > self.limit:
            self._timeout()
        return reply

    def _fail(self, reason: str):
        self.crashed = True
        self.close_worker()
        raise SandboxError(reason)

    def _timeout(self):
        self.budget.count_timeout(self.exercise.id, self._calling)
        self._charge(self.limit)            # a test that timed out waited its whole limit
        if self.limit < self.allowance:
            self._fail(f"timed out: this submission's code has waited without computing (a "
                       f"sleep, a blocking call) for its whole allowance of "
                       f"{self.limits.submission_wait:g} s")
        self._fail(f"timed out: waited more than {self.allowance:g} s without computing (a "
                   "sleep, a blocking call, or a process that never answers)")

    def _died(self):
        status = self.sandbox.status(self.pid, wait=1.0)
        self._reaped = "running" not in status
        if "exit" in status:
            reason = (f"the worker process exited with status {status['exit']} while running "
                      "your code (sys.exit in a thread, os._exit, or similar)")
        elif "signal" in status:
            sig = status["signal"]
            name = SIGNAL_NAMES.get(sig, f"signal {sig}")
            if sig == signal.SIGXCPU:
                self.budget.count_timeout(self.exercise.id, self._calling)
                reason = (f"timed out: used more than {self.cpu:g} s of CPU time (killed by "
                          "SIGXCPU; an infinite loop, or far too slow)")
            else:
                reason = f"the worker process was killed by {name} while running your code"
            if sig == signal.SIGKILL:
                reason += " (it killed itself, or ran out of memory or time)"
        else:
            reason = "the worker process stopped answering (its reply pipe was closed)"
        self._fail(reason)

    # --- output ----------------------------------------------------------------------
    def take_output(self) -> str:
        """What the student's code printed since the last call (as text)."""
        try:
            with open(self._out_path, "rb") as fh:
                fh.seek(self._out_read)
                data = fh.read(self.limits.output + 1)
                self._out_read = fh.tell()
        except OSError:
            return ""
        return self._clean(data.decode("utf-8", errors="replace"))


def _processes_of(uid: int) -> int:
    n = 0
    for entry in os.listdir("/proc") if os.path.isdir("/proc") else ():
        if entry.isdigit():
            try:
                if os.stat(f"/proc/{entry}").st_uid == uid:
                    n += 1
            except OSError:
                pass
    return n


class SandboxStudent:
    """The ``student`` a test receives: calls run in the sandboxed worker."""

    def __init__(self, session: Session):
        self._session = session

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self.call(name, *args, **kwargs)

    def call(self, name, *args, attrs=None, **kwargs):
        return self._session.call(name, args, kwargs, attrs=attrs)

    def evaluate_symbolic(self, name, subs: dict, *args, **kwargs):
        """``name(*args)`` returns a sympy expression; it crosses as a plain tree and is
        rebuilt and substituted here, in the grader (:func:`._calls.substitute_tree`)."""
        from . import _calls

        tree = self._session.call(name, args, kwargs, symbolic=True)
        try:
            return _calls.substitute_tree(tree, {str(k): float(v) for k, v in subs.items()})
        except (codec.CodecError, RecursionError) as exc:
            raise StudentError("BadReturnValue", f"`{name}` returned a value the grader "
                               f"cannot read: {exc}") from None

    def has(self, name) -> bool:
        return bool(self._session.defined.get(name))

    @property
    def crashed(self) -> bool:
        return self._session.crashed
