"""Exercise 10: calibrating the sensor's noise against known landmarks, and a consistency test.

Independent routes: residuals of detections built as ``h(x, m) + n`` with a known noise
``n`` (the residual is ``n`` itself); the robust sigma and the bins from ``np.median``
written here; ``lmlib.calibration.calibrate_noise`` on simulated scans (the reference the
course ships, which the student's view does not hold); NEES through an explicit inverse;
the chi-square band in closed form for 2 dof at n = 1 (``-2 ln(1 - p)``) and from
``scipy.stats.chi2`` otherwise.

The data sets of the larger tests are rebuilt by the public generators below, so a
failure's inputs are one line of code a student can run::

    from lmgrade.exercises.ex10_calibration import outlier_residuals
    e = outlier_residuals(n=2001, seed=3)
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from lmlib import calibration

from ..spec import (
    BAD_INPUT,
    Exercise,
    Failure,
    _describe_inputs,
    as_result_array,
    expect_close,
    expect_raises,
    expect_true,
    seeded,
    show,
)
from ._checks import as_scalar, h_model, random_spd, unpack, wrap

EXERCISE = Exercise(
    id="ex10",
    notebook="ex10_calibration.ipynb",
    title="Calibration and a consistency test",
    functions=("residuals", "robust_sigma", "calibrate", "nees", "mean_band",
               "consistency_test"),
    forbidden=("lmlib.calibration",),
)

#: 1 / Phi^-1(3/4), as the notebook states it (scipy's exact 1.482602... is within the
#: tests' relative tolerance of 1e-5).
MAD_SCALE = 1.4826
SIGMA_RTOL = 1e-5

CAL_ATTRS = ("bias", "sigma", "bin_ranges", "bin_sigma", "bin_counts")
BAND_ATTRS = ("value", "low", "high", "inside")

RESIDUAL_HINT = ("for each detection with id >= 0: e = z - h(x, m_id), range z_r - |m - p| and "
                 "bearing wrap(z_phi - (atan2(m_y - y, m_x - x) - theta)), in radians")
WRAP_HINT = ("wrap the bearing residual into [-pi, pi) (wrap_angle): a landmark behind the robot "
             "is measured near +pi or -pi, and the two differ by 2 pi, not by the noise")
DEGREES_HINT = ("the bearing residual must be in radians, as the bearings are: do not convert "
                "it with np.degrees / np.rad2deg")
SIGN_HINT = "the residual is z - h(x, m) (measured minus predicted), not h - z"
HEADING_HINT = "the predicted bearing is atan2(dy, dx) - theta: subtract the robot's heading"
SKIP_HINT = "skip the detections whose id is negative (clutter): they have no landmark"

SIGMA_HINT = "sigma = 1.4826 * median(|e - median(e)|), column by column (axis=0)"
STD_HINT = ("you computed the standard deviation (np.std): a few outliers inflate it; the robust "
            "sigma = 1.4826 * median(|e - median(e)|) hardly moves")
SCALE_HINT = ("the median absolute deviation of Gaussian data is 0.6745 sigma: multiply it by "
              "1.4826 to make it a standard deviation")
BIAS_HINT = ("take the median of |e - median(e)|, not of |e|: remove the bias (the median) first, "
             "or a biased sensor looks noisier than it is")
MEAN_BIAS_HINT = ("the bias is the median residual (np.median(e, axis=0)), not the mean: a few "
                  "outliers pull the mean")
BIN_HINT = "bin b holds the residuals with bin_edges[b] <= r < bin_edges[b + 1]"
BIN_SIGMA_HINT = "each bin's sigma is robust_sigma of that bin's residuals only, not of all of them"
BIN_RANGE_HINT = ("a bin's range is the median measured range of its residuals, not the middle "
                  "of its edges")
SPARSE_HINT = "leave out the bins with fewer than min_per_bin residuals (from every field)"

NEES_HINT = ("eps = e^T Sigma^-1 e with e = mu - m: solve Sigma u = e and take e . u (Sigma^-1, "
             "not Sigma)")
BAND_HINT = ("n * mean is chi-square with n * dof degrees of freedom: the band is "
             "chi2.ppf([(1 - c) / 2, (1 + c) / 2], n * dof) / n")
ONE_VALUE_HINT = ("that is the band of one value: the mean of n values has n * dof degrees of "
                  "freedom (chi2.ppf(q, n * dof) / n), and a band n times narrower in chi2 units")
SUM_HINT = ("that is the band of the sum of the n values: the band of their mean divides both "
            "ends by n")
ONE_SIDED_HINT = ("the band is two-sided: its ends are the quantiles (1 - confidence) / 2 and "
                  "(1 + confidence) / 2, not 0 (or 1 - confidence) and confidence")
DOF_HINT = "use the dof argument: the values here are not chi-square with 2 degrees of freedom"
MEAN_HINT = ("the statistic is the mean of the values, not their sum: the band of mean_band is "
             "for the mean")
VERDICT_HINT = ("inside is low <= value <= high (both ends count): a consistent filter lies "
                "inside, one whose covariances are too small lies above, too large below")


class _Code:
    """Python source shown as is among a failure's inputs (how to rebuild a data set)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


