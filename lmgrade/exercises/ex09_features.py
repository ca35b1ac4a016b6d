"""Exercise 9: poles from a laser scan (segmentation and the circle fit with its covariance).

Independent routes: scans built run by run so the segments are known by construction;
noise-free arcs of a known circle; the geometric optimum found by
``scipy.optimize.least_squares`` (not by the method the exercise asks for); a Monte Carlo
of range noise for the covariance; and lmlib.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import optimize

from lmlib import features

from ..spec import (
    BAD_INPUT,
    Exercise,
    Failure,
    StudentError,
    _describe_inputs,
    as_result_array,
    expect_close,
    expect_raises,
    expect_true,
    seeded,
    show,
)
from ._checks import expect_spd, unpack

EXERCISE = Exercise(
    id="ex09",
    notebook="ex09_features.ipynb",
    title="Poles from a laser scan",
    functions=("segment_scan", "fit_circle"),
    forbidden=("lmlib.features",),
)

SEG_HINT = ("walk through the valid returns in order; start a new segment when more than "
            "max_gap beams are missing in between or the end points are more than jump apart")
FIT_HINT = ("minimise the distances ||p_i - c|| - rho (Gauss-Newton from the algebraic fit), "
            "not the algebraic residual x^2 + y^2 + Dx + Ey + F")
#: The stopping rule the notebook specifies.  On the tests' noisy arcs Gauss-Newton from the
#: algebraic start needs 7 to 40 iterations to reach it (measured: 10, 8, 13, 40, 11, 7 on the
#: arcs of minimises_the_geometric_distances); after 5 the worst centre is still 0.14 m off.
CONVERGE_HINT = ("your fit stopped before it converged: iterate until the step is below 1e-12 m "
                 "(at most 100 iterations), not a fixed number of steps; these short arcs need "
                 "up to 40")
STEP_HINT = ("your fit ended worse than the algebraic start it began from (a larger sum of squared "
             "distances, or a centre that ran off): the Gauss-Newton step goes the wrong way; it "
             "solves J delta = -e (least squares) and is added: c, rho = c + delta[:2], "
             "rho + delta[2]")
DIVERGED_HINT = ("noise-free arcs come back, so the algebraic start is right, but on noisy ones the "
                 "iteration ran away: the Gauss-Newton step goes the wrong way if it is "
                 "subtracted; it solves J delta = -e (least squares) and is added")


# ----------------------------------------------------------------------------- helpers


def _segments(got, what, inputs):
    """The student's segments as a list of lists of ints, or a Failure saying why not."""
    if not isinstance(got, (list, tuple)):
        raise Failure(f"{what}: expected a list of index arrays, got {show(got)} "
                      f"(a {type(got).__name__})" + _inputs_text(inputs))
    out = []
    for k, seg in enumerate(got):
        arr = as_result_array(seg, f"{what}[{k}]", inputs=inputs)
        if arr.ndim != 1 or np.any(arr != np.round(arr)):
            raise Failure(f"{what}[{k}]: expected a 1-D array of beam indices, got {show(seg)}"
                          + _inputs_text(inputs))
        out.append([int(i) for i in arr])
    return out


def _inputs_text(inputs):
    return _describe_inputs(inputs)


