"""The other-language labs (lmlib/labs/) give lmlib's map, to 1e-9, on shared scenario files.

Each lab is built once per session (g++ with Eigen, javac) and run on the lesson's
world and on seeded random worlds; its map must have the same landmarks, counts
and associations as lmlib.map_landmarks, with every mean and covariance entry
within 1e-9.  A lab whose toolchain is missing is skipped, with the reason.

The appendix shows the table recorded in lmlib/data/labs_parity.json by
``python -m lmlib.labs --record``; the same fresh runs check that this record is
current (same programs, scenarios, counts and structure, differences within 1e-9).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from lmlib import labs as parity
from lmlib.scenario import compare_maps, map_from_csv, map_to_csv, run_scenario, write_scenario

LABS = {lab.key: lab for lab in parity.LABS}
WORLDS = parity.parity_worlds()
TOL = 1e-9
# The lesson's own lab, run as written, printed these counts for its 7 landmarks.
LESSON_COUNTS = [43, 16, 36, 1, 6, 3, 1]
CASES = [(key, n) for key in LABS for n in range(len(WORLDS))]
APPENDIX = Path(__file__).resolve().parents[1] / "book" / "appendix_labs.ipynb"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    work = tmp_path_factory.mktemp("labs")
    for n, (_, sc) in enumerate(WORLDS):
        write_scenario(sc, work / f"scenario{n}.csv")
    return work


@pytest.fixture(scope="module")
def runs(workdir):
    """Build each available lab once and run it on every world, as the recorded table was made.

    Maps ``(key, variant, n)`` to the :class:`lmlib.labs.LabRun`, in the table's order.
    """
    return {(run.lab.key, run.variant, run.n): run for run in parity.run_labs(workdir)}


@pytest.fixture(scope="module")
def built(runs):
    """Map a key to the Lab (built in ``workdir`` by ``runs``) or to the reason it is missing."""
    return {key: lab.missing() or lab for key, lab in LABS.items()}


def _lab(built, key):
    lab = built[key]
    if isinstance(lab, str):
        pytest.skip(f"{LABS[key].title} lab not run: {lab}")
    return lab


@pytest.mark.toolchain
@pytest.mark.timeout(300)
@pytest.mark.parametrize("key, n", CASES, ids=[f"{k}-world{n}" for k, n in CASES])
def test_lab_map_equals_lmlib(built, runs, key, n):
    _lab(built, key)
    label, sc = WORLDS[n]
    got = runs[key, "", n].got
    ref = run_scenario(sc)
    assert got.n_landmarks == ref.n_landmarks, label
    np.testing.assert_array_equal(got.counts, ref.counts)
    assert len(got.associations) == len(sc.poses)
    for k, (a, b) in enumerate(zip(got.associations, ref.associations)):
        np.testing.assert_array_equal(a, b, err_msg=f"{label}: scan {k}")
    np.testing.assert_allclose(got.means, ref.means, rtol=0, atol=TOL)
    np.testing.assert_allclose(got.covs, ref.covs, rtol=0, atol=TOL)
    assert compare_maps(ref, got).agrees(TOL)
    if n == 0:  # the lesson's world: the counts its own lab printed
        assert got.counts.tolist() == LESSON_COUNTS


@pytest.mark.toolchain
@pytest.mark.parametrize("key", sorted(LABS))
def test_lab_rejects_a_malformed_scenario(built, workdir, key):
    lab = _lab(built, key)
    bad = workdir / f"bad_{key}.csv"
    text = (workdir / "scenario0.csv").read_text().replace("pose,3,", "pose,7,", 1)
    bad.write_text(text)
    proc = subprocess.run(lab.command(workdir, bad, workdir / f"bad_map_{key}.csv"),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "line" in proc.stderr and "order" in proc.stderr, proc.stderr


@pytest.mark.toolchain
def test_cpp_plain_form_is_round_off_away_from_joseph(built, runs):
    """The lesson's (I - K H) Sigma update gives the same map to round-off, and no more."""
    _lab(built, "cpp")
    for n, (label, sc) in enumerate(WORLDS):
        plain = runs["cpp", "--plain", n].got
        d = compare_maps(run_scenario(sc), plain)
        assert d.agrees(TOL), label
        # the plain form does not symmetrise: its covariances carry round-off asymmetry
        asym = np.abs(plain.covs - np.swapaxes(plain.covs, 1, 2)).max()
        assert asym < 1e-15


