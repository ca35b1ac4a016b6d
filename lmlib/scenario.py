r"""One plain-text format for a mapping run and for its map, shared by every language.

The labs in C++, Java and MATLAB/Octave (``lmlib/labs/``) read a *scenario*
written here and write back a *map*; lmlib reads that map and compares it with
its own.  Both files are CSV: one record per line, fields separated by commas,
and the **first field of every line is a tag** that says what the line holds.
Lines that are empty or start with ``#`` are ignored.  Indices are 0-based.
Floats are written so that they read back to the same double (Python's
``repr``, C's ``%.17g``), so the files add no round-off of their own.

Scenario file::

    format,lmlib-scenario,1
    R,R00,R01,R10,R11            measurement noise covariance (m^2, m rad, rad^2)
    gate,9.21                    threshold on d^2
    sigma0,1.5                   std of a new landmark's sigma0^2 I covariance, m
    pose,k,x,y,theta             one line per scan k = 0..K-1, in order (m, m, rad)
    z,k,r,bearing,true_id        one line per measurement, scans in order and each
                                 scan's measurements in the order they are processed
                                 (m, rad; true_id = -1 for clutter or unknown)

Map file::

    format,lmlib-map,1
    scans,K                      number of scans the map was built from
    landmark,i,mx,my,S00,S01,S10,S11,count     i = 0..N-1 in order (m, m^2)
    assoc,k,j,i                  measurement j of scan k went to landmark i, or
                                 i = -1: its landmark was pruned (lmlib.robust)

All four covariance entries are written, so that an asymmetric covariance (from
a program that does not symmetrise) shows up instead of being hidden.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass

import numpy as np

from ._validation import ArgumentTypeError, as_covariance, as_float_array, as_positive
from .mapper import LESSON_GATE, LESSON_SIGMA0, LandmarkMap, check_scans, map_landmarks

SCENARIO_FORMAT = ("lmlib-scenario", "1")
MAP_FORMAT = ("lmlib-map", "1")


@dataclass(frozen=True)
class Scenario:
    """Everything the lesson's mapper needs, plus the true identity of each measurement.

    Attributes
    ----------
    poses : ndarray, shape (K, 3)
        Known poses ``(x, y, theta)``, metres and radians.
    measurements : list of ndarray
        K arrays of shape (M_k, 2): ``(r, bearing)`` of each scan, metres and radians.
    ids : list of ndarray of int
        K arrays of shape (M_k,): the true landmark of each measurement, -1 for
        clutter or unknown.  The mapper never reads them; they let a reader
        score associations.
    R : ndarray, shape (2, 2)
        Measurement noise covariance.
    gate : float
        Threshold on d^2.
    sigma0 : float
        Standard deviation of a new landmark's covariance ``sigma0^2 I``, metres.
    """

    poses: np.ndarray
    measurements: list
    ids: list
    R: np.ndarray
    gate: float = LESSON_GATE
    sigma0: float = LESSON_SIGMA0

    def __post_init__(self):
        poses, scans = check_scans(self.poses, self.measurements)
        ids = _check_ids(self.ids, scans)
        # frozen: the validated, normalised arrays replace the raw inputs once, here.
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "measurements", scans)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "R", as_covariance(self.R, "R", 2))
        object.__setattr__(self, "gate", as_positive(self.gate, "gate"))
        object.__setattr__(self, "sigma0", as_positive(self.sigma0, "sigma0"))

    @property
    def n_measurements(self) -> int:
        """Total number of measurements over all scans."""
        return int(sum(len(z) for z in self.measurements))


def _check_ids(ids, scans):
    if ids is None:
        return [np.full(len(s), -1, dtype=np.int64) for s in scans]
    if not isinstance(ids, (list, tuple)):
        raise ArgumentTypeError(f"ids must be a list with one array per scan ({len(scans)} scans), "
                        f"got {type(ids).__name__}")
    if len(ids) != len(scans):
        raise ValueError(f"ids must be a list with one array per scan ({len(scans)} scans), "
                         f"got {len(ids)} arrays")
    out = []
    for k, (scan_ids, scan) in enumerate(zip(ids, scans)):
        arr = np.asarray(scan_ids)
        if arr.size == 0 and len(scan) == 0:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        if arr.shape != (len(scan),) or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < -1):
            raise ValueError(f"ids[{k}] must be {len(scan)} integers >= -1 (one per measurement), "
                             f"got {arr.tolist()!r}")
        out.append(arr.astype(np.int64))
    return out


def scenario_from_world(world, gate=LESSON_GATE, sigma0=LESSON_SIGMA0) -> Scenario:
    """The scenario of a simulated :class:`lmlib.World` with the mapper's settings.

    Parameters
    ----------
    world : lmlib.World
        For instance ``simulate_lesson_world(4)`` or ``make_world(...)``.
    gate, sigma0 : float > 0
        The mapper's gate on d^2 and initial standard deviation (metres).
    """
    for attr in ("poses", "measurements", "ids", "R"):
        if not hasattr(world, attr):
            raise ArgumentTypeError(f"world must be an lmlib.World (with .{attr}), "
                                    f"got {type(world).__name__}")
    return Scenario(world.poses, world.measurements, world.ids, world.R, gate, sigma0)


def run_scenario(scenario: Scenario, method: str | None = None) -> LandmarkMap:
    """lmlib's map of a scenario: :func:`lmlib.map_landmarks` with the scenario's settings.

    ``method`` is passed on to ``map_landmarks``; None keeps its default.
    """
    if not isinstance(scenario, Scenario):
        raise ArgumentTypeError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    options = {} if method is None else {"method": method}
    return map_landmarks(scenario.poses, scenario.measurements, scenario.R, scenario.gate,
                         scenario.sigma0, **options)


# ----------------------------------------------------------------------------- writing

def _f(x) -> str:
    """A float as the shortest text that reads back to the same double."""
    return repr(float(x))


def scenario_to_csv(scenario: Scenario) -> str:
    """The scenario file's text (see the module docstring for the format)."""
    if not isinstance(scenario, Scenario):
        raise ArgumentTypeError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    lines = [",".join(("format",) + SCENARIO_FORMAT),
             "R," + ",".join(_f(v) for v in scenario.R.ravel()),
             f"gate,{_f(scenario.gate)}",
             f"sigma0,{_f(scenario.sigma0)}"]
    lines += [f"pose,{k},{_f(x)},{_f(y)},{_f(th)}" for k, (x, y, th) in enumerate(scenario.poses)]
    for k, (scan, ids) in enumerate(zip(scenario.measurements, scenario.ids)):
        lines += [f"z,{k},{_f(r)},{_f(b)},{int(i)}" for (r, b), i in zip(scan, ids)]
    return "\n".join(lines) + "\n"