_GEN = "from lmgrade.exercises.ex10_calibration import "


# ----------------------------------------------------------------------------- data sets


def outlier_residuals(n=2001, seed=0, sigma=(0.1, 0.01), bias=(0.3, -0.02), outliers=0.05):
    """Gaussian residuals with a bias and a fraction of gross outliers, shape (n, 2).

    The outliers (all on the positive side, 1 to 3 m and 0.1 to 0.3 rad) pull the mean
    and the standard deviation, but hardly the median and the MAD.
    """
    rng = np.random.default_rng(seed)
    e = np.asarray(bias) + rng.standard_normal((n, 2)) * np.asarray(sigma)
    bad = rng.random(n) < outliers
    e[bad] = np.asarray(bias) + rng.uniform(1.0, 3.0, (bad.sum(), 2)) * [1.0, 0.1]
    return e


def range_dependent_residuals(n=1200, seed=0):
    """Residuals whose sigma grows with range, and their ranges: ``(e (n, 2), r (n,))``.

    sigma_r = 0.03 + 0.02 r m, sigma_phi = 0.004 + 0.002 r rad, r uniform in [0.5, 8) m
    on a 0.01 m grid (so that some ranges fall exactly on whole-metre bin edges).
    """
    rng = np.random.default_rng(seed)
    r = np.round(rng.uniform(0.5, 8.0, n), 2)
    s = np.column_stack([0.03 + 0.02 * r, 0.004 + 0.002 * r])
    e = np.array([0.02, 0.001]) + rng.standard_normal((n, 2)) * s
    return e, r


def labelled_scans(seed=0, n_scans=6, n_landmarks=5, clutter=True, far=0.0, noise=(0.05, 0.02)):
    """Poses, scans and labels of detections built as h(x, m) + noise, and that noise.

    Returns ``(poses (K, 3), scans [K x (M_k, 2)], landmarks (N, 2), ids [K x (M_k,)],
    noise (n, 2))``: ``noise`` holds, scan by scan, the noise added to each labelled
    detection, which is exactly its residual.  Clutter (id -1) is a random detection.
    Every landmark is at least 0.5 m from every pose.
    """
    rng = np.random.default_rng(seed)
    centre = np.array([far, -far])
    L = centre + rng.uniform(-6.0, 6.0, (n_landmarks, 2))
    poses, scans, ids, added = [], [], [], []
    while len(poses) < n_scans:
        pose = np.array([*(centre + rng.uniform(-5.0, 5.0, 2)), rng.uniform(-np.pi, np.pi)])
        if np.min(np.linalg.norm(L - pose[:2], axis=1)) < 0.5:
            continue
        seen = rng.permutation(n_landmarks)[: int(rng.integers(1, n_landmarks + 1))]
        z, lab = [], []
        for i in seen:
            n = rng.standard_normal(2) * np.asarray(noise)
            h = h_model(pose, L[i])
            z.append([h[0] + n[0], float(wrap(h[1] + n[1]))])
            lab.append(int(i))
            added.append(n)
            if clutter and rng.random() < 0.4:             # clutter between the detections
                z.append([rng.uniform(0.5, 8.0), rng.uniform(-np.pi, np.pi)])
                lab.append(-1)
        poses.append(pose)
        scans.append(np.array(z))
        ids.append(np.array(lab, dtype=np.int64))
    return np.array(poses), scans, L, ids, np.array(added).reshape(-1, 2)