def _run_scan(rng, n_runs, with_gaps=False, max_gap=2):
    """A scan built from runs of returns on separate objects; returns (bearings, ranges, runs).

    Consecutive runs sit at ranges at least 1 m apart, so any jump threshold below 0.5 m
    separates them; within a run neighbouring points are a few centimetres apart. With
    ``with_gaps``, up to ``max_gap`` beams inside a run are missing (the run stays one
    segment), and runs are separated by ``max_gap + 1`` missing beams or more at times.
    """
    ranges, runs, i, base = [], [], 0, rng.uniform(2.0, 3.0)
    for k in range(n_runs):
        length = int(rng.integers(4, 12))
        r0 = base + (1.2 + rng.uniform(0, 2)) * (k % 2)          # alternate near and far
        run = []
        for j in range(length):
            if with_gaps and 0 < j < length - 1 and rng.random() < 0.25:
                gap = int(rng.integers(1, max_gap + 1))
                ranges += [np.nan] * gap
                i += gap
            ranges.append(r0 + 0.005 * j)
            run.append(i)
            i += 1
        runs.append(run)
        if with_gaps and rng.random() < 0.5:                    # a long dropout between runs
            gap = max_gap + 1 + int(rng.integers(0, 3))
            ranges += [np.nan] * gap
            i += gap
    # Beams 0.3 degree apart: neighbouring points on one object 1-3 cm apart at 2-6 m.
    bearings = np.deg2rad(0.3) * (np.arange(len(ranges)) - len(ranges) / 2)
    return bearings, np.array(ranges), runs


def _arc(rng, n=None, span=None, radius=None, noise=0.0):
    """Points on an arc facing a sensor at the origin, plus range noise along each beam."""
    radius = rng.uniform(0.08, 0.6) if radius is None else radius
    d = rng.uniform(1.5, 6.0)
    heading = rng.uniform(-1.2, 1.2)
    centre = d * np.array([np.cos(heading), np.sin(heading)])
    span = rng.uniform(0.8, 2.4) if span is None else span
    n = int(rng.integers(6, 25)) if n is None else n
    t = heading + np.pi + np.linspace(-span / 2, span / 2, n)
    pts = centre + radius * np.column_stack([np.cos(t), np.sin(t)])
    if noise:
        r = np.linalg.norm(pts, axis=1)
        pts = pts * ((r + noise * rng.standard_normal(n)) / r)[:, None]
    return pts, centre, radius


def _algebraic(pts):
    """Kasa's circle (the notebook's start), by the normal equations of x^2+y^2+Dx+Ey+F = 0."""
    m = pts.mean(axis=0)
    Q = pts - m
    A = np.column_stack([Q, np.ones(len(Q))])
    D, E, F = np.linalg.solve(A.T @ A, -A.T @ (Q**2).sum(axis=1))
    c = np.array([-D / 2, -E / 2])
    return c + m, float(np.sqrt(c @ c - F))


def _cost(pts, c, rho) -> float:
    return float(np.sum((np.linalg.norm(pts - c, axis=1) - rho) ** 2))


def _fit_hint(pts, c, rho) -> str:
    """The likeliest cause of a circle that is not the geometric optimum of ``pts``: the
    algebraic fit alone, a step of the wrong sign (the cost went up), or too few iterations."""
    c_alg, rho_alg = _algebraic(pts)
    if np.max(np.abs(np.r_[c - c_alg, rho - rho_alg])) < 1e-9:
        return FIT_HINT
    far = not np.all(np.isfinite(np.r_[c, rho])) or np.linalg.norm(c - c_alg) > 100.0 * rho_alg
    if far or _cost(pts, c, rho) > _cost(pts, c_alg, rho_alg) * (1.0 + 1e-9):
        return STEP_HINT                # a circle 100 radii away has run off, whatever its cost
    return CONVERGE_HINT


def _diagnosed_fit(student, pts, sigma_r):
    """``_call_fit`` on a noisy arc; a fit that raised or returned NaN after the noise-free arcs
    passed (this test requires them) has run away: the hint says so."""
    inputs = dict(points=pts, sigma_r=sigma_r)
    try:
        return _call_fit(student, pts, sigma_r)
    except StudentError as err:
        if err.kind in ("NotImplementedError", "ArgumentModified"):
            raise                        # the runner's own messages
        raise Failure(f"fit_circle raised {err.kind}: {err.message}" + _inputs_text(inputs)
                      + f"\n  hint: {DIVERGED_HINT}") from None
    except Failure as failure:
        if "NaN or infinity" not in str(failure):
            raise
        raise Failure(f"{failure}\n  hint: {DIVERGED_HINT}") from None


