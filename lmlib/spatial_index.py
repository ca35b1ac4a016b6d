r"""A uniform grid hash of moving points, and the gate radius that makes its pruning exact.

Why an index
------------
Nearest-neighbour association (:mod:`lmlib.association`) evaluates :math:`d_i^2`
against every landmark of the map, so one measurement costs :math:`O(N)` and a
run that maps :math:`N` landmarks costs :math:`O(N^2)`.  A landmark whose mean is
far from the point :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})` where the
measurement puts its landmark cannot pass the gate.  :func:`gate_radius` turns
"far" into a number that is a *proof*, and :class:`GridIndex` returns the
landmarks within that distance, so the mapper evaluates :math:`d^2` only on them
and still chooses exactly what the full scan chooses.

The bound
---------
Let the robot be at :math:`\mathbf{x} = (x, y, \theta)`, the measurement be
:math:`\mathbf{z} = (r, \varphi)`, and a landmark have mean :math:`\boldsymbol{\mu}`
at range :math:`\hat r > 0` and bearing :math:`\hat\varphi` from the robot, with
covariance :math:`\boldsymbol{\Sigma}` whose largest eigenvalue is at most
:math:`\lambda`.  The innovation is :math:`\mathbf{y} = (r - \hat r,\ \beta)` with
:math:`\beta = \operatorname{wrap}(\varphi - \hat\varphi) \in [-\pi, \pi)`, and
:math:`\mathbf{S} = \mathbf{H}\boldsymbol{\Sigma}\mathbf{H}^\top + \mathbf{R}`.

1. *One component at a time.*  For symmetric positive-definite :math:`\mathbf{S}`
   and any unit vector :math:`\mathbf{e}_j`, Cauchy-Schwarz applied to
   :math:`\mathbf{e}_j^\top\mathbf{y} = (\mathbf{S}^{1/2}\mathbf{e}_j)^\top(\mathbf{S}^{-1/2}\mathbf{y})`
   gives :math:`y_j^2 \le S_{jj}\,\mathbf{y}^\top\mathbf{S}^{-1}\mathbf{y}`, i.e.
   :math:`d^2 \ge y_j^2 / S_{jj}`.
2. *The diagonal of S.*  The rows of :math:`\mathbf{H}` are
   :math:`\mathbf{h}_r = (d_x, d_y)/\hat r` (length 1) and
   :math:`\mathbf{h}_\beta = (-d_y, d_x)/\hat r^2` (length :math:`1/\hat r`), so by the
   Rayleigh quotient :math:`S_{rr} \le \lambda + R_{rr}` and
   :math:`S_{\beta\beta} \le \lambda/\hat r^2 + R_{\beta\beta}`.
3. *Necessary conditions to pass a gate* :math:`d^2 \le G`:

   .. math::
       |r - \hat r| \le a := \sqrt{G(\lambda + R_{rr})}, \qquad
       \beta^2 \le G\left(\frac{\lambda}{\hat r^2} + R_{\beta\beta}\right).

   The first confines :math:`\hat r` to :math:`[t_0, t_1] = [\max(r - a, 0),\ r + a]`.
4. *From polar to Cartesian.*  Both :math:`\boldsymbol{\mu}` and
   :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})` are given in polar coordinates about
   the sensor, so by the law of cosines

   .. math::
       \|\boldsymbol{\mu} - \mathbf{g}(\mathbf{x}, \mathbf{z})\|^2
       = (r - \hat r)^2 + 2 r \hat r (1 - \cos\beta)
       = (r - \hat r)^2 + 4 r \hat r \sin^2(\beta/2).

   The cosine is :math:`2\pi`-periodic, so the *wrapped* innovation :math:`\beta`
   can be used: the wrap needs no special case.  With
   :math:`\sin^2(\beta/2) \le \min(1, \beta^2/4)` and step 3,

   .. math::
       4 r \hat r \sin^2(\beta/2) \le r\,\phi(\hat r), \qquad
       \phi(t) = \min\!\left(4t,\ G\left(\frac{\lambda}{t} + R_{\beta\beta}\, t\right)\right).

5. *The radius.*  Every landmark that can pass the gate lies in the closed disc of
   radius :math:`\rho` about :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`, with

   .. math::
       \rho^2 = a^2 + r \max_{t \in [t_0, t_1]} \phi(t).

   The maximum has a closed form: :math:`4t` increases, the second branch
   :math:`f(t) = G(\lambda/t + R_{\beta\beta} t)` is convex, and (when
   :math:`G R_{\beta\beta} < 4`) they cross once, at
   :math:`t^\ast = \sqrt{G\lambda / (4 - G R_{\beta\beta})}`; :math:`\phi = 4t` left
   of :math:`t^\ast` and :math:`f` right of it.  A convex function on an interval
   peaks at an end, so the maximum is :math:`4t_1` if :math:`t_1 \le t^\ast`,
   :math:`\max(f(t_0), f(t_1))` if :math:`t_0 \ge t^\ast`, and
   :math:`\max(4t^\ast, f(t_1))` otherwise (and :math:`4t_1` if
   :math:`G R_{\beta\beta} \ge 4`, when :math:`\phi = 4t` throughout).

The bound needs only an upper bound :math:`\lambda` on the largest eigenvalue of
*every* landmark covariance; the mapper keeps the largest value it has ever
stored.  The bound is exact arithmetic; :func:`gate_radius` inflates the gate,
:math:`\lambda` and the radius by a relative :data:`SAFETY` so that round-off in
the computed :math:`d^2` (relative error near :math:`10^{-15}`) can never make a
dropped landmark pass.

For the sensor of the lesson (:math:`\mathbf{R} = \operatorname{diag}(0.15^2,
(2^\circ)^2)`, gate 9.21, :math:`\lambda = \sigma_0^2 = 1.5^2`) the radius is about
8.3 m at a range of 8 m and 5.5 m at 1 m.

The index
---------
:class:`GridIndex` hashes each point to the square cell
:math:`(\lfloor x/c \rfloor, \lfloor y/c \rfloor)` of side :math:`c`.  Points are added
as the map grows and moved when an update changes a mean; both are :math:`O(1)`.
A disc query visits the cells its bounding square overlaps and keeps the points
inside the disc, so with a cell near the query radius it visits at most 9 cells
and its cost depends on the local density, not on the map's size
(Bentley's k-d tree is the tree-shaped alternative; a grid suits points that
are inserted and moved all the time).
"""