def heavy_tailed_scans(seed=0, n_scans=300, n_landmarks=12):
    """Scans with range-dependent, heavy-tailed (Student t, 3 dof) noise and a bias.

    Returns ``(poses, scans, landmarks, ids)`` as :func:`labelled_scans`.
    """
    rng = np.random.default_rng(seed)
    L = rng.uniform(-10.0, 10.0, (n_landmarks, 2))
    poses, scans, ids = [], [], []
    for _ in range(n_scans):
        pose = np.array([*rng.uniform(-8.0, 8.0, 2), rng.uniform(-np.pi, np.pi)])
        d = np.linalg.norm(L - pose[:2], axis=1)
        seen = np.flatnonzero((d > 0.5) & (d < 9.0))
        z, lab = [], []
        for i in seen:
            h = h_model(pose, L[i])
            s = np.array([0.03 + 0.02 * h[0], 0.004 + 0.001 * h[0]])
            n = np.array([0.03, -0.002]) + s * rng.standard_t(3, 2) / np.sqrt(3.0)
            z.append([h[0] + n[0], float(wrap(h[1] + n[1]))])
            lab.append(int(i))
        poses.append(pose)
        scans.append(np.array(z).reshape(-1, 2))
        ids.append(np.array(lab, dtype=np.int64))
    return np.array(poses), scans, L, ids


# ----------------------------------------------------------------------------- references


def _robust(e):
    e = np.asarray(e, dtype=float)
    return MAD_SCALE * np.median(np.abs(e - np.median(e, axis=0)), axis=0)


def _bins(e, r, edges, min_per_bin):
    """(bin_ranges, bin_sigma, bin_counts) of the kept bins, written from the notebook's rule."""
    centres, sigmas, counts = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (r >= lo) & (r < hi)
        if sel.sum() >= min_per_bin:
            centres.append(np.median(r[sel]))
            sigmas.append(_robust(e[sel]))
            counts.append(int(sel.sum()))
    return np.array(centres), np.array(sigmas).reshape(-1, 2), np.array(counts, dtype=np.int64)


def _band(n, dof, c):
    a = 1.0 - c
    return stats.chi2.ppf([a / 2, 1.0 - a / 2], n * dof) / n


def _near(got, want, rtol=1e-4, atol=1e-12) -> bool:
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    return got.shape == want.shape and bool(np.allclose(got, want, rtol=rtol, atol=atol))


# ----------------------------------------------------------------------------- diagnoses


def _residual_hint(got_e, want_e, scene=None) -> str:
    """The likeliest mistake behind residuals ``got_e`` (right shape) that are not ``want_e``."""
    if _near(got_e, -want_e, 1e-6, 1e-9):
        return SIGN_HINT
    if _near(got_e[:, 0], want_e[:, 0], 1e-6, 1e-9):
        b_got, b_want = got_e[:, 1], want_e[:, 1]
        if _near(b_got, np.rad2deg(b_want), 1e-6, 1e-9):
            return DEGREES_HINT
        if _near(wrap(b_got), b_want, 1e-6, 1e-9):
            return WRAP_HINT
        if scene is not None:
            poses, k = scene
            if _near(wrap(b_got - poses[k, 2]), b_want, 1e-6, 1e-9) or \
                    _near(wrap(b_got + poses[k, 2]), b_want, 1e-6, 1e-9):
                return HEADING_HINT
    return RESIDUAL_HINT


def _scan_index(ids):
    """The scan of each labelled detection, in the order residuals returns them."""
    return np.concatenate([np.full(int(np.sum(np.asarray(i) >= 0)), k)
                           for k, i in enumerate(ids)]).astype(np.int64)


def _sigma_hint(e, got) -> str:
    """The likeliest wrong formula behind a robust sigma ``got`` of residuals ``e``."""
    e = np.asarray(e, dtype=float)
    mad = np.median(np.abs(e - np.median(e, axis=0)), axis=0)
    if _near(got, np.std(e, axis=0)) or _near(got, np.std(e, axis=0, ddof=1)):
        return STD_HINT
    if _near(got, mad):
        return SCALE_HINT
    if _near(got, MAD_SCALE * np.median(np.abs(e), axis=0)) or _near(got, np.median(np.abs(e), axis=0)):
        return BIAS_HINT
    return SIGMA_HINT


def _band_hint(n, dof, c, got) -> str:
    """The likeliest mistake behind a band ``got`` (two numbers) of the mean of n chi2(dof)."""
    a = 1.0 - c
    q = np.array([a / 2, 1.0 - a / 2])
    if n > 1 and _near(got, stats.chi2.ppf(q, dof)):
        return ONE_VALUE_HINT
    if n > 1 and _near(got, stats.chi2.ppf(q, n * dof)):
        return SUM_HINT
    for one_sided in (np.array([0.0, c]), np.array([a, c])):
        for k in {n * dof, dof}:
            if _near(got, stats.chi2.ppf(one_sided, k) / n) or _near(got, stats.chi2.ppf(one_sided, k)):
                return ONE_SIDED_HINT
    if dof != 2 and _near(got, _band(n, 2, c)):
        return DOF_HINT
    return BAND_HINT


