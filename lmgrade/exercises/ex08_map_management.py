"""Exercise 8: map management (fusing and merging landmarks) and the lesson's gradable problems.

Independent routes: the information form (precisions and information vectors
add) for fusion and for the fused groups of a merge; a brute-force merge that
recomputes every pair from scratch at every step; the normal equations'
gradient for Problem 4; closed forms for Problem 5.
"""

from __future__ import annotations

import numpy as np

import lmlib

from ..spec import (
    BAD_INPUT,
    Exercise,
    Failure,
    SandboxError,
    StudentError,
    _describe_inputs,
    as_result_array,
    expect_close,
    expect_raises,
    expect_true,
    seeded,
    show,
)
from ._checks import as_scalar, random_spd, unpack

EXERCISE = Exercise(
    id="ex08",
    notebook="ex08_map_management.ipynb",
    title="Map management and the lesson's problems",
    functions=("fuse_gaussians", "difference_d2", "merge_duplicates", "linear_map_estimate",
               "memory_bytes", "break_even_resolution"),
    forbidden=("lmlib.fuse_gaussians", "lmlib.fusion.fuse_gaussians",
               "lmlib.difference_d2", "lmlib.fusion.difference_d2", "lmlib.robust"),
)

FUSE_HINT = ("information form: Sigma = (Sa^-1 + Sb^-1)^-1, mu = Sigma (Sa^-1 mu_a + Sb^-1 mu_b); "
             "or K = Sa (Sa + Sb)^-1, mu = mu_a + K (mu_b - mu_a), Sigma = (I - K) Sa")


# ----------------------------------------------------------------------------- references

def _info_fuse(mus, Sigmas):
    """Fusion of any number of independent Gaussians: precisions and information vectors add."""
    Lam = sum(np.linalg.inv(S) for S in Sigmas)
    eta = sum(np.linalg.inv(S) @ m for m, S in zip(mus, Sigmas))
    P = np.linalg.inv(Lam)
    return P @ eta, 0.5 * (P + P.T)


def _d2(mu_a, Sa, mu_b, Sb):
    e = mu_a - mu_b
    return float(e @ np.linalg.inv(Sa + Sb) @ e)


def _brute_force_merge(means, covs, counts, confidence):
    """The specified greedy merge, recomputed from the original estimates at every step.

    Each current landmark is a group of original indices; its Gaussian is the
    information-form fusion of the group's originals (fusion is associative, so
    this equals any order of pairwise fusions).  Returns the groups in output order
    and the sorted list of (d2, i, j) of the last step (for the margin checks).
    """
    gate = -2.0 * np.log1p(-confidence)
    groups = [[k] for k in range(len(means))]
    margins = []
    while len(groups) > 1:
        fused = [_info_fuse(means[g], covs[g]) for g in groups]
        pairs = sorted((_d2(*fused[i], *fused[j]), i, j)
                       for i in range(len(groups)) for j in range(i + 1, len(groups)))
        margins.append(pairs)
        d2, i, j = pairs[0]
        if d2 > gate:
            break
        groups[i] = groups[i] + groups.pop(j)
    return groups, margins, gate


def _expected_merge(means, covs, counts, confidence):
    groups, margins, gate = _brute_force_merge(means, covs, counts, confidence)
    # The test's own inputs must not sit on a knife edge where round-off could decide.
    for pairs in margins:
        d2s = np.array([p[0] for p in pairs])
        if len(d2s) > 1 and d2s[1] - d2s[0] < 1e-6 * max(d2s[0], 1.0):
            raise RuntimeError("test construction: two pairs are nearly tied")
        if np.min(np.abs(d2s - gate)) < 1e-6 * gate:
            raise RuntimeError("test construction: a pair sits on the gate")
    labels = np.empty(len(means), dtype=int)
    out_m, out_c, out_n = [], [], []
    for g_index, g in enumerate(groups):
        labels[g] = g_index
        mu, P = _info_fuse(means[g], covs[g])
        out_m.append(mu)
        out_c.append(P)
        out_n.append(int(np.sum(counts[g])))
    return (np.reshape(out_m, (-1, 2)), np.reshape(out_c, (-1, 2, 2)), np.array(out_n), labels)


