r"""A landmark mapper for dense worlds: the lesson's mapper plus map management.

The lesson's mapper (:func:`lmlib.map_landmarks`) takes each measurement on its
own, sends it to the nearest landmark in :math:`d^2` if that passes the gate,
and otherwise starts a landmark with covariance :math:`\sigma_0^2\mathbf{I}`.
As the world gets dense this goes wrong in a few distinct ways, and each has
its own remedy here, switched on independently through :class:`MapperOptions`
so that its effect can be measured alone:

``association="assignment"`` -- exclusive association within a scan.
    One landmark produces at most one return per scan, so the measurements of
    a scan are assigned jointly: minimise
    :math:`\sum_{(j,i)\,\text{paired}} d^2_{ji} + \gamma\,\#\{\text{unpaired}\}`
    over one-to-one pairings with every paired :math:`d^2_{ji} \le \gamma`
    (:math:`\gamma` the gate), an optimal assignment problem
    :cite:`kuhn1955hungarian` solved by ``scipy.optimize.linear_sum_assignment``.
    An unpaired measurement starts a landmark, exactly as a measurement that
    misses the gate does in the lesson's mapper.

``association="jcbb"`` -- the optimum that joint compatibility branch and bound
    :cite:`neira2001jcbb` searches for: the largest set of one-to-one pairings,
    each inside the individual gate, whose *joint* innovation passes
    :math:`\chi^2_{2k}` (k pairings), ties broken by the smaller joint :math:`d^2`.
    With known poses the joint :math:`d^2` is the sum of the pairs' :math:`d^2`,
    and the optimum is found exactly in polynomial time by min-cost
    k-matchings (:func:`_jcbb`, where the argument is written out) instead of
    by a branch and bound.

``jacobian_init=True`` -- a new landmark gets
    :math:`\boldsymbol{\Sigma}_{\text{init}} = \mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top`
    (:func:`lmlib.init_landmark`) instead of :math:`\sigma_0^2\mathbf{I}`.

``tentative=True`` -- a new landmark is *tentative* until it has been seen
    ``confirm_hits`` (M) times within its first ``confirm_chances`` (N)
    chances; one that uses up its N chances unconfirmed is pruned, and so is
    one still unconfirmed when the run ends.  A *chance* is a scan in which the
    landmark was re-observed, or in which the predicted measurement of its mean,
    :math:`\mathbf{h}(\mathbf{x}, \boldsymbol{\mu})`, lies inside the sensor's
    range and field of view by a margin of three standard deviations of a
    once-seen landmark's predicted measurement, :math:`\sqrt{2R_{rr}}` in range and
    :math:`\sqrt{2R_{\varphi\varphi}}` in bearing (:func:`_in_view`).  The margin is
    that of the *sensor*, not of the landmark's covariance: a landmark's mean is
    where a measurement put it, within the measurement's noise, whatever prior
    covariance the mapper gave it, and with the lesson's
    :math:`\sigma_0 = 1.5` m a margin of :math:`3\sqrt{S}` would need
    :math:`\hat r > 4.5` m and :math:`\hat r \le 3.5` m at once, so that no scan
    would ever count.  Confirmed landmarks are never pruned by this rule: a
    missed detection costs them nothing.  When a return could go to a confirmed
    or to a tentative landmark, the confirmed one has precedence (the association
    runs on confirmed landmarks first, then on tentative ones with the returns
    left over).  This is what removes clutter (false alarms), which is almost
    never seen twice in the same place.

``prune_sigma=s`` -- prune landmarks with persistently high uncertainty.
    A landmark whose position standard deviation
    :math:`\sqrt{\lambda_{\max}(\boldsymbol{\Sigma})}` is still above ``s`` metres
    after ``confirm_chances`` chances (counted as for ``tentative``) is pruned:
    the sensor had that many opportunities to improve it and did not.  It is
    the lesson's "remove landmarks with persistently high uncertainty", and it
    applies to every landmark, tentative or confirmed.

``merge=True`` -- after each scan, every landmark the scan touched is tested
    against its neighbours: if :math:`(\boldsymbol{\mu}_a-\boldsymbol{\mu}_b)^\top
    (\boldsymbol{\Sigma}_a+\boldsymbol{\Sigma}_b)^{-1}(\boldsymbol{\mu}_a-\boldsymbol{\mu}_b)
    \le` ``merge_gate`` the two are fused (:func:`lmlib.fuse_gaussians`).  Only
    estimates whose covariance describes their error are tested: a landmark
    qualifies once it has absorbed a measurement by an EKF update (count >= 2),
    or from its first sighting with ``jacobian_init``.  A fresh landmark of the
    lesson's mapper still carries :math:`\sigma_0^2\mathbf{I}`, and against it a
    well-mapped landmark up to :math:`\sqrt{13.82 \times 2.25} \approx 5.6` m away
    passes the test.  Two landmarks that took
    two different measurements of one scan are two objects (a sensor returns one
    echo per object) and are never merged.  The fusion assumes the two estimates
    independent, true here because each absorbed different measurements from
    exactly known poses.  With ``tentative``, at least one of the two must be
    confirmed.

``error_correlation=(rho_r, rho_phi)`` -- keep covariances honest when errors are
    correlated in time.  The EKF treats every measurement as independent, so after
    n sightings a landmark's variance is about :math:`\sigma^2/n`.  If the error of
    one landmark seen by one sensor is instead an AR(1) process with lag-one
    correlation :math:`\rho` between consecutive scans (a real camera: 0.95 in
    range, 0.7 in bearing at 0.24 s), the error of the mean of n consecutive
    sightings has variance :math:`\sigma^2 f(n)/n` with

    .. math::
        f(n) = \frac{1+\rho}{1-\rho} - \frac{2\rho\,(1-\rho^n)}{n\,(1-\rho)^2}

    (the sum :math:`n^{-2}\sum_{i,j}\rho^{|i-j|}`), i.e. the n sightings are worth
    :math:`n_{\text{eff}}(n) = n/f(n)` independent ones, about :math:`n/39` for
    :math:`\rho = 0.95`: the covariance shrinks 39 times too fast and the landmark
    becomes overconfident (on real data: sigma 2 mm, error 34 mm after 1000 detections).
    The safeguard gives the n-th sighting of a run the noise
    :math:`\kappa_n\mathbf{R}`, per component (:math:`\mathbf{D}\mathbf{R}\mathbf{D}`,
    :math:`\mathbf{D} = \operatorname{diag}(\sqrt{\kappa_{n,r}}, \sqrt{\kappa_{n,\varphi}})`),
    with :math:`\kappa_n = 1/(n_{\text{eff}}(n) - n_{\text{eff}}(n-1))`, so that the
    information after n sightings from one viewpoint is :math:`n_{\text{eff}}(n)/\sigma^2`,
    the information of the correlated data (:func:`inflation_factors`; :math:`\kappa_1 = 1`,
    :math:`\kappa_2 = (1+\rho)/(1-\rho)`, and :math:`\kappa_n \to (1+\rho)/(1-\rho)`).
    A run ends when the landmark goes unseen for as many scans as make
    :math:`\rho^{\text{gap}} < 0.05`; the next sighting starts a new run (errors that far
    apart are nearly independent).  Only the update and the information it adds are
    inflated: association still gates with the sensor's own R plus the (now honest)
    landmark covariance.  It is an approximation: the viewpoint changes along a run
    and the weights are not exactly the sample mean's; ``tests/test_robust.py``
    checks that it brings NEES back inside its band on correlated simulated data.

``prune_unseen=True`` -- forget landmarks the sensor stopped seeing.  A landmark
    missed in view for more consecutive chances than it has measurements (and at
    least ``confirm_chances``) is pruned, even if confirmed: the evidence against
    it has outgrown the evidence for it.  Correlated heavy tails make this needed:
    a burst of bad detections of one landmark (a partial occlusion lasting
    seconds) is offset from it consistently and builds a confirmed, static ghost,
    which stops being seen when the burst ends.  A real landmark with hundreds of
    sightings survives any such burst, during which its returns went to the ghost.

``confirm_span=S`` -- moving objects cannot confirm.  A walker re-seen from
    nearby poses a few scans apart gates with its own tentative landmark and would
    pass M-of-N.  With ``confirm_span`` a tentative landmark is confirmed only by a
    hit at least S scans after its birth whose point :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`
    is still consistent with the birth estimate: :math:`d^2` of the difference, with
    covariance :math:`\boldsymbol{\Sigma}_{\text{birth}} + \mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top`,
    within ``gate`` (a static check across a time gap: a walker has moved by then, a
    landmark has not).  One that fails the check is pruned (its later returns start
    a fresh tentative landmark); M-of-N still prunes one with too few hits.

The sensor
----------
Counting chances needs the sensor's range and field of view.  They are
``max_range`` and ``fov`` of the run: keyword arguments of
:func:`map_landmarks_robust`, else those of :class:`MapperOptions` (which
:func:`sensor_options` sets).  Given by neither, a run with a constant R (the
lesson's runs) uses the lesson's sensor (8 m, 140 degrees), and a run with a
noise model (a real sensor) refuses to guess, so that no real run counts chances
with the lesson's camera by accident.
:func:`sensor_options` is the recipe for a real sensor.

With the default options the mapper is the lesson's algorithm and gives the
same map as :func:`lmlib.map_landmarks`.

Cost
----
The map is kept in a :class:`lmlib.spatial_index.GridIndex`, updated as landmarks
are added, moved, merged and pruned; the bound on the covariances' largest
eigenvalue is kept as a running maximum; the tentative landmarks are a set
updated as they are born, confirmed and pruned.  A scan therefore touches only
the landmarks within the proven gate radius (:func:`lmlib.spatial_index.gate_radius`)
of its measurements, within the sensor's range (to count chances), and within the
proven merge radius of the landmarks it touched: its cost depends on the local
density of the map, not on its size.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np

from ._validation import ArgumentTypeError
from .association import _innovations
from .ekf import _update
from .fusion import fuse_gaussians
from .gating import chi2_gate, mahalanobis2
from .initialization import init_landmark
from .jacobians import inverse_jacobians
from .maptypes import LESSON_GATE, LESSON_SIGMA0, LandmarkMap, check_scans
from .noise import NoiseModel, as_noise
from .sensor import inverse_range_bearing, range_bearing
from .spatial_index import SAFETY, GridIndex, _gate_radius, max_eigenvalue
from .worlds import LESSON_FOV, LESSON_MAX_RANGE

# The lesson's settings, from their homes.
_LESSON_GATE = LESSON_GATE
_LESSON_SIGMA0 = LESSON_SIGMA0
_LESSON_MAX_RANGE = float(LESSON_MAX_RANGE)
_LESSON_FOV = float(LESSON_FOV)

ASSOCIATIONS = ("nearest", "assignment", "jcbb")

# Landmark states.
_DEAD, _TENTATIVE, _CONFIRMED = -1, 0, 1

def _sensor(opt, max_range, fov, required):
    """The run's sensor range and field of view: the arguments, else the options, else
    the lesson's (refused when ``required``: a noise model that counts chances)."""
    mr = max_range if max_range is not None else opt.max_range
    fv = fov if fov is not None else opt.fov
    if (mr is None or fv is None) and required:
        raise ValueError("max_range and fov must be given (to map_landmarks_robust or in the "
                         "MapperOptions, e.g. from lmlib.sensor_options) when R is a noise model "
                         "and the options count chances (tentative or prune_sigma): the lesson's "
                         "sensor is not assumed for a real one")
    if max_range is not None:
        _check_number(max_range, "max_range")
    if fov is not None:
        _check_number(fov, "fov")
        if fov > 2 * np.pi:
            raise ValueError(f"fov is a full field of view in radians and must be <= 2 pi, "
                             f"got {fov!r}")
    return (_LESSON_MAX_RANGE if mr is None else float(mr)), (_LESSON_FOV if fv is None else float(fv))


