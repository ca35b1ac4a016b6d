"""The other-language labs (lmlib/labs/) give lmlib's map, to 1e-9, on shared scenario files.

Each lab is built once per session (g++ with Eigen, javac) and run on the lesson's
world and on seeded random worlds; its map must have the same landmarks, counts
and associations as lmlib.map_landmarks, with every mean and covariance entry
within 1e-9.  A lab whose toolchain is missing is skipped, with the reason.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from lmlib import labs as parity
from lmlib.scenario import compare_maps, map_from_csv, map_to_csv, run_scenario, write_scenario

LABS = {lab.key: lab for lab in parity.LABS}
WORLDS = parity.parity_worlds()
TOL = 1e-9
# The lesson's own lab, run as written, printed these counts for its 7 landmarks.
LESSON_COUNTS = [43, 16, 36, 1, 6, 3, 1]
# Octave is the slowest to start: it runs on the lesson's world and one random world only.
CASES = [(key, n) for key in ("cpp", "java") for n in range(len(WORLDS))] + [("octave", 0), ("octave", 1)]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    work = tmp_path_factory.mktemp("labs")
    for n, (_, sc) in enumerate(WORLDS):
        write_scenario(sc, work / f"scenario{n}.csv")
    return work


@pytest.fixture(scope="module")
def built(workdir):
    """Build each available lab once; map a key to the Lab or to the reason it is missing."""
    out = {}
    for key, lab in LABS.items():
        reason = lab.missing()
        if reason is None:
            lab.build(workdir)
            out[key] = lab
        else:
            out[key] = reason
    return out


def _lab(built, key):
    lab = built[key]
    if isinstance(lab, str):
        pytest.skip(f"{LABS[key].title} lab not run: {lab}")
    return lab


@pytest.mark.toolchain
@pytest.mark.timeout(300)
@pytest.mark.parametrize("key, n", CASES, ids=[f"{k}-world{n}" for k, n in CASES])
def test_lab_map_equals_lmlib(built, workdir, key, n):
    lab = _lab(built, key)
    label, sc = WORLDS[n]
    got = lab.run(workdir, workdir / f"scenario{n}.csv", workdir / f"map_{key}{n}.csv")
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
def test_cpp_plain_form_is_round_off_away_from_joseph(built, workdir):
    """The lesson's (I - K H) Sigma update gives the same map to round-off, and no more."""
    lab = _lab(built, "cpp")
    for n, (label, sc) in enumerate(WORLDS):
        plain = lab.run(workdir, workdir / f"scenario{n}.csv", workdir / f"plain{n}.csv", "--plain")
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
