r"""A loader for the UTIAS Multi-Robot Cooperative Localization and Mapping (MRCLAM) format.

The MRCLAM data (Leung, Halpern, Barfoot and Liu,
IJRR 2011) (nine data sets, five robots, poses from a
motion-capture system, barcoded landmarks detected by a monocular camera) is the
course's problem on a real sensor: with the ground-truth poses taken as known,
mapping its 15 surveyed landmarks is known-pose landmark mapping.  Its licence for
redistribution is unclear, so the course does not ship it: download a data set
from its publishers and point :func:`load_mrclam` at the unpacked folder.

The files read (whitespace-separated columns, ``#`` starts a comment):

``Barcodes.dat``
    ``subject barcode``: subjects 1-5 are the robots, the others landmarks.
``Landmark_Groundtruth.dat``
    ``subject x y [x_sd y_sd]``: surveyed landmark positions, metres.
``RobotN_Groundtruth.dat``
    ``time x y theta``: the robot's pose, seconds, metres, radians.
``RobotN_Measurement.dat``
    ``time barcode range bearing``: one detection per line, seconds, metres, radians.

Detections sharing a time stamp (within ``frame_tolerance``) are one camera frame,
i.e. one scan; the pose of a frame is the ground truth interpolated linearly at
its time (heading unwrapped first, so that an interpolation across
:math:`\pm\pi` takes the short way).  A detection of a robot's barcode is a
moving object: its id is -1, as clutter is in :class:`lmlib.World`.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._validation import ArgumentTypeError
from .angles import wrap_angle

#: Subjects 1 to 5 of the MRCLAM data are the robots.
ROBOT_SUBJECTS = (1, 2, 3, 4, 5)


class MrclamRun(NamedTuple):
    """One robot's run, as the mappers and :func:`lmlib.calibrate_noise` take it."""

    times: np.ndarray
    """Time of each frame (scan), seconds, shape (K,)."""
    poses: np.ndarray
    """Interpolated ground-truth pose of each frame, shape (K, 3)."""
    measurements: list
    """Per frame, shape (M_k, 2): ``(range, bearing)`` of each detection."""
    ids: list
    """Per frame, shape (M_k,): index into ``landmarks``, -1 for a robot or unknown barcode."""
    subjects: list
    """Per frame, shape (M_k,): the MRCLAM subject detected, -1 for an unknown barcode."""
    landmarks: np.ndarray
    """Surveyed landmark positions, shape (N, 2), metres."""
    landmark_subjects: np.ndarray
    """The subject number of each landmark, shape (N,)."""


