"""One suite on every machine: no result depends on the CPU's last bits, on any supported Python.

- the stored outputs of every chapter and solution hold no digit a CPU can change (the rule
  in tests/nbval_sanitize.cfg);
- the perturbation mode (``LMLIB_PERTURB=1``, tests/perturb/sitecustomize.py) really moves
  the last bits, and the seeded-world tests and two chapters' stored outputs pass under it,
  in a subprocess, on every run;
- grading does not depend on the CPU: the solutions keep full marks when every reference
  value the graders compare with is moved by 1e-12 relative;
- CI runs the Pythons that pyproject.toml promises.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest
import yaml
from conftest import perturb

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted([*ROOT.glob("book/*.ipynb"), *ROOT.glob("solutions/*.ipynb")])
GLUE_MIME = "application/papermill.record/text/plain"

#: A glued float carries at most this many significant digits: the prose shows three or four.
MAX_GLUED_DIGITS = 8
_FLOAT = re.compile(r"^-?(\d+)\.?(\d*)(?:e[-+]?\d+)?$")
#: A printed number of magnitude below 1e-12 is round-off, whose digits are the CPU's ...
_ROUNDOFF = re.compile(r"(?<![\w.])\d(?:\.\d+)?e-(?:1[3-9]|[2-9]\d|\d{3})\b")
#: ... and so are the 12th and later decimals of a printed full-precision float.
_LONG_DECIMAL = re.compile(r"(?<![\w.])-?\d+\.\d{12,}")
#: The first line of a cell that shows numbers read from a committed file (the same bits on
#: every machine, whatever their digits): rule 4 of tests/nbval_sanitize.cfg.
RECORDED = "# recorded output:"


def _sanitizers() -> list[tuple[re.Pattern, str]]:
    text = (ROOT / "tests" / "nbval_sanitize.cfg").read_text(encoding="utf-8")
    return [(re.compile(a), b) for a, b in re.findall(r"^regex: (.*)$\n^replace: (.*)$", text, re.M)]


def significant_digits(text: str) -> int:
    """Significant digits of a float's repr: ``0.0037`` -> 2, ``799.9999999999999`` -> 16."""
    m = _FLOAT.match(text)
    if m is None:
        raise ValueError(f"text: expected a float's repr, got {text!r}")
    digits = (m.group(1) + m.group(2)).lstrip("0")
    return len(digits.rstrip("0")) if m.group(2) else len(digits)


def cpu_digits(nb) -> list[str]:
    """Where the stored outputs of notebook ``nb`` hold digits a CPU decides (empty: none)."""
    found = []
    subs = _sanitizers()
    code = [c for c in nb.cells if c.cell_type == "code"]
    for n, cell in enumerate(code):
        if cell.source.startswith(RECORDED):
            continue
        for out in cell.get("outputs", []):
            texts = []
            if out.get("output_type") == "stream":
                texts.append(("stream", out.get("text", "")))
            for mime, value in out.get("data", {}).items():
                if mime.startswith("text/") and mime != "text/html" or mime == GLUE_MIME:
                    texts.append((mime, value if isinstance(value, str) else "".join(value)))
            for mime, text in texts:
                for pattern, replacement in subs:
                    text = pattern.sub(replacement, text)
                if mime == GLUE_MIME and _FLOAT.match(text) and significant_digits(text) > MAX_GLUED_DIGITS:
                    found.append(f"Cell {n}: glued float {text}")
                    continue
                found += [f"Cell {n}: printed round-off {m}" for m in _ROUNDOFF.findall(text)]
                found += [f"Cell {n}: printed full-precision float {m}" for m in _LONG_DECIMAL.findall(text)]
    return found


@pytest.mark.parametrize("text, digits", [("0.0037", 2), ("0.0036999999999999976", 17), ("800.0", 1),
                                          ("799.9999999999999", 16), ("2.275595019541157", 16),
                                          ("1e-12", 1), ("-6.6", 2), ("1000000.0", 1)])
def test_significant_digits(text, digits):
    assert significant_digits(text) == digits