# ----------------------------------------------------------------------------- inputs

def _pair(rng, scale=0.3):
    mu_a = rng.uniform(-10, 10, 2)
    mu_b = mu_a + rng.normal(0, 0.5, 2)
    return (mu_a, random_spd(rng, 2, scale=scale**2, cond=20.0),
            mu_b, random_spd(rng, 2, scale=(scale * rng.uniform(0.3, 3)) ** 2, cond=20.0))


def _clustered_map(rng, n_true=4, max_copies=3, spacing=6.0):
    """Landmarks in clusters of 1-3 noisy copies of a few true points, shuffled."""
    means, covs, counts = [], [], []
    centres = rng.uniform(0, spacing * n_true, (n_true, 2))
    for c in centres:
        for _ in range(rng.integers(1, max_copies + 1)):
            S = random_spd(rng, 2, scale=rng.uniform(0.1, 0.6) ** 2, cond=10.0)
            means.append(c + np.linalg.cholesky(S) @ rng.standard_normal(2))
            covs.append(S)
            counts.append(int(rng.integers(1, 30)))
    order = rng.permutation(len(means))
    return (np.array(means)[order], np.array(covs)[order], np.array(counts)[order])


def _merge(student, means, covs, counts, confidence):
    """The student's merged map as float arrays (means, covs, counts, labels), or a Failure."""
    inputs = dict(means=means, covs=covs, counts=counts, confidence=confidence)
    got = unpack(student.merge_duplicates(means, covs, counts, confidence), 4,
                 "merge_duplicates", inputs=inputs)
    names = ("means", "covs", "counts", "labels")
    out = [as_result_array(g, name, inputs=inputs) for g, name in zip(got, names)]
    m = len(out[2].reshape(-1))
    if out[0].size == 0 and out[1].size == 0 and m == 0:
        out[0], out[1] = out[0].reshape(0, 2), out[1].reshape(0, 2, 2)
    if out[0].shape != (m, 2) or out[1].shape != (m, 2, 2) or out[2].shape != (m,):
        raise Failure(f"merge_duplicates: means {out[0].shape}, covs {out[1].shape} and counts "
                      f"{out[2].shape} must have shapes (M, 2), (M, 2, 2) and (M,) for one M"
                      + _describe_inputs(inputs))
    if out[3].shape != (len(means),):
        raise Failure(f"merge_duplicates: labels must have one entry per input landmark, shape "
                      f"({len(means)},), got shape {out[3].shape}" + _describe_inputs(inputs))
    return out, inputs


def _ints(a) -> list:
    return [int(v) if float(v).is_integer() else float(v) for v in np.reshape(a, -1)]


def _helper_cause(student, inputs):
    """A hint naming the student's difference_d2 or fuse_gaussians when one of them is wrong on
    the map's first two landmarks (merge_duplicates is meant to use both), else None."""
    means, covs = np.asarray(inputs["means"]), np.asarray(inputs["covs"])
    if student is None or len(means) < 2:
        return None
    a, b = (means[0], covs[0]), (means[1], covs[1])
    try:
        d2 = as_scalar(student.difference_d2(*a, *b), "difference_d2")
        if not np.isclose(d2, _d2(*a, *b), rtol=1e-7, atol=1e-12):
            return (f"your difference_d2 of landmarks 0 and 1 is {show(d2)}, expected "
                    f"{show(_d2(*a, *b))}: fix it first (the merge decisions rest on it)")
        fused = unpack(student.fuse_gaussians(*a, *b), 2, "fuse_gaussians")
        mu, P = _info_fuse([a[0], b[0]], [a[1], b[1]])
        if not (np.allclose(as_result_array(fused[0], "mu"), mu, rtol=1e-7, atol=1e-9)
                and np.allclose(as_result_array(fused[1], "Sigma"), P, rtol=1e-6, atol=1e-12)):
            return "your fuse_gaussians is wrong (see fuse_matches_information_form): fix it first"
    except (Failure, StudentError, SandboxError):
        return "your difference_d2 or fuse_gaussians fails on landmarks 0 and 1: fix them first"
    return None


