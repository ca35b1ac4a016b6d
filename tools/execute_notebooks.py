"""Execute notebooks in place, so the outputs stored in the repository are current.

    python tools/execute_notebooks.py book/05_ekf_update.ipynb [more.ipynb ...]
    python tools/execute_notebooks.py book solutions      # every notebook under these folders

Each notebook runs top to bottom in a fresh ``python3`` kernel with its own folder
as the working directory, exactly as nbval and the book build will run it.
Volatile metadata (execution timings) is dropped so that re-running an unchanged
notebook leaves ``git diff`` empty.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

KERNEL = "python3"


def notebooks(paths: list[str]) -> list[Path]:
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found += sorted(q for q in p.rglob("*.ipynb") if ".ipynb_checkpoints" not in q.parts)
        else:
            found.append(p)
    return found


def execute(path: Path, timeout: int = 600) -> None:
    nb = nbformat.read(path, as_version=4)
    nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python 3", "language": "python"}
    client = NotebookClient(nb, timeout=timeout, kernel_name=KERNEL,
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
    nb.metadata.pop("widgets", None)
    nbformat.validate(nb)
    nbformat.write(nb, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", help="notebooks or folders of notebooks")
    parser.add_argument("--timeout", type=int, default=600, help="seconds per cell")
    args = parser.parse_args(argv)
    failed = 0
    for path in notebooks(args.paths):
        try:
            execute(path, args.timeout)
            print(f"ok      {path}")
        except Exception as exc:  # report every notebook, then fail at the end
            failed += 1
            last = str(exc).strip().splitlines()[-1:] or [""]
            print(f"FAILED  {path}: {type(exc).__name__}: {last[0]}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