# ----------------------------------------------------------------------------- calls


def _residuals(student, poses, scans, landmarks, ids, inputs):
    e, r = unpack(student.residuals(poses, scans, landmarks, ids), 2, "residuals", inputs=inputs)
    n = int(sum(np.sum(np.asarray(i) >= 0) for i in ids))
    total = int(sum(len(i) for i in ids))
    e = as_result_array(e, "e", inputs=inputs)
    if e.shape == (total, 2) and total != n:
        raise Failure(f"e: expected shape ({n}, 2) (the {n} labelled detections), got shape "
                      f"{e.shape}" + _describe_inputs(inputs) + f"\n  hint: {SKIP_HINT}")
    if e.size == 0 and n == 0:
        e = e.reshape(0, 2)
    e = as_result_array(e, "e", (n, 2), inputs)
    r = as_result_array(r, "r", (n,), inputs)
    return e, r


def _calibrate(student, e, r, edges, min_per_bin, inputs):
    got = student.call("calibrate", e, r, edges, min_per_bin, attrs=CAL_ATTRS)
    if not isinstance(got, dict) or any(a not in got for a in CAL_ATTRS):
        raise Failure(f"calibrate must return a NoiseCalibration (fields {', '.join(CAL_ATTRS)}),"
                      f" got {show(got)}" + _describe_inputs(inputs))
    out = {k: as_result_array(got[k], k, inputs=inputs) for k in CAL_ATTRS}
    B = out["bin_counts"].reshape(-1).shape[0]
    out["bin_counts"] = out["bin_counts"].reshape(-1)
    if out["bin_sigma"].size == 0 and B == 0:
        out["bin_sigma"] = out["bin_sigma"].reshape(0, 2)
    for k, shape in (("bias", (2,)), ("sigma", (2,)), ("bin_ranges", (B,)), ("bin_sigma", (B, 2))):
        if out[k].shape != shape:
            raise Failure(f"{k}: expected shape {shape} (with {B} bin_counts), got shape "
                          f"{out[k].shape}" + _describe_inputs(inputs))
    return out


def _mean_band(student, n, dof, c, inputs):
    low, high = unpack(student.mean_band(n, dof, c), 2, "mean_band", inputs=inputs)
    return np.array([as_scalar(low, "low", inputs), as_scalar(high, "high", inputs)])


def _consistency(student, values, dof, c, inputs):
    got = student.call("consistency_test", values, dof, c, attrs=BAND_ATTRS)
    if not isinstance(got, dict) or any(a not in got for a in BAND_ATTRS):
        raise Failure(f"consistency_test must return a Band (value, low, high and inside), "
                      f"got {show(got)}" + _describe_inputs(inputs))
    nums = [as_scalar(got[k], k, inputs) for k in ("value", "low", "high")]
    inside = got["inside"]
    if not isinstance(inside, (bool, np.bool_)):
        raise Failure(f"inside: expected True or False, got {show(inside)}" + _describe_inputs(inputs))
    return nums, bool(inside)


# ----------------------------------------------------------------------------- residuals


@EXERCISE.test(points=1)
def residual_worked_example(student):
    """Pose (1, 2, pi/2), landmarks (1, 5) and (4, 2), one clutter detection: hand-computed e."""
    poses = np.array([[1.0, 2.0, np.pi / 2]])
    landmarks = np.array([[1.0, 5.0], [4.0, 2.0]])
    # h = (3, 0) for the first, (3, -pi/2) for the second.
    scans = [np.array([[3.1, 0.02], [6.0, 1.0], [2.9, -np.pi / 2 - 0.01]])]
    ids = [np.array([0, -1, 1])]
    inputs = dict(poses=poses, scans=scans, landmarks=landmarks, ids=ids)
    e, r = _residuals(student, poses, scans, landmarks, ids, inputs)
    want = np.array([[0.1, 0.02], [-0.1, -0.01]])
    hint = _residual_hint(e, want)
    expect_close(e, want, what="e", atol=1e-9, inputs=inputs, hint=hint)
    expect_close(r, [3.1, 2.9], what="r", atol=1e-12, inputs=inputs,
                 hint="r is the measured range z_r of each labelled detection")