def _compare_merge(got, want, inputs, label, student=None):
    w_means, w_covs, w_counts, w_labels = want
    if got[3].shape != w_labels.shape or not np.array_equal(got[3], w_labels):
        raise Failure(f"{label}: labels: expected {w_labels.tolist()}, got {_ints(got[3])}"
                      + _describe_inputs(inputs)
                      + "\n  hint: " + (_helper_cause(student, inputs) or
                                         "merge the pair with the smallest d^2 first, recompute, "
                                         "and stop when no pair is within the gate; keep the "
                                         "lower index, drop the higher one"))
    expect_close(got[2], w_counts, what=f"{label}: counts", atol=0, rtol=0, inputs=inputs,
                 hint="a merged landmark's count is the sum of its members' counts")
    expect_close(got[0], w_means, what=f"{label}: means", atol=1e-8, rtol=1e-7, inputs=inputs,
                 hint=_helper_cause(student, inputs) or FUSE_HINT)
    expect_close(got[1], w_covs, what=f"{label}: covs", atol=1e-10, rtol=1e-6, inputs=inputs,
                 hint=FUSE_HINT)


# ----------------------------------------------------------------------------- fusion

@EXERCISE.test(points=2)
def fuse_matches_information_form(student):
    """fuse_gaussians equals the information-form product of the two Gaussians (6 random pairs)."""
    rng = seeded("ex08.fuse")
    for _ in range(6):
        mu_a, Sa, mu_b, Sb = _pair(rng)
        inputs = dict(mu_a=mu_a, Sigma_a=Sa, mu_b=mu_b, Sigma_b=Sb)
        got = unpack(student.fuse_gaussians(mu_a, Sa, mu_b, Sb), 2, "fuse_gaussians", inputs)
        mu, P = _info_fuse([mu_a, mu_b], [Sa, Sb])
        expect_close(got[0], mu, what="mu", atol=1e-9, rtol=1e-7, inputs=inputs, hint=FUSE_HINT)
        expect_close(got[1], P, what="Sigma", atol=1e-12, rtol=1e-7, inputs=inputs, hint=FUSE_HINT)


@EXERCISE.test(points=1)
def fuse_properties(student):
    """Fusion is symmetric in a and b, never grows the covariance, and a vague estimate barely counts."""
    rng = seeded("ex08.fuse_props")
    mu_a, Sa, mu_b, Sb = _pair(rng)
    inputs = dict(mu_a=mu_a, Sigma_a=Sa, mu_b=mu_b, Sigma_b=Sb)
    ab = unpack(student.fuse_gaussians(mu_a, Sa, mu_b, Sb), 2, "fuse_gaussians", inputs)
    ba = unpack(student.fuse_gaussians(mu_b, Sb, mu_a, Sa), 2, "fuse_gaussians", inputs)
    mu_ab = as_result_array(ab[0], "mu", (2,), inputs)
    expect_close(ba[0], mu_ab, what="mu of fuse(b, a) against fuse(a, b)", atol=1e-9,
                 inputs=inputs, hint="the fused estimate must not depend on the order of a and b")
    P = as_result_array(ab[1], "Sigma", (2, 2), inputs)
    for name, S in (("Sigma_a", Sa), ("Sigma_b", Sb)):
        eig = np.linalg.eigvalsh(S - 0.5 * (P + P.T))
        expect_true(eig.min() >= -1e-12, f"{name} - Sigma must be positive semi-definite "
                    f"(eigenvalues {show(eig)})", inputs=inputs,
                    hint="fusing never adds uncertainty: Sigma = (Sa^-1 + Sb^-1)^-1")
    vague = 1e6 * np.eye(2)
    inputs = dict(mu_a=mu_a, Sigma_a=Sa, mu_b=mu_b, Sigma_b=vague)
    got = unpack(student.fuse_gaussians(mu_a, Sa, mu_b, vague), 2, "fuse_gaussians", inputs)
    expect_close(got[0], mu_a, what="mu when b is vague (Sigma_b = 1e6 I)", atol=1e-4,
                 inputs=inputs)