from __future__ import annotations

import math

import numpy as np

from ._validation import ArgumentTypeError, as_covariance, as_point, as_positive

#: Relative inflation of the gate, the eigenvalue bound and the radius, so that
#: floating-point round-off in d^2 cannot turn a pruned landmark into a passing one.
SAFETY = 1e-6


def max_eigenvalue(Sigma) -> float:
    r"""Largest eigenvalue of a symmetric 2x2 matrix, in closed form.

    .. math:: \lambda_{\max} = \tfrac{a + c}{2} + \sqrt{\left(\tfrac{a - c}{2}\right)^2 + b^2}
        \quad\text{for}\quad \begin{bmatrix} a & b \\ b & c \end{bmatrix}.

    Parameters
    ----------
    Sigma : ndarray, shape (2, 2)
        Symmetric matrix (checked by the caller).

    Returns
    -------
    float
    """
    a, b, c = float(Sigma[0, 0]), 0.5 * float(Sigma[0, 1] + Sigma[1, 0]), float(Sigma[1, 1])
    return 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)


def _phi_max(t0: float, t1: float, lam: float, gate: float, R_bb: float) -> float:
    """max over t in [t0, t1] of min(4 t, gate (lam / t + R_bb t)); see the module docstring."""
    gb = gate * R_bb
    if gb >= 4.0:
        return 4.0 * t1

    def f(t):
        return gate * (lam / t + R_bb * t)

    t_star = math.sqrt(gate * lam / (4.0 - gb))
    if t1 <= t_star:
        return 4.0 * t1
    if t0 >= t_star:
        return max(f(t0), f(t1))
    return max(4.0 * t_star, f(t1))


def _gate_radius(r: float, lam: float, gate: float, R_rr: float, R_bb: float) -> float:
    """:func:`gate_radius` on already-checked floats (the mapper's inner loop)."""
    g = gate * (1.0 + SAFETY)
    lam = lam * (1.0 + SAFETY)
    a = math.sqrt(g * (lam + R_rr))
    t0, t1 = max(r - a, 0.0), r + a
    rho2 = a * a + r * _phi_max(t0, t1, lam, g, R_bb)
    return math.sqrt(rho2) * (1.0 + SAFETY)


def gate_radius(r, lam, gate, R) -> float:
    r"""Radius of a disc about g(x, z) that holds every landmark able to pass the gate.

    A landmark whose covariance has largest eigenvalue at most ``lam`` and whose
    mean lies farther than this radius from :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`
    has :math:`d^2 > G` for the measurement :math:`\mathbf{z} = (r, \varphi)`,
    whatever the pose and the bearing (derivation in the module docstring):

    .. math::
        \rho^2 = a^2 + r \max_{t \in [\max(r - a, 0),\, r + a]}
        \min\!\left(4t,\ G\left(\frac{\lambda}{t} + R_{\beta\beta} t\right)\right),
        \qquad a = \sqrt{G(\lambda + R_{rr})}.

    Parameters
    ----------
    r : float > 0
        Measured range, metres.
    lam : float > 0
        Upper bound on the largest eigenvalue of every landmark covariance, m^2.
    gate : float > 0
        Threshold :math:`G` on d^2.
    R : array_like, shape (2, 2)
        Measurement noise covariance (only its diagonal enters the bound).

    Returns
    -------
    float
        The radius :math:`\rho` in metres, inflated by the relative :data:`SAFETY`.
    """
    R_ = as_covariance(R, "R", 2)
    return _gate_radius(as_positive(r, "r"), as_positive(lam, "lam"), as_positive(gate, "gate"),
                        float(R_[0, 0]), float(R_[1, 1]))