def map_to_csv(landmark_map: LandmarkMap) -> str:
    """The map file's text (see the module docstring for the format)."""
    if not isinstance(landmark_map, LandmarkMap):
        raise ArgumentTypeError(f"landmark_map must be a LandmarkMap, got {type(landmark_map).__name__}")
    m = landmark_map
    lines = [",".join(("format",) + MAP_FORMAT), f"scans,{len(m.associations)}"]
    for i, (mu, S, c) in enumerate(zip(m.means, m.covs, m.counts)):
        lines.append(f"landmark,{i},{_f(mu[0])},{_f(mu[1])},"
                     + ",".join(_f(v) for v in np.asarray(S).ravel()) + f",{int(c)}")
    for k, chosen in enumerate(m.associations):
        lines += [f"assoc,{k},{j},{int(i)}" for j, i in enumerate(chosen)]
    return "\n".join(lines) + "\n"


def write_scenario(scenario: Scenario, path) -> None:
    """Write a scenario file (UTF-8, ``\\n`` line ends)."""
    _write(path, scenario_to_csv(scenario))


def write_map(landmark_map: LandmarkMap, path) -> None:
    """Write a map file (UTF-8, ``\\n`` line ends)."""
    _write(path, map_to_csv(landmark_map))


def _write(path, text: str) -> None:
    if not isinstance(path, (str, os.PathLike)):
        raise ArgumentTypeError(f"path must be a file path (str or os.PathLike), got {type(path).__name__}")
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


# ----------------------------------------------------------------------------- reading

