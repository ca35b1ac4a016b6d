"""A variant of the exercises per term, so that lmlib's code is not the answer.

An instructor's term file (``term.toml``; ``term.example.toml`` documents every key)
changes the conventions the graded functions follow, not the mathematics of the chapters:

* the sensor is mounted off the robot's centre, ``mount = (forward, left)`` in metres:
  a ``pose`` argument is the robot's pose and every measurement is taken from the sensor's
  pose ``pose (+) mount`` (:func:`sensor_pose`);
* the bearing convention: counter-clockwise (the lesson's) or clockwise positive, in
  radians or degrees, wrapped into ``[-half turn, half turn)``;
* the range unit: metres, centimetres or millimetres (a covariance ``R`` of a measurement
  is in the measurement's units);
* the gate's confidence: a fraction (0.95) or a percentage (95), wherever an exercise
  takes one (ex04's gate, ex08's merge, ex10's band);
* the term's length unit (``range_unit``) for ex08 (means ``k``, covariances ``k^2``,
  Problem 5's area, resolution and density), ex09's ``fit_circle`` (points, centre,
  radius) and ex10's residuals, sigmas and range bins;
* ex08's Problem 5 sizes: the default bytes per grid cell and per landmark
  (``cell_bytes``, ``landmark_bytes``; the lesson's 4 and 56);
* what the scale-free functions are asked (:data:`ASKED`), since no unit changes a d^2, a
  fusion, a radius, a robust sigma or a count of cells: information matrices instead of
  covariances (ex04's ``mahalanobis2``, ex08's fusion, d^2, merge and Problem 4, ex10's
  ``nees``), the circle's diameter (ex09's ``fit_circle``), variances (ex10's
  ``robust_sigma`` and ``calibrate``), a grid resolution in cells per unit length (ex08's
  Problem 5).

In ex01-ex07 (and ex10's ``residuals``) landmark positions, means, covariances and poses
stay in metres and radians; ex10's ``nees`` is unit-free and stays the lesson's.

How the grade follows the term: every built-in test keeps its inputs and its expected
values in the lesson's conventions (its independent routes, lmlib, its knife edges), and
:class:`TermStudent` converts between the two around the student's functions: the
test's arguments into the term's (``pose`` becomes the robot pose whose sensor sits at the
test's pose, ``z`` and ``R`` into the term's units), the student's results back (``H``
and ``S`` by the chain rule).  A test ``want == f(x)`` thus checks exactly
``student(x') == T_out(f(T_in(x')))`` with ``x' = T_in^-1(x)``: the term's answer, which
:data:`REFERENCES` computes from lmlib the same way (used in the feedback, and checked
against independent routes in ``tests/test_grading_variants.py``).

Covered (:data:`COVERED`): every exercise, ex01-ex10.  Under ``term.example.toml`` the
lesson's code scores 0 of 155 points; under a seed alone only ex01's ``wrap_angle`` in
radians and the round trip ``h(g(z)) = z`` survive.  A term that keeps the lesson's
questions (``uncertainty = "covariance"`` and so on) leaves it the scale-free tests.
Tolerances stay those of the tests, in the lesson's units.  One rule changes with a mount:
the sensor's position is computed, so "a landmark at the sensor" means closer than 1e-9 m
(the statement says so).  A notebook records the term it states (``metadata.lmgrade``);
graded with another, its feedback says so (:func:`notebook_term_note`), and the grade
uses the grader's term whatever the notebook says.

Which term is in force (:func:`active_term`): ``python -m lmgrade ... --term FILE`` (which
sets :data:`TERM_ENV` for the child processes), else the environment variable
:data:`TERM_ENV`, else the term a release ships in ``lmgrade/term.json``
(:data:`SHIPPED`), else none: the lesson's conventions, today's exercises exactly.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

#: The environment variable naming the term file in force ("none": the lesson's).
TERM_ENV = "LMGRADE_TERM"
#: Where a release (and the Gradescope bundle) ships the term its notebooks state.
SHIPPED = Path(__file__).with_name("term.json")
#: The notebook metadata key (``metadata.lmgrade.term``) holding the term's fingerprint.
METADATA_KEY = "lmgrade"

RANGE_UNITS = {"m": 1.0, "cm": 100.0, "mm": 1000.0}
BEARING_UNITS = ("radian", "degree")
DIRECTIONS = ("counterclockwise", "clockwise")
CONFIDENCE_UNITS = ("fraction", "percent")
#: What some functions are asked for (the first is the lesson's): no unit can change a
#: scale-free answer (d^2, a fusion, a radius, a robust sigma, a count of cells), so these
#: change the question itself.
UNCERTAINTIES = ("covariance", "information")
CIRCLE_SIZES = ("radius", "diameter")
SPREADS = ("sigma", "variance")
GRID_RESOLUTIONS = ("cell_size", "cells_per_unit")
KEYS = ("name", "seed", "mount_forward", "mount_left", "bearing_direction", "bearing_unit",
        "range_unit", "confidence_unit", "cell_bytes", "landmark_bytes", "uncertainty",
        "circle_size", "spread", "grid_resolution")
#: A seed's choices (each key drawn on its own): a forward offset is never 0, so a seeded
#: term changes every measurement; the confidence becomes a percentage (its only variant).
SEEDED = {
    "mount_forward": tuple(round(0.10 + 0.05 * k, 2) for k in range(7)),    # 0.10 ... 0.40 m
    "mount_left": tuple(round(-0.20 + 0.05 * k, 2) for k in range(9)),      # -0.20 ... 0.20 m
    "bearing_direction": DIRECTIONS,
    "bearing_unit": BEARING_UNITS,
    "range_unit": ("cm", "mm"),
    "confidence_unit": ("percent",),
    # ex08's Problem 5 sizes (the lesson's are 4 and 56 bytes): never the lesson's under a seed
    "cell_bytes": (1, 2, 8),
    "landmark_bytes": (24, 32, 40, 48, 64, 72),
    # what is asked: never the lesson's under a seed, or lmlib's code would answer it
    "uncertainty": UNCERTAINTIES[1:],
    "circle_size": CIRCLE_SIZES[1:],
    "spread": SPREADS[1:],
    "grid_resolution": GRID_RESOLUTIONS[1:],
}
#: The lesson's sizes of ex08's Problem 5: bytes per grid cell, bytes per landmark.
LESSON_BYTES = (4, 56)


class TermError(ValueError):
    """The term file is wrong; the message names the key and what was expected."""


class Term(NamedTuple):
    """The conventions of one term's exercises.

    Attributes
    ----------
    name : str
        A label for people (the statement and the feedback show it).
    mount : tuple of float
        ``(forward, left)``, metres: the sensor's position in the robot's frame.
    bearing_direction : str
        ``"counterclockwise"`` (the lesson's) or ``"clockwise"`` positive.
    bearing_unit : str
        ``"radian"`` (the lesson's) or ``"degree"``.
    range_unit : str
        ``"m"`` (the lesson's), ``"cm"`` or ``"mm"``.
    confidence_unit : str
        ``"fraction"`` (the lesson's, 0.95) or ``"percent"`` (95).
    cell_bytes, landmark_bytes : int
        ex08's Problem 5: the default bytes per grid cell and per landmark (the lesson's 4
        and 56).
    uncertainty : str
        ``"covariance"`` (the lesson's) or ``"information"``: ex04's ``mahalanobis2``, ex08's
        fusion, d^2, merge and Problem 4, and ex10's ``nees`` take (and return) information
        matrices ``W = Sigma^-1`` where the lesson's take covariances.
    circle_size : str
        ``"radius"`` (the lesson's) or ``"diameter"``: what ex09's ``fit_circle`` returns
        (and the last row and column of its covariance).
    spread : str
        ``"sigma"`` (the lesson's) or ``"variance"``: ex10's ``robust_sigma`` and
        ``calibrate`` (``sigma``, ``bin_sigma``) return variances, sigma squared.
    grid_resolution : str
        ``"cell_size"`` (the lesson's, a length) or ``"cells_per_unit"`` (cells per unit of
        length): ex08's Problem 5 ``resolution`` and ``break_even_resolution``'s answer.
    """

    name: str = "the lesson's conventions"
    mount: tuple = (0.0, 0.0)
    bearing_direction: str = "counterclockwise"
    bearing_unit: str = "radian"
    range_unit: str = "m"
    confidence_unit: str = "fraction"
    cell_bytes: int = LESSON_BYTES[0]
    landmark_bytes: int = LESSON_BYTES[1]
    uncertainty: str = UNCERTAINTIES[0]
    circle_size: str = CIRCLE_SIZES[0]
    spread: str = SPREADS[0]
    grid_resolution: str = GRID_RESOLUTIONS[0]

    @property
    def is_lesson(self) -> bool:
        """True when the term changes nothing (the name aside)."""
        return self._replace(name=LESSON.name) == LESSON

    def fingerprint(self) -> str:
        """The parameters as one line (the notebooks' metadata; names do not count).

        What is asked (``uncertainty`` ... ``grid_resolution``) appears only where it is not
        the lesson's, so a term written before those keys existed keeps its fingerprint."""
        asked = "".join(f"; {key}={getattr(self, key)}" for key in ASKED
                        if getattr(self, key) != getattr(LESSON, key))
        return (f"mount={self.mount[0]:g},{self.mount[1]:g}; bearing={self.bearing_direction},"
                f"{self.bearing_unit}; range={self.range_unit}; "
                f"confidence={self.confidence_unit}; "
                f"bytes={self.cell_bytes},{self.landmark_bytes}" + asked)

    def to_json(self) -> str:
        """The term with explicit parameters, as JSON: what a release and the Gradescope
        bundle ship (the standard library reads it on every Python the course runs on)."""
        table = {"name": self.name, "mount_forward": self.mount[0],
                 "mount_left": self.mount[1], "bearing_direction": self.bearing_direction,
                 "bearing_unit": self.bearing_unit, "range_unit": self.range_unit,
                 "confidence_unit": self.confidence_unit, "cell_bytes": self.cell_bytes,
                 "landmark_bytes": self.landmark_bytes,
                 **{key: getattr(self, key) for key in ASKED}}
        return json.dumps(table, indent=2) + "\n"


LESSON = Term()
#: The term's fields that change what a function is asked for, not its units.
ASKED = ("uncertainty", "circle_size", "spread", "grid_resolution")


# --- reading a term file --------------------------------------------------------------------

def _seeded_choice(seed: int, key: str):
    """The choice of ``key`` for ``seed``: sha256 of both, so every machine picks the same."""
    options = SEEDED[key]
    digest = hashlib.sha256(f"lmgrade-term:{seed}:{key}".encode()).digest()
    return options[int.from_bytes(digest[:8], "little") % len(options)]


def _choice(table: dict, key: str, options, seed):
    value = table.get(key)
    if value is None:
        return LESSON._asdict()[key] if seed is None else _seeded_choice(seed, key)
    if value not in options:
        raise TermError(f"term: {key} must be one of {', '.join(map(repr, options))}, "
                        f"got {value!r}")
    return value


def _offset(table: dict, key: str, seed) -> float:
    value = table.get(key)
    if value is None:
        return 0.0 if seed is None else float(_seeded_choice(seed, key))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            np.isfinite(value) and abs(value) <= 2.0):
        raise TermError(f"term: {key} must be a number of metres in [-2, 2], got {value!r}")
    return float(value)


def _bytes(table: dict, key: str, seed) -> int:
    value = table.get(key)
    if value is None:
        return LESSON._asdict()[key] if seed is None else int(_seeded_choice(seed, key))
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 4096:
        raise TermError(f"term: {key} must be an integer number of bytes in [1, 4096], "
                        f"got {value!r}")
    return value


def parse_term(table: dict) -> Term:
    """A term from the key/value pairs of a term file (see ``term.example.toml``).

    Parameters
    ----------
    table : dict
        ``seed`` (an int) picks every parameter not given; the others are as in
        :class:`Term` (``mount_forward``, ``mount_left`` in metres).

    Raises
    ------
    TermError
        For an unknown key or a value out of its set (the message names both).
    """
    if not isinstance(table, dict):
        raise TermError(f"term: expected a table of keys, got {type(table).__name__}")
    unknown = sorted(set(table) - set(KEYS))
    if unknown:
        raise TermError(f"term: unknown key(s) {', '.join(unknown)}; the keys are "
                        f"{', '.join(KEYS)}")
    seed = table.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise TermError(f"term: seed must be an integer, got {seed!r}")
    name = table.get("name", f"seed {seed}" if seed is not None else "this term")
    if not isinstance(name, str) or not name.strip() or len(name) > 80:
        raise TermError(f"term: name must be a short text, got {name!r}")
    return Term(name=name.strip(),
                mount=(_offset(table, "mount_forward", seed), _offset(table, "mount_left", seed)),
                bearing_direction=_choice(table, "bearing_direction", DIRECTIONS, seed),
                bearing_unit=_choice(table, "bearing_unit", BEARING_UNITS, seed),
                range_unit=_choice(table, "range_unit", tuple(RANGE_UNITS), seed),
                confidence_unit=_choice(table, "confidence_unit", CONFIDENCE_UNITS, seed),
                cell_bytes=_bytes(table, "cell_bytes", seed),
                landmark_bytes=_bytes(table, "landmark_bytes", seed),
                uncertainty=_choice(table, "uncertainty", UNCERTAINTIES, seed),
                circle_size=_choice(table, "circle_size", CIRCLE_SIZES, seed),
                spread=_choice(table, "spread", SPREADS, seed),
                grid_resolution=_choice(table, "grid_resolution", GRID_RESOLUTIONS, seed))


def read_term(path) -> Term:
    """The term of the term file at ``path``: TOML (the instructor's ``term.toml``) or, for a
    ``.json`` name, JSON (the shipped ``lmgrade/term.json``); a TermError says what is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TermError(f"term file {path}: cannot be read ({exc.strerror or exc})") from None
    if path.suffix == ".json":                  # what a release ships
        try:
            table = json.loads(text)
        except ValueError as exc:
            raise TermError(f"term file {path}: not valid JSON: {exc}") from None
    else:
        try:
            import tomllib  # Python 3.11+
        except ModuleNotFoundError:
            raise TermError(f"term file {path}: reading TOML needs Python 3.11 or later; on "
                            "3.10 write the same keys as JSON (term.json)") from None
        try:
            table = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise TermError(f"term file {path}: not valid TOML: {exc}") from None
    try:
        return parse_term(table)
    except TermError as exc:
        raise TermError(f"term file {path}: {str(exc).removeprefix('term: ')}") from None


def active_term() -> Term:
    """The term in force: :data:`TERM_ENV`'s file ("none" or empty: the lesson's), else the
    shipped :data:`SHIPPED`, else the lesson's conventions."""
    named = os.environ.get(TERM_ENV)
    if named is not None:
        return LESSON if named.strip() in ("", "none") else read_term(named)
    return read_term(SHIPPED) if SHIPPED.is_file() else LESSON


# --- the transformations (one home for each) ------------------------------------------------

def range_scale(term: Term) -> float:
    """Term units per metre of range."""
    return RANGE_UNITS[term.range_unit]


def bearing_scale(term: Term) -> float:
    """The term's bearing per radian counter-clockwise: -1 for clockwise, 180/pi for degrees."""
    sign = -1.0 if term.bearing_direction == "clockwise" else 1.0
    return sign * (180.0 / np.pi if term.bearing_unit == "degree" else 1.0)


def angle_scale(term: Term) -> float:
    """The term's angle unit per radian (no direction: ``wrap_angle`` has none)."""
    return 180.0 / np.pi if term.bearing_unit == "degree" else 1.0


def measurement_scale(term: Term) -> np.ndarray:
    """``D`` (2, 2): ``z_term = D z`` for a small change of a measurement (range, bearing)."""
    return np.diag([range_scale(term), bearing_scale(term)])


def wrap_term_angle(term: Term, a):
    """Angle(s) in the term's unit wrapped into ``[-half turn, half turn)``."""
    half = 180.0 if term.bearing_unit == "degree" else np.pi
    a = np.asarray(a, dtype=float)
    return a - 2.0 * half * np.floor((a + half) / (2.0 * half))


def sensor_pose(term: Term, pose) -> np.ndarray:
    """The sensor's pose ``pose (+) mount``: (3,) or (N, 3), metres and radians.

    ``x_s = x + cos(theta) a - sin(theta) b``, ``y_s = y + sin(theta) a + cos(theta) b``,
    ``theta_s = theta``, with ``mount = (a, b)`` (forward, left).
    """
    p = np.asarray(pose, dtype=float)
    a, b = term.mount
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    return np.stack([p[..., 0] + c * a - s * b, p[..., 1] + s * a + c * b, p[..., 2]], axis=-1)


def robot_pose(term: Term, sensor) -> np.ndarray:
    """The robot's pose whose sensor sits at ``sensor`` (the inverse of :func:`sensor_pose`)."""
    q = np.asarray(sensor, dtype=float)
    a, b = term.mount
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    return np.stack([q[..., 0] - c * a + s * b, q[..., 1] - s * a - c * b, q[..., 2]], axis=-1)


def mount_jacobian(term: Term, pose) -> np.ndarray:
    """``J`` (3, 3) = d sensor_pose / d pose at the robot pose ``pose`` (3,)."""
    a, b = term.mount
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([[1.0, 0.0, -s * a - c * b], [0.0, 1.0, c * a - s * b], [0.0, 0.0, 1.0]])


def to_term_measurement(term: Term, z, wrap: bool = True) -> np.ndarray:
    """A measurement (..., 2) in metres and radians counter-clockwise, in the term's units
    (the bearing wrapped into the term's half-open interval unless ``wrap=False``)."""
    z = np.asarray(z, dtype=float)
    b = z[..., 1] * bearing_scale(term)
    return np.stack([z[..., 0] * range_scale(term), wrap_term_angle(term, b) if wrap else b],
                    axis=-1)


def from_term_measurement(term: Term, z) -> np.ndarray:
    """A measurement (..., 2) in the term's units, in metres and radians counter-clockwise
    (not wrapped: clockwise ``[-pi, pi)`` becomes ``(-pi, pi]``)."""
    z = np.asarray(z, dtype=float)
    return np.stack([z[..., 0] / range_scale(term), z[..., 1] / bearing_scale(term)], axis=-1)


def to_term_covariance(term: Term, R) -> np.ndarray:
    """A measurement covariance (2, 2) in the term's units: ``D R D``."""
    D = measurement_scale(term)
    return D @ np.asarray(R, dtype=float) @ D


def from_term_covariance(term: Term, R) -> np.ndarray:
    """The inverse of :func:`to_term_covariance`: ``D^-1 R D^-1``."""
    Dinv = np.linalg.inv(measurement_scale(term))
    return Dinv @ np.asarray(R, dtype=float) @ Dinv


def robot_pose_covariance(term: Term, pose, sensor_cov) -> np.ndarray:
    """The robot pose's covariance (3, 3) whose sensor pose has ``sensor_cov``:
    ``J^-1 C J^-T`` with ``J`` = :func:`mount_jacobian` at the robot pose ``pose``."""
    Jinv = np.linalg.inv(mount_jacobian(term, pose))
    return Jinv @ np.asarray(sensor_cov, dtype=float) @ Jinv.T


def to_term_confidence(term: Term, p):
    """A confidence (a fraction) in the term's unit."""
    return float(p) * 100.0 if term.confidence_unit == "percent" else p


def from_term_confidence(term: Term, p):
    return float(p) / 100.0 if term.confidence_unit == "percent" else p


def _inverse_or_same(C):
    """``C^-1`` for a finite invertible square matrix (or stack), else ``C`` itself.

    Inversion keeps what a graded function must refuse: the inverse of an indefinite matrix
    is indefinite, and a singular or non-finite one (no inverse) goes on unchanged, not
    positive-definite in either form.  A symmetric ``C`` gets an exactly symmetric inverse
    (LU round-off would otherwise break a student's symmetry check); a non-symmetric one
    keeps its asymmetry."""
    C = np.asarray(C, dtype=float)
    if C.ndim < 2 or C.shape[-1] != C.shape[-2] or not np.all(np.isfinite(C)):
        return C
    try:
        with np.errstate(all="ignore"):
            W = np.linalg.inv(C)
    except np.linalg.LinAlgError:
        return C
    if not np.all(np.isfinite(W)):
        return C
    if np.array_equal(C, np.swapaxes(C, -1, -2)):
        W = 0.5 * (W + np.swapaxes(W, -1, -2))
    return W


def to_term_uncertainty(term: Term, C):
    """A covariance as the term asks for it: itself, or the information matrix ``C^-1``."""
    return _inverse_or_same(C) if term.uncertainty == "information" else C


def from_term_uncertainty(term: Term, W):
    """The term's uncertainty matrix back as a covariance (inversion is its own inverse)."""
    return _inverse_or_same(W) if term.uncertainty == "information" else W


def circle_size_scale(term: Term) -> float:
    """What ``fit_circle`` returns per unit of radius: 1, or 2 for the diameter."""
    return 2.0 if term.circle_size == "diameter" else 1.0


def from_term_spread(term: Term, v):
    """A spread as the term returns it (a sigma or a variance) back as a sigma, same unit: a
    negative variance becomes nan, which no test accepts."""
    if term.spread != "variance":
        return v
    with np.errstate(invalid="ignore"):
        return np.sqrt(v)


def to_term_resolution(term: Term, delta):
    """A grid's resolution as the term gives it: the cell's side (a length), or the cells
    per unit of length ``1 / delta``.  A side that is not positive (which must be refused)
    stays as it is: its reciprocal would be no more valid."""
    if term.grid_resolution != "cells_per_unit":
        return delta
    delta = np.asarray(delta, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(delta > 0, 1.0 / np.where(delta > 0, delta, 1.0), delta)[()]


def from_term_resolution(term: Term, q):
    """The term's resolution back as the cell's side (the reciprocal is its own inverse)."""
    return to_term_resolution(term, q)


# --- the term's answers, from lmlib (the feedback's "this term's answer") --------------------

def _wrap_output(term, z):
    return to_term_measurement(term, z)


def term_range_bearing(term: Term, pose, landmark) -> np.ndarray:
    """``z`` (..., 2) in the term's units: lmlib's measurement from the sensor's pose."""
    import lmlib

    return _wrap_output(term, lmlib.range_bearing(sensor_pose(term, pose), landmark))


def term_inverse_range_bearing(term: Term, pose, z) -> np.ndarray:
    import lmlib

    return lmlib.inverse_range_bearing(sensor_pose(term, pose), from_term_measurement(term, z))


def term_landmark_jacobian(term: Term, pose, landmark) -> np.ndarray:
    """``H_term = D H(sensor_pose(pose), m)`` (the chain rule; the mount does not depend on m)."""
    import lmlib

    return measurement_scale(term) @ lmlib.landmark_jacobian(sensor_pose(term, pose), landmark)


def term_inverse_jacobians(term: Term, pose, z) -> tuple:
    """``(G_x J, G_z D^-1)``: lmlib's Jacobians at the sensor's pose, by the chain rule."""
    import lmlib

    pose = np.asarray(pose, dtype=float)
    G = lmlib.inverse_jacobians(sensor_pose(term, pose), from_term_measurement(term, z))
    return (G[0] @ mount_jacobian(term, pose),
            G[1] @ np.linalg.inv(measurement_scale(term)))


def term_wrap_angle(term: Term, a):
    return wrap_term_angle(term, a)


def term_ekf_update(term: Term, mu, Sigma, pose, z, R) -> tuple:
    """``(mu_new, Sigma_new, y, S)`` with ``y = D y`` (wrapped) and ``S = D S D``."""
    import lmlib

    out = lmlib.ekf_update(mu, Sigma, sensor_pose(term, pose), from_term_measurement(term, z),
                           from_term_covariance(term, R))
    D = measurement_scale(term)
    return out[0], out[1], to_term_measurement(term, out[2]), D @ out[3] @ D


def term_init_landmark(term: Term, pose, z, R, pose_cov=None) -> tuple:
    """lmlib's new landmark from the sensor's pose, ``pose_cov`` carried by ``J C J^T``."""
    import lmlib

    pose = np.asarray(pose, dtype=float)
    J = mount_jacobian(term, pose)
    Q = None if pose_cov is None else J @ np.asarray(pose_cov, dtype=float) @ J.T
    return lmlib.init_landmark(sensor_pose(term, pose), from_term_measurement(term, z),
                               from_term_covariance(term, R), Q)


def term_chi2_gate(term: Term, confidence, dof=2) -> float:
    import lmlib

    return lmlib.chi2_gate(from_term_confidence(term, confidence), dof)


def term_associate(term: Term, pose, z, means, covs, R, gate):
    import lmlib

    return lmlib.associate(sensor_pose(term, pose), from_term_measurement(term, z), means, covs,
                           from_term_covariance(term, R), gate)


#: ``{function: f(term, *args)}``: the term's answer of each graded function lmlib has.
REFERENCES = {
    "wrap_angle": term_wrap_angle,
    "range_bearing": term_range_bearing,
    "inverse_range_bearing": term_inverse_range_bearing,
    "landmark_jacobian": term_landmark_jacobian,
    "inverse_jacobians": term_inverse_jacobians,
    "ekf_update": term_ekf_update,
    "init_landmark": term_init_landmark,
    "chi2_gate": term_chi2_gate,
    "associate": term_associate,
}


# --- the student's side: a test's arguments in, the student's results out ------------------

def _array(value, last=None):
    """``value`` as a float array (last axis of size ``last``), or None when it is not one:
    then the result goes to the test unconverted, and the test names what is wrong."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None
    if arr.dtype.kind != "f" or (last is not None and (arr.ndim == 0 or arr.shape[-1] != last)):
        return None
    return arr


def _tuple_of(value, n):
    return isinstance(value, (list, tuple)) and len(value) == n


def _convert(value, fn, last=None, shape=None):
    arr = _array(value, last)
    if arr is None or (shape is not None and arr.shape != shape):
        return value
    return fn(arr)


class Conversion(NamedTuple):
    """How one graded function's arguments go into the term and its result comes back."""

    params: tuple           # parameter names, in order
    args_in: object         # f(term, args: dict) -> dict (the term's arguments)
    result_out: object      # f(term, args: dict, result) -> the result in the lesson's terms


def _pose_in(term, args):
    out = dict(args)
    if "pose" in out:
        out["pose"] = _convert(out["pose"], lambda p: robot_pose(term, p), last=3)
    if "z" in out:
        out["z"] = _convert(out["z"], lambda z: to_term_measurement(term, z, wrap=False), last=2)
    if "R" in out:
        out["R"] = _convert(out["R"], lambda R: to_term_covariance(term, R), shape=(2, 2))
    robot = out.get("pose")
    if out.get("pose_cov") is not None and isinstance(robot, np.ndarray) and robot.shape == (3,):
        out["pose_cov"] = _convert(out["pose_cov"],
                                   lambda C: robot_pose_covariance(term, robot, C), shape=(3, 3))
    if "confidence" in out:
        c = out["confidence"]
        if isinstance(c, (int, float)) and not isinstance(c, bool):
            out["confidence"] = to_term_confidence(term, c)
    return out


def _mapper_in(term, args):
    """``map_landmarks``: every pose the robot's, every scan's measurements in the term's units."""
    out = _pose_in(term, {k: v for k, v in args.items() if k != "poses"})
    if "poses" in args:
        out["poses"] = _convert(args["poses"], lambda P: robot_pose(term, P), last=3)
    scans = args.get("measurements")
    if isinstance(scans, (list, tuple)):
        out["measurements"] = [_convert(z, lambda z: to_term_measurement(term, z, wrap=False),
                                        last=2) for z in scans]
    return {k: out[k] for k in args}


def _scan_in(term, args):
    """``segment_scan``: beam bearings and ranges in the term's units (``jump`` stays metres)."""
    out = dict(args)
    if "bearings" in out:
        out["bearings"] = _convert(out["bearings"], lambda b: b * bearing_scale(term))
    if "ranges" in out:
        out["ranges"] = _convert(out["ranges"], lambda r: r * range_scale(term))
    return out


def _same(term, args, result):
    return result


def _d2_in(term, args):
    """``mahalanobis2``: ``S`` (one matrix or a stack) as the term asks (maybe ``S^-1``)."""
    out = dict(args)
    if "S" in out:
        out["S"] = _convert(out["S"], lambda S: to_term_uncertainty(term, S))
    return out


def _nees_in(term, args):
    """``nees``: every covariance as the term asks (positions stay in metres: unit-free)."""
    out = dict(args)
    if "covs" in out:
        out["covs"] = _convert(out["covs"], lambda C: to_term_uncertainty(term, C))
    return out


def _measurement_out(term, args, result):
    return _convert(result, lambda z: from_term_measurement(term, z), last=2)


def _jacobian_out(term, args, result):
    Dinv = np.linalg.inv(measurement_scale(term))
    return _convert(result, lambda H: Dinv @ H, shape=(2, 2))


def _inverse_jacobians_out(term, args, result):
    if not _tuple_of(result, 2):
        return result
    pose = _array(args.get("pose"), 3)
    if pose is None or pose.shape != (3,):
        return result
    Jinv = np.linalg.inv(mount_jacobian(term, pose))
    D = measurement_scale(term)
    return (_convert(result[0], lambda G: G @ Jinv, shape=(2, 3)),
            _convert(result[1], lambda G: G @ D, shape=(2, 2)))


def _ekf_out(term, args, result):
    if not _tuple_of(result, 4):
        return result
    Dinv = np.linalg.inv(measurement_scale(term))
    return (result[0], result[1],
            _convert(result[2], lambda y: Dinv @ y, shape=(2,)),
            _convert(result[3], lambda S: Dinv @ S @ Dinv, shape=(2, 2)))


def _angle_in(term, args):
    return {"a": _convert(args["a"], lambda a: a * angle_scale(term))} if "a" in args else args


def _angle_out(term, args, result):
    return _convert(result, lambda a: a / angle_scale(term))


# --- ex08, ex09's fit_circle, ex10: lengths in the term's unit, confidences, sizes ----------

def _scale(k):
    return lambda v: v * k


def _confidence_in(term, args):
    out = dict(args)
    c = out.get("confidence")
    if isinstance(c, (int, float)) and not isinstance(c, bool):
        out["confidence"] = to_term_confidence(term, c)
    return out


def _gaussians_in(term, args):
    """Means in the term's length unit (``k`` per metre), covariances in its square."""
    k = range_scale(term)
    out = _confidence_in(term, args)
    for name in ("mu_a", "mu_b", "mu", "means", "truth", "z"):
        if name in out:
            out[name] = _convert(out[name], _scale(k))
    for name in ("Sigma_a", "Sigma_b", "Sigma", "covs", "R"):
        if name in out:
            out[name] = _convert(out[name], lambda C: to_term_uncertainty(term, k * k * C))
    return out


def _gaussian_out(term, args, result):
    """``(mean, covariance, ...)`` back in metres (the fields after the first two unit-free)."""
    if not isinstance(result, (list, tuple)) or len(result) < 2:
        return result
    k = range_scale(term)
    return (_convert(result[0], _scale(1.0 / k)),
            _convert(result[1], lambda W: from_term_uncertainty(term, W) / (k * k)),
            *result[2:])


def _memory_in(term, args):
    k = range_scale(term)
    out = dict(args)
    for name, power in (("area", 2), ("resolution", 1), ("density", -2)):
        if name in out:
            out[name] = _convert(out[name], _scale(k ** power))
    if "resolution" in out:
        out["resolution"] = _convert(out["resolution"], lambda d: to_term_resolution(term, d))
    return out


def _default_bytes(term, args):
    """The lesson's sizes over the term's, for each size the call left to its default: the
    test's expected values use the lesson's defaults, the student's function the term's."""
    return (LESSON_BYTES[0] / term.cell_bytes if "cell_bytes" not in args else 1.0,
            LESSON_BYTES[1] / term.landmark_bytes if "landmark_bytes" not in args else 1.0)


def _memory_out(term, args, result):
    if not _tuple_of(result, 2):
        return result
    cell, landmark = _default_bytes(term, args)
    return (_convert(result[0], _scale(cell)), _convert(result[1], _scale(landmark)))


def _break_even_out(term, args, result):
    cell, landmark = _default_bytes(term, args)
    # Delta = sqrt(b_cell / (b_lm rho)): in the term's unit, with the term's default sizes
    factor = np.sqrt(cell / landmark) / range_scale(term)
    return _convert(result, lambda q: from_term_resolution(term, q) * factor)


def _circle_in(term, args):
    k = range_scale(term)
    out = dict(args)
    for name in ("points", "sigma_r", "origin"):
        if out.get(name) is not None:
            out[name] = _convert(out[name], _scale(k))
    return out


def _circle_out(term, args, result):
    if not _tuple_of(result, 3):
        return result
    k, size = range_scale(term), circle_size_scale(term)
    # (c_x, c_y, size) = diag(1, 1, size per radius) (c_x, c_y, radius), in the term's unit
    J = np.diag([1.0 / k, 1.0 / k, 1.0 / (k * size)])
    return (_convert(result[0], _scale(1.0 / k)), _convert(result[1], _scale(1.0 / (k * size))),
            _convert(result[2], lambda C: J @ C @ J, shape=(3, 3)))


def _residuals_in(term, args):
    """``residuals``: robot poses, every scan's detections in the term's units (landmarks
    stay in metres, as in ex01-ex07)."""
    out = dict(args)
    if "poses" in out:
        out["poses"] = _convert(out["poses"], lambda P: robot_pose(term, P), last=3)
    scans = out.get("scans")
    if isinstance(scans, (list, tuple)):
        out["scans"] = [_convert(z, lambda z: to_term_measurement(term, z), last=2)
                        for z in scans]
    return out


def _residuals_out(term, args, result):
    if not _tuple_of(result, 2):
        return result
    return (_convert(result[0], lambda e: from_term_measurement(term, e), last=2),
            _convert(result[1], _scale(1.0 / range_scale(term))))


def _spread(term):
    """Term units per lesson unit of a standard deviation (range, bearing): positive."""
    return np.abs(np.diag(measurement_scale(term)))


def _sigma_in(term, args):
    k = range_scale(term)
    out = dict(args)
    if "e" in out:
        out["e"] = _convert(out["e"], lambda e: to_term_measurement(term, e, wrap=False), last=2)
    for name in ("r", "bin_edges"):
        if name in out:
            out[name] = _convert(out[name], _scale(k))
    return out


def _sigma_out(term, args, result):
    return _convert(result, lambda s: from_term_spread(term, s) / _spread(term), shape=(2,))


def _calibration_out(term, args, result):
    """The calibration's fields back: ``bias`` signed, sigmas positive, ranges in metres."""
    fields = result if isinstance(result, dict) else (
        result._asdict() if hasattr(result, "_asdict") else None)
    if fields is None:
        return result
    back = {"bias": lambda b: from_term_measurement(term, b),
            "sigma": lambda s: from_term_spread(term, s) / _spread(term),
            "bin_sigma": lambda s: from_term_spread(term, s) / _spread(term),
            "bin_ranges": _scale(1.0 / range_scale(term))}
    out = {key: (_convert(v, back[key], last=2 if key != "bin_ranges" else None)
                 if key in back else v) for key, v in fields.items()}
    return out if isinstance(result, dict) else type(result)(**out)


CONVERSIONS = {
    "wrap_angle": Conversion(("a",), _angle_in, _angle_out),
    "range_bearing": Conversion(("pose", "landmark"), _pose_in, _measurement_out),
    "inverse_range_bearing": Conversion(("pose", "z"), _pose_in, _same),
    "landmark_jacobian": Conversion(("pose", "landmark"), _pose_in, _jacobian_out),
    "inverse_jacobians": Conversion(("pose", "z"), _pose_in, _inverse_jacobians_out),
    "ekf_update": Conversion(("mu", "Sigma", "pose", "z", "R"), _pose_in, _ekf_out),
    "init_landmark": Conversion(("pose", "z", "R", "pose_cov"), _pose_in, _same),
    "mahalanobis2": Conversion(("y", "S"), _d2_in, _same),
    "chi2_gate": Conversion(("confidence", "dof"), _pose_in, _same),
    "gate_acceptance_rate": Conversion(("S", "confidence", "n_samples", "seed"), _pose_in,
                                       _same),
    "associate": Conversion(("pose", "z", "means", "covs", "R", "gate"), _pose_in, _same),
    "map_landmarks": Conversion(("poses", "measurements", "R", "gate", "sigma0"), _mapper_in,
                                _same),
    "segment_scan": Conversion(("bearings", "ranges", "jump", "min_points", "max_gap"),
                               _scan_in, _same),
    "fit_circle": Conversion(("points", "sigma_r", "origin"), _circle_in, _circle_out),
    # ex08
    "fuse_gaussians": Conversion(("mu_a", "Sigma_a", "mu_b", "Sigma_b"), _gaussians_in,
                                 _gaussian_out),
    "difference_d2": Conversion(("mu_a", "Sigma_a", "mu_b", "Sigma_b"), _gaussians_in, _same),
    "merge_duplicates": Conversion(("means", "covs", "counts", "confidence"), _gaussians_in,
                                   _gaussian_out),
    "linear_map_estimate": Conversion(("mu", "Sigma", "H", "z", "R"), _gaussians_in,
                                      _gaussian_out),
    "memory_bytes": Conversion(("area", "resolution", "density", "cell_bytes",
                                "landmark_bytes"), _memory_in, _memory_out),
    "break_even_resolution": Conversion(("density", "cell_bytes", "landmark_bytes"),
                                        _memory_in, _break_even_out),
    # ex10
    "residuals": Conversion(("poses", "scans", "landmarks", "ids"), _residuals_in,
                            _residuals_out),
    "robust_sigma": Conversion(("e",), _sigma_in, _sigma_out),
    "calibrate": Conversion(("e", "r", "bin_edges", "min_per_bin"), _sigma_in,
                            _calibration_out),
    # nees is unit-free (e^T Sigma^-1 e): only the uncertainty's form changes it
    "nees": Conversion(("means", "covs", "truth"), _nees_in, _same),
    "mean_band": Conversion(("n", "dof", "confidence"), _confidence_in, _same),
    "consistency_test": Conversion(("values", "dof", "confidence"), _confidence_in, _same),
}
#: The sympy exercise: ``derive_landmark_jacobian()`` in the robot's pose symbols.
SYMBOLIC = {"derive_landmark_jacobian": "landmark_jacobian"}

#: The exercises whose graded functions the term changes or converts: all of them.
COVERED = ("ex01", "ex02", "ex03", "ex04", "ex05", "ex06", "ex07", "ex08", "ex09", "ex10")


def _split(params, args, kwargs):
    named = dict(zip(params, args))
    named.update({k: v for k, v in kwargs.items() if k in params})
    return named


def _join(params, args, kwargs, named):
    new_args = tuple(named.get(p, a) for p, a in zip(params, args)) + tuple(args[len(params):])
    new_kwargs = {k: (named[k] if k in params else v) for k, v in kwargs.items()}
    return new_args, new_kwargs


def _short(text: str, limit: int = 600) -> str:
    """A long call (a mapper's whole run) cut to ``limit`` characters in the feedback."""
    return text if len(text) <= limit else text[:limit] + " ... (cut)"


class TermStudent:
    """The ``student`` a test receives under a term: the same interface, conversions around.

    Each call of a graded function in :data:`CONVERSIONS` goes to the student's function
    with the term's arguments, and its result comes back in the lesson's conventions, so
    the test's own expected values apply.  The last call is remembered for the feedback
    (:meth:`annotate`): the student sees the arguments their function really received.
    """

    def __init__(self, base, term: Term):
        self._base, self._term, self._last = base, term, None

    @property
    def crashed(self):
        return getattr(self._base, "crashed", False)

    def has(self, name):
        return self._base.has(name)

    def _through(self, name, args, kwargs, call):
        conv = CONVERSIONS.get(name)
        if conv is None:            # a function with no conversion: nothing to annotate
            self._last = None
            return call(args, kwargs)
        named = _split(conv.params, args, kwargs)
        term_named = conv.args_in(self._term, named)
        new_args, new_kwargs = _join(conv.params, args, kwargs, term_named)
        self._last = (name, term_named, None)
        result = call(new_args, new_kwargs)
        self._last = (name, term_named, result)
        return conv.result_out(self._term, term_named, result)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        function = getattr(self._base, name)
        return lambda *args, **kwargs: self._through(name, args, kwargs,
                                                     lambda a, kw: function(*a, **kw))

    def call(self, name, *args, attrs=None, **kwargs):
        return self._through(name, args, kwargs,
                             lambda a, kw: self._base.call(name, *a, attrs=attrs, **kw))

    def evaluate_symbolic(self, name, subs, *args, **kwargs):
        if name not in SYMBOLIC:
            return self._base.evaluate_symbolic(name, subs, *args, **kwargs)
        values = dict(subs)
        try:
            sensor = np.array([float(subs["x"]), float(subs["y"]), float(subs["theta"])])
        except (KeyError, TypeError, ValueError):
            return self._base.evaluate_symbolic(name, subs, *args, **kwargs)
        robot = robot_pose(self._term, sensor)
        values.update(x=float(robot[0]), y=float(robot[1]), theta=float(robot[2]))
        landmark = [values.get("m_x"), values.get("m_y")]
        self._last = (SYMBOLIC[name], {"pose": robot, "landmark": landmark}, None)
        result = self._base.evaluate_symbolic(name, values, *args, **kwargs)
        self._last = (SYMBOLIC[name], {"pose": robot, "landmark": landmark}, result)
        return _jacobian_out(self._term, {}, result)

    def annotate(self, message: str) -> str:
        """``message`` (a failure, in the lesson's conventions) with the term's view of the
        last call: the arguments the function received, what it returned, and the term's
        answer where lmlib has the function."""
        from .spec import INPUT_DIGITS, show

        if self._last is None:      # no call converted: the message is the lesson's as it is
            return message
        lines = [message, "  this term: the values above are in the lesson's conventions "
                          "(metres, radians counter-clockwise,",
                 "  pose = the sensor's pose); your function works in this term's: "
                 + self._term.fingerprint()]
        if self._last is not None:
            name, named, result = self._last
            self._last = None
            shown = ", ".join(f"{k}={show(v, INPUT_DIGITS)}" for k, v in named.items())
            lines.append(f"  your function's last call, in this term's units: "
                         f"{name}({_short(shown)})")
            if result is not None:
                lines.append(f"    it returned {_short(show(result))}")
            reference = REFERENCES.get(name)
            if reference is not None:
                try:
                    with np.errstate(all="ignore"):
                        want = reference(self._term, *named.values())
                    lines.append(f"    this term's answer: {show(want)}")
                except Exception:  # noqa: BLE001 - bad input: lmlib raises, nothing to show
                    pass
        return "\n".join(lines)


def for_run(exercise, student, term: Term | None = None):
    """``(student, annotate)`` for running ``exercise``'s tests under ``term`` (default: the
    active one): the student itself and the identity under the lesson's conventions."""
    term = active_term() if term is None else term
    if term.is_lesson or student is None or exercise.id not in COVERED:
        return student, (lambda message: message)
    wrapped = TermStudent(student, term)
    return wrapped, wrapped.annotate


# --- the statement a student reads ------------------------------------------------------------

def _direction_words(term):
    return ("positive clockwise (to the right)" if term.bearing_direction == "clockwise"
            else "positive counter-clockwise (to the left)")


def statement(term: Term, functions) -> str:
    """The "This term" markdown cell of an exercise whose graded functions are ``functions``."""
    functions = set(functions)
    unit = "degrees" if term.bearing_unit == "degree" else "radians"
    half = "180" if term.bearing_unit == "degree" else "\\pi"
    forward, left = term.mount
    measures = functions & {"range_bearing", "inverse_range_bearing", "landmark_jacobian",
                            "inverse_jacobians", "derive_landmark_jacobian", "ekf_update",
                            "init_landmark", "associate", "map_landmarks", "residuals"}
    lines = [f"**This term's conventions** ({term.name}). The functions you write follow "
             "these, not the lesson's: the chapters and the worked examples in this notebook "
             "use metres, radians counter-clockwise and a sensor at the robot's centre. "
             "Your check and the instructor's grader use this term's conventions.", ""]
    if measures:
        ahead = f"{abs(forward):g} m {'ahead of' if forward >= 0 else 'behind'}"
        side = f"{abs(left):g} m to the {'left' if left >= 0 else 'right'} of"
        lines += [
            f"- The sensor is mounted {ahead} and {side} the robot's centre. A `pose` "
            "argument $(x, y, \\theta)$ is the **robot's** pose (metres, radians "
            "counter-clockwise); every measurement is taken from the sensor's pose "
            f"$(x + a\\cos\\theta - b\\sin\\theta,\\; y + a\\sin\\theta + b\\cos\\theta,"
            f"\\; \\theta)$ with $(a, b) = ({forward:g}, {left:g})$ m.",
            f"- A measurement $z = (r, \\phi)$: the range $r$ in {term.range_unit}, the "
            f"bearing $\\phi$ in {unit}, {_direction_words(term)}, wrapped into "
            f"$[-{half}, {half})$.",
            f"- A measurement covariance `R` is in the units of $z$ ({term.range_unit} and "
            f"{unit}); landmark positions, means `mu` and covariances `Sigma` stay in metres.",
        ]
        if functions & {"landmark_jacobian", "inverse_jacobians", "derive_landmark_jacobian",
                        "ekf_update"}:
            lines.append("- Jacobians are derivatives of these quantities (the chain rule "
                         "through the mount and the units); the innovation `y` and its "
                         "covariance `S` are in the units of $z$.")
        lines.append("- A landmark (or a mean `mu`) closer than 1e-9 m to the sensor counts "
                     "as at the sensor (raise `ValueError`): the sensor's position is "
                     "computed, so round-off keeps an exact 0 out of reach.")
        if "map_landmarks" in functions:
            lines.append("- `poses` are the robot's poses, one per step; every scan of "
                         "`measurements` is in the units of $z$; `gate` (on $d^2$) and "
                         "`sigma0` (metres) keep their meaning.")
        if "init_landmark" in functions:
            lines.append("- `pose_cov` is the covariance of the robot's pose (metres, "
                         "radians).")
    length = term.range_unit
    if "residuals" in functions:
        lines.append(f"- `residuals` takes the robot's `poses` and the scans' detections in "
                     f"the units of $z$ (`landmarks` in metres) and returns `e` in the units "
                     f"of $z$ (the bearing residual wrapped) and `r` in {length}; "
                     f"`robust_sigma` and `calibrate` take and return residuals in those "
                     f"units, `bin_edges` and `bin_ranges` in {length}. `nees` takes its means "
                     "and truth in metres (a NEES has no unit).")
    if functions & {"fuse_gaussians", "difference_d2", "merge_duplicates",
                    "linear_map_estimate"}:
        inverse = (f" (given as information matrices, in {length}$^{{-2}}$: see below)"
                   if term.uncertainty == "information" else "")
        lines.append(f"- Positions and means are in {length}, their covariances in "
                     f"{length}$^2${inverse} (`z` and `R` of `linear_map_estimate` too); a "
                     "$d^2$ has no unit.")
    if "memory_bytes" in functions:
        per = "cells per " if term.grid_resolution == "cells_per_unit" else ""
        lines.append(f"- Problem 5: `area` in {length}$^2$, `resolution` in {per}{length}, "
                     f"`density` in landmarks per {length}$^2$; the default sizes are "
                     f"`cell_bytes={term.cell_bytes}` and `landmark_bytes="
                     f"{term.landmark_bytes}` bytes; `break_even_resolution` returns "
                     f"{per}{length}.")
    if "segment_scan" in functions:
        lines.append(f"- `segment_scan` takes the beams' bearings in {unit}, "
                     f"{_direction_words(term)}, and their ranges in {term.range_unit}; `jump` "
                     f"stays in metres. `fit_circle` takes `points`, `sigma_r` and `origin` in "
                     f"{length} and returns the centre and {term.circle_size} in {length}, "
                     f"their covariance in {length}$^2$.")
    lines += _asked_lines(term, functions)
    if "wrap_angle" in functions:
        lines.append(f"- `wrap_angle` takes and returns {unit}, wrapped into "
                     f"$[-{half}, {half})$.")
    if functions & {"chi2_gate", "gate_acceptance_rate", "merge_duplicates", "mean_band",
                    "consistency_test"}:
        how = ("a percentage (95 means 95 %)" if term.confidence_unit == "percent"
               else "a fraction (0.95)")
        lines.append(f"- A `confidence` argument is {how}.")
    return "\n".join(lines)


def _asked_lines(term: Term, functions) -> list:
    """The statement's lines for what the term asks differently (not its units)."""
    length, lines = term.range_unit, []
    if term.uncertainty == "information":
        if "mahalanobis2" in functions:
            lines.append("- `mahalanobis2(y, S)` takes the **information matrix** "
                         "$W = S^{-1}$ as its second argument, not $S$: $d^2 = y^\\top W y$. "
                         "It raises `ValueError` when $W$ is not symmetric positive-definite "
                         "(one $W$ or a stack of them, as for $S$).")
        if functions & {"fuse_gaussians", "difference_d2", "merge_duplicates",
                        "linear_map_estimate"}:
            lines.append("- Every Gaussian is given by its mean and its **information matrix** "
                         "$\\Sigma^{-1}$ (in "
                         f"{length}$^{{-2}}$), not its covariance: the arguments `Sigma_a`, "
                         "`Sigma_b`, `covs` and `Sigma`, `R` of `linear_map_estimate` "
                         "are information matrices, and so are the matrices these functions "
                         "return.")
        if "nees" in functions:
            lines.append("- `nees(means, covs, truth)` takes **information matrices** "
                         "$\\Sigma^{-1}$ as `covs`: NEES $= e^\\top \\Sigma^{-1} e$.")
    if term.grid_resolution == "cells_per_unit" and "memory_bytes" in functions:
        lines.append(f"- Problem 5's `resolution` is the number of cells per {length} (a "
                     f"cell's side is 1 / `resolution` {length}), and "
                     f"`break_even_resolution` returns cells per {length}.")
    if term.circle_size == "diameter" and "fit_circle" in functions:
        lines.append("- `fit_circle` returns `(centre, diameter, cov)`: the circle's "
                     "**diameter** $2a$ instead of its radius, and `cov` the covariance of "
                     "$(c_x, c_y, 2a)$.")
    if term.spread == "variance" and functions & {"robust_sigma", "calibrate"}:
        lines.append("- `robust_sigma` returns **variances**, the squares of the robust "
                     "sigmas (in the squared units of `e`); `calibrate`'s fields `sigma` and "
                     "`bin_sigma` hold variances too.")
    return lines


def notebook_metadata(term: Term) -> dict:
    return {"term": term.fingerprint(), "term_name": term.name}


def notebook_term_note(path, term: Term | None = None) -> str | None:
    """A note when the notebook at ``path`` states another term than the grader's, else None.

    The grade always uses the grader's term (a notebook cannot choose it); the note says
    why a solution of the notebook's statement fails."""
    term = active_term() if term is None else term
    try:
        meta = json.loads(Path(path).read_text(encoding="utf-8")).get("metadata", {})
        stated = (meta.get(METADATA_KEY) or {}).get("term")
    except (OSError, ValueError, AttributeError):
        return None
    graded = None if term.is_lesson else term.fingerprint()
    if stated == graded or (stated is None and graded is None):
        return None
    said = f"the conventions {stated}" if stated else "the lesson's conventions"
    used = f"this term's, {graded}" if graded else "the lesson's conventions"
    return (f"this notebook states {said}, but it is graded with {used}: the grade "
            "follows the grader's term (ask your instructor if the statement is not the "
            "one you were given)")


def notebook_notes(path) -> list:
    """``[note]`` when the notebook at ``path`` states another term than the one in force."""
    note = notebook_term_note(path)
    return [note] if note else []
