"""Python environments that tests build beside the outer one (standalone, unprivileged).

Both reuse the outer environment's installed packages by hard links: real files in the
new ``site-packages``, as ``pip install`` would leave them, at no copying cost, and with
no download.  :func:`make_pip_installed_environment` installs the course into one the
way an instructor (or Gradescope's ``setup.sh``) does: ``pip install`` without ``-e``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Debian's interpreter: readable by every user, unlike one installed under root's home.
SYSTEM_PYTHON = Path("/usr/bin/python3")


def is_outer_lmlib(name: str) -> bool:
    """An entry of site-packages that is the outer (editable) course or its finder."""
    return name.startswith(("lmlib", "lmgrade", "__editable__.lmlib", "__editable___lmlib"))


def link_site_packages(outer: Path, site: Path, *, keep_lmlib: bool = False) -> None:
    """Give ``site`` the packages of ``outer`` (lmlib and its editable finder excepted).

    Hard links where both folders are on one file system, copies elsewhere.
    """
    def link(src, dst):
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    for entry in outer.iterdir():
        if (is_outer_lmlib(entry.name) and not keep_lmlib) or (site / entry.name).exists():
            continue
        if entry.is_dir() and not entry.is_symlink():
            # Bytecode included: it is valid for any interpreter of the same minor version
            # (the sources keep their mtimes), and a user who cannot write __pycache__ would
            # otherwise compile numpy, scipy and sympy afresh in every process.
            shutil.copytree(entry, site / entry.name, symlinks=True, copy_function=link)
        else:
            link(entry, site / entry.name)


def outside_tmp_folder(prefix: str) -> Path:
    """A new world-readable (0755) folder, not under /tmp.

    The grader's sandbox mounts a private /tmp, which would hide an environment kept
    there; /tmp/pytest-of-root is also private to root, so an unprivileged user could
    not reach anything below it.
    """
    base = "/var/tmp" if Path("/var/tmp").is_dir() else None
    folder = Path(tempfile.mkdtemp(prefix=prefix, dir=base))
    folder.chmod(0o755)
    return folder


def unprivileged_python_problem() -> str | None:
    """Why :func:`make_unprivileged_environment` cannot work here, or None."""
    if not SYSTEM_PYTHON.exists():
        return f"{SYSTEM_PYTHON} is missing (Debian: apt-get install python3 python3-venv)"
    proc = subprocess.run([str(SYSTEM_PYTHON), "-c",
                           "import sys, venv; print(*sys.version_info[:2], sep='.')"],
                          capture_output=True, text=True, timeout=60)
    want = ".".join(map(str, sys.version_info[:2]))
    if proc.returncode != 0:
        return f"{SYSTEM_PYTHON} cannot make a venv: {proc.stderr.strip()[-300:]}"
    if proc.stdout.strip() != want:
        return (f"{SYSTEM_PYTHON} is Python {proc.stdout.strip()}, the suite's is {want}: "
                "the outer environment's compiled packages would not load in it")
    return None


def skip_unless_possible(problem: str | None, what: str) -> None:
    """Skip, saying why, when ``problem`` is set; in CI (``CI`` set, as root) fail instead.

    .ci/run installs every piece these environments need, so there a missing one is a
    defect of the set-up, not a reason to run less.
    """
    if problem:
        if os.environ.get("CI") and os.geteuid() == 0:
            pytest.fail(f"{what} cannot be tested: {problem}")
        pytest.skip(problem)


def make_unprivileged_environment(folder: Path) -> Path:
    """A venv in ``folder`` that any user can run: Debian's interpreter, the course copied in.

    An instructor without root has a Python of their own; the suite's own interpreter
    may live where other users cannot read (pyenv under /root), so the unprivileged run
    gets this one: ``/usr/bin/python3`` of the same minor version, the outer
    environment's packages hard-linked in, and plain copies of the repository's
    ``lmlib`` and ``lmgrade`` in its site-packages, as a non-editable install leaves
    them (the repository itself need not be readable by that user). Returns the
    environment's ``python``.
    """
    python, site = _bare_environment(folder)
    for package in ("lmlib", "lmgrade"):
        shutil.copytree(ROOT / package, site / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
        subprocess.run([str(python), "-m", "compileall", "-q", str(site / package)],
                       check=True, capture_output=True, timeout=300)
    _world_readable(folder)
    return python


def _world_readable(folder: Path) -> None:
    for p in [folder, *folder.rglob("*")]:
        want = 0o555 if p.is_dir() else 0o444
        if not p.is_symlink() and p.stat().st_mode & want != want:
            p.chmod(p.stat().st_mode | want)


def _bare_environment(folder: Path) -> tuple:
    """``(python, site)``: a venv of Debian's interpreter with the outer packages linked in
    (the course excepted)."""
    venv = folder / "venv"
    subprocess.run([str(SYSTEM_PYTHON), "-m", "venv", "--without-pip", str(venv)],
                   check=True, capture_output=True, timeout=300)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; "
                                "print(sysconfig.get_path('purelib'))"],
                               check=True, capture_output=True, text=True).stdout.strip())
    link_site_packages(Path(sysconfig.get_path("purelib")), site)
    return python, site


def make_pip_installed_environment(folder: Path) -> Path:
    """A venv in ``folder`` with the course installed by ``pip install`` (not editable).

    The repository's sources are copied first (a build writes ``build/`` and
    ``*.egg-info`` beside them), then installed with ``pip install --no-deps --target``
    into the venv's own site-packages: lmlib, lmgrade, the labs and data as package
    data, ``lmlib-*.dist-info`` with its ``direct_url.json``; numpy and the rest are the
    outer environment's, linked.  Returns the environment's ``python``.
    """
    python, site = _bare_environment(folder)
    src = folder / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for package in ("lmlib", "lmgrade"):
        shutil.copytree(ROOT / package, src / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                           "--target", str(site), str(src)],
                          capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(f"pip install of the course failed: {proc.stderr[-2000:]}")
    _world_readable(folder)
    return python


def make_root_only_course_environment(folder: Path) -> tuple:
    """``(python, private)``: a world-readable venv of Debian's interpreter with numpy and
    the rest, and lmlib and lmgrade copied into ``private``, a folder only root can read
    (put it on ``PYTHONPATH``): the layout uid mode needs (the course where only root can
    read it, the libraries readable by the private uid)."""
    python, _site = _bare_environment(folder)
    _world_readable(folder)
    private = folder / "private"
    private.mkdir(mode=0o700)
    for package in ("lmlib", "lmgrade"):
        shutil.copytree(ROOT / package, private / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    private.chmod(0o700)
    return python, private