class _Records:
    """The tagged records of one file, with line numbers for error messages."""

    def __init__(self, text: str, what: str, fmt: tuple[str, str]):
        if not isinstance(text, str):
            raise ArgumentTypeError(f"{what} text must be a str, got {type(text).__name__}")
        self.what = what
        self.rows = []
        for n, line in enumerate(io.StringIO(text), start=1):
            line = line.strip()
            if line and not line.startswith("#"):
                self.rows.append((n, [f.strip() for f in line.split(",")]))
        if not self.rows or tuple(self.rows[0][1]) != ("format",) + fmt:
            got = ",".join(self.rows[0][1]) if self.rows else "an empty file"
            raise ValueError(f"{what} must start with the line 'format,{fmt[0]},{fmt[1]}', got {got!r}")
        self.rows = self.rows[1:]

    def fail(self, n: int, message: str):
        raise ValueError(f"{self.what} line {n}: {message}")

    def fields(self, n, row, count):
        if len(row) != count:
            self.fail(n, f"a {row[0]!r} record needs {count} fields, got {len(row)}: {','.join(row)!r}")
        return row[1:]

    def number(self, n, text):
        try:
            x = float(text)
        except ValueError:
            self.fail(n, f"expected a number, got {text!r}")
        if not math.isfinite(x):
            self.fail(n, f"expected a finite number, got {text!r}")
        return x

    def integer(self, n, text):
        try:
            return int(text)
        except ValueError:
            self.fail(n, f"expected an integer, got {text!r}")


def scenario_from_csv(text: str) -> Scenario:
    """Parse a scenario file's text; ValueError with the line number on any defect."""
    rec = _Records(text, "scenario", SCENARIO_FORMAT)
    settings, poses, zs = {}, [], []
    for n, row in rec.rows:
        tag = row[0]
        if tag == "R" or tag in ("gate", "sigma0"):
            if tag in settings:
                rec.fail(n, f"{tag!r} given twice")
            vals = rec.fields(n, row, 5 if tag == "R" else 2)
            settings[tag] = [rec.number(n, v) for v in vals]
        elif tag == "pose":
            k, *xyz = rec.fields(n, row, 5)
            if rec.integer(n, k) != len(poses):
                rec.fail(n, f"pose records must be numbered 0, 1, 2, ... in order; expected "
                            f"{len(poses)}, got {k}")
            poses.append([rec.number(n, v) for v in xyz])
        elif tag == "z":
            k, r, b, i = rec.fields(n, row, 5)
            zs.append((n, rec.integer(n, k), rec.number(n, r), rec.number(n, b), rec.integer(n, i)))
        else:
            rec.fail(n, f"unknown record {tag!r} (expected R, gate, sigma0, pose or z)")
    for tag in ("R", "gate", "sigma0"):
        if tag not in settings:
            raise ValueError(f"scenario has no {tag!r} record")
    K = len(poses)
    scans = [[] for _ in range(K)]
    ids = [[] for _ in range(K)]
    last_k = 0
    for n, k, r, b, i in zs:
        if not (0 <= k < K) or k < last_k:
            rec.fail(n, f"z records need a scan index in 0..{K - 1}, in non-decreasing order; "
                        f"got {k} after {last_k}")
        last_k = k
        scans[k].append((r, b))
        ids[k].append(i)
    return Scenario(np.array(poses).reshape(-1, 3),
                    [np.array(s, dtype=float).reshape(-1, 2) for s in scans],
                    [np.array(i, dtype=np.int64) for i in ids],
                    np.array(settings["R"]).reshape(2, 2), settings["gate"][0], settings["sigma0"][0])


