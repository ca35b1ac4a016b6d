"""How long the copy comparison of a batch takes (lmgrade.similarity.compare_batch).

    python tools/bench_similarity.py                 # 25 and 50 submissions x 9 notebooks
    python tools/bench_similarity.py --out benchmarks/similarity.json

A synthetic batch: every submission holds all nine solution notebooks, each graded cell
with seeded trivial edits (a renamed variable, an inert line), so every pair of
submissions shares fingerprints: the worst case for the pairwise part.  The time of a
batch is fitted as ``a * units + b * pairs`` from two sizes (units: graded functions,
which fingerprinting scales with; pairs: n (n - 1) / 2 per function) and extrapolated to
300 submissions.  CPU time of this process (``time.process_time``), so a busy machine
changes it less than the wall clock; both are reported.
"""

from __future__ import annotations

import argparse
import json
import random
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lmgrade import similarity  # noqa: E402
from lmgrade.exercises import EXERCISES  # noqa: E402

HEADER = "# graded: the grader runs only the cells that start with this line\n"


def _edited(source: str, rng: random.Random) -> str:
    names = sorted(set(re.findall(r"^\s+([a-z_][a-z0-9_]*) = ", source, re.M)))
    if names:
        old = rng.choice(names)
        source = re.sub(rf"\b{old}\b", f"{old}_{rng.randrange(1000)}", source)
    lines = source.split("\n")
    body = [k for k, line in enumerate(lines) if line.startswith("    ") and line.strip()]
    if body:
        k = rng.choice(body)
        lines.insert(k, lines[k][: len(lines[k]) - len(lines[k].lstrip())] + "_ = None")
    return "\n".join(lines)


def synthetic_batch(folder: Path, n: int, seed: int = 0) -> list:
    """``n`` submissions of the nine notebooks; returns their ``{id: path}`` maps."""
    rng = random.Random(seed)
    out = []
    for i in range(n):
        nbs = {}
        for ex_id, ex in sorted(EXERCISES.items()):
            cells = similarity._solution_cells(ROOT / "solutions", ex.notebook)
            nb = {"cells": [{"cell_type": "code", "execution_count": None, "id": f"c{k}",
                             "metadata": {"tags": ["graded"]}, "outputs": [],
                             "source": HEADER + _edited(src, rng)}
                            for k, src in enumerate(cells)],
                  "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
            path = folder / f"s{i:03d}" / ex.notebook
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(nb), encoding="utf-8")
            nbs[ex_id] = path
        out.append(nbs)
    return out


def measure(n: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        notebooks = synthetic_batch(Path(tmp), n)
        similarity._lmlib_index()                 # built once per process: not per batch
        cpu, wall = time.process_time(), time.perf_counter()
        report = similarity.compare_batch(notebooks, EXERCISES, solutions=ROOT / "solutions")
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    functions = sum(len(ex.functions) for ex in EXERCISES.values())
    return {"submissions": n, "units": n * functions, "pairs": functions * n * (n - 1) // 2,
            "cpu_s": round(cpu, 2), "wall_s": round(wall, 2),
            "flagged_pairs": sum(m.kind == "submission" and m.flagged for m in report.matches)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="25,50")
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parser.parse_args(argv)
    cpu, wall = time.process_time(), time.perf_counter()
    similarity._lmlib_index()
    index = {"cpu_s": round(time.process_time() - cpu, 2),
             "wall_s": round(time.perf_counter() - wall, 2)}
    measure(2)                                    # warm-up: caches, lexer tables
    runs = [measure(int(n)) for n in args.sizes.split(",")]
    (r1, r2) = runs[0], runs[-1]
    # cpu = a * units + b * pairs, solved from the two sizes.
    det = r1["units"] * r2["pairs"] - r2["units"] * r1["pairs"]
    a = (r1["cpu_s"] * r2["pairs"] - r2["cpu_s"] * r1["pairs"]) / det
    b = (r1["units"] * r2["cpu_s"] - r2["units"] * r1["cpu_s"]) / det
    functions = r1["units"] // r1["submissions"]
    n = 300
    predicted = a * n * functions + b * functions * n * (n - 1) // 2
    result = {"lmlib_index": index, "runs": runs,
              "per_unit_cpu_ms": round(1000 * a, 3), "per_pair_cpu_ms": round(1000 * b, 4),
              "cpu_ratio_largest_to_smallest": round(r2["cpu_s"] / r1["cpu_s"], 2),
              "predicted_300_cpu_s": round(predicted + index["cpu_s"], 1)}
    text = json.dumps(result, indent=1) + "\n"
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