def _call_fit(student, pts, sigma_r=None, origin=None):
    inputs = dict(points=pts) if sigma_r is None else dict(points=pts, sigma_r=sigma_r)
    args = (pts,) if sigma_r is None else (pts, sigma_r)
    if origin is not None:
        inputs["origin"] = origin
        args = args + (origin,)
    c, rho, cov = unpack(student.fit_circle(*args), 3, "fit_circle", inputs=inputs)
    c = as_result_array(c, "centre", (2,), inputs)
    rho = as_result_array(rho, "radius", (), inputs)
    cov = as_result_array(cov, "cov", (3, 3), inputs)
    return c, float(rho), cov, inputs


def _geometric_optimum(pts):
    """The geometric circle by a general-purpose solver (trust region, not Gauss-Newton)."""
    c0 = pts.mean(axis=0)
    r0 = np.mean(np.linalg.norm(pts - c0, axis=1))
    # Start behind the arc, where the centre of a pole seen from the origin lies.
    direction = c0 / np.linalg.norm(c0)
    x0 = np.array([*(c0 + r0 * direction), r0])
    sol = optimize.least_squares(lambda b: np.linalg.norm(pts - b[:2], axis=1) - b[2], x0,
                                 xtol=1e-15, ftol=1e-15, gtol=1e-15, method="trf")
    return sol.x[:2], abs(sol.x[2])


# ----------------------------------------------------------------------------- segmentation


@EXERCISE.test(points=1)
def splits_where_the_points_jump_apart(student):
    """Runs of returns on objects 1 m or more apart, no missing beams: one segment per run; and
    returns at one range whose points are farther apart than the jump (coarse beams) split."""
    rng = seeded("ex09.jumps")
    for _ in range(4):
        phi, r, runs = _run_scan(rng, int(rng.integers(2, 6)))
        inputs = dict(bearings=phi, ranges=r, jump=0.3, min_points=3)
        got = _segments(student.segment_scan(phi, r, 0.3, 3), "segments", inputs)
        expect_true(got == runs, f"segments: expected {runs}, got {got}", inputs=inputs, hint=SEG_HINT)
    # An arc around the sensor: every range 8 m, beams 2 degrees apart, so neighbouring points
    # are 8 * 0.0349 = 0.28 m apart although their ranges are equal.
    phi = np.deg2rad(np.arange(-10.0, 10.1, 2.0))
    r = np.full(len(phi), 8.0)
    for jump, want in ((0.2, []), (0.3, [list(range(len(phi)))])):
        inputs = dict(bearings=phi, ranges=r, jump=jump, min_points=3)
        got = _segments(student.segment_scan(phi, r, jump, 3), "segments", inputs)
        expect_true(got == want, f"segments: expected {want}, got {got}", inputs=inputs,
                    hint="the jump is the distance between the end points, not the difference of ranges")


@EXERCISE.test(points=1)
def bridges_short_dropouts_only(student):
    """Up to max_gap missing beams inside an object keep it one segment; longer gaps split."""
    rng = seeded("ex09.gaps")
    for max_gap in (1, 2, 3):
        phi, r, runs = _run_scan(rng, 4, with_gaps=True, max_gap=max_gap)
        inputs = dict(bearings=phi, ranges=r, jump=0.3, min_points=3, max_gap=max_gap)
        got = _segments(student.segment_scan(phi, r, 0.3, 3, max_gap), "segments", inputs)
        expect_true(got == runs, f"segments: expected {runs}, got {got}", inputs=inputs,
                    hint="a missing return is nan: skip it, and count how many in a row you skipped")
    # Every missing beam ends a segment with max_gap=0.
    phi = np.linspace(-0.5, 0.5, 11)
    r = np.array([2, 2, 2, 2, np.nan, 2, 2, 2, 2, 2, 2], dtype=float)
    inputs = dict(bearings=phi, ranges=r, jump=0.5, min_points=3, max_gap=0)
    got = _segments(student.segment_scan(phi, r, 0.5, 3, 0), "segments", inputs)
    expect_true(got == [[0, 1, 2, 3], [5, 6, 7, 8, 9, 10]],
                f"segments: expected [[0, 1, 2, 3], [5, 6, 7, 8, 9, 10]], got {got}", inputs=inputs)