class GridIndex:
    r"""Points hashed to square cells of side ``cell_size``; supports insert, move and disc queries.

    Points get the ids 0, 1, 2, ... in the order they are inserted, so that the
    mapper's landmark index is the point's id.

    Parameters
    ----------
    cell_size : float > 0
        Side of a cell, metres.  Any value gives the same query results; a side
        close to the usual query radius keeps a query to at most 9 cells.
    """

    def __init__(self, cell_size):
        self.cell_size = as_positive(cell_size, "cell_size")
        self._cells: dict[tuple[int, int], list[int]] = {}
        self._pos = np.empty((64, 2))
        self._keys: list[tuple[int, int]] = []

    def __len__(self) -> int:
        return len(self._keys)

    @property
    def points(self) -> np.ndarray:
        """The stored points, shape (n, 2) (a view: do not modify)."""
        return self._pos[: len(self._keys)]

    def _key(self, x: float, y: float) -> tuple[int, int]:
        c = self.cell_size
        return math.floor(x / c), math.floor(y / c)

    def insert(self, point) -> int:
        """Add a point; returns its id (the number of points inserted before it)."""
        p = as_point(point, "point")
        return self._insert(float(p[0]), float(p[1]))

    def _insert(self, x: float, y: float) -> int:
        i = len(self._keys)
        if i == len(self._pos):  # grow by doubling: amortised O(1) appends, linear memory
            self._pos = np.concatenate([self._pos, np.empty_like(self._pos)])
        self._pos[i, 0], self._pos[i, 1] = x, y
        key = self._key(x, y)
        self._keys.append(key)
        self._cells.setdefault(key, []).append(i)
        return i

    def move(self, i, point) -> None:
        """Move point ``i`` to ``point``, re-hashing it if it changed cell."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise ArgumentTypeError(f"i must be the integer id of a stored point, got {i!r}")
        if not 0 <= i < len(self):
            raise ValueError(f"i must be the id of a stored point, 0 <= i < {len(self)}, got {i!r}")
        p = as_point(point, "point")
        self._move(int(i), float(p[0]), float(p[1]))

    def _move(self, i: int, x: float, y: float) -> None:
        self._pos[i, 0], self._pos[i, 1] = x, y
        key = self._key(x, y)
        old = self._keys[i]
        if key != old:
            members = self._cells[old]
            members.remove(i)
            if not members:
                del self._cells[old]
            self._keys[i] = key
            self._cells.setdefault(key, []).append(i)

    def query_disc(self, center, radius) -> np.ndarray:
        r"""Ids of the points within ``radius`` of ``center`` (closed disc), in increasing order.

        Parameters
        ----------
        center : array_like, shape (2,)
            Centre of the disc, metres.
        radius : float >= 0
            Radius, metres.

        Returns
        -------
        ndarray of int64, shape (k,)
            Sorted ids :math:`i` with :math:`\|\mathbf{p}_i - \mathbf{c}\| \le` ``radius``.
        """
        c = as_point(center, "center")
        if isinstance(radius, bool) or not isinstance(radius, (int, float, np.integer, np.floating)):
            raise ArgumentTypeError(f"radius must be a number >= 0, got {radius!r}")
        if not (math.isfinite(radius) and radius >= 0.0):
            raise ValueError(f"radius must be a finite number >= 0, got {radius!r}")
        return self._query_disc(float(c[0]), float(c[1]), float(radius))

    def _query_cells(self, cx: float, cy: float, radius: float) -> np.ndarray:
        """Sorted ids of every point in a cell that the disc's bounding square overlaps.

        A superset of the disc's points (all of them, plus some near its corners),
        which is all the mapper needs: evaluating d^2 on a few extra candidates
        costs less than the distance test that would remove them.
        """
        ix0, iy0 = self._key(cx - radius, cy - radius)
        ix1, iy1 = self._key(cx + radius, cy + radius)
        cells = self._cells
        if (ix1 - ix0 + 1) * (iy1 - iy0 + 1) <= len(cells):
            found: list[int] = []
            for ix in range(ix0, ix1 + 1):
                for iy in range(iy0, iy1 + 1):
                    members = cells.get((ix, iy))
                    if members:
                        found += members
        else:  # a window wider than the occupied cells: visit those instead
            found = [i for (ix, iy), members in cells.items()
                     if ix0 <= ix <= ix1 and iy0 <= iy <= iy1 for i in members]
        ids = np.array(found, dtype=np.int64)
        ids.sort()
        return ids

    def _query_disc(self, cx: float, cy: float, radius: float) -> np.ndarray:
        ids = self._query_cells(cx, cy, radius)
        if len(ids) == 0:
            return ids
        d = self._pos[ids]
        dx, dy = d[:, 0] - cx, d[:, 1] - cy
        return ids[dx * dx + dy * dy <= radius * radius]