@EXERCISE.test(points=1)
def residual_bearing_is_wrapped(student):
    """A landmark right behind the robot, measured across +-pi: the residual is the small angle."""
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 1.0, np.pi]])
    landmarks = np.array([[-5.0, 0.01], [5.0, 0.99]])
    # Predicted bearings: pi - 0.002 and -pi + 0.0067 (wrapped); measured on the other side.
    scans = [np.array([[5.02, -np.pi + 0.003]]), np.array([[3.0, np.pi - 0.004]])]
    ids = [np.array([0]), np.array([1])]
    inputs = dict(poses=poses, scans=scans, landmarks=landmarks, ids=ids)
    e, _ = _residuals(student, poses, scans, landmarks, ids, inputs)
    want = np.array([[z[0, 0] - h_model(p, landmarks[i[0]])[0],
                      float(wrap(z[0, 1] - h_model(p, landmarks[i[0]])[1]))]
                     for p, z, i in zip(poses, scans, ids)])
    expect_close(e, want, what="e", atol=1e-9, inputs=inputs, hint=_residual_hint(e, want))


@EXERCISE.test(points=2)
def residuals_of_random_scans(student):
    """Detections built as h(x, m) + n, with clutter, poses far from the origin: e is n."""
    for seed, far in ((1, 0.0), (2, 0.0), (3, 1000.0)):
        poses, scans, L, ids, noise = labelled_scans(seed=seed, far=far)
        inputs = dict(data=_Code(f"{_GEN}labelled_scans; poses, scans, landmarks, ids, n = "
                                 f"labelled_scans(seed={seed}, far={far})"),
                      call=_Code("residuals(poses, scans, landmarks, ids)"))
        e, r = _residuals(student, poses, scans, L, ids, inputs)
        hint = _residual_hint(e, noise, (poses, _scan_index(ids)))
        expect_close(e, noise, what="e", atol=1e-9, inputs=inputs, hint=hint)
        z = np.concatenate([s[np.asarray(i) >= 0] for s, i in zip(scans, ids)])
        expect_close(r, z[:, 0], what="r", atol=1e-12, inputs=inputs,
                     hint="r is the measured range z_r of each labelled detection, in order")


@EXERCISE.test(points=1, requires=("residuals_of_random_scans",), why=BAD_INPUT)
def residuals_reject_mismatched_ids(student):
    """ids with one label too few, or a label beyond the landmarks, raise ValueError."""
    poses, scans, L, ids, _ = labelled_scans(seed=4, clutter=False)
    short = [i[:-1] if k == 0 else i for k, i in enumerate(ids)]
    beyond = [np.full(len(i), len(L)) if k == 0 else i for k, i in enumerate(ids)]
    for bad, what in ((short, "one label too few in ids[0]"),
                      (beyond, f"a label {len(L)} with {len(L)} landmarks")):
        expect_raises(lambda bad=bad: student.residuals(poses, scans, L, bad), "ValueError",
                      what=f"residuals with {what}",
                      inputs=dict(poses=poses, scans=scans, landmarks=L, ids=bad))


# ----------------------------------------------------------------------------- robust sigma


@EXERCISE.test(points=1)
def robust_sigma_worked_example(student):
    """Columns [1, 2, 3, 4, 100] and [-0.02, 0, 0.01, 0.03, 0.5]: MADs 1 and 0.02."""
    e = np.array([[1.0, -0.02], [2.0, 0.0], [3.0, 0.01], [4.0, 0.03], [100.0, 0.5]])
    inputs = dict(e=e)
    got = as_result_array(student.robust_sigma(e), "robust_sigma", (2,), inputs)
    want = MAD_SCALE * np.array([1.0, 0.02])
    expect_close(got, want, what="robust_sigma", rtol=SIGMA_RTOL, atol=0.0, inputs=inputs,
                 hint=_sigma_hint(e, got))


@EXERCISE.test(points=2)
def robust_sigma_ignores_outliers_and_bias(student):
    """Gaussian residuals (0.1 m, 0.01 rad) with a bias and 5 % outliers: sigma stays near them."""
    for seed, n in ((3, 2001), (4, 400)):
        e = outlier_residuals(n=n, seed=seed)
        inputs = dict(e=_Code(f"{_GEN}outlier_residuals; e = outlier_residuals(n={n}, "
                              f"seed={seed})"))
        got = as_result_array(student.robust_sigma(e), "robust_sigma", (2,), inputs)
        expect_close(got, _robust(e), what="robust_sigma", rtol=SIGMA_RTOL, atol=0.0,
                     inputs=inputs, hint=_sigma_hint(e, got))


@EXERCISE.test(points=1, requires=("robust_sigma_worked_example",
                                   "robust_sigma_ignores_outliers_and_bias"), why=BAD_INPUT)