def read_table(path, n_columns) -> np.ndarray:
    """The numbers of a whitespace-separated file with ``#`` comments, shape (rows, n_columns).

    Only the first ``n_columns`` columns are kept (rows may have more).

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    ValueError
        When a row has fewer than ``n_columns`` numbers, naming the file and line.
    """
    path = Path(path)
    rows = []
    with path.open() as f:
        for line_no, line in enumerate(f, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.split()
            try:
                values = [float(x) for x in parts[:n_columns]]
            except ValueError:
                raise ValueError(f"{path.name} line {line_no}: expected {n_columns} numbers, "
                                 f"got {line.strip()!r}") from None
            if len(values) < n_columns:
                raise ValueError(f"{path.name} line {line_no}: expected {n_columns} numbers, "
                                 f"got {len(values)}")
            rows.append(values)
    return np.array(rows, dtype=float).reshape(-1, n_columns)


def interpolate_poses(truth, times) -> np.ndarray:
    """Poses at ``times`` from ground-truth rows ``time x y theta`` (linear; heading unwrapped).

    Parameters
    ----------
    truth : ndarray, shape (T, 4)
        Rows sorted by time or not; at least two.
    times : ndarray, shape (K,)
        Inside the ground truth's time span.

    Returns
    -------
    ndarray, shape (K, 3)
        Heading wrapped into [-pi, pi).
    """
    order = np.argsort(truth[:, 0], kind="stable")
    t, x, y, th = truth[order].T
    th = np.unwrap(th)
    return np.column_stack([np.interp(times, t, x), np.interp(times, t, y),
                            wrap_angle(np.interp(times, t, th))])


def group_frames(times, tolerance) -> np.ndarray:
    """Frame number of each (time-sorted) detection: a new frame when the time jumps > tolerance."""
    if len(times) == 0:
        return np.zeros(0, np.int64)
    return np.concatenate([[0], np.cumsum(np.diff(times) > tolerance)]).astype(np.int64)


def load_mrclam(folder, robot=1, *, frame_tolerance=1e-3, camera_lag=0.0) -> MrclamRun:
    """Load one robot's detections, with its poses at each camera frame, from an MRCLAM folder.

    Parameters
    ----------
    folder : str or Path
        The unpacked data set (``Barcodes.dat``, ``Landmark_Groundtruth.dat``,
        ``RobotN_Groundtruth.dat``, ``RobotN_Measurement.dat``).
    robot : int in 1..5
        Which robot's camera.
    frame_tolerance : float >= 0
        Detections closer in time than this (seconds) are one frame.
    camera_lag : float
        Seconds by which the camera's stamps lag the frames (the pose is taken at
        ``time - camera_lag``); the data's is about 0.019 s.

    Returns
    -------
    MrclamRun
        Frames outside the ground truth's time span are dropped.

    Raises
    ------
    FileNotFoundError
        When a file is missing (the data set is downloaded separately).
    ValueError
        On a malformed file or argument.
    """
    if isinstance(robot, bool) or not isinstance(robot, (int, np.integer)):
        raise ArgumentTypeError(f"robot must be an integer 1..5, got {robot!r}")
    if robot not in ROBOT_SUBJECTS:
        raise ValueError(f"robot must be one of {ROBOT_SUBJECTS}, got {robot!r}")
    for name, v in (("frame_tolerance", frame_tolerance), ("camera_lag", camera_lag)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                or not np.isfinite(v):
            raise ArgumentTypeError(f"{name} must be a finite number, got {v!r}")
    if frame_tolerance < 0:
        raise ValueError(f"frame_tolerance must be >= 0 seconds, got {frame_tolerance!r}")
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder} is not a folder holding an MRCLAM data set (the data "
                                f"is not shipped with the course: download it separately)")
    barcodes = read_table(folder / "Barcodes.dat", 2).astype(np.int64)
    lm = read_table(folder / "Landmark_Groundtruth.dat", 3)
    truth = read_table(folder / f"Robot{robot}_Groundtruth.dat", 4)
    meas = read_table(folder / f"Robot{robot}_Measurement.dat", 4)
    if len(truth) < 2:
        raise ValueError(f"Robot{robot}_Groundtruth.dat must hold at least two poses")

    subject_of = {int(b): int(s) for s, b in barcodes}
    lm_subjects = lm[:, 0].astype(np.int64)
    index_of = {int(s): i for i, s in enumerate(lm_subjects)}

    meas = meas[np.argsort(meas[:, 0], kind="stable")]
    t_pose = meas[:, 0] - camera_lag
    inside = (t_pose >= truth[:, 0].min()) & (t_pose <= truth[:, 0].max())
    meas, t_pose = meas[inside], t_pose[inside]
    frame = group_frames(meas[:, 0], frame_tolerance)
    n_frames = int(frame[-1]) + 1 if len(frame) else 0
    first = np.searchsorted(frame, np.arange(n_frames))
    times = meas[first, 0] if n_frames else np.zeros(0)
    poses = interpolate_poses(truth, t_pose[first]) if n_frames else np.zeros((0, 3))

    subj = np.array([subject_of.get(int(b), -1) for b in meas[:, 1]], dtype=np.int64)
    ids = np.array([index_of.get(int(s), -1) for s in subj], dtype=np.int64)
    z = meas[:, 2:4].copy()
    z[:, 1] = wrap_angle(z[:, 1])
    cuts = first[1:] if n_frames else []
    return MrclamRun(times, poses, [a.reshape(-1, 2) for a in np.split(z, cuts)] if n_frames else [],
                     list(np.split(ids, cuts)) if n_frames else [],
                     list(np.split(subj, cuts)) if n_frames else [],
                     lm[:, 1:3].copy(), lm_subjects)
