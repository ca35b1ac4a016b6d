"""Data files the chapters read, shipped inside the package.

The benchmark outputs that chapters 11 and 12 plot are written here by the tools that
measure them (``tools/benchmark_mapper.py``, ``tools/compare_mappers.py``), so a chapter
opened on Colab or downloaded alone finds them through ``importlib.resources`` rather than
a path into the repository.
"""

from __future__ import annotations

import json
from importlib import resources


def path(name: str):
    """The file ``name`` of this package, as a traversable resource (read-only)."""
    if not isinstance(name, str) or "/" in name or name.startswith("."):
        raise ValueError(f"name must be a plain file name inside lmlib/data, got {name!r}")
    return resources.files(__name__) / name


def load_json(name: str):
    """Read and decode the JSON file ``name`` shipped in ``lmlib/data``."""
    return json.loads(path(name).read_text(encoding="utf-8"))