@EXERCISE.test(points=1)
def drops_short_segments_and_empty_scans(student):
    """Runs shorter than min_points are dropped; a scan with no returns has no segments."""
    phi = np.linspace(-0.5, 0.5, 10)
    r = np.array([5, 5, 2, 2, 2, 2, 3, 3, 3, np.nan], dtype=float)   # the 5 m returns 0.56 m apart
    for min_points, want in ((3, [[2, 3, 4, 5], [6, 7, 8]]), (4, [[2, 3, 4, 5]]), (5, [])):
        inputs = dict(bearings=phi, ranges=r, jump=0.5, min_points=min_points)
        got = _segments(student.segment_scan(phi, r, 0.5, min_points), "segments", inputs)
        expect_true(got == want, f"segments: expected {want}, got {got}", inputs=inputs)
    empty = np.full(5, np.nan)
    inputs = dict(bearings=phi[:5], ranges=empty)
    got = _segments(student.segment_scan(phi[:5], empty), "segments", inputs)
    expect_true(got == [], f"segments of a scan with no returns: expected [], got {got}", inputs=inputs)


@EXERCISE.test(points=1)
def agrees_with_lmlib_on_simulated_scans(student):
    """Scans of a yard of poles and walls, with noise and dropouts: the same segments as lmlib."""
    rng = seeded("ex09.simulated")
    world = features.make_pole_world(n_poles=25, seed=9)
    scanner = features.LaserScanner(dropout=0.05)
    for _ in range(3):
        pose = np.array([*rng.uniform(3, 17, 2), rng.uniform(-np.pi, np.pi)])
        scan = features.simulate_scan(pose, world, scanner, rng)
        want = [s.tolist() for s in features.segment_scan(scan, jump=0.2, min_points=4, max_gap=2)]
        inputs = dict(bearings=scan.bearings, ranges=scan.ranges, jump=0.2, min_points=4, max_gap=2)
        got = _segments(student.segment_scan(scan.bearings, scan.ranges, 0.2, 4, 2), "segments", inputs)
        expect_true(got == want, f"segments: expected {want}, got {got}", inputs=inputs, hint=SEG_HINT)


@EXERCISE.test(points=1, requires=("splits_where_the_points_jump_apart", "bridges_short_dropouts_only"),
               why=BAD_INPUT)
def segment_scan_rejects_bad_input(student):
    """ValueError for bearings and ranges of different lengths, and for jump <= 0."""
    phi = np.linspace(-0.5, 0.5, 6)
    r = np.full(6, 2.0)
    expect_raises(lambda: student.segment_scan(phi, r[:5]), "ValueError", what="segment_scan",
                  inputs=dict(bearings=phi, ranges=r[:5]))
    for jump in (0.0, -0.2):
        expect_raises(lambda j=jump: student.segment_scan(phi, r, j), "ValueError", what="segment_scan",
                      inputs=dict(bearings=phi, ranges=r, jump=jump))


# ----------------------------------------------------------------------------- the fit


@EXERCISE.test(points=1)
def noise_free_arcs_come_back_exactly(student):
    """Points on an arc of a known circle (6 to 24 points, spans 0.8 to 2.4 rad): that circle."""
    rng = seeded("ex09.exact")
    for _ in range(6):
        pts, centre, radius = _arc(rng)
        c, rho, _, inputs = _call_fit(student, pts, 0.01)
        expect_close(c, centre, what="centre", atol=1e-8, rtol=0, inputs=inputs)
        expect_close(rho, radius, what="radius", atol=1e-8, rtol=0, inputs=inputs)


