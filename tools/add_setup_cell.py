"""Give every notebook a first, hidden cell that installs the course package where it is missing.

    python tools/add_setup_cell.py book/*.ipynb solutions/*.ipynb   # insert or refresh the cell
    python tools/add_setup_cell.py --check book solutions           # exit 1 if a cell is missing or stale
    python tools/add_setup_cell.py --print-tag                      # the release tag, e.g. v0.1.0
    python -m lmgrade.make_exercises                          # carries the cell into exercises/

A chapter or exercise opened on Colab or Binder, or downloaded alone, has no ``lmlib``.
The cell written here tries ``import lmlib`` and, only when that fails, pip-installs the
course package from the course's repository at the release the book was built from:

* the repository is ``repository.url`` in ``_config.yml``, the one place the course's
  address is set (the book's repository, launch and download buttons use it too);
* the release is the git tag ``v<version>``, ``<version>`` being ``project.version`` in
  ``pyproject.toml``; the book workflow (``.github/workflows/book.yml``) refuses to
  publish from a tag that is not this one, so a published book's cells install the
  package the book was built with.

Where ``lmlib`` imports (the repository, the test suite, the book build) the cell does
nothing and prints nothing, so nbval's stored outputs are unchanged. It is tagged
``remove-cell`` (hidden in the book) and ``lmlib-setup`` (how this tool finds it again:
running the tool twice changes nothing; after the URL or the version changes, running it
again rewrites the cell).  A folder argument means every ``*.ipynb`` directly inside it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import nbformat
import yaml

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as the tomli package
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
TAG = "lmlib-setup"
TAGS = ["remove-cell", TAG]


def repository_url(config: Path = ROOT / "_config.yml") -> str:
    """``repository.url`` from the book's ``_config.yml``, without a trailing slash or ``.git``."""
    data = yaml.safe_load(Path(config).read_text(encoding="utf-8")) or {}
    url = (data.get("repository") or {}).get("url")
    if not isinstance(url, str) or not url.startswith("https://"):
        raise ValueError(f"{config}: repository.url must be an https:// URL, got {url!r}")
    url = url.rstrip("/")
    return url[:-4] if url.endswith(".git") else url


def package_version(pyproject: Path = ROOT / "pyproject.toml") -> str:
    """``project.version`` from ``pyproject.toml``."""
    data = tomllib.loads(Path(pyproject).read_text(encoding="utf-8"))
    version = data.get("project", {}).get("version")
    if not isinstance(version, str) or not version:
        raise ValueError(f"{pyproject}: project.version must be a non-empty string, got {version!r}")
    return version


def release_tag(version: str | None = None) -> str:
    """The git tag of a release: ``v`` and the package version."""
    return f"v{package_version() if version is None else version}"


def install_spec(url: str | None = None, tag: str | None = None) -> str:
    """What pip installs: lmlib with its symbolic extra (sympy), from git at ``tag``."""
    url = repository_url() if url is None else url
    tag = release_tag() if tag is None else tag
    return f"lmlib[symbolic] @ git+{url}@{tag}"


def setup_source(spec: str | None = None) -> str:
    """The code of the set-up cell."""
    spec = install_spec() if spec is None else spec
    return (
        "# Set-up for Colab, Binder or a notebook downloaded alone: install the course package\n"
        "# when it is missing. Written by tools/add_setup_cell.py from _config.yml (repository.url)\n"
        "# and pyproject.toml (version -> release tag); re-run that tool instead of editing this.\n"
        "try:\n"
        "    import lmlib  # noqa: F401\n"
        "except ImportError:\n"
        "    import subprocess\n"
        "    import sys\n"
        "\n"
        f"    spec = {json.dumps(spec)}\n"
        "    subprocess.check_call([sys.executable, \"-m\", \"pip\", \"install\", \"--quiet\", spec])\n"
    )


def setup_cell(spec: str | None = None):
    """A new set-up code cell (no outputs, no execution count)."""
    return nbformat.v4.new_code_cell(setup_source(spec), metadata={"tags": list(TAGS)})


def find_setup_cells(nb) -> list[int]:
    """Indices of the cells this tool wrote (tagged ``lmlib-setup``)."""
    return [k for k, c in enumerate(nb.cells) if TAG in c.get("metadata", {}).get("tags", [])]


def apply(nb, spec: str | None = None) -> bool:
    """Make ``nb``'s first cell the set-up cell, in place; True if anything changed.

    An existing set-up cell anywhere is replaced (and moved first) only if it is not
    already the first cell with the current source, so applying twice is a no-op.
    """
    want = setup_source(spec)
    found = find_setup_cells(nb)
    if found == [0] and nb.cells[0].cell_type == "code" and nb.cells[0].source == want:
        return False
    for k in reversed(found):
        del nb.cells[k]
    nb.cells.insert(0, setup_cell(spec))
    return True


def is_current(nb, spec: str | None = None) -> bool:
    """Whether ``nb`` starts with the set-up cell of the current URL and release."""
    found = find_setup_cells(nb)
    return found == [0] and nb.cells[0].source == setup_source(spec)


def notebooks(paths) -> list[Path]:
    """The notebooks named by ``paths``: files as given, folders' ``*.ipynb`` (sorted)."""
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(p.glob("*.ipynb"))
        elif p.suffix == ".ipynb" and p.is_file():
            out.append(p)
        else:
            raise ValueError(f"paths: {p} is neither a notebook (.ipynb) nor a folder")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", help="notebooks, or folders of notebooks")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a cell is stale")
    parser.add_argument("--print-tag", action="store_true", help="print the release tag and exit")
    args = parser.parse_args(argv)
    if args.print_tag:
        print(release_tag())
        return 0
    if not args.paths:
        parser.error("name at least one notebook or folder")
    spec = install_spec()
    stale = []
    for path in notebooks(args.paths):
        nb = nbformat.read(path, as_version=4)
        if args.check:
            if not is_current(nb, spec):
                stale.append(path)
        elif apply(nb, spec):
            nbformat.write(nb, path)
            print(f"set-up cell written: {path}")
    for path in stale:
        print(f"set-up cell missing or stale: {path}", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
