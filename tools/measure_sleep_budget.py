"""What a submission whose every graded function only sleeps costs the grader.

Builds a 9-notebook submission from the exercise stubs, each asked function replaced
by ``time.sleep(1000)``, grades it with the default limits (sandbox ``auto``) and
prints the wall-clock time, the score and each exercise's distinct messages.  The
waiting it may cost is stated in ``lmgrade.sandbox.Limits`` (per test
``wall(timeout)``, per submission ``submission_wait``); the rest of the wall time is
the ordinary start-up of the sandbox and the workers.

    python tools/measure_sleep_budget.py
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import grading_submissions as gs  # noqa: E402

from lmgrade.exercises import EXERCISES, REGISTRY_ERRORS  # noqa: E402
from lmgrade.grade import grade_submission  # noqa: E402
from lmgrade.sandbox import Limits  # noqa: E402

SLEEPER = ("import time\ndef _sleep(*args, **kwargs):\n    time.sleep(1000)\n"
           "for _name in {names!r}:\n    globals()[_name] = _sleep\n")


def main() -> None:
    root = Path(tempfile.mkdtemp(prefix="sleep-budget-"))
    try:
        files = {ex.notebook: gs.appended(ROOT / "exercises" / ex.notebook,
                                          SLEEPER.format(names=list(ex.functions)))
                 for ex in EXERCISES.values()}
        folder = gs.folder(root, "sleeper", files)
        limits = Limits()
        started = time.monotonic()
        sub = grade_submission(folder, exercises=EXERCISES, registry_errors=REGISTRY_ERRORS)
        wall = time.monotonic() - started
        print(f"stated: at most {limits.wall(10):g} s of waiting per test (default 10 s of CPU), "
              f"{limits.submission_wait:g} s per submission")
        print(f"measured: {wall:.1f} s of wall-clock time for {len(EXERCISES)} notebooks, "
              f"score {sub.score:g}, sandbox {sub.sandbox}")
        for ex_id, r in sorted(sub.exercises.items()):
            messages = sorted({t.message.splitlines()[0][:100] for t in r.tests})
            print(f"  {ex_id}: {len(r.tests)} tests: " + " | ".join(messages))
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