# Standard deviations of margin in the "could the sensor have seen it" test.
_VIEW_SIGMAS = 3.0

# Where a pruned or merged landmark's point is parked in the grid index: a cell no
# query near the mapped area visits, so dead landmarks cost nothing.
_GRAVEYARD = 1e15


def _check_number(value, name, *, integer=False):
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ArgumentTypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    if integer and not isinstance(value, (numbers.Integral, np.integer)):
        raise ArgumentTypeError(f"{name} must be an integer >= 1, got {value!r}")
    if not np.isfinite(value) or value <= 0:
        kind = "an integer >= 1" if integer else "a finite number > 0"
        raise ValueError(f"{name} must be {kind}, got {value!r}")


@dataclass(frozen=True)
class MapperOptions:
    """Configuration of :func:`map_landmarks_robust`; the defaults are the lesson's mapper.

    Attributes
    ----------
    gate : float > 0
        Threshold on the innovation's d^2 (default the lesson's 9.21).
    sigma0 : float > 0
        Standard deviation (metres) of a new landmark's constant covariance,
        used unless ``jacobian_init``.
    association : {"nearest", "assignment", "jcbb"}
        ``"nearest"``: each measurement in turn to its nearest landmark (the lesson's);
        ``"assignment"``: optimal one-to-one assignment within each scan;
        ``"jcbb"``: the joint-compatibility optimum within each scan.
    jcbb_confidence : float in (0, 1)
        Confidence of the joint chi-square test of ``"jcbb"``.
    jacobian_init : bool
        New landmarks get ``G_z R G_z^T`` instead of ``sigma0^2 I``.
    tentative : bool
        New landmarks must be confirmed by ``confirm_hits`` sightings within
        ``confirm_chances`` chances, or they are pruned.
    confirm_hits, confirm_chances : int >= 1
        M and N of the M-of-N confirmation (``confirm_hits <= confirm_chances``);
        N is also the number of chances after which ``prune_sigma`` applies.
    prune_sigma : float > 0 or None
        Prune a landmark whose ``sqrt(lambda_max(Sigma))`` (metres) is still above
        this after ``confirm_chances`` chances; ``None`` (default) never does.
    merge : bool
        Fuse landmarks whose difference passes ``merge_gate``.
    merge_gate : float > 0
        Threshold on the d^2 of the difference of two estimates.  The default,
        chi-square(2) at 0.999 (13.82), is looser than the association gate:
        the test is repeated every scan a pair is in view, and a duplicate is
        usually born from a measurement in the tail of the noise, so its early
        estimate is off by more than its covariance says; co-observation, not
        the gate, is what keeps two close true landmarks apart.
    max_range, fov : float > 0 or None
        The sensor's range (metres) and full field of view (radians), used to
        count chances.  ``None`` (default): not given here; then the run's (keyword
        arguments of :func:`map_landmarks_robust`), else the lesson's sensor (8 m,
        140 degrees) for a constant R, and a ValueError for a noise model.
    error_correlation : (float, float) in [0, 1) or None
        Lag-one correlations (range, bearing) of a landmark's errors between
        consecutive scans; the covariance safeguard (module text).  ``None``: off.
    confirm_span : int >= 1 or None
        Scans between a tentative landmark's birth and the static-consistent hit
        that may confirm it (module text).  ``None``: off (M-of-N alone).
    prune_unseen : bool
        Prune a landmark, confirmed or not, missed in view for more consecutive
        chances than it has measurements (and at least ``confirm_chances``).
    """

    gate: float = _LESSON_GATE
    sigma0: float = _LESSON_SIGMA0
    association: str = "nearest"
    jcbb_confidence: float = 0.99
    jacobian_init: bool = False
    tentative: bool = False
    confirm_hits: int = 3
    confirm_chances: int = 5
    prune_sigma: float | None = None
    merge: bool = False
    merge_gate: float = chi2_gate(0.999, 2)
    max_range: float | None = None
    fov: float | None = None
    error_correlation: tuple | None = None
    confirm_span: int | None = None
    prune_unseen: bool = False

    def __post_init__(self):
        for name in ("gate", "sigma0", "merge_gate"):
            _check_number(getattr(self, name), f"options.{name}")
        for name in ("max_range", "fov", "prune_sigma"):
            if getattr(self, name) is not None:
                _check_number(getattr(self, name), f"options.{name}")
        if self.confirm_span is not None:
            _check_number(self.confirm_span, "options.confirm_span", integer=True)
        if self.error_correlation is not None:
            rho = self.error_correlation
            if not (isinstance(rho, (tuple, list)) and len(rho) == 2):
                raise ArgumentTypeError(f"options.error_correlation must be a (range, bearing) "
                                        f"pair of correlations or None, got {rho!r}")
            for x in rho:
                if isinstance(x, bool) or not isinstance(x, (numbers.Real, np.floating)):
                    raise ArgumentTypeError(f"options.error_correlation must hold numbers, "
                                            f"got {rho!r}")
                if not 0.0 <= x < 1.0:
                    raise ValueError(f"options.error_correlation must hold correlations in "
                                     f"[0, 1), got {rho!r}")
        if self.fov is not None and self.fov > 2 * np.pi:
            raise ValueError(f"options.fov is a full field of view in radians and must be "
                             f"<= 2 pi, got {self.fov!r}")
        for name in ("confirm_hits", "confirm_chances"):
            _check_number(getattr(self, name), f"options.{name}", integer=True)
        if self.confirm_hits > self.confirm_chances:
            raise ValueError(f"options.confirm_hits (M = {self.confirm_hits}) must not exceed "
                             f"options.confirm_chances (N = {self.confirm_chances})")
        if not isinstance(self.association, str):
            raise ArgumentTypeError(f"options.association must be one of {ASSOCIATIONS}, "
                            f"got {type(self.association).__name__}")
        if self.association not in ASSOCIATIONS:
            raise ValueError(f"options.association must be one of {ASSOCIATIONS}, "
                             f"got {self.association!r}")
        c = self.jcbb_confidence
        if isinstance(c, bool) or not isinstance(c, (numbers.Real, np.floating)):
            raise ArgumentTypeError(f"options.jcbb_confidence must be a number in (0, 1), got {c!r}")
        if not 0 < c < 1:
            raise ValueError(f"options.jcbb_confidence must lie strictly between 0 and 1, "
                             f"got {c!r}")
        for name in ("jacobian_init", "tentative", "merge", "prune_unseen"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ArgumentTypeError(f"options.{name} must be True or False, "
                                f"got {getattr(self, name)!r}")

    def describe(self) -> str:
        """The switches that differ from the lesson's mapper, e.g. ``"assignment+merge"``."""
        parts = [] if self.association == "nearest" else [self.association]
        parts += [f.name for f in fields(self)
                  if f.name in ("jacobian_init", "tentative", "merge", "prune_unseen")
                  and getattr(self, f.name)]
        if self.prune_sigma is not None:
            parts.append(f"prune_sigma={self.prune_sigma:g}")
        if self.error_correlation is not None:
            parts.append("decorrelated")
        if self.confirm_span is not None:
            parts.append(f"span={self.confirm_span}")
        return "+".join(parts) or "lesson"


#: Every remedy switched on: exclusive assignment, Jacobian initialisation,
#: M-of-N confirmation with pruning, and merging.
ROBUST = MapperOptions(association="assignment", jacobian_init=True, tentative=True, merge=True)


class _State:
    """The map while it is being built: parallel arrays grown by doubling, a grid
    index of the means, the running eigenvalue bound and the set of tentative ids."""

    def __init__(self, cell_size, capacity=256):
        self.n = 0
        self.means = np.empty((capacity, 2))
        self.covs = np.empty((capacity, 2, 2))
        self.counts = np.zeros(capacity, np.int64)
        self.hits = np.zeros(capacity, np.int64)
        self.chances = np.zeros(capacity, np.int64)
        self.born = np.zeros(capacity, np.int64)   # scan of the first sighting
        self.run = np.zeros(capacity, np.int64)    # sightings in the current correlated run
        self.last = np.zeros(capacity, np.int64)   # scan of the latest sighting
        self.misses = np.zeros(capacity, np.int64)  # consecutive chances without a hit
        self.birth = np.empty((capacity, 2, 3))    # first estimate: mean | covariance
        self.status = np.full(capacity, _DEAD, np.int64)
        self.parent = np.arange(capacity)  # union-find: where a merged landmark went
        self.scan = 0                      # index of the scan being processed
        self.distinct: list[set] = []      # landmarks proven to be other objects
        self.tentative: set[int] = set()
        self.index = GridIndex(cell_size)
        # Largest eigenvalue of any covariance ever stored: a bound on every current one.
        self.lam = 0.0

    def add(self, mu, Sigma, status) -> int:
        if self.n == len(self.means):
            grow = len(self.means)
            self.means = np.concatenate([self.means, np.empty((grow, 2))])
            self.covs = np.concatenate([self.covs, np.empty((grow, 2, 2))])
            for name in ("counts", "hits", "chances", "born", "run", "last", "misses"):
                setattr(self, name, np.concatenate([getattr(self, name), np.zeros(grow, np.int64)]))
            self.birth = np.concatenate([self.birth, np.empty((grow, 2, 3))])
            self.status = np.concatenate([self.status, np.full(grow, _DEAD, np.int64)])
            self.parent = np.concatenate([self.parent, np.arange(grow, 2 * grow)])
        i = self.n
        self.means[i], self.covs[i] = mu, Sigma
        self.counts[i] = self.hits[i] = self.chances[i] = self.run[i] = 1
        self.misses[i] = 0
        self.born[i] = self.last[i] = self.scan
        self.birth[i, :, 0], self.birth[i, :, 1:] = mu, Sigma
        self.status[i] = status
        if status == _TENTATIVE:
            self.tentative.add(i)
        self.distinct.append(set())
        self.index._insert(float(mu[0]), float(mu[1]))  # the index's id is i
        self.lam = max(self.lam, max_eigenvalue(Sigma))
        self.n += 1
        return i

    def set(self, i, mu, Sigma) -> None:
        self.means[i], self.covs[i] = mu, Sigma
        self.index._move(i, float(mu[0]), float(mu[1]))
        self.lam = max(self.lam, max_eigenvalue(Sigma))

    def kill(self, i) -> None:
        self.status[i] = _DEAD
        self.tentative.discard(i)
        self.index._move(i, _GRAVEYARD, _GRAVEYARD)

    def confirm(self, i) -> None:
        self.status[i] = _CONFIRMED
        self.tentative.discard(i)

    def near(self, x, y, radius) -> np.ndarray:
        """Sorted ids of the live landmarks within ``radius`` of (x, y)."""
        ids = self.index._query_disc(x, y, radius)
        return ids[self.status[ids] != _DEAD]

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return int(i)


def _new_landmark(pose, z, R, opt):
    """Mean g(x, z) and the initial covariance the options ask for."""
    if opt.jacobian_init:
        return init_landmark(pose, z, R)
    return inverse_range_bearing(pose, z), opt.sigma0**2 * np.eye(2)


def inflation_factor(rho, n) -> float:
    r"""The noise inflation :math:`\kappa_n` of the n-th sighting of a correlated run.

    .. math::
        \kappa_n = \frac{1}{n_{\text{eff}}(n) - n_{\text{eff}}(n-1)}, \qquad
        n_{\text{eff}}(n) = \frac{n}{f(n)}, \qquad
        f(n) = \frac{1+\rho}{1-\rho} - \frac{2\rho\,(1-\rho^n)}{n\,(1-\rho)^2},

    with :math:`n_{\text{eff}}(0) = 0`: n sightings whose errors are AR(1) with
    lag-one correlation :math:`\rho` carry the information of :math:`n_{\text{eff}}(n)`
    independent ones (see the module text).  :math:`\kappa_1 = 1` and
    :math:`\kappa_2 = (1+\rho)/(1-\rho)`; 1 for every n when :math:`\rho = 0`.

    Parameters
    ----------
    rho : float in [0, 1)
        Lag-one correlation between consecutive sightings.
    n : int >= 1
        Position of the sighting in its run.
    """
    def n_eff(m):
        if m == 0:
            return 0.0
        f = (1 + rho) / (1 - rho) - 2 * rho * (1 - rho**m) / (m * (1 - rho) ** 2)
        return m / f

    return 1.0 / (n_eff(n) - n_eff(n - 1))


_RUN_END = 0.05  # a run ends when the correlation across the gap falls below this


def _run_gap(rho) -> int:
    """Scans without a sighting after which a correlated run ends: rho^gap < 0.05."""
    top = max(rho)
    return 1 if top <= _RUN_END else int(math.ceil(math.log(_RUN_END) / math.log(top)))


def _inflated(R, rho, n):
    """``D R D`` with ``D = diag(sqrt(kappa_n(rho_r)), sqrt(kappa_n(rho_phi)))``."""
    d = np.sqrt([inflation_factor(float(rho[0]), n), inflation_factor(float(rho[1]), n)])
    return R * np.outer(d, d)


def _static(state, i, pose, z, R, gate) -> bool:
    r"""Whether the point of ``z`` is consistent with landmark i's birth estimate.

    :math:`d^2 = (\mathbf{g} - \boldsymbol{\mu}_b)^\top(\boldsymbol{\Sigma}_b +
    \mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top)^{-1}(\mathbf{g} - \boldsymbol{\mu}_b) \le`
    ``gate``, with :math:`\mathbf{g} = \mathbf{g}(\mathbf{x}, \mathbf{z})`.
    """
    g = inverse_range_bearing(pose, z)
    _, G_z = inverse_jacobians(pose, z)
    C = state.birth[i, :, 1:] + G_z @ R @ G_z.T
    return mahalanobis2(g - state.birth[i, :, 0], 0.5 * (C + C.T)) <= gate


def _absorb(state, i, pose, z, R, opt, new_status, updated, created) -> int:
    """EKF-update landmark ``i`` with ``z``, or start a new landmark from ``z`` when ``i < 0``.

    Records the index in ``updated`` or ``created`` and returns it.
    """
    if i >= 0:
        if opt.error_correlation is not None:
            # a new correlated run after a long gap; otherwise one more sighting of this run
            fresh = state.scan - state.last[i] > _run_gap(tuple(opt.error_correlation))
            state.run[i] = 1 if fresh else state.run[i] + 1
            R = _inflated(R, opt.error_correlation, int(state.run[i]))
        state.last[i] = state.scan
        mu, Sigma, _, _ = _update(state.means[i], state.covs[i], pose, z, R)
        state.set(i, mu, Sigma)
        state.counts[i] += 1
        updated.append(i)
        return i
    mu, Sigma = _new_landmark(pose, z, R, opt)
    i = state.add(mu, Sigma, new_status)
    created.append(i)
    return i


def _assign(d2, gate):
    """Optimal one-to-one pairing of measurements (rows) with landmarks (columns).

    Cost of pairing j with i: d2[j, i] if it passes the gate, forbidden
    otherwise; cost of leaving j unpaired: the gate.  Returns, per row, the
    paired column or -1.
    """
    m, c = d2.shape
    cost = np.full((m, c + m), np.inf)
    cost[:, :c] = np.where(d2 <= gate, d2, np.inf)
    cost[np.arange(m), c + np.arange(m)] = gate  # always feasible: every row can stay unpaired
    from scipy.optimize import linear_sum_assignment  # here: scipy.optimize costs ~0.5 s to import

    rows, cols = linear_sum_assignment(cost)
    out = np.full(m, -1, np.int64)
    real = cols < c
    out[rows[real]] = cols[real]
    return out


def _min_cost_k_matching(cost, k):
    """Min-cost one-to-one pairing of exactly ``k`` rows with ``k`` columns of ``cost``.

    ``cost`` is (m, c) with ``inf`` for a forbidden pair.  Padded with m - k columns
    of zeros, every row is assigned: at most m - k rows can take a zero column, so at
    least k take a real one, and at an optimum exactly k do (a real pair can always
    give its row to an unused zero column at no extra cost, the costs being >= 0).
    Returns (rows, cols, total) of the real pairs, or None when no k pairs exist.
    """
    m, c = cost.shape
    padded = np.concatenate([cost, np.zeros((m, m - k))], axis=1)
    from scipy.optimize import linear_sum_assignment

    try:
        rows, cols = linear_sum_assignment(padded)
    except ValueError:  # no assignment with finite cost: fewer than k disjoint pairs
        return None
    real = cols < c
    rows, cols = rows[real], cols[real]
    if len(rows) > k:  # zero-cost real pairs tied with the padding: drop the extras
        rows, cols = rows[:k], cols[:k]
    return rows, cols, float(cost[rows, cols].sum())


def _jcbb(d2, gate, confidence):
    r"""The joint-compatibility optimum of a scan's d^2 table, exactly.

    The problem JCBB :cite:`neira2001jcbb` solves: among one-to-one pairings of
    measurements (rows) with landmarks (columns), each pairing inside the
    individual ``gate``, whose joint innovation passes the chi-square test with
    2k degrees of freedom (k pairings), take one with the most pairings, and
    among those one with the smallest joint :math:`d^2`.

    With known poses the landmarks are independent of each other and of the
    measurement noise, so the joint innovation covariance is block diagonal and
    the joint :math:`d^2` of a pairing P is :math:`D(P) = \sum_{(j,i)\in P} d^2_{ji}`.
    Let :math:`c_k` be the smallest :math:`D(P)` over the gated pairings with
    :math:`|P| = k` (:math:`+\infty` if there is none), and :math:`\ell_k =
    \chi^2_{2k}(\text{confidence})`.  A jointly compatible pairing with k pairs
    exists if and only if :math:`c_k \le \ell_k` (if one exists its D is at least
    :math:`c_k`; conversely the minimiser itself passes).  So the most pairings
    possible is the largest k with :math:`c_k \le \ell_k`, found by trying k
    from :math:`\min(m, c)` downwards and stopping at the first that passes; and
    among the compatible pairings with that many pairs the smallest joint
    :math:`d^2` is :math:`c_k`, attained by the min-cost k-matching itself.
    No monotonicity of :math:`c_k` or :math:`\ell_k` is needed, since every k
    is examined from the top.  Each :math:`c_k` is one rectangular assignment
    problem (:func:`_min_cost_k_matching`), so a scan costs at most
    :math:`\min(m, c)` of them instead of a search that grows exponentially.
    When k = 0 is reached the scan pairs nothing.  ``tests/test_robust.py`` checks
    the result against enumeration of every pairing.

    Returns
    -------
    ndarray of int, shape (m,)
        The paired column of each row, or -1.
    """
    m, c = d2.shape
    out = np.full(m, -1, np.int64)
    gated = d2 <= gate
    rows_ok = np.flatnonzero(gated.any(axis=1))
    cols_ok = np.flatnonzero(gated.any(axis=0))
    if len(rows_ok) == 0:
        return out
    cost = np.where(gated, d2, np.inf)[np.ix_(rows_ok, cols_ok)]
    for k in range(min(len(rows_ok), len(cols_ok)), 0, -1):
        found = _min_cost_k_matching(cost, k)
        if found is None:
            continue
        rows, cols, total = found
        if total <= chi2_gate(confidence, 2 * k):
            out[rows_ok[rows]] = cols_ok[cols]
            return out
    return out


def _two_stage(d2, confirmed, gate, solve):
    """Assign returns to confirmed landmarks first, then the rest to tentative ones.

    Confirmed landmarks take precedence, as confirmed tracks do in tracking: a
    tentative landmark born from a false alarm next to a real landmark would
    otherwise compete for that landmark's returns, and, its covariance being
    the wider, often win them.
    """
    pick = np.full(d2.shape[0], -1, np.int64)
    conf_cols = np.flatnonzero(confirmed)
    tent_cols = np.flatnonzero(~confirmed)
    if len(conf_cols):
        p = solve(d2[:, conf_cols], gate)
        pick[p >= 0] = conf_cols[p[p >= 0]]
    rest = np.flatnonzero(pick < 0)
    if len(rest) and len(tent_cols):
        p = solve(d2[np.ix_(rest, tent_cols)], gate)
        pick[rest[p >= 0]] = tent_cols[p[p >= 0]]
    return pick


def _in_view(pose, means, R, max_range, fov, model=None):
    r"""Whether the sensor could have seen each landmark, were it at its mean.

    True when :math:`\mathbf{h}(\mathbf{x}, \boldsymbol{\mu}) = (\hat r, \hat\varphi)`
    has :math:`m_r < \hat r \le r_{\max} - m_r` and
    :math:`|\hat\varphi| \le \text{fov}/2 - m_\varphi`, with the margins
    :math:`m_r = 3\sqrt{2R_{rr}}` and :math:`m_\varphi = 3\sqrt{2R_{\varphi\varphi}}`:
    three standard deviations of the predicted measurement of a landmark seen
    once (its covariance :math:`\mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top` maps to
    :math:`\mathbf{R}` through :math:`\mathbf{H}`, plus the new measurement's
    :math:`\mathbf{R}`).  For the lesson's sensor the margins are 0.64 m and 8.5 deg.  With a noise
    ``model`` the margins are its standard deviations at each predicted range.
    """
    out = np.zeros(len(means), bool)
    off = np.any(means != pose[:2], axis=1)  # a mean on the sensor has no bearing: not in view
    if off.any():
        r, b = range_bearing(pose, means[off]).T
        if model is None:
            m_r = _VIEW_SIGMAS * math.sqrt(2.0 * float(R[0, 0]))
            m_b = _VIEW_SIGMAS * math.sqrt(2.0 * float(R[1, 1]))
        else:
            s_r, s_b = model.sigmas(r)
            m_r, m_b = _VIEW_SIGMAS * math.sqrt(2.0) * s_r, _VIEW_SIGMAS * math.sqrt(2.0) * s_b
        out[off] = (r > m_r) & (r <= max_range - m_r) & (np.abs(b) <= fov / 2 - m_b)
    return out


def _mergeable(state, i, opt) -> bool:
    r"""Whether landmark i's covariance describes its error (see the module docstring)."""
    return opt.jacobian_init or state.counts[i] >= 2


def _merge_touched(state, touched, opt):
    r"""Fuse touched landmarks with statistically indistinguishable neighbours.

    The neighbours searched are every live landmark within
    :math:`\sqrt{2\gamma_m\lambda}` of a touched mean (:math:`\gamma_m` the merge
    gate, :math:`\lambda` the running bound on every covariance's largest
    eigenvalue): :math:`d^2_{ab} \ge \|\boldsymbol{\mu}_a-\boldsymbol{\mu}_b\|^2 /
    \lambda_{\max}(\boldsymbol{\Sigma}_a+\boldsymbol{\Sigma}_b)` and
    :math:`\lambda_{\max}(\boldsymbol{\Sigma}_a+\boldsymbol{\Sigma}_b) \le 2\lambda`, so no
    landmark farther away can pass the test.  Returns the landmarks that survived a merge.
    """
    kept = []
    for a in touched:
        if state.status[a] == _DEAD:
            continue
        while _mergeable(state, a, opt):
            radius = math.sqrt(2.0 * opt.merge_gate * state.lam) * (1.0 + SAFETY)
            near = state.near(float(state.means[a, 0]), float(state.means[a, 1]), radius)
            # Two tentative landmarks are never merged: a merge adds their sightings,
            # and false alarms that fall near each other would confirm one another.
            need_confirmed = state.status[a] != _CONFIRMED
            others = np.array([b for b in near.tolist() if b != a and _mergeable(state, b, opt)
                               and not (need_confirmed and state.status[b] != _CONFIRMED)
                               and b not in state.distinct[a]], dtype=np.int64)
            if len(others) == 0:
                break
            # lmlib.fusion.difference_d2 of a against each candidate, in one call
            d2 = mahalanobis2(state.means[a] - state.means[others],
                              state.covs[a] + state.covs[others])
            k = int(np.argmin(d2))
            if d2[k] > opt.merge_gate:
                break
            b = int(others[k])
            # the older landmark survives, so indices of established landmarks stay put
            keep, drop = (a, b) if a < b else (b, a)
            mu, Sigma = fuse_gaussians(state.means[keep], state.covs[keep],
                                       state.means[drop], state.covs[drop])
            state.set(keep, mu, Sigma)
            state.counts[keep] += state.counts[drop]
            state.hits[keep] += state.hits[drop]
            state.chances[keep] = max(state.chances[keep], state.chances[drop])
            if max(state.status[keep], state.status[drop]) == _CONFIRMED:
                state.confirm(keep)
            state.kill(drop)
            state.parent[drop] = keep
            state.distinct[keep] |= state.distinct[drop]
            for x in state.distinct[drop]:
                state.distinct[x].add(keep)
            a = keep
            kept.append(keep)
    return kept


def map_landmarks_robust(poses, measurements, R, options=None, *, max_range=None, fov=None):
    r"""Build a landmark map from known poses and scans, with optional map management.

    Parameters
    ----------
    poses : array_like, shape (K, 3)
        Known robot poses ``(x, y, theta)`` (metres, metres, radians), one per scan.
    measurements : list of array_like
        ``K`` arrays of shape (M_k, 2): the ``(r, bearing)`` of each scan.
    R : array_like, shape (2, 2), or lmlib.noise.NoiseModel
        Measurement noise covariance, or a noise model giving each measurement's
        (:func:`lmlib.noise.noise_covariance`).
    options : MapperOptions, optional
        Which remedies to use; ``None`` means ``MapperOptions()``, the lesson's
        algorithm (same map as :func:`lmlib.map_landmarks`).  :data:`ROBUST`
        switches all of them on; :func:`sensor_options` is the recipe for a real sensor.
    max_range, fov : float > 0, optional
        The sensor's range (metres) and full field of view (radians), which
        count the chances of M-of-N and ``prune_sigma``; they override
        ``options.max_range`` and ``options.fov``.  Given by neither, the lesson's
        sensor for a constant R, and a ValueError for a noise model with chances
        to count.

    Returns
    -------
    LandmarkMap
        The landmarks kept at the end (with ``tentative``, confirmed ones only).
        ``associations[k][j]`` is the index of the landmark measurement j of
        scan k ended up in (after merges), or -1 if that landmark was pruned.

    Raises
    ------
    TypeError
        When ``options`` is not a :class:`MapperOptions`.
    ValueError
        On bad poses, measurements or R, or a noise model with chances to count
        and no sensor range and field of view.
    """
    if options is None:
        options = MapperOptions()
    if not isinstance(options, MapperOptions):
        raise ArgumentTypeError(f"options must be a MapperOptions, got {type(options).__name__}")
    P, scans = check_scans(poses, measurements)
    noise = as_noise(R)
    model = noise if isinstance(noise, NoiseModel) else None
    opt = options
    count_chances = opt.tentative or opt.prune_sigma is not None or opt.prune_unseen
    max_range, fov = _sensor(opt, max_range, fov, model is not None and count_chances)
    # R of the sensor's far end: the constant R, or the model's at max_range
    R_ = noise if model is None else model.covariance(np.array([max_range, 0.0]))
    R_rr, R_bb = float(R_[0, 0]), float(R_[1, 1])
    # Cells about as wide as the gate radius of a fresh landmark at the sensor's range.
    lam0 = opt.sigma0**2 if not opt.jacobian_init else max_range**2 * R_bb + R_rr
    state = _State(cell_size=max(_gate_radius(max_range, lam0, opt.gate, R_rr, R_bb), 1.0))
    raw = []  # per scan: internal index of the landmark each measurement went to
    new_status = _TENTATIVE if opt.tentative else _CONFIRMED
    M, N = opt.confirm_hits, opt.confirm_chances
    prune_lam = None if opt.prune_sigma is None else opt.prune_sigma**2

    for k, (pose, scan) in enumerate(zip(P, scans)):
        state.scan = k
        px, py = float(pose[0]), float(pose[1])
        # Each measurement's R: the constant one (the same object), or the model's.
        Rs = [R_] * len(scan) if model is None else list(model.covariance(scan)) if len(scan) else []
        # Every landmark that can pass the gate with measurement j lies within
        # r_j + rho(r_j) of the pose (the proven radius of lmlib.spatial_index), and every
        # one whose chances this scan counts lies within max_range of it.
        reach = max_range if count_chances else 0.0
        if state.n and len(scan):
            reach = max(reach, max(zr + _gate_radius(zr, state.lam, opt.gate, float(Rj[0, 0]),
                                                     float(Rj[1, 1]))
                                   for zr, Rj in zip(scan[:, 0].tolist(), Rs)))
        cand = state.near(px, py, reach) if state.n and reach > 0 else np.zeros(0, np.int64)
        chosen = np.empty(len(scan), np.int64)
        updated = []
        created = []

        if opt.association == "nearest":
            # The lesson's order: each measurement sees the map as the previous one left it,
            # including landmarks started earlier in the same scan.
            for j, z in enumerate(scan):
                best, best_d2 = -1, np.inf
                if len(cand):
                    # lmlib.innovations on arrays this function has checked
                    _, _, d2 = _innovations(pose, z, state.means[cand], state.covs[cand], Rs[j])
                    if opt.tentative:
                        # confirmed landmarks first: a tentative one gets the return only
                        # if no confirmed landmark passes the gate
                        conf = (state.status[cand] == _CONFIRMED) & (d2 <= opt.gate)
                        if conf.any():
                            d2 = np.where(conf, d2, np.inf)
                    b = int(np.argmin(d2))
                    best, best_d2 = int(cand[b]), float(d2[b])
                passed = best >= 0 and best_d2 <= opt.gate
                chosen[j] = _absorb(state, best if passed else -1, pose, z, Rs[j], opt,
                                    new_status, updated, created)
                if not passed:
                    cand = np.append(cand, chosen[j])
        else:
            if len(cand) and len(scan):
                # The d^2 table, row j against every candidate, in one call: measurement j
                # repeated once per candidate (the same numbers as one call per row).
                m, c = len(scan), len(cand)
                # with a model, R of row j repeated likewise: entries R[a, b] of shape (m c,)
                R_tab = R_ if model is None else np.repeat(np.array(Rs), c, axis=0).transpose(1, 2, 0)
                d2 = _innovations(pose, np.repeat(scan, c, axis=0).T, np.tile(state.means[cand], (m, 1)),
                                  np.tile(state.covs[cand], (m, 1, 1)), R_tab).d2.reshape(m, c)
                solve = _assign if opt.association == "assignment" else (
                    lambda t, g: _jcbb(t, g, opt.jcbb_confidence))
                if opt.tentative:
                    pick = _two_stage(d2, state.status[cand] == _CONFIRMED, opt.gate, solve)
                else:
                    pick = solve(d2, opt.gate)
            else:
                pick = np.full(len(scan), -1, np.int64)
            for j, z in enumerate(scan):
                target = int(cand[pick[j]]) if pick[j] >= 0 else -1
                chosen[j] = _absorb(state, target, pose, z, Rs[j], opt, new_status, updated,
                                    created)
        raw.append(chosen)

        # Landmarks that each took a different measurement of this scan are different
        # objects; remember it so that merging never fuses them.
        touched = sorted(set(updated) | set(created))
        if opt.merge and len(touched) > 1:
            for a in touched:
                state.distinct[a].update(b for b in touched if b != a)

        if count_chances:
            old = cand[state.status[cand] != _DEAD]
            old = old[~np.isin(old, created)]
            if len(old):
                hit = np.isin(old, updated)
                view = _in_view(pose, state.means[old], R_, max_range, fov, model)
                state.chances[old] += (hit | view).astype(np.int64)
                state.hits[old] += hit.astype(np.int64)
                state.misses[old] = np.where(hit, 0, state.misses[old] + view)
        else:
            old = np.zeros(0, np.int64)

        merged = _merge_touched(state, touched, opt) if opt.merge else []

        # Only landmarks whose hits or chances changed can change state.
        changed = set(old.tolist()) | set(created) | set(merged)
        if opt.tentative and opt.confirm_span is None:
            for i in sorted(changed & state.tentative):
                if state.hits[i] >= M:
                    state.confirm(i)
                elif state.chances[i] >= N:
                    state.kill(i)
        elif opt.tentative:
            span = opt.confirm_span
            hit_now = {int(i): j for j, i in enumerate(chosen.tolist())}
            for i in sorted(changed & state.tentative):
                age = k - state.born[i]
                j = hit_now.get(i, -1)
                if state.hits[i] >= M and j >= 0 and age >= span:
                    # the static check: confirmed if still where it was born, else pruned
                    # (its next return starts a fresh tentative landmark)
                    if _static(state, i, pose, scan[j], Rs[j], opt.gate):
                        state.confirm(i)
                    else:
                        state.kill(i)
                elif state.hits[i] < M and state.chances[i] >= N:
                    state.kill(i)
        if opt.prune_unseen:
            for i in sorted(changed):
                if state.status[i] != _DEAD and state.misses[i] >= max(N, state.counts[i]):
                    state.kill(i)
        if prune_lam is not None:
            for i in sorted(changed):
                if (state.status[i] != _DEAD and state.chances[i] >= N
                        and max_eigenvalue(state.covs[i]) > prune_lam):
                    state.kill(i)

    # Unconfirmed at the end of the run: not enough evidence to keep.
    for i in sorted(state.tentative):
        state.kill(i)
    keep = np.flatnonzero(state.status[: state.n] == _CONFIRMED)
    new_index = np.full(state.n, -1, np.int64)
    new_index[keep] = np.arange(len(keep))
    root = np.array([state.find(i) for i in range(state.n)], dtype=np.int64)
    final = new_index[root] if state.n else root
    associations = [final[c] if len(c) else np.zeros(0, np.int64) for c in raw]
    return LandmarkMap(state.means[keep].copy(), state.covs[keep].copy(),
                       state.counts[keep].copy(), associations)


#: Seconds between a tentative landmark's birth and the hit that may confirm it, in the
#: recipe: a walker (about 0.5 m/s) has moved more than a metre by then.
RECIPE_STATIC_TIME = 2.0


def sensor_options(noise, fov, max_range, *, scan_period=0.24, error_correlation=None,
                   confirm_span=None) -> MapperOptions:
    r"""The recipe for mapping with a real range-bearing sensor: the options to use.

    Exclusive association within a scan (``"assignment"``), Jacobian-propagated
    initial covariances, M-of-N confirmation (3 of 5) with the static check across
    ``confirm_span`` scans (moving objects cannot confirm), merging of duplicates,
    pruning of landmarks no longer seen (``prune_unseen``: ghosts of bursts of bad
    detections), and the covariance safeguard for errors correlated in time; the
    sensor's range and field of view are the ones given, never the lesson's.  Map
    with the calibration's ``variance_noise`` as ``R`` (:func:`map_landmarks_robust`):
    its standard deviations include the tails, which the EKF's averaging sees.

    Parameters
    ----------
    noise : NoiseModel, array_like (2, 2), or lmlib.calibration.NoiseCalibration
        The sensor's calibrated noise.  A calibration result also supplies the
        measured lag-one correlations (its ``rho``) unless ``error_correlation`` is given.
    fov : float > 0
        Full field of view, radians (<= 2 pi).
    max_range : float > 0
        Detection range, metres.
    scan_period : float > 0
        Seconds between scans (default the MRCLAM camera's 0.24 s; the lesson's
        simulator: 1 s).  The static check spans
        ``ceil(RECIPE_STATIC_TIME / scan_period)`` scans (2 s: 9 scans of the camera, 2 of the lesson).
    error_correlation : (float, float), optional
        Lag-one correlations (range, bearing) of consecutive errors; ``None`` and no
        calibration: the safeguard is off.
    confirm_span : int >= 1, optional
        Overrides the span computed from ``scan_period``; see :class:`MapperOptions`.

    Returns
    -------
    MapperOptions
    """
    rho = error_correlation
    if rho is None and hasattr(noise, "rho") and hasattr(noise, "noise"):
        rho = tuple(float(x) for x in np.clip(noise.rho, 0.0, 0.999))
        noise = noise.noise
    as_noise(noise, "noise")
    _check_number(fov, "fov")
    _check_number(max_range, "max_range")
    _check_number(scan_period, "scan_period")
    if confirm_span is None:
        confirm_span = max(1, math.ceil(RECIPE_STATIC_TIME / scan_period - 1e-9))
    return MapperOptions(association="assignment", jacobian_init=True, tentative=True,
                         merge=True, prune_unseen=True, max_range=float(max_range), fov=float(fov),
                         error_correlation=None if rho is None else tuple(rho),
                         confirm_span=confirm_span)
