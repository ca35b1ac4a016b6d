"""nbgitpuller links: one per exercise, for a JupyterHub (``python -m lmgrade links --hub URL``).

A student who follows such a link logs in to the hub, which clones the course repository
into their home (or pulls it, merging their edits, when they have it already: nbgitpuller's
rules) and opens the exercise in JupyterLab.  The link has the form nbgitpuller's own
link generator writes::

    <hub>/hub/user-redirect/git-pull?repo=<repo>&urlpath=<urlpath>&branch=<branch>

each value url-encoded, with ``urlpath`` = ``lab/tree/<repo-dir>/exercises/<notebook>``:
``<repo-dir>`` is the folder the clone lands in, the repository's last path component
without ``.git`` (nbgitpuller's default target).  The repository and branch default to
``_config.yml``'s ``repository.url`` and ``repository.branch`` (the release's public
repository, the one students clone).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple
from urllib.parse import quote, urlsplit

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "_config.yml"
EXERCISE_NOTEBOOK = re.compile(r"^ex\d\d_[A-Za-z0-9_]+\.ipynb$")


class Repository(NamedTuple):
    """The course repository students clone: its URL and branch."""

    url: str
    branch: str


class ExerciseLink(NamedTuple):
    """One exercise's nbgitpuller link."""

    exercise: str      # the exercise id, ``ex03``
    notebook: str      # its file name in ``exercises/``
    url: str           # the link


def repository_of(config=CONFIG) -> Repository:
    """``repository.url`` and ``repository.branch`` (default ``main``) of a book's
    ``_config.yml``.

    Raises
    ------
    ValueError
        The file has no ``repository.url``.
    """
    import yaml

    data = yaml.safe_load(Path(config).read_text(encoding="utf-8")) or {}
    repo = data.get("repository") or {}
    url = repo.get("url") if isinstance(repo, dict) else None
    if not isinstance(url, str) or not url:
        raise ValueError(f"config {config} has no repository.url (the repository students "
                         "clone): set it, or pass repo explicitly")
    return Repository(url, str(repo.get("branch") or "main"))


def _check_http_url(value, what: str) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{what} must be a URL string, got {type(value).__name__}")
    parts = urlsplit(value)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError(f"{what} must be an http(s) URL such as https://hub.example.edu, "
                         f"got {value!r}")
    return value.rstrip("/")


def clone_folder(repo: str) -> str:
    """The folder nbgitpuller clones ``repo`` into: its last path component, no ``.git``."""
    name = urlsplit(repo).path.rstrip("/").rsplit("/", 1)[-1]
    name = name[:-4] if name.endswith(".git") else name
    if not name:
        raise ValueError(f"repo must name a repository (…/owner/name), got {repo!r}")
    return name


def nbgitpuller_link(hub: str, repo: str, branch: str, path: str,
                     interface: str = "lab") -> str:
    """The nbgitpuller link that opens ``path`` (relative to the repository) on ``hub``.

    Parameters
    ----------
    hub : str
        The JupyterHub's base URL, ``https://hub.example.edu`` (a trailing ``/`` is dropped).
    repo : str
        The git repository's URL.
    branch : str
        The branch to pull.
    path : str
        The file to open, relative to the repository root (``exercises/ex03_x.ipynb``).
    interface : {"lab", "notebook"}
        JupyterLab (``lab/tree/...``) or the classic notebook (``tree/...``).

    Raises
    ------
    ValueError, TypeError
        ``hub`` or ``repo`` is not an http(s) URL, ``branch`` or ``path`` is empty, or
        ``interface`` is unknown.
    """
    hub = _check_http_url(hub, "hub")
    repo = _check_http_url(repo, "repo")
    for value, what in ((branch, "branch"), (path, "path")):
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"{what} must be a non-empty string, got {value!r}")
    if interface not in ("lab", "notebook"):
        raise ValueError(f"interface must be 'lab' or 'notebook', got {interface!r}")
    prefix = "lab/tree" if interface == "lab" else "tree"
    urlpath = f"{prefix}/{clone_folder(repo)}/{path.lstrip('/')}"

    # Every reserved character encoded (``/`` and ``:`` too), as encodeURIComponent does
    # in nbgitpuller's link generator: the values are query parameters.
    def enc(text):
        return quote(text, safe="")

    return (f"{hub}/hub/user-redirect/git-pull?repo={enc(repo)}&urlpath={enc(urlpath)}"
            f"&branch={enc(branch)}")


def exercise_notebooks(folder=ROOT / "exercises") -> list:
    """The students' notebooks ``exNN_*.ipynb`` of ``folder``, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"exercises must be the folder of exercise notebooks, got {folder}")
    return sorted(p.name for p in folder.iterdir() if EXERCISE_NOTEBOOK.match(p.name))


def exercise_links(hub: str, repo: Repository | None = None, notebooks=None,
                   interface: str = "lab") -> list:
    """One :class:`ExerciseLink` per exercise notebook (default: ``exercises/``'s), for the
    repository ``repo`` (default: :func:`repository_of` the book's ``_config.yml``)."""
    repo = repository_of() if repo is None else repo
    notebooks = exercise_notebooks() if notebooks is None else list(notebooks)
    return [ExerciseLink(name[:4], name,
                         nbgitpuller_link(hub, repo.url, repo.branch, f"exercises/{name}",
                                          interface))
            for name in notebooks]


def main(args) -> int:
    """``python -m lmgrade links --hub URL [--repo URL] [--branch B] [--markdown]``."""
    try:
        repo = repository_of()
        repo = Repository(args.repo or repo.url, args.branch or repo.branch)
        links = exercise_links(args.hub, repo, interface=args.interface)
    except (ValueError, TypeError) as exc:
        import sys

        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.markdown:
        # The lecturer's guide's table, as it is there (tests/test_links.py compares them).
        print("| exercise | nbgitpuller link |\n|---|---|")
        for link in links:
            print(f"| `{link.exercise}` | [open `{link.notebook}` on the hub]({link.url}) |")
    else:
        for link in links:
            print(f"{link.exercise}  {link.url}")
    return 0