@EXERCISE.test(points=2)
def difference_d2_values(student):
    """difference_d2 = (mu_a - mu_b)^T (Sigma_a + Sigma_b)^-1 (mu_a - mu_b), symmetric in a and b."""
    rng = seeded("ex08.d2")
    for _ in range(5):
        mu_a, Sa, mu_b, Sb = _pair(rng)
        inputs = dict(mu_a=mu_a, Sigma_a=Sa, mu_b=mu_b, Sigma_b=Sb)
        want = _d2(mu_a, Sa, mu_b, Sb)
        for args in ((mu_a, Sa, mu_b, Sb), (mu_b, Sb, mu_a, Sa)):
            got = as_scalar(student.difference_d2(*args), "difference_d2", inputs)
            expect_close(got, want, what="difference_d2", rtol=1e-7, inputs=inputs,
                         hint="under 'same landmark', mu_a - mu_b ~ N(0, Sigma_a + Sigma_b)")


# ----------------------------------------------------------------------------- merging

def _lesson_map_propagated():
    """The lesson's world mapped with the propagated initial covariance G_z R G_z^T.

    Not the lesson's mapper's own map: two of its landmarks were seen once and still
    carry the placeholder sigma0^2 I, against which distinct landmarks pass a merge test
    (chapter 12's first safeguard), so only a map whose every covariance describes its
    error is a fair input for a one-off merge.
    """
    from lmlib.robust import MapperOptions  # grader side: not the student

    w = lmlib.simulate_lesson_world()
    return lmlib.map_landmarks(w.poses, w.measurements, w.R,
                               options=MapperOptions(jacobian_init=True))


@EXERCISE.test(points=2)
def merge_lesson_map(student):
    """The lesson's world, mapped with propagated initial covariances (7 landmarks), merges
    into 5 at chapter 12's gate, confidence 0.999."""
    m = _lesson_map_propagated()
    want = _expected_merge(m.means, m.covs, m.counts, 0.999)
    if len(want[2]) != 5:
        raise RuntimeError("test construction: the lesson's map should merge into 5")
    got, inputs = _merge(student, m.means, m.covs, m.counts, 0.999)
    _compare_merge(got, want, inputs, "lesson's map (propagated covariances)", student)


@EXERCISE.test(points=3)
def merge_random_clusters(student):
    """Random maps of clustered duplicates merge as the specified greedy rule says (4 maps)."""
    rng = seeded("ex08.clusters")
    for k in range(4):
        means, covs, counts = _clustered_map(rng, n_true=3 + k)
        want = _expected_merge(means, covs, counts, 0.99)
        got, inputs = _merge(student, means, covs, counts, 0.99)
        _compare_merge(got, want, inputs, f"clustered map {k}", student)


@EXERCISE.test(points=1, requires=("merge_lesson_map",))
def merge_keeps_distinct_landmarks(student):
    """Landmarks far apart in d^2 are returned unchanged, labels 0..N-1."""
    rng = seeded("ex08.distinct")
    means = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0], [5.0, 5.0]]) + rng.normal(0, 0.1, (4, 2))
    covs = np.stack([random_spd(rng, 2, scale=0.2**2) for _ in range(4)])
    counts = np.array([3, 1, 7, 2])
    got, inputs = _merge(student, means, covs, counts, 0.99)
    _compare_merge(got, (means, covs, counts, np.arange(4)), inputs, "distinct landmarks", student)