def map_from_csv(text: str) -> LandmarkMap:
    """Parse a map file's text; ValueError with the line number on any defect.

    Covariances are read as written (not symmetrised, not checked for
    positive-definiteness), so that a comparison sees exactly what a program produced.
    """
    rec = _Records(text, "map", MAP_FORMAT)
    K, means, covs, counts, assoc = None, [], [], [], []
    for n, row in rec.rows:
        tag = row[0]
        if tag == "scans":
            if K is not None:
                rec.fail(n, "'scans' given twice")
            K = rec.integer(n, rec.fields(n, row, 2)[0])
            if K < 0:
                rec.fail(n, f"scans must be >= 0, got {K}")
        elif tag == "landmark":
            i, *vals = rec.fields(n, row, 9)
            if rec.integer(n, i) != len(means):
                rec.fail(n, f"landmark records must be numbered 0, 1, 2, ... in order; expected "
                            f"{len(means)}, got {i}")
            x = [rec.number(n, v) for v in vals[:6]]
            c = rec.integer(n, vals[6])
            if c < 1:
                rec.fail(n, f"a landmark's count must be >= 1, got {c}")
            means.append(x[:2])
            covs.append(np.reshape(x[2:], (2, 2)))
            counts.append(c)
        elif tag == "assoc":
            k, j, i = (rec.integer(n, v) for v in rec.fields(n, row, 4))
            assoc.append((n, k, j, i))
        else:
            rec.fail(n, f"unknown record {tag!r} (expected scans, landmark or assoc)")
    if K is None:
        raise ValueError("map has no 'scans' record")
    associations = [[] for _ in range(K)]
    for n, k, j, i in assoc:
        if not (0 <= k < K) or j != len(associations[k]):
            rec.fail(n, f"assoc records must run k in 0..{K - 1} and j = 0, 1, ... within each scan; "
                        f"got k={k}, j={j}")
        if not (-1 <= i < len(means)):
            rec.fail(n, f"assoc names landmark {i}, but the map has {len(means)} "
                        f"(-1 stands for a pruned landmark)")
        associations[k].append(i)
    return LandmarkMap(np.array(means, dtype=float).reshape(-1, 2),
                       np.array(covs, dtype=float).reshape(-1, 2, 2),
                       np.array(counts, dtype=np.int64),
                       [np.array(a, dtype=np.int64) for a in associations])


def read_scenario(path) -> Scenario:
    """Read a scenario file written by :func:`write_scenario` (or by hand)."""
    return scenario_from_csv(_read(path))


def read_map(path) -> LandmarkMap:
    """Read a map file written by :func:`write_map` or by one of the labs."""
    return map_from_csv(_read(path))


def _read(path) -> str:
    if not isinstance(path, (str, os.PathLike)):
        raise ArgumentTypeError(f"path must be a file path (str or os.PathLike), got {type(path).__name__}")
    with open(path, encoding="utf-8") as fh:
        return fh.read()


# ----------------------------------------------------------------------------- comparing

@dataclass(frozen=True)
class MapDifference:
    """How far two maps are apart.

    Attributes
    ----------
    same_structure : bool
        Same number of landmarks, same counts and the same association of every
        measurement.  When False the float differences below are ``inf``.
    max_mean_diff : float
        Largest ``|mu_a - mu_b|`` over all landmark coordinates, metres.
    max_cov_diff : float
        Largest ``|Sigma_a - Sigma_b|`` over all covariance entries, m^2.
    """

    same_structure: bool
    max_mean_diff: float
    max_cov_diff: float

    def agrees(self, tol: float = 1e-9) -> bool:
        """Same structure and every mean and covariance entry within ``tol``."""
        return self.same_structure and max(self.max_mean_diff, self.max_cov_diff) <= tol


def compare_maps(a: LandmarkMap, b: LandmarkMap) -> MapDifference:
    """Compare two maps entry by entry (see :class:`MapDifference`)."""
    for name, m in (("a", a), ("b", b)):
        if not isinstance(m, LandmarkMap):
            raise ArgumentTypeError(f"{name} must be a LandmarkMap, got {type(m).__name__}")
    same = (a.n_landmarks == b.n_landmarks and np.array_equal(a.counts, b.counts)
            and len(a.associations) == len(b.associations)
            and all(np.array_equal(x, y) for x, y in zip(a.associations, b.associations)))
    if not same:
        return MapDifference(False, math.inf, math.inf)
    if a.n_landmarks == 0:
        return MapDifference(True, 0.0, 0.0)
    dm = float(np.max(np.abs(as_float_array(a.means, "a.means") - b.means)))
    dS = float(np.max(np.abs(as_float_array(a.covs, "a.covs") - b.covs)))
    return MapDifference(True, dm, dS)