def test_the_check_finds_what_another_cpu_changes():
    # The outputs issue 26 lists as failing on another CPU, as they were stored.
    nb = nbformat.v4.new_notebook()
    glued = nbformat.v4.new_output("display_data", data={GLUE_MIME: "2.275595019541157"})
    printed = nbformat.v4.new_output("stream", text="EKF vs linearised: cov 5.9e-17 m^2, mean 0.0047 m\n")
    csv = nbformat.v4.new_output("stream", text="pose,1,0.29997000099998666,0.0029998000039999644\n")
    full = nbformat.v4.new_output("stream", text="x = 0.29997000099998666\n")
    ok = nbformat.v4.new_output("stream", text="below 1e-12 m, 0.15 m, 3.0e-05\n")
    nb.cells = [nbformat.v4.new_code_cell(outputs=[o]) for o in (glued, printed, csv, full, ok)]
    nb.cells.append(nbformat.v4.new_code_cell(RECORDED + " a file's numbers", outputs=[printed]))
    assert cpu_digits(nb) == ["Cell 0: glued float 2.275595019541157",
                              "Cell 1: printed round-off 5.9e-17",
                              "Cell 3: printed full-precision float 0.29997000099998666"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_stored_outputs_hold_no_digit_a_cpu_decides(path):
    found = cpu_digits(nbformat.read(path, as_version=4))
    assert not found, (f"{path.name}: round or bound these (the rule: tests/nbval_sanitize.cfg): "
                       + "; ".join(found))


def _digest_script() -> str:
    return ("import hashlib, numpy as np, lmlib\n"
            "w = lmlib.simulate_lesson_world(4)\n"
            "x = np.linspace(0.1, 3.0, 1000)\n"
            "arrays = {'sin': np.sin(x), 'atan2': np.arctan2(x, 1.3), 'poses': w.poses,\n"
            "          'z': np.concatenate(w.measurements)}\n"
            "print(__import__('json').dumps({k: v.tolist() for k, v in arrays.items()}))\n")


def test_the_perturbation_mode_moves_the_last_bits_and_only_those():
    env = {k: v for k, v in os.environ.items() if k not in ("LMLIB_PERTURB", "PYTHONPATH")}
    runs = [json.loads(subprocess.run([sys.executable, "-c", _digest_script()], env=e, capture_output=True,
                                      text=True, check=True, timeout=120, cwd=ROOT).stdout)
            for e in (env, perturb.perturbed_environment(env))]
    plain, moved = ({k: np.array(v) for k, v in r.items()} for r in runs)
    for key in plain:
        assert not np.array_equal(plain[key], moved[key]), f"{key}: the perturbation changed nothing"
        np.testing.assert_allclose(moved[key], plain[key], rtol=1e-12, atol=1e-12, err_msg=key)


def test_worlds_and_chapters_pass_as_on_another_cpu():
    """The seeded-world tests and two chapters' stored outputs, with the results perturbed."""
    targets = ["tests/test_worlds.py", "book/03_bayesian_mapping.ipynb", "book/appendix_labs.ipynb"]
    proc = subprocess.run([sys.executable, "-m", "pytest", "-n0", "-p", "no:cacheprovider", *targets],
                          env=perturb.perturbed_environment(), capture_output=True, text=True, cwd=ROOT,
                          timeout=600)
    tail = proc.stdout[-3000:] + proc.stderr[-2000:]
    assert proc.returncode == 0, tail
    assert "perturbation mode" in proc.stdout, "the subprocess did not run perturbed:\n" + tail
    assert re.search(r"\b\d+ passed\b", proc.stdout) and " failed" not in proc.stdout, tail


# --- grading --------------------------------------------------------------------------------

def _perturbed_expect_close(real, exact_floats):
    """``expect_close`` with every non-integer reference moved by 1e-12 relative, signs alternating."""
    def expect_close(got, expected, **kwargs):
        want = np.asarray(expected, dtype=float)
        integral = bool(np.all(np.isfinite(want) & (want == np.round(want))))
        if kwargs.get("atol", 1e-8) == 0 and kwargs.get("rtol", 1e-6) == 0 and not integral:
            exact_floats.append(kwargs.get("what", "?"))
        if not integral:
            signs = np.where(np.arange(want.size).reshape(want.shape) % 2 == 0, 1.0, -1.0)
            want = np.where(np.isfinite(want), want * (1 + 1e-12 * signs), want)
        return real(got, want, **kwargs)
    return expect_close


def _exercise_ids():
    from lmgrade.exercises import EXERCISES

    return sorted(EXERCISES)


@pytest.mark.slow  # a whole grading run per exercise (about 5 s each); the full suite runs it
@pytest.mark.parametrize("ex_id", _exercise_ids())
def test_grading_is_unaffected_by_references_moved_by_1e_12(ex_id, monkeypatch):
    import importlib

    from lmgrade import spec
    from lmgrade.exercises import EXERCISES
    from lmgrade.grade import grade_notebook

    ex = EXERCISES[ex_id]
    exact_floats: list[str] = []
    fake = _perturbed_expect_close(spec.expect_close, exact_floats)
    monkeypatch.setattr(spec, "expect_close", fake)
    for name in ("lmgrade.exercises._checks", f"lmgrade.exercises.{Path(ex.notebook).stem}"):
        module = importlib.import_module(name)
        if hasattr(module, "expect_close"):
            monkeypatch.setattr(module, "expect_close", fake)
    # solutions are trusted code: no sandbox needed, and this test must run on macOS too
    result = grade_notebook(ex, ROOT / "solutions" / ex.notebook, sandbox="none")
    failed = {t.name: t.message for t in result.tests if not t.passed}
    assert not failed and not result.errors, (failed, result.errors)
    assert result.score == ex.max_score
    assert not exact_floats, f"{ex_id}: floats compared bit for bit: {exact_floats}"


def test_the_grading_perturbation_bites():
    # The same wrapper turns an exact comparison of a float into a failure.
    from lmgrade import spec

    exact: list[str] = []
    fake = _perturbed_expect_close(spec.expect_close, exact)
    fake(np.array([0.1, 0.2]), np.array([0.1, 0.2]), what="x")          # default tolerances
    with pytest.raises(spec.Failure):
        fake(np.array([0.1, 0.2]), np.array([0.1, 0.2]), what="y", atol=0, rtol=0)
    assert exact == ["y"]
    fake(np.array([3.0]), np.array([3.0]), what="count", atol=0, rtol=0)  # integers stay exact


# --- Pythons --------------------------------------------------------------------------------

def _pyproject() -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_ci_runs_the_pythons_that_pyproject_promises():
    wf = yaml.safe_load((ROOT / ".github" / "workflows" / "tests.yml").read_text(encoding="utf-8"))
    fast = wf["jobs"]["fast"]
    matrix = fast["strategy"]["matrix"]
    pythons = matrix["python"]
    assert pythons == ["3.10", "3.11", "3.12", "3.13"]
    assert set(matrix["os"]) == {"ubuntu-latest", "macos-14"}              # x86-64 Linux, arm64 macOS
    runs = [s.get("run", "") for s in fast["steps"]]
    assert 'pytest tests -m "not slow and not browser and not toolchain"' in runs
    assert wf["jobs"]["full"]["uses"] == "./.github/workflows/ci.yml"     # the whole suite, once
    ci = yaml.safe_load((ROOT / ".github" / "workflows" / "ci.yml").read_text(encoding="utf-8"))
    ci_python = [s["with"]["python-version"] for s in ci["jobs"]["test"]["steps"] if "with" in s
                 and "python-version" in s["with"]]
    assert ci_python and ci_python[0] in pythons
    project = _pyproject()
    oldest = pythons[0]
    assert project["project"]["requires-python"] == f">={oldest}"
    assert project["tool"]["ruff"]["target-version"] == "py" + oldest.replace(".", "")
    classifiers = {c.rsplit(" :: ", 1)[-1] for c in project["project"].get("classifiers", [])
                   if c.startswith("Programming Language :: Python :: 3.")}
    assert classifiers == set(pythons)