@EXERCISE.test(points=1)
def merge_uses_its_confidence(student):
    """One map, two confidences: a stricter gate merges more, and each result is as specified."""
    rng = seeded("ex08.confidence")
    means, covs, counts = _clustered_map(rng, n_true=4, max_copies=3, spacing=1.5)
    sizes = []
    for p in (0.5, 0.999999):
        want = _expected_merge(means, covs, counts, p)
        sizes.append(len(want[2]))
        got, inputs = _merge(student, means, covs, counts, p)
        lesson = _expected_merge(means, covs, counts, 0.99)[3]
        if not np.array_equal(lesson, want[3]) and np.array_equal(got[3], lesson):
            raise Failure(f"confidence {p}: labels: expected {want[3].tolist()}, got "
                          f"{_ints(got[3])}, the merge at confidence 0.99"
                          + _describe_inputs(inputs)
                          + "\n  hint: use the confidence argument: the gate is "
                            "chi2_gate(confidence, 2), not the lesson's 9.21")
        _compare_merge(got, want, inputs, f"confidence {p}", student)
    if not sizes[0] > sizes[1]:
        raise RuntimeError("test construction: the two confidences must give different maps")


@EXERCISE.test(points=2)
def merge_closest_pair_first(student):
    """Three landmarks in a row where two pairs are compatible: the closer pair merges first
    (not the first compatible pair found), and the merged landmark is then too far to join."""
    S = 0.1 * np.eye(2)
    # d^2 = |mu_a - mu_b|^2 / 0.2 between single landmarks: 1.3 m gives 8.45, 0.9 m 4.05,
    # both within the 0.99 gate (9.21); after one merge the third is 16 or more away.
    rows = (([0.0, 0.9, 2.2], [0, 0, 1]),      # the closest pair is also the first one
            ([0.0, 1.3, 2.2], [0, 1, 1]),      # the first compatible pair (0, 1) is not closest
            ([0.0, 1.3, -0.9], [0, 1, 0]))     # the closest pair (0, 2) is not adjacent
    for xs, labels in rows:
        means = np.column_stack([xs, np.zeros(3)])
        covs = np.stack([S, S, S])
        counts = np.array([1, 2, 3])
        want = _expected_merge(means, covs, counts, 0.99)
        if want[3].tolist() != labels:
            raise RuntimeError("test construction: unexpected merge")
        got, inputs = _merge(student, means, covs, counts, 0.99)
        _compare_merge(got, want, inputs, "three in a row", student)


@EXERCISE.test(points=1, requires=("merge_lesson_map",))
def merge_small_maps(student):
    """An empty map and a one-landmark map come back unchanged."""
    got, inputs = _merge(student, np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0, dtype=int),
                         0.99)
    expect_true(got[0].size == 0 and got[3].size == 0,
                f"an empty map must merge into an empty map, got {show(got)}", inputs=inputs)
    m, c, n = np.array([[1.0, 2.0]]), np.eye(2)[None] * 0.1, np.array([5])
    got, inputs = _merge(student, m, c, n, 0.99)
    _compare_merge(got, (m, c, n, np.array([0])), inputs, "one landmark", student)


# ----------------------------------------------------------------------------- Problem 4

def _kalman(mu, Sigma, H, z, R):
    S = H @ Sigma @ H.T + R
    K = Sigma @ H.T @ np.linalg.inv(S)
    return mu + K @ (z - H @ mu), Sigma - K @ S @ K.T


