"""Exercise 4: Mahalanobis distance, the chi-square gate, and a Monte Carlo check of the gate.

Independent routes: d^2 through an explicit inverse (lmlib uses a Cholesky
factor); the closed form -2 ln(1 - p) of the 2-dof quantile and scipy's chi2
for other dofs; for the Monte Carlo estimate, a binomial interval around the
nominal confidence (the estimate is a count of n Bernoulli(p) trials over n).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ..spec import Exercise, expect_close, expect_raises, expect_true, seeded
from ._checks import as_scalar, random_spd

EXERCISE = Exercise(
    id="ex04",
    notebook="ex04_gating.ipynb",
    title="Mahalanobis gating",
    functions=("mahalanobis2", "chi2_gate", "gate_acceptance_rate"),
    forbidden=(
        "lmlib.mahalanobis2", "lmlib.gating.mahalanobis2", "lmlib.fusion.mahalanobis2",
        "lmlib.chi2_gate", "lmlib.gating.chi2_gate",
    ),
)

D2_HINT = "d^2 = y^T S^-1 y: solve S u = y and take y . u (S itself, not S^-1, is the argument)"

# z-score of a two-sided 99.99% interval: a correct estimate fails one check in ten thousand.
Z_9999 = 3.8906


def _d2(y, S):
    return float(y @ np.linalg.inv(S) @ y)


@EXERCISE.test(points=1)
def d2_worked_example(student):
    """mahalanobis2([3, 4], diag(9, 16)) is 1 + 1 = 2."""
    y, S = np.array([3.0, 4.0]), np.diag([9.0, 16.0])
    got = as_scalar(student.mahalanobis2(y, S), "mahalanobis2", inputs=dict(y=y, S=S))
    expect_close(got, 2.0, what="mahalanobis2", inputs=dict(y=y, S=S), hint=D2_HINT)


@EXERCISE.test(points=2)
def d2_random_correlated(student):
    """mahalanobis2 is right for random correlated S of sizes 1, 2 and 3, badly scaled included."""
    rng = seeded("ex04.d2")
    for m, cond in ((2, 5.0), (2, 1e4), (3, 50.0), (1, 1.0), (2, 100.0)):
        S = random_spd(rng, m, scale=rng.uniform(0.01, 4.0), cond=cond)
        y = rng.standard_normal(m) * 2.0
        got = as_scalar(student.mahalanobis2(y, S), "mahalanobis2", inputs=dict(y=y, S=S))
        expect_close(got, _d2(y, S), what="mahalanobis2", rtol=1e-6, atol=1e-9,
                     inputs=dict(y=y, S=S), hint=D2_HINT)


@EXERCISE.test(points=1)
def d2_stack_of_innovations(student):
    """mahalanobis2 of y with shape (N, m) returns N values, with one shared S or N of them."""
    rng = seeded("ex04.stack")
    y = rng.standard_normal((5, 2))
    S = random_spd(rng, 2, cond=20.0)
    want = np.array([_d2(v, S) for v in y])
    expect_close(student.mahalanobis2(y, S), want, what="mahalanobis2(y (5, 2), S (2, 2))",
                 rtol=1e-6, inputs=dict(y=y, S=S),
                 hint="one d^2 per row of y: e.g. np.einsum('ni,ni->n', y, solve(S, y.T).T)")
    Ss = np.stack([random_spd(rng, 2, cond=20.0) for _ in range(5)])
    want = np.array([_d2(v, s) for v, s in zip(y, Ss)])
    expect_close(student.mahalanobis2(y, Ss), want, what="mahalanobis2(y (5, 2), S (5, 2, 2))",
                 rtol=1e-6, inputs=dict(y=y), hint="row n of y goes with S[n]")


@EXERCISE.test(points=1, hidden=True)
def d2_rejects_indefinite_S(student):
    """mahalanobis2 raises ValueError for an S that is not positive-definite."""
    y = np.array([1.0, 0.5])
    for S in (np.array([[1.0, 2.0], [2.0, 1.0]]), np.array([[1.0, 0.0], [0.0, -1.0]])):
        expect_raises(lambda S=S: student.mahalanobis2(y, S), "ValueError",
                      what="mahalanobis2 with an indefinite S", inputs=dict(y=y, S=S),
                      hint="a Cholesky factorisation fails exactly when S is not positive-"
                           "definite (np.linalg.LinAlgError): turn that into a ValueError")


@EXERCISE.test(points=2)
def gate_values(student):
    """chi2_gate(p, 2) = -2 ln(1 - p), and matches the chi-square quantile for 1 and 3 dof."""
    for p in (0.5, 0.9, 0.95, 0.99, 0.999):
        got = as_scalar(student.chi2_gate(p, 2), "chi2_gate", inputs=dict(confidence=p, dof=2))
        expect_close(got, -2.0 * np.log1p(-p), what="chi2_gate", rtol=1e-7,
                     inputs=dict(confidence=p, dof=2),
                     hint="the gate is the chi-square quantile: scipy.stats.chi2.ppf(p, dof)")
    for p, k in ((0.95, 1), (0.99, 3), (0.9, 4)):
        got = as_scalar(student.chi2_gate(p, k), "chi2_gate", inputs=dict(confidence=p, dof=k))
        expect_close(got, stats.chi2.ppf(p, k), what="chi2_gate", rtol=1e-7,
                     inputs=dict(confidence=p, dof=k), hint="use dof, do not assume 2")


@EXERCISE.test(points=1)
def gate_default_dof_and_bad_confidence(student):
    """chi2_gate(0.99) uses 2 dof by default; confidences outside (0, 1) raise ValueError."""
    got = as_scalar(student.chi2_gate(0.99), "chi2_gate(0.99)")
    expect_close(got, -2.0 * np.log(0.01), what="chi2_gate(0.99)", rtol=1e-7)
    for p in (0.0, 1.0, 1.5, -0.1):
        expect_raises(lambda p=p: student.chi2_gate(p, 2), "ValueError",
                      what=f"chi2_gate({p})", hint="check 0 < confidence < 1 first")


def _rate(student, S, p, n, seed):
    inputs = dict(S=S, confidence=p, n_samples=n, seed=seed)
    return as_scalar(student.gate_acceptance_rate(S, p, n, seed), "gate_acceptance_rate",
                     inputs=inputs), inputs


@EXERCISE.test(points=3)
def acceptance_rate_within_binomial_interval(student):
    """The Monte Carlo rate lies in the 99.99% binomial interval around the confidence."""
    rng = seeded("ex04.rate")
    cases = ((2, 0.99, 1.0), (2, 0.9, 1e4), (2, 0.5, 30.0), (3, 0.95, 100.0), (2, 0.75, 1e6))
    for k, (m, p, cond) in enumerate(cases):
        S = random_spd(rng, m, scale=rng.uniform(0.001, 10.0), cond=cond)
        n = 20000
        got, inputs = _rate(student, S, p, n, seed=100 + k)
        half = Z_9999 * np.sqrt(p * (1.0 - p) / n) + 1.0 / n
        expect_true(abs(got - p) <= half,
                    f"gate_acceptance_rate: {got:.4f} lies outside the 99.99% binomial interval "
                    f"[{p - half:.4f}, {p + half:.4f}] around the confidence {p}",
                    inputs=inputs,
                    hint="draw y ~ N(0, S) (not N(0, I)), compute d^2 with S, and count "
                         "d^2 <= chi2_gate(confidence, dof) with dof = S.shape[0]")


@EXERCISE.test(points=1)
def acceptance_rate_is_a_fraction_of_n(student):
    """With n samples the rate is a count over n: n = 1 gives 0 or 1, n = 7 a multiple of 1/7."""
    S = np.diag([0.04, 0.001])
    for n in (1, 7, 13, 50):
        got, inputs = _rate(student, S, 0.9, n, seed=3)
        count = got * n
        expect_true(0.0 <= got <= 1.0 and abs(count - round(count)) < 1e-9,
                    f"gate_acceptance_rate: {got!r} is not k/{n} for an integer k in [0, {n}]",
                    inputs=inputs, hint="draw exactly n_samples innovations")


@EXERCISE.test(points=1)
def acceptance_rate_follows_the_seed(student):
    """The same seed gives the same rate; different seeds give different rates."""
    S = np.array([[0.5, 0.2], [0.2, 0.3]])
    first, inputs = _rate(student, S, 0.9, 400, seed=11)
    again, _ = _rate(student, S, 0.9, 400, seed=11)
    expect_true(first == again, f"gate_acceptance_rate: seed 11 gave {first} and then {again}",
                inputs=inputs, hint="use numpy.random.default_rng(seed) and nothing else random")
    rates = {first} | {_rate(student, S, 0.9, 400, seed=s)[0] for s in (12, 13, 14, 15, 16)}
    expect_true(len(rates) > 1, f"gate_acceptance_rate gave {first} for six different seeds",
                inputs=inputs, hint="seed the generator with the seed argument")


@EXERCISE.test(points=1, hidden=True)
def acceptance_rate_rejects_bad_arguments(student):
    """gate_acceptance_rate raises ValueError for n_samples < 1 or a confidence outside (0, 1)."""
    S = np.eye(2)
    for args in ((S, 0.9, 0, 1), (S, 1.2, 100, 1)):
        expect_raises(lambda args=args: student.gate_acceptance_rate(*args), "ValueError",
                      what="gate_acceptance_rate with a bad argument",
                      inputs=dict(confidence=args[1], n_samples=args[2]))


@EXERCISE.test(points=1, hidden=True)
def acceptance_rate_tracks_the_confidence(student):
    """Lowering the confidence lowers the rate: a gate that ignores its confidence fails here."""
    S = np.diag([2.0, 0.5])
    rates = [_rate(student, S, p, 5000, seed=21)[0] for p in (0.3, 0.6, 0.9)]
    expect_true(rates[0] < rates[1] < rates[2],
                f"gate_acceptance_rate at confidences 0.3, 0.6, 0.9 gave {rates}",
                hint="the threshold is chi2_gate(confidence, dof), recomputed for each call")
