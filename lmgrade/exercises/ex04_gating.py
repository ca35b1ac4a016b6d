"""Exercise 4: Mahalanobis distance, the chi-square gate, and a Monte Carlo check of the gate.

Independent routes: d^2 through an explicit inverse (lmlib uses a Cholesky
factor); the closed form -2 ln(1 - p) of the 2-dof quantile and scipy's chi2
for other dofs; for the Monte Carlo estimate, a binomial interval around the
nominal confidence (the estimate is a count of n Bernoulli(p) trials over n).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ..spec import BAD_INPUT, Exercise, expect_close, expect_raises, expect_true, seeded, show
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
# False-alarm probability of each check of the spread test (two checks: at most 2e-4 in all).
ALPHA = 1e-4


def spread_bounds(k: int, n: int, p: float, alpha: float = ALPHA):
    """Acceptance bounds of the spread test for ``k`` runs of ``n`` draws at confidence ``p``.

    Returns ``(lo, hi, v_lo, v_hi)``: the total count of the k runs must lie in
    [lo, hi] (exact Binomial(k n, p) quantiles, false alarm <= alpha) and the sample
    variance of the k counts in [v_lo, v_hi] (sigma^2 chi2(k - 1) / (k - 1) with
    sigma^2 = n p (1 - p), false alarm alpha under the normal approximation).
    """
    lo, hi = stats.binom.ppf(alpha / 2, k * n, p), stats.binom.isf(alpha / 2, k * n, p)
    sigma2 = n * p * (1.0 - p)
    v_lo = sigma2 * stats.chi2.ppf(alpha / 2, k - 1) / (k - 1)
    v_hi = sigma2 * stats.chi2.isf(alpha / 2, k - 1) / (k - 1)
    return float(lo), float(hi), float(v_lo), float(v_hi)


#: The spread test's setting: 50 seeds of 200 draws at confidence 0.8.
SPREAD = dict(p=0.8, n=200, seeds=range(1000, 1050))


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


@EXERCISE.test(points=1, requires=("d2_random_correlated",), why=BAD_INPUT)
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
    got = as_scalar(student.chi2_gate(0.99), "chi2_gate(0.99)", inputs=dict(confidence=0.99))
    expect_close(got, -2.0 * np.log(0.01), what="chi2_gate(0.99)", rtol=1e-7,
                 inputs=dict(confidence=0.99), hint="dof=2 is the default (range and bearing)")
    for p in (0.0, 1.0, 1.5, -0.1):
        expect_raises(lambda p=p: student.chi2_gate(p, 2), "ValueError",
                      what=f"chi2_gate({p}, 2)", inputs=dict(confidence=p, dof=2),
                      hint="check 0 < confidence < 1 first")


def _rate(student, S, p, n, seed):
    inputs = dict(S=S, confidence=p, n_samples=n, seed=seed)
    return as_scalar(student.gate_acceptance_rate(S, p, n, seed), "gate_acceptance_rate",
                     inputs=inputs), inputs


# The Monte Carlo's tests pay only with the spread test: a closed form such as
# round(p n) / n passes each of them, and only the spread tells it from random draws.
MC = ("acceptance_rate_spread_is_binomial",)
MC_WHY = ("a rate from a formula in the confidence passes this check alone; it counts once the "
          "rate comes from random draws")


@EXERCISE.test(points=3, requires=MC, why=MC_WHY)
def acceptance_rate_within_binomial_interval(student):
    """The Monte Carlo rate lies in the 99.99% binomial interval around the confidence."""
    rng = seeded("ex04.rate")
    cases = ((2, 0.99, 1.0), (2, 0.9, 1e4), (2, 0.5, 30.0), (3, 0.95, 100.0), (2, 0.75, 1e6))
    for k, (m, p, cond) in enumerate(cases):
        S = random_spd(rng, m, scale=rng.uniform(0.001, 10.0), cond=cond)
        n = 20000
        got, inputs = _rate(student, S, p, n, seed=100 + k)
        half = Z_9999 * np.sqrt(p * (1.0 - p) / n) + 1.0 / n
        # What a gate with the default 2 dof accepts of m-dimensional innovations.
        p_two = float(stats.chi2.cdf(stats.chi2.ppf(p, 2), m))
        if m != 2 and abs(got - p_two) <= half:
            hint = (f"S is {m} x {m} here, so d^2 has {m} degrees of freedom: the gate is "
                    f"chi2_gate(confidence, dof) with dof = S.shape[0] = {m}, not the default 2 "
                    f"(which accepts {p_two:.4f} of them)")
        else:
            hint = ("draw y ~ N(0, S) (not N(0, I)), compute d^2 with S, and count "
                    "d^2 <= chi2_gate(confidence, dof) with dof = S.shape[0]")
        expect_true(abs(got - p) <= half,
                    f"gate_acceptance_rate: {got:.4f} lies outside the 99.99% binomial interval "
                    f"[{p - half:.4f}, {p + half:.4f}] around the confidence {p}",
                    inputs=inputs, hint=hint)


@EXERCISE.test(points=1, requires=MC, why=MC_WHY)
def acceptance_rate_is_a_fraction_of_n(student):
    """With n samples the rate is a count over n: n = 1 gives 0 or 1, n = 7 a multiple of 1/7."""
    S = np.diag([0.04, 0.001])
    for n in (1, 7, 13, 50):
        got, inputs = _rate(student, S, 0.9, n, seed=3)
        count = got * n
        expect_true(0.0 <= got <= 1.0 and abs(count - round(count)) < 1e-9,
                    f"gate_acceptance_rate: {show(got)} is not k/{n} for an integer k in [0, {n}]",
                    inputs=inputs, hint="draw exactly n_samples innovations")


@EXERCISE.test(points=1, requires=MC, why=MC_WHY)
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


@EXERCISE.test(points=2)
def acceptance_rate_spread_is_binomial(student):
    """Over 50 seeds the counts k = n * rate scatter like Binomial(n, p) draws, not less.

    With a correct Monte Carlo each seed's count is an independent Binomial(n, p)
    draw (whatever S: d^2 of y ~ N(0, S) is chi-square).  Two checks, each with a
    false-alarm probability of 1e-4 for a correct implementation (at most 2e-4 in
    all): the total count of the 50 runs lies in the central 1 - 1e-4 interval of
    Binomial(50 n, p) (exact quantiles); and the sample variance s^2 of the counts
    lies in the central 1 - 1e-4 interval of sigma^2 chi2(49) / 49, sigma^2 = n p (1 - p)
    (the normal approximation: the binomial's excess kurtosis, 1e-3 here, changes
    the variance of s^2 by under 3%).  A closed form such as round(p n) + seed % 2
    has the right mean but almost no spread and fails the second check.  A fake
    that draws the count itself from a binomial cannot be told apart this way.
    """
    S = np.array([[0.8, -0.3], [-0.3, 0.25]])
    p, n, seeds = SPREAD["p"], SPREAD["n"], SPREAD["seeds"]
    counts = []
    for seed in seeds:
        got, inputs = _rate(student, S, p, n, seed)
        count = got * n
        expect_true(0.0 <= got <= 1.0 and abs(count - round(count)) < 1e-6,
                    f"gate_acceptance_rate: {show(got)} is not k/{n} for an integer k in [0, {n}]",
                    inputs=inputs, hint="draw exactly n_samples innovations")
        counts.append(round(count))
    counts = np.array(counts, dtype=float)
    k = len(counts)
    inputs = dict(S=S, confidence=p, n_samples=n, seeds=f"{seeds.start}, ..., {seeds.stop - 1}")
    lo, hi, v_lo, v_hi = spread_bounds(k, n, p)
    total = int(counts.sum())
    expect_true(lo <= total <= hi,
                f"gate_acceptance_rate: the {k} runs accepted {total} of {k * n} draws in all, "
                f"outside [{lo:g}, {hi:g}], the 99.99% range of Binomial({k * n}, {p})",
                inputs=inputs, hint="count d^2 <= chi2_gate(confidence, dof) over draws y ~ N(0, S)")
    sigma2 = n * p * (1.0 - p)
    s2 = float(np.var(counts, ddof=1))
    expect_true(v_lo <= s2 <= v_hi,
                f"gate_acceptance_rate: over {k} seeds the counts n * rate have variance "
                f"{s2:.4g}; Binomial({n}, {p}) draws have variance {sigma2:g}, and a sample of "
                f"{k} lies in [{v_lo:.4g}, {v_hi:.4g}] but once in 10,000 (counts: "
                f"{show(counts.astype(int))})",
                inputs=inputs,
                hint="the rate must come from n_samples random draws y ~ N(0, S), seeded with "
                     "numpy.random.default_rng(seed), not from a formula in the confidence")


@EXERCISE.test(points=1, requires=MC + ("acceptance_rate_within_binomial_interval",), why=BAD_INPUT)
def acceptance_rate_rejects_bad_arguments(student):
    """gate_acceptance_rate raises ValueError for n_samples < 1 or a confidence outside (0, 1)."""
    S = np.eye(2)
    for args in ((S, 0.9, 0, 1), (S, 1.2, 100, 1)):
        expect_raises(lambda args=args: student.gate_acceptance_rate(*args), "ValueError",
                      what="gate_acceptance_rate with a bad argument",
                      inputs=dict(S=S, confidence=args[1], n_samples=args[2], seed=args[3]))


@EXERCISE.test(points=1, requires=MC, why=MC_WHY)
def acceptance_rate_tracks_the_confidence(student):
    """Lowering the confidence lowers the rate: a gate that ignores its confidence fails here."""
    S = np.diag([2.0, 0.5])
    rates = [_rate(student, S, p, 5000, seed=21)[0] for p in (0.3, 0.6, 0.9)]
    expect_true(rates[0] < rates[1] < rates[2],
                f"gate_acceptance_rate at confidences 0.3, 0.6, 0.9 gave {show(rates)}",
                inputs=dict(S=S, n_samples=5000, seed=21),
                hint="the threshold is chi2_gate(confidence, dof), recomputed for each call")