@EXERCISE.test(points=2)
def map_estimate_equals_kalman_update(student):
    """Problem 4: the minimiser of the quadratic objective equals the Kalman update (3 sizes)."""
    rng = seeded("ex08.problem4")
    for n, k in ((2, 2), (2, 1), (3, 2)):
        mu = rng.normal(0, 2, n)
        Sigma = random_spd(rng, n, scale=0.5, cond=10.0)
        H = rng.normal(0, 1, (k, n))
        R = random_spd(rng, k, scale=0.05, cond=5.0)
        z = H @ mu + rng.normal(0, 0.5, k)
        inputs = dict(mu=mu, Sigma=Sigma, H=H, z=z, R=R)
        got = unpack(student.linear_map_estimate(mu, Sigma, H, z, R), 2, "linear_map_estimate",
                     inputs)
        m_w, P_w = _kalman(mu, Sigma, H, z, R)
        expect_close(got[0], m_w, what="m_hat", atol=1e-9, rtol=1e-7, inputs=inputs,
                     hint="solve (Sigma^-1 + H^T R^-1 H) m = Sigma^-1 mu + H^T R^-1 z")
        expect_close(got[1], P_w, what="P", atol=1e-10, rtol=1e-6, inputs=inputs,
                     hint="the posterior covariance is the inverse of the Hessian of J")
        m = as_result_array(got[0], "m_hat", (n,), inputs)
        grad = np.linalg.solve(Sigma, m - mu) - H.T @ np.linalg.solve(R, z - H @ m)
        expect_true(np.max(np.abs(grad)) < 1e-6, f"the gradient of J at m_hat is {show(grad)}, not 0",
                    inputs=inputs)


# ----------------------------------------------------------------------------- Problem 5

@EXERCISE.test(points=1)
def memory_formulas(student):
    """Problem 5: grid bytes = b_cell A / Delta^2 and landmark bytes = b_lm rho A."""
    rng = seeded("ex08.problem5")
    for _ in range(4):
        A, delta, rho = rng.uniform(100, 1e5), rng.uniform(0.02, 2.0), rng.uniform(1e-3, 0.1)
        cb, lb = float(rng.integers(1, 9)), float(rng.integers(16, 80))
        inputs = dict(area=A, resolution=delta, density=rho, cell_bytes=cb, landmark_bytes=lb)
        got = unpack(student.memory_bytes(A, delta, rho, cb, lb), 2, "memory_bytes", inputs)
        expect_close(got[0], cb * A / delta**2, what="grid bytes", rtol=1e-9, inputs=inputs,
                     hint="a grid of cell side Delta over area A has A / Delta^2 cells")
        expect_close(got[1], lb * rho * A, what="landmark bytes", rtol=1e-9, inputs=inputs,
                     hint="about rho A landmarks")
    inputs = dict(area=1e4, resolution=0.1, density=0.01)
    got = unpack(student.memory_bytes(1e4, 0.1, 0.01), 2, "memory_bytes(1e4, 0.1, 0.01)", inputs)
    expect_close(list(got), [4 * 1e4 / 0.01, 56 * 0.01 * 1e4], what="memory_bytes with default sizes",
                 rtol=1e-9, inputs=inputs, hint="defaults: 4 bytes per cell, 56 bytes per landmark")


@EXERCISE.test(points=1)
def break_even(student):
    """Problem 5: at the break-even resolution both maps cost the same; finer grids cost more."""
    for rho, cb, lb in ((0.01, 4.0, 56.0), (0.05, 1.0, 40.0), (0.001, 8.0, 56.0)):
        inputs = dict(density=rho, cell_bytes=cb, landmark_bytes=lb)
        got = as_scalar(student.break_even_resolution(rho, cb, lb), "break_even_resolution", inputs)
        expect_close(got, np.sqrt(cb / (lb * rho)), what="break_even_resolution", rtol=1e-9,
                     inputs=inputs, hint="solve b_cell A / Delta^2 = b_lm rho A for Delta")


@EXERCISE.test(points=1, requires=("memory_formulas", "break_even"), why=BAD_INPUT)
def problem5_rejects_bad_input(student):
    """memory_bytes and break_even_resolution raise ValueError for non-positive sizes."""
    expect_raises(lambda: student.memory_bytes(100.0, 0.0, 0.01), "ValueError",
                  what="memory_bytes with resolution 0",
                  inputs=dict(area=100.0, resolution=0.0, density=0.01))
    expect_raises(lambda: student.break_even_resolution(-0.01), "ValueError",
                  what="break_even_resolution with a negative density", inputs=dict(density=-0.01))