@EXERCISE.test(points=2, requires=("noise_free_arcs_come_back_exactly",))
def minimises_the_geometric_distances(student):
    """On short noisy arcs the fit is the geometric optimum (found here by a trust-region solver);
    the algebraic fit alone is off by millimetres there."""
    rng = seeded("ex09.geometric")
    for _ in range(6):
        pts, _, _ = _arc(rng, n=int(rng.integers(8, 16)), span=rng.uniform(0.8, 1.4), noise=0.01)
        c, rho, _, inputs = _diagnosed_fit(student, pts, 0.01)
        c_opt, rho_opt = _geometric_optimum(pts)
        hint = _fit_hint(pts, c, rho)
        expect_close(c, c_opt, what="centre", atol=1e-7, rtol=0, inputs=inputs, hint=hint)
        expect_close(rho, rho_opt, what="radius", atol=1e-7, rtol=0, inputs=inputs, hint=hint)


@EXERCISE.test(points=1, requires=("noise_free_arcs_come_back_exactly",))
def covariance_from_range_noise(student):
    """cov = (J^T J)^-1 J^T V J (J^T J)^-1 with V = sigma_r^2 diag((b_i . u_i)^2), against lmlib,
    with the sensor at the origin and elsewhere."""
    rng = seeded("ex09.cov")
    for k in range(5):
        pts, _, _ = _arc(rng, noise=0.01)
        origin = None if k < 3 else rng.uniform(-0.3, 0.3, 2)
        sigma_r = float(rng.uniform(0.005, 0.03))
        shift = np.zeros(2) if origin is None else origin
        ref = features.fit_circle(pts, sigma_r=sigma_r, origin=shift)
        want = ref.cov
        c, rho, cov, inputs = _call_fit(student, pts, sigma_r, None if origin is None else origin)
        _expect_fit(c, rho, ref, pts, inputs)
        cov = expect_spd(cov, "cov", inputs=inputs)
        expect_close(cov, want, what="cov", atol=1e-12, rtol=1e-5, inputs=inputs,
                     hint="a range error moves point i along its beam b_i: its residual changes "
                          "by (b_i . u_i) times the error")


def _expect_fit(c, rho, ref, pts, inputs):
    """The covariance is evaluated at the fitted circle: check that circle first (cause first)."""
    hint = _fit_hint(pts, c, rho)
    expect_close(c, ref.centre, what="centre (the covariance is evaluated there)", atol=1e-7,
                 rtol=0, inputs=inputs, hint=hint)
    expect_close(rho, ref.radius, what="radius", atol=1e-7, rtol=0, inputs=inputs, hint=hint)


MC_DRAWS = 2000


@functools.lru_cache(maxsize=1)
def _monte_carlo_pole():
    """One pole scanned MC_DRAWS times; the sample sd of the geometric fit's (c_x, c_y, rho).

    Computed once per grading process (it does not depend on the submission). With 2000
    draws a standard deviation is estimated to about 1.6 %, so the test's 10 % band is
    six of those: an honest covariance fails it with negligible probability.
    """
    rng = seeded("ex09.monte_carlo")
    pole = features.PoleWorld(np.array([[3.5, 0.6]]), np.array([0.25]), np.zeros((0, 2, 2)))
    scanner = features.LaserScanner(sigma_r=0.01, dropout=0.0)
    phi = scanner.bearings()
    t = features.true_ranges([0.0, 0.0, 0.0], pole, phi)
    hit = np.isfinite(t)
    beams = np.column_stack([np.cos(phi[hit]), np.sin(phi[hit])])
    r = t[hit] + 0.01 * rng.standard_normal((MC_DRAWS, hit.sum()))
    return t[hit, None] * beams, np.std(_batch_geometric_fit(r[:, :, None] * beams), axis=0)


