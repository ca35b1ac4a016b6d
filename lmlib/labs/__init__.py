"""The mapper in C++, Java and MATLAB/Octave: build, run and compare with lmlib.

The three programs ship inside the package (``lmlib/labs/cpp``, ``java``, ``matlab``), so
the appendix chapter runs wherever lmlib is installed, a notebook downloaded alone
included::

    python -m lmlib.labs                  # build in a temporary folder, print the table
    python -m lmlib.labs --sources DIR    # copy the three programs into DIR

Each lab is built (C++, Java) or located (Octave) once; a lab whose toolchain is
missing is reported with the reason instead of a number.  ``tests/test_labs.py``
and the appendix chapter use the same functions.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import lmlib
import lmlib.streaming
from lmlib.association import innovations
from lmlib.scenario import compare_maps, read_map, run_scenario, scenario_from_world, write_scenario

# The sources are package data; a wheel installs them as plain files next to this module
# (the compilers need real paths, and lmlib is never imported from a zip).
HERE = Path(__file__).resolve().parent

#: Debian's libeigen3-dev puts the headers here; EIGEN3_INCLUDE_DIR overrides it.
EIGEN_INCLUDE = Path(os.environ.get("EIGEN3_INCLUDE_DIR", "/usr/include/eigen3"))


@dataclass(frozen=True)
class Lab:
    """One other-language program: where its source is, what it needs, how to run it."""

    key: str        # short name: cpp, java, octave
    title: str      # shown in tables
    source: Path

    def missing(self) -> str | None:
        """Why this lab cannot run here, or None when its toolchain is present."""
        needs = {"cpp": ["g++"], "java": ["javac", "java"], "octave": ["octave-cli"]}[self.key]
        absent = [tool for tool in needs if shutil.which(tool) is None]
        if absent:
            return f"{', '.join(absent)} not found on PATH"
        if self.key == "cpp" and not (EIGEN_INCLUDE / "Eigen" / "Dense").is_file():
            return f"Eigen headers not found in {EIGEN_INCLUDE} (Debian: libeigen3-dev)"
        return None

    def build(self, workdir: Path) -> None:
        """Compile into ``workdir`` (nothing to do for Octave)."""
        if self.key == "cpp":
            _check([
                "g++", "-std=c++17", "-O2", "-Wall", "-Wextra", f"-I{EIGEN_INCLUDE}",
                str(self.source), "-o", str(workdir / "landmark_mapper"),
            ])
        elif self.key == "java":
            _check(["javac", "-Xlint:all", "-Werror", "-d", str(workdir / "java"), str(self.source)])

    def command(self, workdir: Path, scenario: Path, out: Path, *extra: str) -> list[str]:
        """The command line that maps ``scenario`` into ``out``."""
        if self.key == "cpp":
            return [str(workdir / "landmark_mapper"), *extra, str(scenario), str(out)]
        if self.key == "java":
            return ["java", "-cp", str(workdir / "java"), "LandmarkMapper", str(scenario), str(out)]

        def quote(p):  # a single-quoted Octave string literal
            return "'" + str(p).replace("'", "''") + "'"
        call = f"addpath({quote(self.source.parent)}); landmark_mapper({quote(scenario)}, {quote(out)})"
        return ["octave-cli", "--no-gui", "--quiet", "--no-init-file", "--eval", call]

    def run(self, workdir: Path, scenario: Path, out: Path, *extra: str):
        """Run the lab on a scenario file and read back its map."""
        _check(self.command(workdir, scenario, out, *extra))
        return read_map(out)


LABS = (
    Lab("cpp", "C++17 + Eigen", HERE / "cpp" / "landmark_mapper.cpp"),
    Lab("java", "Java 17", HERE / "java" / "LandmarkMapper.java"),
    Lab("octave", "MATLAB / GNU Octave", HERE / "matlab" / "landmark_mapper.m"),
)


def _check(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed with status {proc.returncode}:\n{proc.stderr[-2000:]}")


def parity_worlds():
    """The scenarios the labs are checked on: the lesson's world and two seeded random ones.

    Returns a list of ``(label, Scenario)``.  The second random world has missed
    detections and clutter, so it exercises many new landmarks and dense association.
    """
    return [
        ("lesson world (seed 4)", scenario_from_world(lmlib.simulate_lesson_world(4))),
        ("lawnmower, 30 landmarks (seed 1)",
         scenario_from_world(lmlib.make_world(30, 0.01, "lawnmower", seed=1))),
        ("random walk, clutter (seed 2)",
         scenario_from_world(lmlib.make_world(40, 0.03, "random_walk", seed=2,
                                              clutter_rate=0.5, detection_prob=0.9))),
    ]


def decision_margins(scenario):
    """How close each of the mapper's decisions came to going the other way.

    Replays lmlib's map of ``scenario`` and, before each measurement, computes d^2
    against every landmark that exists at that moment.  Returns two arrays over
    the measurements that met a non-empty map: ``|d2_best - gate|`` (how far the
    gate decision was from flipping) and ``d2_second - d2_best`` (how far the
    choice of landmark was from a tie; ``inf`` with a single landmark).  Round-off
    can change a decision only where one of these is of the order of 1e-12.
    """
    ref = run_scenario(scenario)
    store = lmlib.streaming.StreamingLandmarkFilter
    filters, to_gate, to_tie = [], [], []
    for x, scan, chosen in zip(scenario.poses, scenario.measurements, ref.associations):
        for z, i in zip(scan, chosen):
            if filters:
                means = np.array([f.mean for f in filters])
                covs = np.array([f.covariance for f in filters])
                d2 = np.sort(innovations(x, z, means, covs, scenario.R)[2])
                to_gate.append(abs(d2[0] - scenario.gate))
                to_tie.append(d2[1] - d2[0] if len(d2) > 1 else np.inf)
            if i == len(filters):
                filters.append(store(scenario.R, sigma0=scenario.sigma0))
            filters[i].step(x, z)
    return np.array(to_gate), np.array(to_tie)


@dataclass(frozen=True)
class ParityRow:
    """One (lab, scenario) comparison against lmlib; ``note`` says why a lab did not run."""

    lab: str
    scenario: str
    n_measurements: int
    n_landmarks: int | None = None
    same_structure: bool | None = None
    max_mean_diff: float | None = None
    max_cov_diff: float | None = None
    note: str = ""


def parity_table(workdir: Path | None = None, worlds=None, labs=LABS, extra_runs=True):
    """Run every available lab on every scenario and compare with :func:`lmlib.map_landmarks`.

    With ``extra_runs`` the C++ lab is also run with ``--plain`` (the lesson's
    ``(I - K H) Sigma`` update) to measure how far that form is from Joseph's.
    """
    worlds = parity_worlds() if worlds is None else worlds
    rows = []
    with tempfile.TemporaryDirectory(prefix="labs-") as tmp:
        work = Path(workdir) if workdir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        files = []
        for n, (label, sc) in enumerate(worlds):
            path = work / f"scenario{n}.csv"
            write_scenario(sc, path)
            files.append((label, sc, path, run_scenario(sc)))
        for lab in labs:
            reason = lab.missing()
            if reason is None:
                lab.build(work)
            variants = [("", ())]
            if extra_runs and lab.key == "cpp":
                variants.append((" --plain", ("--plain",)))
            for suffix, extra in variants:
                for n, (label, sc, path, ref) in enumerate(files):
                    if reason is not None:
                        rows.append(ParityRow(lab.title + suffix, label, sc.n_measurements, note=reason))
                        continue
                    got = lab.run(work, path, work / f"map_{lab.key}{n}{suffix.strip()}.csv", *extra)
                    d = compare_maps(ref, got)
                    rows.append(ParityRow(lab.title + suffix, label, sc.n_measurements, got.n_landmarks,
                                          d.same_structure, d.max_mean_diff, d.max_cov_diff))
    return rows


def format_table(rows) -> str:
    """The rows as a fixed-width text table (differences in scientific notation)."""
    head = (f"{'program':<24} {'scenario':<34} {'meas.':>5} {'lmks':>5} {'same':>5} "
            f"{'max|dmu| m':>11} {'max|dSigma| m^2':>15}")
    out = [head, "-" * len(head)]
    for r in rows:
        if r.note:
            out.append(f"{r.lab:<24} {r.scenario:<34} {r.n_measurements:>5} skipped: {r.note}")
        else:
            same = "yes" if r.same_structure else "NO"
            out.append(f"{r.lab:<24} {r.scenario:<34} {r.n_measurements:>5} {r.n_landmarks:>5} "
                       f"{same:>5} {r.max_mean_diff:>11.1e} {r.max_cov_diff:>15.1e}")
    return "\n".join(out)


def copy_sources(dest) -> list[Path]:
    """Copy the three programs into the folder ``dest`` (created); return the new files."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    for lab in LABS:
        target = dest / lab.source.parent.name / lab.source.name
        target.parent.mkdir(exist_ok=True)
        shutil.copyfile(lab.source, target)
        out.append(target)
    return out