def robust_sigma_rejects_no_residuals(student):
    """robust_sigma of an empty (0, 2) array raises ValueError (a median of nothing)."""
    e = np.zeros((0, 2))
    expect_raises(lambda: student.robust_sigma(e), "ValueError",
                  what="robust_sigma with no residual", inputs=dict(e=e),
                  hint="check len(e) >= 1 first: np.median of nothing is nan with a warning")


# ----------------------------------------------------------------------------- calibrate


@EXERCISE.test(points=2)
def calibration_bias_and_pooled_sigma(student):
    """One bin [0, inf): the bias is the median residual and sigma the pooled robust sigma."""
    e = outlier_residuals(n=801, seed=5)
    r = np.random.default_rng(5).uniform(0.5, 8.0, len(e))
    edges = np.array([0.0, np.inf])
    inputs = dict(e=_Code(f"{_GEN}outlier_residuals; e = outlier_residuals(n=801, seed=5)"),
                  r=_Code("np.random.default_rng(5).uniform(0.5, 8.0, len(e))"),
                  bin_edges=edges, min_per_bin=20)
    got = _calibrate(student, e, r, edges, 20, inputs)
    bias = np.median(e, axis=0)
    hint = MEAN_BIAS_HINT if _near(got["bias"], e.mean(axis=0)) else \
        "bias = np.median(e, axis=0), per component"
    expect_close(got["bias"], bias, what="bias", rtol=1e-9, atol=1e-12, inputs=inputs, hint=hint)
    expect_close(got["sigma"], _robust(e), what="sigma", rtol=SIGMA_RTOL, atol=0.0,
                 inputs=inputs, hint=_sigma_hint(e, got["sigma"]))
    expect_close(got["bin_counts"], [len(e)], what="bin_counts", atol=0, rtol=0, inputs=inputs,
                 hint=BIN_HINT)


@EXERCISE.test(points=2)
def calibration_range_bins(student):
    """Sigma growing with range, bins [0, 2, 4, 6, inf) (ranges on the edges included)."""
    e, r = range_dependent_residuals(n=1200, seed=6)
    edges = np.array([0.0, 2.0, 4.0, 6.0, np.inf])
    inputs = dict(data=_Code(f"{_GEN}range_dependent_residuals; e, r = "
                             f"range_dependent_residuals(n=1200, seed=6)"),
                  bin_edges=edges, min_per_bin=20)
    got = _calibrate(student, e, r, edges, 20, inputs)
    ranges, sigma, counts = _bins(e, r, edges, 20)
    expect_close(got["bin_counts"], counts, what="bin_counts", atol=0, rtol=0, inputs=inputs,
                 hint=BIN_HINT)
    expect_close(got["bin_ranges"], ranges, what="bin_ranges", rtol=1e-9, atol=1e-12,
                 inputs=inputs, hint=BIN_RANGE_HINT)
    pooled = _robust(e)
    hint = BIN_SIGMA_HINT if _near(got["bin_sigma"], np.tile(pooled, (len(counts), 1))) else None
    if hint is None:
        hints = {_sigma_hint(e[(r >= lo) & (r < hi)], g)
                 for lo, hi, g in zip(edges[:-1], edges[1:], got["bin_sigma"])}
        hint = next(iter(hints)) if len(hints) == 1 else SIGMA_HINT + ", on each bin's residuals"
    expect_close(got["bin_sigma"], sigma, what="bin_sigma", rtol=SIGMA_RTOL, atol=0.0,
                 inputs=inputs, hint=hint)


@EXERCISE.test(points=1)
def calibration_drops_sparse_bins(student):
    """A bin with fewer than min_per_bin residuals is left out of bin_ranges, bin_sigma, bin_counts."""
    e, r = range_dependent_residuals(n=300, seed=7)
    edges = np.array([0.0, 0.6, 4.0, np.inf])       # [0, 0.6) holds only a few ranges
    for m in (10, 20, 300):
        inputs = dict(data=_Code(f"{_GEN}range_dependent_residuals; e, r = "
                                 f"range_dependent_residuals(n=300, seed=7)"),
                      bin_edges=edges, min_per_bin=m)
        got = _calibrate(student, e, r, edges, m, inputs)
        ranges, sigma, counts = _bins(e, r, edges, m)
        expect_close(got["bin_counts"], counts, what="bin_counts", atol=0, rtol=0, inputs=inputs,
                     hint=SPARSE_HINT)
        expect_close(got["bin_sigma"], sigma, what="bin_sigma", rtol=SIGMA_RTOL, atol=0.0,
                     inputs=inputs, hint=SPARSE_HINT)