def test_the_comparison_detects_a_difference_above_the_tolerance():
    """compare_maps, which the table uses, is not blind: 2e-9 on one entry fails it."""
    _, sc = WORLDS[0]
    ref = run_scenario(sc)
    text = map_to_csv(ref)
    first = text.splitlines()[2].split(",")
    first[2] = repr(float(first[2]) + 2e-9)
    moved = map_from_csv(text.replace(text.splitlines()[2], ",".join(first)))
    assert not compare_maps(ref, moved).agrees(TOL)
    assert compare_maps(ref, moved).max_mean_diff == pytest.approx(2e-9, rel=1e-6)


@pytest.mark.parametrize("n", range(len(WORLDS)), ids=[label for label, _ in WORLDS])
def test_no_decision_in_the_scenarios_is_within_round_off_of_flipping(n):
    """Identical associations are a fair demand only if no d^2 sits within round-off
    of the gate and no two candidates tie; check that the scenarios have neither."""
    to_gate, to_tie = parity.decision_margins(WORLDS[n][1])
    assert len(to_gate) == WORLDS[n][1].n_measurements - 1  # every measurement but the first
    assert to_gate.min() > 1e-6 and to_tie.min() > 1e-6


# The appendix shows each source whole through {literalinclude}; its code box at 1280 px
# holds 77 characters, and a longer line overflows it (issue 27).
SOURCE_WIDTH = 77


def _overlong_lines(text, width=SOURCE_WIDTH):
    """The (line number, length) of every line of ``text`` longer than ``width`` characters."""
    return [(n, len(line)) for n, line in enumerate(text.splitlines(), 1) if len(line) > width]


def test_every_lab_source_line_fits_the_books_code_box():
    """Every file the appendix includes, and it includes each lab's source."""
    cells = json.loads(APPENDIX.read_text(encoding="utf-8"))["cells"]
    text = "".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
    shown = re.findall(r"^```\{literalinclude\} (\S+)$", text, flags=re.MULTILINE)
    paths = sorted((APPENDIX.parent / p).resolve() for p in shown)
    assert paths == sorted(lab.source.resolve() for lab in parity.LABS)
    for path in paths:
        assert _overlong_lines(path.read_text(encoding="utf-8")) == [], path.name


def test_the_width_check_sees_one_character_too_many():
    assert _overlong_lines("x" * SOURCE_WIDTH + "\n" + "y" * 10) == []
    assert _overlong_lines("ok\n" + "x" * (SOURCE_WIDTH + 1) + "\n") == [(2, SOURCE_WIDTH + 1)]


# --- the recorded table the appendix shows ----------------------------------------------------

@pytest.mark.toolchain
@pytest.mark.timeout(300)
def test_the_committed_record_is_current(runs):
    """lmlib/data/labs_parity.json is what the programs give today; if this fails, run
    ``python -m lmlib.labs --record`` and re-execute book/appendix_labs.ipynb."""
    missing = {run.lab.title: run.note for run in runs.values() if run.note}
    if missing:
        pytest.skip(f"the record cannot be checked without every lab: {missing}")
    rows = [run.row() for run in runs.values()]
    assert parity.record_problems(parity.load_record(), rows) == []


def _expected_keys():
    titles = []
    for lab in parity.LABS:
        titles.append(lab.title)
        if lab.key == "cpp":
            titles.append(f"{lab.title} --plain")
    return [(title, label) for title in titles for label, _ in WORLDS]


def test_the_record_holds_what_the_appendix_shows():
    """The record's fields, and the table's rows for every program and scenario, without a toolchain."""
    record = parity.load_record()
    assert set(record) == {"format", "version", "command", "date", "toolchains", "lmlib", "numpy",
                           "tolerance", "rows"}
    assert record["format"] == parity.RECORD_FORMAT and record["version"] == 1
    assert record["command"] == parity.RECORD_COMMAND == "python -m lmlib.labs --record"
    datetime.date.fromisoformat(record["date"])
    assert set(record["toolchains"]) == {"g++", "java", "octave"}
    assert record["toolchains"]["g++"].startswith("g++")
    assert "version" in record["toolchains"]["java"]
    assert record["toolchains"]["octave"].startswith("GNU Octave")
    assert record["tolerance"] == TOL
    assert all(set(row) == set(parity.RECORD_ROW_FIELDS) for row in record["rows"])
    rows = parity.recorded_rows(record)
    assert [(r.lab, r.scenario) for r in rows] == _expected_keys()
    scenarios = dict(WORLDS)
    for r in rows:
        sc = scenarios[r.scenario]
        assert r.n_measurements == sc.n_measurements, r
        assert r.same_structure is True and r.n_landmarks == run_scenario(sc).n_landmarks, r
        assert isinstance(r.max_mean_diff, float) and 0 <= r.max_mean_diff <= TOL, r
        assert isinstance(r.max_cov_diff, float) and 0 <= r.max_cov_diff <= TOL, r
    assert parity.record_problems(record, rows) == []


