"""Write tests/data/seeded_worlds.npz: the seeded worlds as the per-pose generator drew them.

    python tests/data/make_seeded_worlds.py            # from the repository's root

The reference is drawn by lmlib as of commit c028c75, before the vectorised generator
existed (an independent route: tests/test_worlds.py compares today's generator with it),
extracted with ``git archive`` into a temporary folder and imported from there. The arrays
hold floats of one machine; the test compares them with a tolerance, never bit for bit.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().with_name("seeded_worlds.npz")
REFERENCE_COMMIT = "c028c75"

#: name -> make_world keyword arguments (None: simulate_lesson_world(4)); read by the test too
CASES = {
    "lesson": None,
    "lawnmower150": dict(n_landmarks=150, density=0.05, path="lawnmower", seed=100),
    "arc150": dict(n_landmarks=150, density=0.05, path="arc", seed=101, clutter_rate=0.5,
                   detection_prob=0.8),
    "walk120": dict(n_landmarks=120, density=0.03, path="random_walk", seed=2, clutter_rate=1.0),
    "lawnmower1000": dict(n_landmarks=1000, density=0.05, path="lawnmower", seed=0),
}


def flatten(world) -> dict:
    """The world's arrays, measurements and ids concatenated, with the count per pose."""
    import numpy as np

    return {"poses": world.poses, "landmarks": world.landmarks,
            "measurements": np.concatenate(world.measurements).reshape(-1, 2),
            "ids": np.concatenate(world.ids).astype(np.int64),
            "counts": np.array([len(i) for i in world.ids], dtype=np.int64)}


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "archive", REFERENCE_COMMIT, "lmlib"], cwd=ROOT,
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        sys.path.insert(0, tmp)
        import numpy as np

        import lmlib

        assert Path(lmlib.__file__).is_relative_to(tmp), lmlib.__file__
        arrays = {}
        for name, kwargs in CASES.items():
            world = lmlib.simulate_lesson_world(4) if kwargs is None else lmlib.make_world(**kwargs)
            arrays.update({f"{name}/{k}": v for k, v in flatten(world).items()})
        np.savez_compressed(OUT, **arrays)
    print(f"wrote {OUT.relative_to(ROOT)} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