@EXERCISE.test(points=2)
def calibration_agrees_with_lmlib_on_simulated_scans(student):
    """residuals then calibrate on heavy-tailed, range-dependent scans: as lmlib.calibrate_noise."""
    poses, scans, L, ids = heavy_tailed_scans(seed=8)
    edges = np.array([0.0, 2.5, 5.0, 100.0])        # lmlib takes finite edges only
    inputs = dict(data=_Code(f"{_GEN}heavy_tailed_scans; poses, scans, landmarks, ids = "
                             f"heavy_tailed_scans(seed=8)"),
                  call=_Code("calibrate(*residuals(poses, scans, landmarks, ids), "
                             "bin_edges=[0, 2.5, 5, 100], min_per_bin=20)"))
    ref = calibration.calibrate_noise(poses, scans, L, ids, bin_edges=edges, min_per_bin=20)
    e, r = _residuals(student, poses, scans, L, ids, inputs)
    got = _calibrate(student, e, r, edges, 20, inputs)
    cause = " (if residuals or the tests above fail, fix those first)"
    for key in ("bias", "sigma", "bin_ranges", "bin_sigma"):
        expect_close(got[key], getattr(ref, key), what=key, rtol=SIGMA_RTOL, atol=1e-12,
                     inputs=inputs, hint=f"lmlib.calibrate_noise's {key} differs{cause}")


@EXERCISE.test(points=1, requires=("calibration_range_bins",), why=BAD_INPUT)
def calibration_rejects_bad_edges(student):
    """bin_edges that are not two or more strictly increasing ranges raise ValueError."""
    e, r = range_dependent_residuals(n=100, seed=9)
    for edges in (np.array([0.0, 4.0, 2.0, np.inf]), np.array([1.0]), np.array([0.0, 2.0, 2.0])):
        expect_raises(lambda edges=edges: student.calibrate(e, r, edges, 5), "ValueError",
                      what="calibrate with bad bin_edges",
                      inputs=dict(data=_Code(f"{_GEN}range_dependent_residuals; e, r = "
                                             f"range_dependent_residuals(n=100, seed=9)"),
                                  bin_edges=edges, min_per_bin=5))


# ----------------------------------------------------------------------------- NEES


@EXERCISE.test(points=1)
def nees_worked_example(student):
    """mu (1, 2), truth (0, 0), Sigma diag(1, 4): eps = 1 + 1 = 2; and 0 at the truth."""
    means = np.array([[1.0, 2.0], [5.0, -1.0]])
    truth = np.array([[0.0, 0.0], [5.0, -1.0]])
    covs = np.array([np.diag([1.0, 4.0]), np.diag([0.01, 0.02])])
    inputs = dict(means=means, covs=covs, truth=truth)
    got = as_result_array(student.nees(means, covs, truth), "nees", (2,), inputs)
    hint = NEES_HINT
    expect_close(got, [2.0, 0.0], what="nees", atol=1e-12, inputs=inputs, hint=hint)


@EXERCISE.test(points=2)
def nees_random_correlated(student):
    """Random correlated covariances (badly scaled ones too), in 2 and 3 dimensions."""
    rng = seeded("ex10.nees")
    for d, n, cond in ((2, 6, 10.0), (2, 4, 1e4), (3, 5, 50.0)):
        covs = np.array([random_spd(rng, d, scale=rng.uniform(1e-4, 1.0), cond=cond)
                         for _ in range(n)])
        truth = rng.uniform(-50.0, 50.0, (n, d))
        means = truth + np.array([np.linalg.cholesky(c) @ rng.standard_normal(d) for c in covs])
        inputs = dict(means=means, covs=covs, truth=truth)
        got = as_result_array(student.nees(means, covs, truth), "nees", (n,), inputs)
        err = means - truth
        want = np.array([v @ np.linalg.inv(c) @ v for v, c in zip(err, covs)])
        wrong = np.array([v @ c @ v for v, c in zip(err, covs)])
        hint = NEES_HINT if _near(got, wrong) else "one eps per estimate, with its own Sigma_i"
        expect_close(got, want, what="nees", rtol=1e-6, atol=1e-9, inputs=inputs, hint=hint)


# ----------------------------------------------------------------------------- the band


@EXERCISE.test(points=1)
def mean_band_one_value_closed_form(student):
    """n = 1, dof = 2: chi-square(2) is exponential, so the ends are -2 ln(1 - q)."""
    for c in (0.95, 0.99, 0.5):
        q = np.array([(1.0 - c) / 2, (1.0 + c) / 2])
        inputs = dict(n=1, dof=2, confidence=c)
        got = _mean_band(student, 1, 2, c, inputs)
        expect_close(got, -2.0 * np.log1p(-q), what="(low, high)", rtol=1e-7, inputs=inputs,
                     hint=_band_hint(1, 2, c, got))