def test_the_appendix_reads_only_fields_the_record_has():
    """The appendix's table cell reads the record, and every key and row field it names exists."""
    cells = [c for c in json.loads(APPENDIX.read_text(encoding="utf-8"))["cells"] if c["cell_type"] == "code"]
    (cell,) = [c for c in cells if "parity.load_record()" in "".join(c["source"])]
    source = "".join(cell["source"])
    assert "NBVAL_IGNORE_OUTPUT" not in source and "parity_table(" not in source
    record = parity.load_record()
    keys = set(re.findall(r"""record\[["'](\w+)["']\]""", source))
    assert keys >= {"date", "command", "toolchains"} and keys <= set(record), keys
    attrs = set(re.findall(r"\br\.(\w+)", source))
    assert attrs and attrs <= set(parity.RECORD_ROW_FIELDS), attrs


def _doctor(record, n, **changes):
    doctored = json.loads(json.dumps(record))
    doctored["rows"][n].update(changes)
    return doctored


STALE = {
    "fewer landmarks": lambda rec: _doctor(rec, 0, n_landmarks=rec["rows"][0]["n_landmarks"] - 1),
    "more measurements": lambda rec: _doctor(rec, 4, n_measurements=rec["rows"][4]["n_measurements"] + 3),
    "structure differs": lambda rec: _doctor(rec, 7, same_structure=False),
    "mean beyond tolerance": lambda rec: _doctor(rec, 2, max_mean_diff=2e-9),
    "covariance beyond tolerance": lambda rec: _doctor(rec, 11, max_cov_diff=2e-9),
    "scenario renamed": lambda rec: _doctor(rec, 1, scenario="lawnmower, 31 landmarks (seed 1)"),
    "program missing": lambda rec: {**rec, "rows": rec["rows"][:-1]},
    "other format": lambda rec: {**rec, "format": "lmlib-labs-parity-draft"},
}


@pytest.mark.parametrize("how", sorted(STALE))
def test_a_stale_record_fails_the_check(how):
    """record_problems, which test_the_committed_record_is_current relies on, is not blind:
    a doctored record fails against the committed one's rows standing in for fresh runs."""
    record = parity.load_record()
    fresh = parity.recorded_rows(record)
    assert parity.record_problems(record, fresh) == []
    assert parity.record_problems(STALE[how](record), fresh) != []


def test_a_fresh_run_beyond_the_tolerance_or_skipped_fails_the_check():
    record = parity.load_record()
    fresh = parity.recorded_rows(record)
    worse = [dataclasses.replace(fresh[0], max_cov_diff=2e-9)] + fresh[1:]
    assert parity.record_problems(record, worse) != []
    skipped = fresh[:-1] + [dataclasses.replace(fresh[-1], n_landmarks=None, same_structure=None,
                                                max_mean_diff=None, max_cov_diff=None, note="absent")]
    assert parity.record_problems(record, skipped) != []


def test_other_last_digits_do_not_make_the_record_stale():
    """Differences that moved within the tolerance (another compiler) keep the record current."""
    record = parity.load_record()
    fresh = [dataclasses.replace(r, max_mean_diff=3 * r.max_mean_diff + 1e-15, max_cov_diff=0.0)
             for r in parity.recorded_rows(record)]
    assert parity.record_problems(record, fresh) == []


def test_write_record_round_trips_and_refuses_anything_but_a_record(tmp_path):
    """``write_record`` writes exactly what it was given, and nothing else: the grader's route
    finder calls lmlib's functions on numbers, which once overwrote the record with ``7.0``."""
    record = parity.load_record()
    out = parity.write_record(record, tmp_path / "labs_parity.json")
    assert json.loads(out.read_text(encoding="utf-8")) == record
    for args in [(7.0, tmp_path / "x.json"), (0.95, 2), ({"rows": []}, tmp_path / "y.json"), (record, 2)]:
        with pytest.raises(TypeError):
            parity.write_record(*args)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labs_parity.json"]