def _batch_geometric_fit(P, iterations=30):
    """Geometric circle fits of many point sets at once, by Gauss-Newton; P has shape (D, n, 2).

    Started from the true circle's neighbourhood (the mean point pushed back by the mean
    distance), which for these well-sampled arcs converges to the same optimum as any other
    start; returns (D, 3) rows (c_x, c_y, rho).
    """
    m = P.mean(axis=1)
    rho = np.full(len(P), 0.25)
    c = m + rho[:, None] * m / np.linalg.norm(m, axis=1, keepdims=True)
    for _ in range(iterations):
        diff = P - c[:, None, :]
        dist = np.linalg.norm(diff, axis=2)
        J = np.concatenate([-diff / dist[..., None], -np.ones(dist.shape + (1,))], axis=2)
        e = dist - rho[:, None]
        rhs = -np.einsum("dni,dn->di", J, e)[..., None]
        step = np.linalg.solve(np.einsum("dni,dnj->dij", J, J), rhs)[..., 0]
        c, rho = c + step[:, :2], rho + step[:, 2]
    return np.column_stack([c, rho])


@EXERCISE.test(points=2, requires=("noise_free_arcs_come_back_exactly",), timeout=30.0)
def covariance_matches_monte_carlo(student):
    """The predicted standard deviations of (c_x, c_y, rho) match 2000 fits of noisy scans of one
    pole within 10 %."""
    pts_true, sd_mc = _monte_carlo_pole()
    _, _, cov, inputs = _call_fit(student, pts_true, 0.01)
    cov = expect_spd(cov, "cov", inputs=inputs)
    sd = np.sqrt(np.diag(cov))
    ratio = sd / sd_mc
    expect_true(np.all(np.abs(ratio - 1) < 0.10),
                f"standard deviations of (c_x, c_y, rho): predicted {show(sd)}, Monte Carlo of {MC_DRAWS} "
                f"noisy scans {show(sd_mc)} (ratios {show(ratio, 3)})", inputs=inputs,
                hint="V holds the variance of each residual: sigma_r^2 (b_i . u_i)^2")


@EXERCISE.test(points=1, requires=("noise_free_arcs_come_back_exactly",))
def covariance_estimated_from_residuals(student):
    """With sigma_r=None: cov = s^2 (J^T J)^-1, s^2 = sum(e_i^2) / (n - 3), against lmlib."""
    rng = seeded("ex09.residuals")
    for _ in range(4):
        pts, _, _ = _arc(rng, noise=0.01)
        ref = features.fit_circle(pts)
        want = ref.cov
        c, rho, cov, inputs = _call_fit(student, pts)
        _expect_fit(c, rho, ref, pts, inputs)
        expect_close(cov, want, what="cov", atol=1e-14, rtol=1e-5, inputs=inputs,
                     hint="divide the residual sum of squares by n - 3: three parameters were fitted")


@EXERCISE.test(points=1, requires=("noise_free_arcs_come_back_exactly", "covariance_from_range_noise"),
               why=BAD_INPUT)
def fit_circle_rejects_degenerate_input(student):
    """ValueError for collinear points, fewer than 3 points, and 3 points without sigma_r."""
    line = np.column_stack([np.linspace(1, 2, 6), np.linspace(0, 1, 6)])
    expect_raises(lambda: student.fit_circle(line, 0.01), "ValueError", what="fit_circle",
                  inputs=dict(points=line, sigma_r=0.01))
    two = np.array([[1.0, 0.0], [0.0, 1.0]])
    expect_raises(lambda: student.fit_circle(two, 0.01), "ValueError", what="fit_circle",
                  inputs=dict(points=two, sigma_r=0.01))
    three = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    expect_raises(lambda: student.fit_circle(three), "ValueError", what="fit_circle",
                  inputs=dict(points=three), hint="with sigma_r=None the noise is estimated: n - 3 > 0")