@EXERCISE.test(points=2)
def mean_band_values(student):
    """The band of the mean of n chi-square(dof) values for several n, dof and confidences."""
    for n, dof, c in ((50, 2, 0.95), (10, 3, 0.99), (200, 1, 0.9), (7, 2, 0.5), (1000, 2, 0.95)):
        inputs = dict(n=n, dof=dof, confidence=c)
        got = _mean_band(student, n, dof, c, inputs)
        expect_close(got, _band(n, dof, c), what="(low, high)", rtol=1e-7, inputs=inputs,
                     hint=_band_hint(n, dof, c, got))


@EXERCISE.test(points=1, requires=("mean_band_one_value_closed_form", "mean_band_values"),
               why=BAD_INPUT)
def mean_band_rejects_bad_arguments(student):
    """n < 1, dof < 1 or a confidence outside (0, 1) raise ValueError."""
    for n, dof, c in ((0, 2, 0.95), (10, 0, 0.95), (10, 2, 1.0), (10, 2, 0.0), (10, 2, 1.5)):
        expect_raises(lambda n=n, dof=dof, c=c: student.mean_band(n, dof, c), "ValueError",
                      what="mean_band with a bad argument", inputs=dict(n=n, dof=dof, confidence=c))


# ----------------------------------------------------------------------------- the verdict


def _quantile_values(n, dof, scale=1.0):
    """n values spread like chi-square(dof) (its quantiles at (i + 1/2) / n), times scale."""
    return scale * stats.chi2.ppf((np.arange(n) + 0.5) / n, dof)


@EXERCISE.test(points=1)
def consistency_value_is_the_mean(student):
    """values [1, 2, 3, 6] with dof 2: value 3, the band mean_band(4, 2, 0.95)."""
    values = np.array([1.0, 2.0, 3.0, 6.0])
    inputs = dict(values=values, dof=2, confidence=0.95)
    (value, low, high), _ = _consistency(student, values, 2, 0.95, inputs)
    hint = MEAN_HINT if abs(value - values.sum()) < 1e-9 else "value = np.mean(values)"
    expect_close(value, 3.0, what="value", atol=1e-12, inputs=inputs, hint=hint)
    expect_close([low, high], _band(4, 2, 0.95), what="(low, high)", rtol=1e-7, inputs=inputs,
                 hint=_band_hint(4, 2, 0.95, [low, high]))


@EXERCISE.test(points=2)
def consistency_verdicts(student):
    """Consistent values lie inside; 3 x too large (overconfident) above; 0.3 x below; any dof."""
    for n, dof, scale, verdict in ((100, 2, 1.0, True), (100, 3, 1.0, True), (40, 1, 1.0, True),
                                   (100, 2, 3.0, False), (100, 2, 0.3, False), (60, 3, 0.5, False),
                                   (100, 1, 2.0, False)):
        values = _quantile_values(n, dof, scale)
        inputs = dict(values=_Code(f"{scale} * scipy.stats.chi2.ppf((np.arange({n}) + 0.5) / {n}, "
                                   f"{dof})"), dof=dof, confidence=0.95)
        (value, low, high), inside = _consistency(student, values, dof, 0.95, inputs)
        expect_close(value, values.mean(), what="value", rtol=1e-9, inputs=inputs,
                     hint=MEAN_HINT if abs(value - values.sum()) < 1e-6 else "value = np.mean(values)")
        expect_close([low, high], _band(n, dof, 0.95), what="(low, high)", rtol=1e-7,
                     inputs=inputs, hint=_band_hint(n, dof, 0.95, [low, high]))
        expect_true(inside == verdict,
                    f"inside: expected {verdict}, got {inside} (value {value:.4g} in "
                    f"[{low:.4g}, {high:.4g}])", inputs=inputs, hint=VERDICT_HINT)


@EXERCISE.test(points=1, requires=("consistency_value_is_the_mean", "consistency_verdicts"),
               why=BAD_INPUT)
def consistency_rejects_no_values(student):
    """consistency_test of no values raises ValueError."""
    values = np.zeros(0)
    expect_raises(lambda: student.consistency_test(values, 2, 0.95), "ValueError",
                  what="consistency_test with no values",
                  inputs=dict(values=values, dof=2, confidence=0.95),
                  hint="check len(values) >= 1 first: the mean of nothing is nan")
