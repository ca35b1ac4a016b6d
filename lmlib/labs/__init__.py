"""The mapper in C++, Java and MATLAB/Octave: build, run and compare with lmlib.

The three programs ship inside the package (``lmlib/labs/cpp``, ``java``, ``matlab``), so
they can be built wherever lmlib is installed, a notebook downloaded alone included::

    python -m lmlib.labs                  # build in a temporary folder, print the table
    python -m lmlib.labs --record         # the same, and write lmlib/data/labs_parity.json
    python -m lmlib.labs --sources DIR    # copy the three programs into DIR

Each lab is built (C++, Java) or located (Octave) once; a lab whose toolchain is
missing is reported with the reason instead of a number.

The appendix chapter does not build anything: it shows the table from the *record*
``lmlib/data/labs_parity.json`` (:func:`load_record`), written by ``--record`` with the
toolchain versions and the date.  ``tests/test_labs.py`` runs the programs afresh
(:func:`run_labs`) and checks with :func:`record_problems` that the record is current.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

import lmlib
import lmlib.data
import lmlib.streaming
from lmlib.association import innovations
from lmlib.maptypes import LandmarkMap
from lmlib.scenario import Scenario, compare_maps, read_map, run_scenario, scenario_from_world, write_scenario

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


#: The tolerance of "the same map": every mean and covariance entry within it.
TOL = 1e-9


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


@dataclass(frozen=True)
class LabRun:
    """One run of a lab on one scenario: the lab's map next to lmlib's (``ref``).

    ``variant`` is ``""`` or ``"--plain"`` (the C++ lab's lesson-form update); ``n`` indexes
    the worlds.  ``got`` is None, and ``note`` gives the reason, when the lab could not run.
    """

    lab: Lab
    variant: str
    n: int
    label: str
    scenario: Scenario
    ref: LandmarkMap
    got: LandmarkMap | None
    note: str = ""

    @property
    def title(self) -> str:
        return f"{self.lab.title} {self.variant}" if self.variant else self.lab.title

    def row(self) -> ParityRow:
        if self.got is None:
            return ParityRow(self.title, self.label, self.scenario.n_measurements, note=self.note)
        d = compare_maps(self.ref, self.got)
        return ParityRow(self.title, self.label, self.scenario.n_measurements, self.got.n_landmarks,
                         bool(d.same_structure), float(d.max_mean_diff), float(d.max_cov_diff))


def run_labs(workdir: Path | None = None, worlds=None, labs=LABS, extra_runs=True) -> list[LabRun]:
    """Build every available lab once and run it on every scenario (default :func:`parity_worlds`).

    With ``extra_runs`` the C++ lab is also run with ``--plain`` (the lesson's
    ``(I - K H) Sigma`` update) to measure how far that form is from Joseph's.  The
    scenario files, programs and maps go to ``workdir`` (a temporary folder if None);
    the maps are read back, so the runs outlive the folder.
    """
    worlds = parity_worlds() if worlds is None else worlds
    runs = []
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
            variants = [""]
            if extra_runs and lab.key == "cpp":
                variants.append("--plain")
            for variant in variants:
                extra = (variant,) if variant else ()
                for n, (label, sc, path, ref) in enumerate(files):
                    if reason is not None:
                        runs.append(LabRun(lab, variant, n, label, sc, ref, None, reason))
                        continue
                    got = lab.run(work, path, work / f"map_{lab.key}{n}{variant.strip('-')}.csv", *extra)
                    runs.append(LabRun(lab, variant, n, label, sc, ref, got))
    return runs


def parity_table(workdir: Path | None = None, worlds=None, labs=LABS, extra_runs=True) -> list[ParityRow]:
    """Run every available lab on every scenario and compare with :func:`lmlib.map_landmarks`.

    One :class:`ParityRow` per :func:`run_labs` run, in the same order.
    """
    return [run.row() for run in run_labs(workdir, worlds, labs, extra_runs)]


# --- the record the appendix shows ----------------------------------------------------------

#: The record's file name in ``lmlib/data`` and the command that writes it.
RECORD = "labs_parity.json"
RECORD_COMMAND = "python -m lmlib.labs --record"
RECORD_FORMAT = "lmlib-labs-parity"
#: The fields of a recorded row: a :class:`ParityRow` of a lab that ran (no ``note``).
RECORD_ROW_FIELDS = tuple(f.name for f in fields(ParityRow) if f.name != "note")
#: The toolchains named in the record, with the command whose first line is recorded.
VERSION_COMMANDS = {
    "g++": ["g++", "--version"],
    "java": ["java", "-version"],          # java prints its version on stderr
    "octave": ["octave-cli", "--version"],
}


def toolchain_versions() -> dict[str, str]:
    """The first line of each toolchain's version message (``g++``, ``java``, ``octave``)."""
    out = {}
    for name, cmd in VERSION_COMMANDS.items():
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        lines = (proc.stdout or proc.stderr).strip().splitlines()
        if proc.returncode != 0 or not lines:
            raise RuntimeError(f"{' '.join(cmd)} failed with status {proc.returncode}: {proc.stderr[-500:]}")
        out[name] = lines[0].strip()
    return out


def make_record(rows, toolchains: dict[str, str] | None = None, date: str | None = None) -> dict:
    """The record of a parity table in which every lab ran (a skipped row is refused)."""
    rows = list(rows)
    skipped = [f"{r.lab} on {r.scenario}: {r.note}" for r in rows if r.note]
    if skipped:
        raise RuntimeError("cannot record a table with skipped labs:\n" + "\n".join(skipped))
    bad = [f"{r.lab} on {r.scenario}" for r in rows
           if not (r.same_structure and max(r.max_mean_diff, r.max_cov_diff) <= TOL)]
    if bad:
        raise RuntimeError(f"cannot record labs whose maps differ from lmlib's beyond {TOL:g}: {bad}")
    return {
        "format": RECORD_FORMAT,
        "version": 1,
        "command": RECORD_COMMAND,
        "date": date or datetime.datetime.now(datetime.timezone.utc).date().isoformat(),
        "toolchains": toolchain_versions() if toolchains is None else dict(toolchains),
        "lmlib": lmlib.__version__,
        "numpy": np.__version__,
        "tolerance": TOL,
        "rows": [{k: v for k, v in asdict(r).items() if k in RECORD_ROW_FIELDS} for r in rows],
    }


def record_path() -> Path:
    """Where ``--record`` writes: ``labs_parity.json`` in the installed ``lmlib/data``."""
    return Path(lmlib.data.__file__).resolve().parent / RECORD


def write_record(record: dict, path) -> Path:
    """Write ``record`` (from :func:`make_record`) to ``path`` as JSON; return the path.

    Floats are written as ``repr``, which reads back as the same double.  Anything but a
    record is refused before the file is touched: the grader's route finder calls lmlib's
    functions on numbers (``lmgrade.view.probe_inputs``), and a stray call must not
    overwrite the committed record.
    """
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        raise TypeError(f"not a {RECORD_FORMAT} record: {type(record).__name__}")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or a path, got {type(path).__name__}")
    path = Path(path)
    path.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return path


def load_record() -> dict:
    """The committed record ``lmlib/data/labs_parity.json`` (no toolchain needed)."""
    return lmlib.data.load_json(RECORD)


def recorded_rows(record: dict) -> list[ParityRow]:
    """The record's rows as :class:`ParityRow`, in the order recorded."""
    return [ParityRow(**{k: row[k] for k in RECORD_ROW_FIELDS}) for row in record["rows"]]


def record_problems(record: dict, rows, tol: float = TOL) -> list[str]:
    """Where ``record`` is no longer what a fresh :func:`parity_table` (``rows``) shows.

    Current means: the same programs and scenarios in the same order, the same counts of
    measurements and landmarks, the same structure, and every difference, recorded or
    fresh, within ``tol``.  The differences themselves are not compared: their last
    digits depend on the compiler, JVM and Octave versions.  Returns an empty list when
    the record is current.
    """
    problems = []
    if record.get("format") != RECORD_FORMAT or record.get("version") != 1:
        problems.append(f"not a {RECORD_FORMAT} record, version 1")
    rows = list(rows)
    problems += [f"{r.lab} on {r.scenario} did not run: {r.note}" for r in rows if r.note]
    old = recorded_rows(record)
    keys_old = [(r.lab, r.scenario) for r in old]
    keys_new = [(r.lab, r.scenario) for r in rows]
    if keys_old != keys_new:
        problems.append(f"programs and scenarios differ: recorded {keys_old}, now {keys_new}")
        return problems
    for a, b in zip(old, rows):
        where = f"{a.lab} on {a.scenario}"
        for name in ("n_measurements", "n_landmarks", "same_structure"):
            if getattr(a, name) != getattr(b, name) and not b.note:
                problems.append(f"{where}: {name} recorded {getattr(a, name)!r}, now {getattr(b, name)!r}")
        for name in ("max_mean_diff", "max_cov_diff"):
            if not getattr(a, name) <= tol:
                problems.append(f"{where}: recorded {name} {getattr(a, name)!r} exceeds {tol:g}")
            if not b.note and not getattr(b, name) <= tol:
                problems.append(f"{where}: {name} is now {getattr(b, name)!r}, beyond {tol:g}")
    return problems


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
